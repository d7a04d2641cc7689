//! N environments stepped in parallel on all cores (rayon), with autoreset: an env whose
//! episode ends is reset in the same call, and the finished episode's final observation and
//! info are kept beside the new episode's first observation.

use rayon::prelude::*;

use serde::{Deserialize, Serialize};

use crate::env::{Env, Info, ToolChoice};
use crate::expert;
use crate::frame_stack::{FrameStack, Stacked};
use crate::rng::Rng;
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
    /// Env steps the action was applied for (the action repeat, fewer if the episode ended).
    pub env_steps: u32,
    /// The paper's reward ([`crate::task::reward`], k_w = the arena's width) summed over those
    /// steps, whatever shaping scale the env trains on.
    pub paper_reward: f32,
    /// req1 held after one of those steps.
    pub reached_tool: bool,
    /// req2 held after one of those steps.
    pub grasped_tool: bool,
}

/// How one env reached its current state: the generator as it was when the current episode was
/// reset, and every action since. Episodes are deterministic, so replaying this rebuilds the
/// env, its frame stack and its physics bit for bit: a checkpoint stores this instead of
/// serialising the physics engine's internals (at most 500 steps of replay per env).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeLog {
    /// The env's generator just before the current episode's reset drew the placement.
    pub rng_at_reset: Rng,
    /// The actions applied since that reset, in order.
    pub actions: Vec<[f32; 4]>,
    /// How many of the first `actions` were the scripted expert's (an expert start, see
    /// [`ExpertStarts`]); 0 for an episode that the learner played from its reset.
    #[serde(default)]
    pub expert_steps: u32,
    /// The expert start was grasp-anchored ([`ExpertStarts::grasp_share`]); false for
    /// success-anchored ones and the reset.
    #[serde(default)]
    pub grasp_anchored: bool,
    /// The episode was drawn to start from the reset: not drawn as an expert start (false
    /// for an expert start whose expert failed and so began at the reset too, and in older
    /// checkpoints). A curriculum's graduation reads only these, an unbiased sample of
    /// placements; the expert's failures are the hardest ones.
    #[serde(default)]
    pub drawn_from_reset: bool,
    /// The start settings this episode was reset with, when a [`StartMix`] drew them (`None`:
    /// the env's own, and in older checkpoints). [`VecEnv::restore`] replays with them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start: Option<crate::start::StartSettings>,
    /// A [`StartMix`] drew its variant for this episode (false: its base, or no mix; written
    /// only when true).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub start_variant: bool,
}

/// A training aid, not the paper's (off unless set): each episode's start settings are drawn
/// from two, `variant` with probability `variant_share` and `base` otherwise — a start-pose
/// curriculum's current rung beside the run's own start (`corvid_rl::start_curriculum`). The
/// draw comes from a generator seeded by the episode's own generator (as [`ExpertStarts`]'s),
/// so it is as deterministic as the placement, and the env's stream of generators is unchanged.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StartMix {
    /// The run's own start settings (drawn with probability 1 − `variant_share`).
    pub base: crate::start::StartSettings,
    /// The other start settings.
    pub variant: crate::start::StartSettings,
    /// The share of episodes that start with `variant`, in [0, 1].
    pub variant_share: f32,
}

impl StartMix {
    /// Checks the share and both settings; the message names what is wrong.
    pub fn validate(&self) -> Result<(), EnvError> {
        if !(0.0..=1.0).contains(&self.variant_share) {
            return Err(EnvError::BadSetting(format!(
                "start mix variant_share must be in [0, 1], got {}",
                self.variant_share
            )));
        }
        self.base.validate()?;
        self.variant.validate()
    }
}

/// Mixed into the episode's generator to draw a [`StartMix`]'s choice (any constant other
/// than [`EXPERT_START_SALT`]).
const START_MIX_SALT: u64 = 0x57A2_7B1E_0DD5_F00D;

/// A training aid, off unless set (not the paper's): some episodes begin with the scripted
/// expert playing the approach, and the learner takes over shortly before the expert would
/// close the claws on the handle (the "start from a demonstration's states" curriculum of
/// Salimans & Chen, 2018). The episode's step counter and time limit include the expert's steps.
/// Whether an episode is an expert start, and how early the handover is, are drawn from a
/// generator seeded by the episode's own generator, so they are as deterministic as the
/// episode's placement, and the env's stream of placements is the same as without this aid.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ExpertStarts {
    /// Share of episodes that begin with the expert's approach (0 = off, the paper).
    pub probability: f32,
    /// The handover is this many steps or fewer (uniform, `min_rewind_steps` included) before
    /// the anchor.
    pub max_rewind_steps: u32,
    /// The handover is at least this many steps before the anchor (0 by default).
    #[serde(default)]
    pub min_rewind_steps: u32,
    /// What the rewind counts back from.
    #[serde(default)]
    pub anchor: StartAnchor,
    /// With a success anchor: the share of expert starts that are grasp-anchored instead,
    /// 0 to `grasp_max_rewind_steps` steps before the expert would close the claws (0 = none;
    /// drawn only when above 0, so the other streams are unchanged). A reverse curriculum's
    /// frontier is judged on the success-anchored starts only ([`EpisodeLog::grasp_anchored`]).
    #[serde(default)]
    pub grasp_share: f32,
    /// The grasp-anchored starts' largest rewind.
    #[serde(default)]
    pub grasp_max_rewind_steps: u32,
}

/// The expert's step that [`ExpertStarts`] hands over before.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StartAnchor {
    /// The step on which the expert would start closing the claws on the handle: the learner
    /// takes over the grasp and everything after it.
    #[default]
    Grasp,
    /// The step on which the expert's episode succeeds (the object in the strip): with the
    /// rewind anywhere along the expert's whole episode, the reverse curriculum's starts
    /// (drag first, then the sweep, the turn, the grasp, the approach). Episodes the expert
    /// fails start from the reset. The rewind is at least 1 step (the success itself is not a
    /// start), and a rewind past the expert's first step is the reset.
    Success,
}

impl ExpertStarts {
    /// Checks the values; the message names the field.
    pub fn validate(&self) -> Result<(), EnvError> {
        if !(0.0..=1.0).contains(&self.probability) {
            return Err(EnvError::BadSetting(format!(
                "expert start probability must be in [0, 1], got {}",
                self.probability
            )));
        }
        if !(0.0..=1.0).contains(&self.grasp_share) {
            return Err(EnvError::BadSetting(format!(
                "expert start grasp_share must be in [0, 1], got {}",
                self.grasp_share
            )));
        }
        if self.grasp_share > 0.0 && self.anchor != StartAnchor::Success {
            return Err(EnvError::BadSetting(
                "expert start grasp_share is a share of success-anchored starts".into(),
            ));
        }
        if self.min_rewind_steps > self.max_rewind_steps {
            return Err(EnvError::BadSetting(format!(
                "expert start min_rewind_steps {} exceeds max_rewind_steps {}",
                self.min_rewind_steps, self.max_rewind_steps
            )));
        }
        Ok(())
    }
}

/// Mixed into the episode's generator to draw the expert start (any constant: it only has to
/// differ from what the placement sampler draws).
const EXPERT_START_SALT: u64 = 0xE4E7_5A17_0D0C_C0DE;

/// A vector of environments with frame stacking.
pub struct VecEnv {
    envs: Vec<Env>,
    stacks: Vec<FrameStack>,
    logs: Vec<EpisodeLog>,
    expert_starts: ExpertStarts,
    start_mix: Option<StartMix>,
    action_repeat: u32,
}

/// The most env steps one action may be held for ([`VecEnv::set_action_repeat`]).
pub const MAX_ACTION_REPEAT: u32 = 8;

impl VecEnv {
    /// One env per tool choice, each stacking `stack` snapshots.
    pub fn new(tools: Vec<ToolChoice>, stack: usize) -> VecEnv {
        let n = tools.len();
        VecEnv {
            envs: tools.into_iter().map(Env::new).collect(),
            stacks: (0..n).map(|_| FrameStack::new(stack)).collect(),
            logs: (0..n)
                .map(|_| EpisodeLog {
                    rng_at_reset: Rng::new(0),
                    actions: Vec::new(),
                    expert_steps: 0,
                    grasp_anchored: false,
                    drawn_from_reset: true,
                    start: None,
                    start_variant: false,
                })
                .collect(),
            expert_starts: ExpertStarts::default(),
            start_mix: None,
            action_repeat: 1,
        }
    }

    /// A training aid, not the paper's (1 = off): every [`VecEnv::step`] applies each env's
    /// action for `n` env steps (fewer if the episode ends), summing their rewards, so a
    /// policy decides at 100 / `n` Hz. Every env step is logged and stacked as without it, so
    /// [`VecEnv::restore`] replays it unchanged. At most [`MAX_ACTION_REPEAT`].
    pub fn set_action_repeat(&mut self, n: u32) -> Result<(), EnvError> {
        if !(1..=MAX_ACTION_REPEAT).contains(&n) {
            return Err(EnvError::BadSetting(format!(
                "action repeat must be 1 to {MAX_ACTION_REPEAT} env steps, got {n}"
            )));
        }
        self.action_repeat = n;
        Ok(())
    }

    /// Env steps per [`VecEnv::step`] (1 = the paper's).
    pub fn action_repeat(&self) -> u32 {
        self.action_repeat
    }

    /// Turns expert starts on or off from the next reset on (see [`ExpertStarts`]).
    pub fn set_expert_starts(&mut self, starts: ExpertStarts) -> Result<(), EnvError> {
        starts.validate()?;
        self.expert_starts = starts;
        Ok(())
    }

    /// The expert-start setting.
    pub fn expert_starts(&self) -> ExpertStarts {
        self.expert_starts
    }

    /// Draws each episode's start settings from `mix` from every env's next reset on (see
    /// [`StartMix`]); `None` turns it off, every env going back to the last mix's base.
    pub fn set_start_mix(&mut self, mix: Option<StartMix>) -> Result<(), EnvError> {
        if let Some(m) = &mix {
            m.validate()?;
        } else if let Some(old) = self.start_mix {
            self.set_start_settings(old.base)?;
        }
        self.start_mix = mix;
        Ok(())
    }

    /// The start-mix setting.
    pub fn start_mix(&self) -> Option<StartMix> {
        self.start_mix
    }

    /// Sets what every env's observations carry (see [`Env::set_obs_mode`]); with
    /// [`crate::ObsMode::State`] the stacked pixels are empty.
    pub fn set_obs_mode(&mut self, mode: crate::ObsMode) {
        for e in &mut self.envs {
            e.set_obs_mode(mode);
        }
    }

    /// Sets k_w of every env's reward shaping (see [`Env::set_shaping_scale`]).
    pub fn set_shaping_scale(&mut self, metres: f32) -> Result<(), EnvError> {
        self.envs
            .iter_mut()
            .try_for_each(|e| e.set_shaping_scale(metres))
    }

    /// Sets how the tool lies at every env's next resets (see [`Env::set_start_settings`]).
    pub fn set_start_settings(
        &mut self,
        start: crate::start::StartSettings,
    ) -> Result<(), EnvError> {
        self.envs
            .iter_mut()
            .try_for_each(|e| e.set_start_settings(start))
    }

    /// Rebuilds envs from their logs (see [`EpisodeLog`]): each env gets the reward shaping
    /// scale `shaping_scale_m`, the start settings `start` and the observations `obs_mode`, is reset from its logged
    /// generator and replays its logged actions. Returns the envs with each one's current stacked observation and info. Fails if
    /// a log does not fit its env (an episode that ends during the replay, or a bad action).
    pub fn restore(
        tools: Vec<ToolChoice>,
        stack: usize,
        logs: Vec<EpisodeLog>,
        shaping_scale_m: f32,
        start: crate::start::StartSettings,
        obs_mode: crate::ObsMode,
    ) -> Result<(VecEnv, Vec<(Stacked, Info)>), EnvError> {
        if logs.len() != tools.len() {
            return Err(EnvError::BadAction(format!(
                "{} episode logs for {} envs",
                logs.len(),
                tools.len()
            )));
        }
        let mut venv = VecEnv::new(tools, stack);
        venv.set_shaping_scale(shaping_scale_m)?;
        venv.set_start_settings(start)?;
        venv.set_obs_mode(obs_mode);
        let current = venv
            .envs
            .par_iter_mut()
            .zip(venv.stacks.par_iter_mut())
            .zip(logs.par_iter())
            .map(|((env, stack), log)| replay(env, stack, log, |_| {}))
            .collect::<Result<Vec<_>, EnvError>>()?;
        venv.logs = logs;
        Ok((venv, current))
    }

    /// Each env's log since its current episode began (what [`VecEnv::restore`] needs).
    pub fn logs(&self) -> &[EpisodeLog] {
        &self.logs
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
        let starts = self.expert_starts;
        let mix = self.start_mix;
        self.envs
            .par_iter_mut()
            .zip(self.stacks.par_iter_mut())
            .zip(self.logs.par_iter_mut())
            .enumerate()
            .map(|(i, ((env, stack), log))| {
                let s = seed.wrapping_add(i as u64);
                env.set_rng(Rng::new(s));
                start_episode(env, stack, log, &starts, mix.as_ref())
            })
            .collect()
    }

    /// Steps every env with its action (`actions.len()` must equal [`VecEnv::len`]).
    pub fn step(&mut self, actions: &[[f32; 4]]) -> Result<Vec<VecStep>, EnvError> {
        let starts = self.expert_starts;
        let mix = self.start_mix;
        let repeat = self.action_repeat;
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
            .zip(self.logs.par_iter_mut())
            .zip(actions.par_iter())
            .map(|(((env, stack), log), action)| {
                step_one(env, stack, log, action, &starts, mix.as_ref(), repeat)
            })
            .collect()
    }

    /// The envs, for inspection.
    pub fn envs(&self) -> &[Env] {
        &self.envs
    }
}

/// Resets `env` from `log`'s generator and applies its actions, calling `each` with every
/// stacked observation on the way (the reset's first); returns the last one and its info.
/// An episode that ends before its last logged action is an error.
fn replay(
    env: &mut Env,
    stack: &mut FrameStack,
    log: &EpisodeLog,
    mut each: impl FnMut(&Stacked),
) -> Result<(Stacked, Info), EnvError> {
    if let Some(start) = log.start {
        env.set_start_settings(start)?;
    }
    env.set_rng(log.rng_at_reset.clone());
    let (obs, mut info) = env.reset(None, None)?;
    let mut stacked = stack.reset(&obs);
    each(&stacked);
    for (k, action) in log.actions.iter().enumerate() {
        let step = env.step(action)?;
        if (step.terminated || step.truncated) && k + 1 < log.actions.len() {
            return Err(EnvError::BadAction(format!(
                "episode log replay ended early at step {}",
                k + 1
            )));
        }
        stacked = stack.push(&step.obs);
        info = step.info;
        each(&stacked);
    }
    Ok((stacked, info))
}

/// The stacked observations of a logged episode, re-simulated in a fresh env of `tool` with
/// k_w `shaping_scale_m`, the start settings `start` and the observations `obs_mode` (no
/// pixels in [`crate::ObsMode::State`]): the reset's and the one after each logged action
/// (`log.actions.len() + 1` in all). What DAgger's dataset keeps instead of frames.
pub fn replay_observations(
    tool: ToolChoice,
    stack: usize,
    log: &EpisodeLog,
    shaping_scale_m: f32,
    start: crate::start::StartSettings,
    obs_mode: crate::ObsMode,
) -> Result<Vec<Stacked>, EnvError> {
    let mut env = Env::new(tool);
    env.set_shaping_scale(shaping_scale_m)?;
    env.set_start_settings(start)?;
    env.set_obs_mode(obs_mode);
    let mut frames = FrameStack::new(stack);
    let mut all = Vec::with_capacity(log.actions.len() + 1);
    replay(&mut env, &mut frames, log, |s| all.push(s.clone()))?;
    Ok(all)
}

fn step_one(
    env: &mut Env,
    stack: &mut FrameStack,
    log: &mut EpisodeLog,
    action: &[f32; 4],
    starts: &ExpertStarts,
    mix: Option<&StartMix>,
    repeat: u32,
) -> Result<VecStep, EnvError> {
    let (mut reward, mut paper_reward) = (0.0, 0.0);
    let (mut reached_tool, mut grasped_tool) = (false, false);
    let mut env_steps = 0;
    loop {
        let step = env.step(action)?;
        log.actions.push(*action);
        let stacked = stack.push(&step.obs);
        env_steps += 1;
        reward += step.reward;
        let info = &step.info;
        paper_reward += crate::task::reward(&info.points, &info.req, info.step).reward;
        reached_tool |= info.req.reach_tool;
        grasped_tool |= info.req.grasp_tool;
        let ended = step.terminated || step.truncated;
        if ended || env_steps >= repeat {
            let (obs, final_obs) = if ended {
                let (first, _) = start_episode(env, stack, log, starts, mix)?;
                (first, Some(stacked))
            } else {
                (stacked, None)
            };
            return Ok(VecStep {
                obs,
                reward,
                terminated: step.terminated,
                truncated: step.truncated,
                info: step.info,
                final_obs,
                env_steps,
                paper_reward,
                reached_tool,
                grasped_tool,
            });
        }
    }
}

/// Starts `env`'s next episode from its generator's current state, with the expert's approach
/// first if `starts` draws an expert start (see [`ExpertStarts`]) and with the start settings
/// `mix` draws, if any (see [`StartMix`]); rewrites `log` and `stack`.
/// Returns the stacked observation and info the learner acts on first.
fn start_episode(
    env: &mut Env,
    stack: &mut FrameStack,
    log: &mut EpisodeLog,
    starts: &ExpertStarts,
    mix: Option<&StartMix>,
) -> Result<(Stacked, Info), EnvError> {
    log.rng_at_reset = env.rng().clone();
    log.actions.clear();
    log.expert_steps = 0;
    log.grasp_anchored = false;
    log.drawn_from_reset = true;
    log.start = None;
    log.start_variant = false;
    if let Some(m) = mix {
        let mut draw = log.rng_at_reset.clone();
        let mut draw = Rng::new(draw.next_u64() ^ START_MIX_SALT);
        let variant = draw.unit() < m.variant_share;
        let start = if variant { m.variant } else { m.base };
        env.set_start_settings(start)?;
        log.start = Some(start);
        log.start_variant = variant;
    }
    let (obs, info) = env.reset(None, None)?;
    let first = (stack.reset(&obs), info);
    if starts.probability <= 0.0 {
        return Ok(first);
    }
    let mut draw = log.rng_at_reset.clone();
    let mut draw = Rng::new(draw.next_u64() ^ EXPERT_START_SALT);
    if draw.unit() >= starts.probability {
        return Ok(first);
    }
    log.drawn_from_reset = false;
    let span = starts
        .max_rewind_steps
        .saturating_sub(starts.min_rewind_steps);
    let rewind = (starts.min_rewind_steps as u64 + draw.below(span as u64 + 1)) as usize;
    // A grasp-anchored share of success-anchored starts, drawn only when set.
    let grasp_instead = starts.grasp_share > 0.0 && draw.unit() < starts.grasp_share;
    let (anchor, rewind) = if grasp_instead {
        let r = draw.below(starts.grasp_max_rewind_steps as u64 + 1) as usize;
        (StartAnchor::Grasp, r)
    } else {
        (starts.anchor, rewind)
    };
    // Steps do not draw from the env's generator, so resetting from `rng_at_reset` again gives
    // the same episode; an expert that does not get to its anchor leaves no prefix.
    // The success itself is no start: a success-anchored rewind is at least one step.
    let (mut actions, rewind) = match anchor {
        StartAnchor::Grasp => (
            expert::approach_actions(env, first.1)?.unwrap_or_default(),
            rewind,
        ),
        StartAnchor::Success => (
            expert::solve_actions(env, first.1)?.unwrap_or_default(),
            rewind.max(1),
        ),
    };
    actions.truncate(actions.len().saturating_sub(rewind));
    env.set_rng(log.rng_at_reset.clone());
    let (obs, mut info) = env.reset(None, None)?;
    let mut stacked = stack.reset(&obs);
    for action in &actions {
        let step = env.step(action)?;
        stacked = stack.push(&step.obs);
        info = step.info;
    }
    log.expert_steps = actions.len() as u32;
    log.grasp_anchored = grasp_instead && !actions.is_empty();
    log.actions = actions;
    Ok((stacked, info))
}
