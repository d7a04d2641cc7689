//! Opt-in start-state settings that the paper leaves open: how the tool lies at reset.
//!
//! ReachDrag-v0 is [`StartSettings::V0`] and stays bit-for-bit what it was (its random numbers
//! are drawn as before, so its episodes and digests do not change). The other settings exist to
//! measure how discoverable the grasp is (`corvid probe grasp`): in v0 the tool's angle is
//! uniform, so the handle's grasp axis, along which the open claws must slide onto the stem's
//! end, points anywhere, while the arm starts pointing straight up. The paper says only that
//! the tool is "placed randomly … within reach of the agent".

use serde::{Deserialize, Serialize};

use crate::params::{HANDLE_MAX_RADIUS_M, HANDLE_MIN_RADIUS_M};
use crate::EnvError;

/// How the tool is placed at reset. Angles in radians, distances in metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartSettings {
    /// Spread of the tool's angle around the radial direction: the angle is the direction
    /// from the arm's base to the handle plus a uniform draw from ±spread, so the grasp axis
    /// points away from the base and the gripper approaches the handle by reaching outwards.
    /// π or more is v0's uniform angle (drawn exactly as v0 draws it).
    pub tool_angle_spread_rad: f32,
    /// The handle's distance from the base, [min, max], within v0's range
    /// [`HANDLE_MIN_RADIUS_M`, `HANDLE_MAX_RADIUS_M`] (v0 uses the whole range).
    pub handle_radius_m: [f32; 2],
    /// The arm's start pose: `None` is v0's (pointing straight up); `Some(d)` starts the open
    /// gripper aligned with the handle's grasp axis, its pinch point `d` behind the handle
    /// (the pose the scripted expert's approach passes through), with the arm and gripper
    /// clear of the tool. At least [`MIN_BEHIND_HANDLE_M`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub arm_behind_handle_m: Option<f32>,
}

/// The smallest `arm_behind_handle_m` (m): nearer, the open gripper would overlap the handle.
pub const MIN_BEHIND_HANDLE_M: f32 = 0.09;
/// The largest `arm_behind_handle_m` (m).
pub const MAX_BEHIND_HANDLE_M: f32 = 0.30;

impl StartSettings {
    /// ReachDrag-v0's start state.
    pub const V0: StartSettings = StartSettings {
        tool_angle_spread_rad: std::f32::consts::PI,
        handle_radius_m: [HANDLE_MIN_RADIUS_M, HANDLE_MAX_RADIUS_M],
        arm_behind_handle_m: None,
    };

    /// Whether these are v0's settings (the tool's angle uniform, the whole radius range, the
    /// arm upright).
    pub fn is_v0(&self) -> bool {
        self.uniform_angle()
            && self.handle_radius_m == Self::V0.handle_radius_m
            && self.arm_behind_handle_m.is_none()
    }

    /// Whether the tool's angle is uniform, drawn as v0 draws it.
    pub fn uniform_angle(&self) -> bool {
        self.tool_angle_spread_rad >= std::f32::consts::PI
    }

    /// Checks the settings: a spread that is a number ≥ 0, a radius range inside v0's, and a
    /// start distance behind the handle in [`MIN_BEHIND_HANDLE_M`, `MAX_BEHIND_HANDLE_M`].
    pub fn validate(&self) -> Result<(), EnvError> {
        let s = self.tool_angle_spread_rad;
        if !s.is_finite() || s < 0.0 {
            return Err(EnvError::BadSetting(format!(
                "tool_angle_spread_rad must be a number ≥ 0 (π or more for v0's uniform angle), got {s}"
            )));
        }
        let [lo, hi] = self.handle_radius_m;
        // A little slack for a range written out in decimals.
        let (v0_lo, v0_hi) = (HANDLE_MIN_RADIUS_M - 1e-4, HANDLE_MAX_RADIUS_M + 1e-4);
        if !(lo.is_finite() && hi.is_finite() && v0_lo <= lo && lo < hi && hi <= v0_hi) {
            return Err(EnvError::BadSetting(format!(
                "handle_radius_m must be [min, max] with {HANDLE_MIN_RADIUS_M} ≤ min < max ≤ {HANDLE_MAX_RADIUS_M:.3} m, got [{lo}, {hi}]"
            )));
        }
        if let Some(d) = self.arm_behind_handle_m {
            if !(MIN_BEHIND_HANDLE_M..=MAX_BEHIND_HANDLE_M).contains(&d) {
                return Err(EnvError::BadSetting(format!(
                    "arm_behind_handle_m must be in [{MIN_BEHIND_HANDLE_M}, {MAX_BEHIND_HANDLE_M}] m, got {d}"
                )));
            }
        }
        Ok(())
    }
}

impl Default for StartSettings {
    fn default() -> Self {
        Self::V0
    }
}
