//! The ReachDrag environment (`ReachDrag-v0`) of Corvid: a planar arm with a gripper must grasp
//! a T-, L- or I-shaped tool and drag an out-of-reach object into the target strip along the
//! bottom of the arena (Nguyen & Choe, AAAI 2021).
//!
//! Layers, one concept per module: [`params`] (constants with units), [`tool`] (tool shapes as
//! data), [`world`] (rapier2d physics and named accessors), [`kinematics`], [`task`] (req
//! predicates and the staged reward), [`sampler`] (initial states), [`render`] (the rasteriser),
//! [`mod@env`] (the Gymnasium-style `Env`), [`frame_stack`], [`vec_env`], [`trace`] (episode files),
//! [`expert`] (the scripted controller) and [`check`] (the environment checker).
#![warn(missing_docs)]

pub mod check;
pub mod env;
pub mod expert;
pub mod frame_stack;
pub mod kinematics;
pub mod params;
pub mod render;
pub mod rng;
pub mod sampler;
pub mod scene_noise;
pub mod start;
pub mod state_obs;
pub mod task;
pub mod tool;
pub mod trace;
pub mod vec_env;
pub mod video;
pub mod world;

/// Everything that can go wrong when using the environment.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    /// A tool name that is not one of `T`, `L_left`, `L_right`, `I`, `random`.
    #[error("unknown tool `{0}` (expected T, L_left, L_right, I or random)")]
    UnknownTool(String),
    /// A tool description that does not parse or is not physically meaningful.
    #[error("bad tool description: {0}")]
    BadToolShape(String),
    /// An action of the wrong length, or with a NaN or infinite value.
    #[error("bad action: {0}")]
    BadAction(String),
    /// `step` before the first `reset`.
    #[error("step called before reset")]
    NotReset,
    /// `step` after the episode terminated or was truncated, without a reset.
    #[error("step called after the episode ended; call reset first")]
    EpisodeOver,
    /// The initial-state sampler found no placement for a tool (it is too big for the arena).
    #[error("no valid initial placement found for tool `{0}`")]
    NoPlacement(String),
    /// A trace file that is not valid.
    #[error("bad trace: {0}")]
    Trace(String),
    /// An environment setting out of its range.
    #[error("bad setting: {0}")]
    BadSetting(String),
    /// A file could not be read or written.
    #[error("{0}: {1}")]
    Io(String, #[source] std::io::Error),
}

pub use env::{Env, Info, Observation, ResetOptions, Step, ToolChoice};
pub use state_obs::{ObsMode, STATE_DIM, STATE_NAMES};
pub use tool::{ToolKind, ToolShape};
