//! N environments stepped in parallel on all cores (rayon), with autoreset: an env whose
//! episode ends is reset in the same call, and the finished episode's final observation and
//! info are kept beside the new episode's first observation.

use rayon::prelude::*;

use crate::env::{Env, Info, ToolChoice};
use crate::frame_stack::{FrameStack, Stacked};
use crate::EnvError;

/// The result of [`VecEnv::step`] for one env.
#[derive(Debug, Clone)]
pub struct VecStep {
    /// The observation to act on next (the new episode's first if this one ended), stacked.
    pub obs: Stacked,
    /// The reward of the step.
    pub reward: f32,
    /// The episode terminated (success) with this step.
    pub terminated: bool,
    /// The episode was truncated with this step.
    pub truncated: bool,
    /// The step's info (of the finished episode, if it ended).
    pub info: Info,
    /// If the episode ended: its final stacked observation (for bootstrapping truncations).
    pub final_obs: Option<Stacked>,
}

/// A vector of environments with frame stacking.
pub struct VecEnv {
    envs: Vec<Env>,
    stacks: Vec<FrameStack>,
}

impl VecEnv {
    /// One env per tool choice, each stacking `stack` snapshots.
    pub fn new(tools: Vec<ToolChoice>, stack: usize) -> VecEnv {
        let n = tools.len();
        VecEnv {
            envs: tools.into_iter().map(Env::new).collect(),
            stacks: (0..n).map(|_| FrameStack::new(stack)).collect(),
        }
    }

    /// Number of environments.
    pub fn len(&self) -> usize {
        self.envs.len()
    }

    /// Whether there are no environments.
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    /// Resets every env; env `i` gets seed `seed + i`, and later autoresets continue each
    /// env's own stream.
    pub fn reset(&mut self, seed: u64) -> Result<Vec<(Stacked, Info)>, EnvError> {
        self.envs
            .par_iter_mut()
            .zip(self.stacks.par_iter_mut())
            .enumerate()
            .map(|(i, (env, stack))| {
                let (obs, info) = env.reset(Some(seed.wrapping_add(i as u64)), None)?;
                Ok((stack.reset(&obs), info))
            })
            .collect()
    }

    /// Steps every env with its action (`actions.len()` must equal [`VecEnv::len`]).
    pub fn step(&mut self, actions: &[[f32; 4]]) -> Result<Vec<VecStep>, EnvError> {
        if actions.len() != self.envs.len() {
            return Err(EnvError::BadAction(format!(
                "expected {} actions (one per env), got {}",
                self.envs.len(),
                actions.len()
            )));
        }
        self.envs
            .par_iter_mut()
            .zip(self.stacks.par_iter_mut())
            .zip(actions.par_iter())
            .map(|((env, stack), action)| step_one(env, stack, action))
            .collect()
    }

    /// The envs, for inspection.
    pub fn envs(&self) -> &[Env] {
        &self.envs
    }
}

fn step_one(env: &mut Env, stack: &mut FrameStack, action: &[f32; 4]) -> Result<VecStep, EnvError> {
    let step = env.step(action)?;
    let stacked = stack.push(&step.obs);
    if step.terminated || step.truncated {
        let (obs, _) = env.reset(None, None)?;
        let first = stack.reset(&obs);
        Ok(VecStep {
            obs: first,
            reward: step.reward,
            terminated: step.terminated,
            truncated: step.truncated,
            info: step.info,
            final_obs: Some(stacked),
        })
    } else {
        Ok(VecStep {
            obs: stacked,
            reward: step.reward,
            terminated: false,
            truncated: false,
            info: step.info,
            final_obs: None,
        })
    }
}
