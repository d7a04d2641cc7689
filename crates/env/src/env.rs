//! `ReachDrag-v0` with Gymnasium's contract in Rust types: `reset(seed, options) -> (obs, info)`
//! and `step(action) -> Step { obs, reward, terminated, truncated, info }`. Terminated is the
//! task's end (req4, success); truncated is the 500-step limit. The env owns one seeded PRNG:
//! the same seed and actions give bit-identical episodes.

use serde::{Deserialize, Serialize};

use crate::params::*;
use crate::render::Renderer;
use crate::rng::Rng;
use crate::start::{Arena, StartSettings};
use crate::state_obs::{state_vector, ObsMode, STATE_DIM};
use crate::task::{self, Requirements, RewardTerms, TaskPoints};
use crate::tool::{ToolKind, ToolShape};
use crate::trace::{Trace, TraceStep};
use crate::world::{BodyState, Contacts, World};
use crate::{sampler, EnvError};

/// The environment's id; a change of dynamics or reward bumps the version.
pub const ENV_ID: &str = "ReachDrag-v0";
/// Length of an action.
pub const ACTION_DIM: usize = 4;
/// Length of the proprioceptive observation.
pub const PROPRIO_DIM: usize = 8;
/// Lower bounds of the proprioceptive values (the observation space): the joint angles'
/// limits with a margin for the soft limit constraints, a closed claw, and speeds no arm of
/// these masses and torques reaches (rad, m, rad/s, m/s).
pub const PROPRIO_LOW: [f32; PROPRIO_DIM] = [
    -std::f32::consts::TAU,
    -std::f32::consts::PI,
    -std::f32::consts::PI,
    0.0,
    -100.0,
    -100.0,
    -100.0,
    -5.0,
];
/// Upper bounds of the proprioceptive values; see [`PROPRIO_LOW`].
pub const PROPRIO_HIGH: [f32; PROPRIO_DIM] = [
    std::f32::consts::TAU,
    std::f32::consts::PI,
    std::f32::consts::PI,
    0.05,
    100.0,
    100.0,
    100.0,
    5.0,
];
/// Bytes of one RGB observation image (55 × 48 × 3).
pub const PIXELS_LEN: usize = OBS_HEIGHT * OBS_WIDTH * 3;

/// Which tool an episode uses.
#[derive(Debug, Clone, PartialEq)]
pub enum ToolChoice {
    /// Always this built-in variant.
    Fixed(ToolKind),
    /// Each episode one of the four built-in variants, with equal probability.
    Random,
    /// A tool from a description file (for tests of generalisation to unseen shapes).
    Custom(ToolShape),
}

impl ToolChoice {
    /// Parses `T`, `L_left`, `L_right`, `I` or `random`.
    pub fn parse(name: &str) -> Result<Self, EnvError> {
        if name == "random" {
            Ok(ToolChoice::Random)
        } else {
            ToolKind::parse(name).map(ToolChoice::Fixed)
        }
    }
}

/// Options of [`Env::reset`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ResetOptions {
    /// Overrides the env's tool choice from this episode on.
    pub tool: Option<ToolChoice>,
}

/// Which half of the arena the object started in (the paper's tables split on it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Hash, PartialOrd, Ord)]
#[serde(rename_all = "lowercase")]
pub enum Half {
    /// The object's start is above the arena's mid-height.
    Upper,
    /// At or below it.
    Lower,
}

/// One observation: a 55×48 RGB image, 8 proprioceptive values, and the privileged state.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// RGB bytes, row-major from the top-left, shape [55, 48, 3]; empty in [`ObsMode::State`].
    pub pixels: Vec<u8>,
    /// Positions of j1, j2, j3 (rad) and the gripper's claw opening (m), then the angular
    /// velocities of j1, j2, j3 (rad/s) and the opening's rate (m/s).
    pub proprio: [f32; PROPRIO_DIM],
    /// The privileged state vector ([`crate::state_obs::STATE_NAMES`]): a training aid, not
    /// part of the paper's observation.
    pub state: [f32; STATE_DIM],
}

/// Everything a step reports besides the observation: the typed form of Gymnasium's `info`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Info {
    /// Steps taken in this episode (0 after reset).
    pub step: u32,
    /// The built-in tool variant, or `None` for a custom shape.
    pub tool: Option<ToolKind>,
    /// Where the object started.
    pub start_half: Half,
    /// req1…req4 now.
    pub req: Requirements,
    /// The reward terms of this step (all zero after reset).
    pub terms: RewardTerms,
    /// p_G, p_L, p_R, p_H, p_E, p_O, p_T.
    pub points: TaskPoints,
    /// Contacts now.
    pub contacts: Contacts,
    /// The claws hold the tool: both touch it and req2 holds.
    pub grasping: bool,
    /// The gripper command of the last action (true: closing).
    pub gripper_closing: bool,
    /// Poses and velocities of the movable bodies.
    pub state: BodyState,
    /// req4 was reached (the episode terminated with success).
    pub success: bool,
    /// The arena the episode runs in (v0's unless a variant sets it; absent from v0's
    /// serialised infos, so their traces are unchanged): the walls a scripted controller
    /// must keep the tool off.
    #[serde(default, skip_serializing_if = "Arena::is_v0")]
    pub arena: Arena,
}

/// The result of [`Env::step`].
#[derive(Debug, Clone)]
pub struct Step {
    /// The observation after the step.
    pub obs: Observation,
    /// The reward of the step.
    pub reward: f32,
    /// The task ended (success).
    pub terminated: bool,
    /// The time limit ended the episode.
    pub truncated: bool,
    /// Details.
    pub info: Info,
}

/// A validated action: torques in N·m and the gripper command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    /// Joint torques (N·m) after clipping and scaling.
    pub torques: [f32; 3],
    /// Close the claws.
    pub close: bool,
}

/// Checks and converts a raw action: 4 finite values; the first three are clipped to [−1, 1]
/// and scaled by [`MAX_JOINT_TORQUE_NM`]; the fourth closes the gripper if > 0.
pub fn command_from_action(action: &[f32]) -> Result<Command, EnvError> {
    if action.len() != ACTION_DIM {
        return Err(EnvError::BadAction(format!(
            "expected {ACTION_DIM} values, got {}",
            action.len()
        )));
    }
    if let Some(i) = action.iter().position(|a| !a.is_finite()) {
        return Err(EnvError::BadAction(format!(
            "value {i} is {} (actions must be finite)",
            action[i]
        )));
    }
    let torques = [0, 1, 2].map(|i| action[i].clamp(-1.0, 1.0) * MAX_JOINT_TORQUE_NM[i]);
    Ok(Command {
        torques,
        close: action[3] > 0.0,
    })
}

struct Episode {
    world: World,
    tool: Option<ToolKind>,
    start_half: Half,
    steps: u32,
    done: bool,
    last_info: Info,
    trace: Option<Trace>,
}

/// The ReachDrag environment.
pub struct Env {
    rng: Rng,
    tool_choice: ToolChoice,
    renderer: Renderer,
    episode: Option<Episode>,
    record: bool,
    seed: Option<u64>,
    /// k_w of the reward's shaping terms (m); `None` is the paper's, the arena's width
    /// ([`task::K_W_M`] in v0's arena).
    shaping_scale_m: Option<f32>,
    /// Whether observations carry the image.
    obs_mode: ObsMode,
    /// How the tool lies at reset; v0's unless set.
    start: StartSettings,
}

impl Env {
    /// A new environment; call [`Env::reset`] before stepping.
    pub fn new(tool_choice: ToolChoice) -> Env {
        Env {
            rng: Rng::new(0),
            tool_choice,
            renderer: Renderer::new(1),
            episode: None,
            record: false,
            seed: None,
            shaping_scale_m: None,
            obs_mode: ObsMode::Pixels,
            start: StartSettings::V0,
        }
    }

    /// Sets how the tool lies at the next resets (see [`StartSettings`]; v0's by default).
    /// Settings that fail [`StartSettings::validate`] are an error and change nothing.
    pub fn set_start_settings(&mut self, start: StartSettings) -> Result<(), EnvError> {
        start.validate()?;
        // The renderer follows at the next reset, with the world: an episode under way keeps
        // being drawn with the gripper and walls it is simulated with.
        self.start = start;
        Ok(())
    }

    /// How the tool lies at reset.
    pub fn start_settings(&self) -> StartSettings {
        self.start
    }

    /// Sets what observations carry from the next one on: in [`ObsMode::State`] the image is not
    /// rendered (the dynamics, rewards and state vectors are the same in both modes).
    pub fn set_obs_mode(&mut self, mode: ObsMode) {
        self.obs_mode = mode;
    }

    /// What observations carry.
    pub fn obs_mode(&self) -> ObsMode {
        self.obs_mode
    }

    /// Sets k_w, the distance scale of the reward's shaping terms (m); the default is the
    /// paper's, the arena's width ([`task::K_W_M`] in v0's arena; a variant's arena
    /// ([`StartSettings::arena_metres_per_pixel`]) brings its own). Only the reward changes,
    /// never the dynamics.
    /// Not finite or not positive is an error.
    pub fn set_shaping_scale(&mut self, metres: f32) -> Result<(), EnvError> {
        if !metres.is_finite() || metres <= 0.0 {
            return Err(EnvError::BadSetting(format!(
                "reward shaping scale must be a positive number of metres, got {metres}"
            )));
        }
        self.shaping_scale_m = Some(metres);
        Ok(())
    }

    /// k_w of the reward's shaping terms (m).
    pub fn shaping_scale(&self) -> f32 {
        self.shaping_scale_m
            .unwrap_or_else(|| self.start.arena().width_m())
    }

    /// Record every step of each episode in a [`Trace`] (see [`Env::trace`]).
    pub fn set_recording(&mut self, on: bool) {
        self.record = on;
    }

    /// The trace of the current (or just finished) episode, if recording.
    pub fn trace(&self) -> Option<&Trace> {
        self.episode.as_ref().and_then(|e| e.trace.as_ref())
    }

    /// The env's random generator state (for checkpoints).
    pub fn rng(&self) -> &Rng {
        &self.rng
    }

    /// Replaces the env's random generator (to rebuild an env from a checkpoint's log).
    pub fn set_rng(&mut self, rng: Rng) {
        self.rng = rng;
    }

    /// Starts an episode. `seed` re-seeds the env's generator (Gymnasium semantics: without a
    /// seed the stream continues, so consecutive episodes differ).
    pub fn reset(
        &mut self,
        seed: Option<u64>,
        options: Option<ResetOptions>,
    ) -> Result<(Observation, Info), EnvError> {
        if let Some(s) = seed {
            self.rng = Rng::new(s);
        }
        self.seed = seed;
        if let Some(tool) = options.and_then(|o| o.tool) {
            if let ToolChoice::Custom(shape) = &tool {
                shape.validate()?;
            }
            self.tool_choice = tool;
        }
        let built_in = |k: ToolKind| match self.start.handle_width_m {
            Some(w) => k.shape_with_bar_width(w),
            None => k.shape(),
        };
        let (kind, shape) = match &self.tool_choice {
            ToolChoice::Fixed(k) => (Some(*k), built_in(*k)),
            ToolChoice::Random => {
                let k = ToolKind::ALL[self.rng.below(4) as usize];
                (Some(k), built_in(k))
            }
            ToolChoice::Custom(s) => {
                if self.start.handle_width_m.is_some() {
                    return Err(EnvError::BadSetting(format!(
                        "handle_width_m sets the built-in tools' width; the custom tool `{}` brings its own",
                        s.name
                    )));
                }
                (None, s.clone())
            }
        };
        let placement = sampler::sample_with(&mut self.rng, &shape, &self.start)
            .ok_or_else(|| EnvError::NoPlacement(shape.name.clone()))?;
        let arena = self.start.arena();
        let start_half = if placement.object_position[1] > arena.mid_y_m() {
            Half::Upper
        } else {
            Half::Lower
        };
        let world = World::with_variant(&shape, &placement, self.start.gripper(), arena);
        self.renderer.set_gripper(world.gripper());
        if self.renderer.arena() != world.arena() {
            self.renderer.set_arena(world.arena()); // redraws the background
        }
        let mut episode = Episode {
            world,
            tool: kind,
            start_half,
            steps: 0,
            done: false,
            last_info: placeholder_info(start_half, kind, arena),
            trace: None,
        };
        let info = make_info(&episode, RewardTerms::default(), false, false);
        episode.last_info = info;
        if self.record {
            let mut trace = Trace::new(seed, kind, &shape, start_half, info.state);
            trace.start = (!self.start.is_v0()).then_some(self.start);
            episode.trace = Some(trace);
        }
        self.episode = Some(episode);
        Ok((self.observe(), info))
    }

    /// Advances one step of [`STEP_DT_S`] with `action` (see [`command_from_action`]).
    pub fn step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        let command = command_from_action(action)?;
        let episode = self.episode.as_mut().ok_or(EnvError::NotReset)?;
        // The episode's own arena: new start settings apply from the next reset.
        let shaping_scale_m = self
            .shaping_scale_m
            .unwrap_or_else(|| episode.world.arena().width_m());
        if episode.done {
            return Err(EnvError::EpisodeOver);
        }
        episode.world.step(command.torques, command.close);
        episode.steps += 1;
        let probe = make_info(episode, RewardTerms::default(), command.close, false);
        let terms =
            task::reward_with_scale(&probe.points, &probe.req, episode.steps, shaping_scale_m);
        let terminated = probe.req.object_reach_target;
        let truncated = !terminated && episode.steps >= MAX_EPISODE_STEPS;
        episode.done = terminated || truncated;
        let info = make_info(episode, terms, command.close, terminated);
        episode.last_info = info;
        if let Some(trace) = episode.trace.as_mut() {
            trace.steps.push(TraceStep {
                action: [action[0], action[1], action[2], action[3]],
                reward: terms.reward,
                terminated,
                truncated,
                info,
            });
        }
        Ok(Step {
            obs: self.observe(),
            reward: terms.reward,
            terminated,
            truncated,
            info,
        })
    }

    /// The last step's (or the reset's) info.
    pub fn info(&self) -> Option<&Info> {
        self.episode.as_ref().map(|e| &e.last_info)
    }

    /// The physics world of the current episode (for the scripted expert and tests).
    pub fn world(&self) -> Option<&World> {
        self.episode.as_ref().map(|e| &e.world)
    }

    /// The shape of the current tool.
    pub fn tool_shape(&self) -> Option<&ToolShape> {
        self.world().map(|w| w.tool_shape())
    }

    fn observe(&mut self) -> Observation {
        let episode = self
            .episode
            .as_ref()
            .expect("observe is only called during an episode"); // callers hold an episode
        let state = episode.last_info.state;
        let pixels = match self.obs_mode {
            ObsMode::Pixels => {
                let mut pixels = vec![0; PIXELS_LEN];
                self.renderer
                    .render_into(episode.world.tool_shape(), &state, &mut pixels);
                pixels
            }
            ObsMode::State => Vec::new(),
        };
        Observation {
            pixels,
            proprio: proprio(&state),
            state: state_vector(&episode.last_info),
        }
    }

    /// A frame of the current state at `scale` × the observation's resolution (RGB, row-major).
    pub fn render(&self, scale: u32) -> Option<Vec<u8>> {
        let e = self.episode.as_ref()?;
        let mut r = Renderer::new(scale);
        r.set_gripper(e.world.gripper());
        r.set_arena(e.world.arena());
        Some(r.render(e.world.tool_shape(), &e.last_info.state))
    }
}

/// The 8 proprioceptive values of a state.
pub fn proprio(s: &BodyState) -> [f32; PROPRIO_DIM] {
    [
        s.joints[0],
        s.joints[1],
        s.joints[2],
        s.claw_opening,
        s.joint_velocities[0],
        s.joint_velocities[1],
        s.joint_velocities[2],
        s.claw_opening_velocity,
    ]
}

fn placeholder_info(start_half: Half, tool: Option<ToolKind>, arena: Arena) -> Info {
    let z = [0.0; 2];
    Info {
        step: 0,
        tool,
        start_half,
        req: Requirements::default(),
        terms: RewardTerms::default(),
        points: TaskPoints {
            gripper: z,
            left_claw: z,
            right_claw: z,
            handle: z,
            tool_end: z,
            object: z,
            target: z,
        },
        contacts: Contacts::default(),
        grasping: false,
        gripper_closing: false,
        state: BodyState {
            joints: [0.0; 3],
            joint_velocities: [0.0; 3],
            claw_opening: 0.0,
            claw_opening_velocity: 0.0,
            tool_pose: [0.0; 3],
            tool_velocity: [0.0; 3],
            object_position: z,
            object_velocity: z,
        },
        success: false,
        arena,
    }
}

fn make_info(e: &Episode, terms: RewardTerms, closing: bool, success: bool) -> Info {
    let w = &e.world;
    let (left, right) = w.claw_tips();
    let object = w.object_position();
    let points = TaskPoints {
        gripper: w.gripper_pinch(),
        left_claw: left,
        right_claw: right,
        handle: w.tool_handle(),
        tool_end: w.tool_end(),
        object,
        target: task::target_point(object),
    };
    let req = task::requirements_with_reach(
        &points,
        w.tool_shape().tip_length,
        w.gripper().half_claw_length_m(),
    );
    let contacts = w.contacts();
    Info {
        step: e.steps,
        tool: e.tool,
        start_half: e.start_half,
        req,
        terms,
        points,
        contacts,
        grasping: task::is_grasping(&req, &contacts),
        gripper_closing: closing,
        state: w.body_state(),
        success,
        arena: w.arena(),
    }
}
