//! Episode traces: every step's poses, velocities, contacts, actions, rewards and flags, so
//! analysis and rendering never re-run a policy.
//!
//! # File format (`corvid-trace`, version 1)
//! One JSON object (UTF-8, `.json`):
//! - `format`: `"corvid-trace"`, `version`: `1`, `env_id`: `"ReachDrag-v0"`;
//! - `seed`: the reset seed or `null`; `tool`: `"T" | "L_left" | "L_right" | "I" | null` (custom);
//! - `tool_shape`: the tool's description (see [`crate::tool::ToolShape`]);
//! - `start_half`: `"upper" | "lower"`; `initial`: the [`BodyState`] after reset;
//! - `steps`: one object per step, in order: `action` (the 4 raw values), `reward`,
//!   `terminated`, `truncated` and `info` (the step's [`Info`]: req flags, reward terms,
//!   p_G…p_T, contacts, grasp state and the full [`BodyState`]).
//!
//! Units as in [`crate::params`]: metres, radians, seconds; one step is 10 ms.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::env::{Half, Info, ENV_ID};
use crate::tool::{ToolKind, ToolShape};
use crate::world::BodyState;
use crate::EnvError;

/// The value of a trace file's `format` field.
pub const TRACE_FORMAT: &str = "corvid-trace";
/// The trace format version this code writes and reads.
pub const TRACE_VERSION: u32 = 1;

/// One recorded step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TraceStep {
    /// The action as given (before clipping).
    pub action: [f32; 4],
    /// The reward received.
    pub reward: f32,
    /// The task ended with this step.
    pub terminated: bool,
    /// The time limit ended the episode with this step.
    pub truncated: bool,
    /// Everything the step reported.
    pub info: Info,
}

/// A whole episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trace {
    /// Always [`TRACE_FORMAT`].
    pub format: String,
    /// Always [`TRACE_VERSION`] for files this code writes.
    pub version: u32,
    /// The environment id.
    pub env_id: String,
    /// The seed given to reset, if any.
    pub seed: Option<u64>,
    /// The built-in tool, or `None` for a custom shape.
    pub tool: Option<ToolKind>,
    /// The tool's geometry.
    pub tool_shape: ToolShape,
    /// Where the object started.
    pub start_half: Half,
    /// The state after reset.
    pub initial: BodyState,
    /// The start settings, when they are not v0's (absent in v0's traces, which are as
    /// before).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start: Option<crate::start::StartSettings>,
    /// The steps.
    pub steps: Vec<TraceStep>,
}

impl Trace {
    /// An empty trace for an episode that starts in `initial`.
    pub fn new(
        seed: Option<u64>,
        tool: Option<ToolKind>,
        tool_shape: &ToolShape,
        start_half: Half,
        initial: BodyState,
    ) -> Trace {
        Trace {
            format: TRACE_FORMAT.into(),
            version: TRACE_VERSION,
            env_id: ENV_ID.into(),
            seed,
            tool,
            tool_shape: tool_shape.clone(),
            start_half,
            initial,
            start: None,
            steps: Vec::new(),
        }
    }

    /// Whether the episode reached the target.
    pub fn success(&self) -> bool {
        self.steps.last().is_some_and(|s| s.terminated)
    }

    /// The sum of rewards.
    pub fn total_reward(&self) -> f32 {
        self.steps.iter().map(|s| s.reward).sum()
    }

    /// The states of the episode, the initial one first.
    pub fn states(&self) -> Vec<BodyState> {
        std::iter::once(self.initial)
            .chain(self.steps.iter().map(|s| s.info.state))
            .collect()
    }

    /// A 64-bit FNV-1a digest of every float and flag of the episode, bit for bit: equal
    /// digests mean identical trajectories.
    pub fn digest(&self) -> u64 {
        let mut h = Fnv::new();
        let mut state = |s: &BodyState| {
            for x in s
                .joints
                .iter()
                .chain(&s.joint_velocities)
                .chain(&s.tool_pose)
            {
                h.f32(*x);
            }
            for x in s
                .tool_velocity
                .iter()
                .chain(&s.object_position)
                .chain(&s.object_velocity)
            {
                h.f32(*x);
            }
            h.f32(s.claw_opening);
            h.f32(s.claw_opening_velocity);
        };
        state(&self.initial);
        for s in &self.steps {
            state(&s.info.state);
        }
        for s in &self.steps {
            h.f32(s.reward);
            h.byte(s.terminated as u8 | (s.truncated as u8) << 1 | (s.info.grasping as u8) << 2);
        }
        h.0
    }

    /// Writes the trace as JSON, atomically (a temporary file renamed into place).
    pub fn save(&self, path: &Path) -> Result<(), EnvError> {
        let text = serde_json::to_string(self).map_err(|e| EnvError::Trace(e.to_string()))?;
        let tmp = path.with_extension("json.tmp");
        std::fs::write(&tmp, text).map_err(|e| EnvError::Io(tmp.display().to_string(), e))?;
        std::fs::rename(&tmp, path).map_err(|e| EnvError::Io(path.display().to_string(), e))
    }

    /// Reads and checks a trace file.
    pub fn load(path: &Path) -> Result<Trace, EnvError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| EnvError::Io(path.display().to_string(), e))?;
        let trace: Trace = serde_json::from_str(&text)
            .map_err(|e| EnvError::Trace(format!("{}: {e}", path.display())))?;
        if trace.format != TRACE_FORMAT || trace.version != TRACE_VERSION {
            return Err(EnvError::Trace(format!(
                "{}: not a {TRACE_FORMAT} v{TRACE_VERSION} file (format `{}`, version {})",
                path.display(),
                trace.format,
                trace.version
            )));
        }
        Ok(trace)
    }
}

/// FNV-1a, 64 bits.
struct Fnv(u64);

impl Fnv {
    fn new() -> Fnv {
        Fnv(0xcbf2_9ce4_8422_2325)
    }
    fn byte(&mut self, b: u8) {
        self.0 ^= b as u64;
        self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
    }
    fn f32(&mut self, x: f32) {
        for b in x.to_bits().to_le_bytes() {
            self.byte(b);
        }
    }
}
