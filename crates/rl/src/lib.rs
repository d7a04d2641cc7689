//! The learner of Corvid. So far: the paper's network as explicit layers over the `gemm` crate,
//! each with `forward` and `backward` proven by finite differences ([`layers`], [`network`]).
//! K-FAC, ACKTR, A2C, GAE and the trainer are the rest of the learner issue.
#![warn(missing_docs)]

pub mod checkpoint;
pub mod gae;
pub mod kfac;
pub mod layers;
pub mod linalg;
pub mod network;
pub mod normalizer;
pub mod policy;
pub mod rmsprop;
pub mod tensorboard;
pub mod trainer;
