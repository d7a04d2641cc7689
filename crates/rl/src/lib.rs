//! The learner of Corvid: the paper's network as explicit layers over faer's matrix products, each
//! with `forward` and `backward` proven by finite differences ([`layers`], [`network`]); the
//! Gaussian policy, GAE, K-FAC (ACKTR), RMSprop (A2C) and PPO (a state policy's); one learner step on any batch
//! ([`learn`]), the training loop over ReachDrag ([`trainer`]), checkpoints and TensorBoard.
#![warn(missing_docs)]

pub mod aux_state;
pub mod checkpoint;
pub mod curriculum;
pub mod dagger;
pub mod demos;
pub mod gae;
pub mod gemm_bench;
pub mod head_fit;
pub mod kfac;
pub mod layers;
pub mod learn;
pub mod linalg;
pub mod network;
pub mod normalizer;
pub mod patch_gram;
pub mod perception;
pub mod policy;
pub mod ppo;
pub mod rmsprop;
pub mod run;
pub mod sac;
pub mod start_curriculum;
pub mod state_input;
pub mod tensorboard;
pub mod trainer;
