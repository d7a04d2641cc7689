//! Corvid's analysis: evaluation with confidence intervals (Table 1), behaviour labels from
//! episode traces with their evidence (Tables 2–4, failure modes), training-curve plots and the
//! HTML report. It reads traces and checkpoints; it never changes the environment or learner.

#![warn(missing_docs)]

pub mod behaviour;
pub mod eval;
pub mod imitation;
pub mod pictures;
pub mod probe;
pub mod report;
pub mod stats;
pub mod tables;
