//! Opt-in settings that the paper leaves open: how the tool lies at reset, the gripper's
//! geometry (claw length and opening; see [`Gripper`]), and the arena's size against the arm
//! (see [`Arena`]).
//!
//! ReachDrag-v0 is [`StartSettings::V0`] and stays bit-for-bit what it was (its random numbers
//! are drawn as before, so its episodes and digests do not change). The other settings exist to
//! measure how discoverable the grasp is (`corvid probe grasp`): in v0 the tool's angle is
//! uniform, so the handle's grasp axis, along which the open claws must slide onto the stem's
//! end, points anywhere, while the arm starts pointing straight up. The paper says only that
//! the tool is "placed randomly … within reach of the agent".

use serde::{Deserialize, Serialize};

use crate::params::{
    ARENA_HEIGHT_M, ARENA_WIDTH_M, ARM_REACH_M, CLAW_LENGTH_M, CLAW_MAX_OPENING_M,
    CLAW_THICKNESS_M, HANDLE_MAX_RADIUS_M, HANDLE_MIN_RADIUS_M, J3_TO_PINCH_M, LINK3_TO_PALM_M,
    OBS_HEIGHT, OBS_METRES_PER_PIXEL, OBS_WIDTH, PALM_DEPTH_M, PALM_WIDTH_M, TOOL_BAR_WIDTH_M,
};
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
    /// The claws' length (m), in [[`CLAW_LENGTH_M`], [`MAX_CLAW_LENGTH_M`]]; `None` is v0's
    /// 6 cm. req1's radius is half of it. The pinch point stays where v0 has it (8 cm ahead
    /// of j3), so the arm's reach, the sampler's annuli and the object's distance beyond reach
    /// do not change: longer claws start further back, the palm moving towards j3.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub claw_length_m: Option<f32>,
    /// The open claws' distance from the gripper's centre line to each inner face (m), in
    /// [[`CLAW_MAX_OPENING_M`], [`MAX_CLAW_OPENING_M`]]; `None` is v0's 3.5 cm (2.25 cm of
    /// clearance each side of the 2.5 cm bar).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub claw_max_opening_m: Option<f32>,
    /// Tool variant: the width of the built-in tools' bars, the handle's included (m,
    /// [`MIN_HANDLE_WIDTH_M`] to v0's 2.5 cm; `None` = v0's). A narrower handle leaves the open
    /// claws more clearance each side. The stem's length, the handle point and the tips' lengths
    /// stay v0's. Custom tool shapes bring their own widths, and this setting is an error with
    /// them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub handle_width_m: Option<f32>,
    /// The arena's size against the arm ([`Arena`]): metres per observation pixel, in
    /// [[`MIN_METRES_PER_PIXEL`], v0's [`OBS_METRES_PER_PIXEL`]]; `None` is v0's 2.5 cm. The
    /// image stays 48 × 55 and the arm, tools and object keep their sizes, so a finer scale
    /// shrinks the arena around the arm and draws the arm larger.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub arena_metres_per_pixel: Option<f32>,
    /// With `arm_behind_handle_m`: the arm starts this fraction of the way, joint by joint,
    /// from that aligned pose to v0's upright one (0 = the aligned pose, 1 = upright; `None`
    /// = 0), the arm and gripper still clear of the tool. A path of start poses from the
    /// near-handle start, which the paper's exploration can learn from, back to v0's, for a
    /// start-pose curriculum. The tool's and the object's draws are those of
    /// `arm_behind_handle_m` (a placement whose blended pose would touch the tool is drawn
    /// again).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub arm_upright_blend: Option<f32>,
}

/// The finest arena scale (m per pixel): the arena is then 0.736 m × 0.848 m, the least that
/// holds the object's start band (up to 0.48 m from the base, 0.32 m up, plus a variant
/// gripper's growth) below its top wall and 0.12 m inside its side walls.
pub const MIN_METRES_PER_PIXEL: f32 = 0.016;

/// The arena: the walls' box around the arm, and the camera that draws it into the 48 × 55
/// observation, one pixel per `metres_per_pixel` with a one-pixel wall all round. v0's is
/// [`Arena::V0`] (2.5 cm per pixel: 1.15 m × 1.325 m inside, the gripper reaching 0.36 m, so
/// the grasp's 2.25 cm of clearance falls inside one pixel). A finer scale keeps the arm's base
/// (on the centre line, 0.32 m above the bottom wall), the target strip along the bottom, the
/// bodies' sizes and the physics, and brings the side and top walls in: the arena's scale
/// against the arm, which the paper leaves open. The paper's k_w is the arena's width, so an
/// env's default shaping scale follows it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Arena {
    /// Metres per observation pixel (and the walls' thickness).
    pub metres_per_pixel: f32,
}

impl Arena {
    /// ReachDrag-v0's arena: the constants of [`crate::params`].
    pub const V0: Arena = Arena {
        metres_per_pixel: OBS_METRES_PER_PIXEL,
    };

    /// Whether this is v0's arena.
    pub fn is_v0(&self) -> bool {
        *self == Arena::V0
    }

    /// The walls' thickness (m): one pixel.
    pub fn wall_m(&self) -> f32 {
        self.metres_per_pixel
    }

    /// The width inside the walls (m); v0's is [`ARENA_WIDTH_M`] to the bit.
    pub fn width_m(&self) -> f32 {
        OBS_WIDTH as f32 * self.metres_per_pixel - 2.0 * self.metres_per_pixel
    }

    /// The height inside the walls (m); v0's is [`ARENA_HEIGHT_M`] to the bit.
    pub fn height_m(&self) -> f32 {
        OBS_HEIGHT as f32 * self.metres_per_pixel - 2.0 * self.metres_per_pixel
    }

    /// The height dividing the arena's upper and lower halves (m; the paper's tables split on
    /// it).
    pub fn mid_y_m(&self) -> f32 {
        self.height_m() / 2.0
    }

    /// Whether `p` lies inside the walls with `margin` to spare (m).
    pub fn holds(&self, p: [f32; 2], margin: f32) -> bool {
        p[0].abs() <= self.width_m() / 2.0 - margin
            && p[1] >= margin
            && p[1] <= self.height_m() - margin
    }
}

impl Default for Arena {
    fn default() -> Self {
        Arena::V0
    }
}

// v0's arena reproduces the constants exactly (the digests depend on it).
const _: () = assert!(ARENA_WIDTH_M == OBS_WIDTH as f32 * 0.025 - 2.0 * 0.025);
const _: () = assert!(ARENA_HEIGHT_M == OBS_HEIGHT as f32 * 0.025 - 2.0 * 0.025);

/// The longest claws of a variant (m). Their tips reach `MAX_CLAW_LENGTH_M / 2` beyond the
/// pinch point; the object starts further out by as much as the gripper's far corner grows
/// ([`Gripper::object_margin_growth_m`]), so the claws alone never touch it.
pub const MAX_CLAW_LENGTH_M: f32 = 0.09;
/// The widest opening of a variant (m): 4.75 cm of clearance each side of the bar.
pub const MAX_CLAW_OPENING_M: f32 = 0.06;

/// The narrowest handle (m): a claw closed on a narrower bar would fall below req2's close
/// threshold on the claw gap (`CLOSE_THRESHOLD_M`), so the grasp could not be told apart from
/// closed empty claws.
pub const MIN_HANDLE_WIDTH_M: f32 = 0.017;

/// The gripper's geometry: v0's ([`Gripper::V0`]) unless a variant sets it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gripper {
    /// Length of each claw along the gripper's forward axis (m).
    pub claw_length_m: f32,
    /// Largest opening: distance from the centre line to each claw's inner face (m).
    pub claw_max_opening_m: f32,
}

impl Gripper {
    /// ReachDrag-v0's gripper: the constants of [`crate::params`].
    pub const V0: Gripper = Gripper {
        claw_length_m: CLAW_LENGTH_M,
        claw_max_opening_m: CLAW_MAX_OPENING_M,
    };

    /// Half the claw length (m): req1 holds when the pinch point is nearer the handle.
    pub fn half_claw_length_m(&self) -> f32 {
        self.claw_length_m / 2.0
    }

    /// Distance from j3 to the palm's front face, where the claws start (m). v0's is
    /// [`LINK3_TO_PALM_M`] exactly; longer claws start nearer j3, keeping the pinch point at
    /// [`J3_TO_PINCH_M`].
    pub fn palm_face_m(&self) -> f32 {
        if self.claw_length_m == CLAW_LENGTH_M {
            LINK3_TO_PALM_M // v0's figures bit for bit
        } else {
            J3_TO_PINCH_M - self.claw_length_m / 2.0
        }
    }

    /// Distance from j3 to the claws' centres along the forward axis (m).
    pub fn claw_centre_m(&self) -> f32 {
        self.palm_face_m() + self.claw_length_m / 2.0
    }

    /// How much larger than v0's the circle that covers the open gripper must be (m): 0 for
    /// v0, so its sampler is unchanged.
    pub fn cover_radius_growth_m(&self) -> f32 {
        let corner = |g: &Gripper| {
            let along = g.claw_length_m / 2.0 + 0.75 * PALM_DEPTH_M;
            let across = (PALM_WIDTH_M / 2.0).max(g.claw_max_opening_m + CLAW_THICKNESS_M);
            (along * along + across * across).sqrt()
        };
        (corner(self) - corner(&Gripper::V0)).max(0.0)
    }

    /// The farthest any part of the gripper gets from the arm's base (m): the outer corner of
    /// an open claw's tip, with the arm straight.
    pub fn farthest_from_base_m(&self) -> f32 {
        let along = ARM_REACH_M + self.half_claw_length_m();
        let across = self.claw_max_opening_m + CLAW_THICKNESS_M;
        (along * along + across * across).sqrt()
    }

    /// How much further out than v0's the object must start so that the gripper alone still
    /// cannot touch it (m): 0 for v0.
    pub fn object_margin_growth_m(&self) -> f32 {
        (self.farthest_from_base_m() - Gripper::V0.farthest_from_base_m()).max(0.0)
    }
}

/// The smallest `arm_behind_handle_m` (m). Down to [`COVER_CLEAR_BEHIND_HANDLE_M`] the circle
/// covering the open gripper keeps clear of the tool; nearer, the claws straddle the stem's end
/// and the sampler checks the palm and the claws as rectangles instead. Nearer than 4 cm the pinch
/// would start within about a centimetre of req1 (3 cm with v0's claws).
pub const MIN_BEHIND_HANDLE_M: f32 = 0.04;
/// Below this `arm_behind_handle_m` (m) the sampler checks the open gripper's palm and claws
/// against the tool as rectangles, not the circle that covers the gripper (which would overlap
/// the stem). From it up, draws are those of the settings' first version (session 12).
pub const COVER_CLEAR_BEHIND_HANDLE_M: f32 = 0.09;
/// The largest `arm_behind_handle_m` (m).
pub const MAX_BEHIND_HANDLE_M: f32 = 0.30;

impl StartSettings {
    /// ReachDrag-v0's start state.
    pub const V0: StartSettings = StartSettings {
        tool_angle_spread_rad: std::f32::consts::PI,
        handle_radius_m: [HANDLE_MIN_RADIUS_M, HANDLE_MAX_RADIUS_M],
        arm_behind_handle_m: None,
        claw_length_m: None,
        claw_max_opening_m: None,
        handle_width_m: None,
        arena_metres_per_pixel: None,
        arm_upright_blend: None,
    };

    /// The gripper these settings build.
    pub fn gripper(&self) -> Gripper {
        Gripper {
            claw_length_m: self.claw_length_m.unwrap_or(CLAW_LENGTH_M),
            claw_max_opening_m: self.claw_max_opening_m.unwrap_or(CLAW_MAX_OPENING_M),
        }
    }

    /// The arena these settings build.
    pub fn arena(&self) -> Arena {
        Arena {
            metres_per_pixel: self.arena_metres_per_pixel.unwrap_or(OBS_METRES_PER_PIXEL),
        }
    }

    /// Whether these are v0's settings (the tool's angle uniform, the whole radius range, the
    /// arm upright).
    pub fn is_v0(&self) -> bool {
        self.uniform_angle()
            && self.handle_radius_m == Self::V0.handle_radius_m
            && self.arm_behind_handle_m.is_none()
            && self.arm_upright_blend.is_none()
            && self.gripper() == Gripper::V0
            && self.handle_width_m.is_none()
            && self.arena().is_v0()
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
        if let Some(b) = self.arm_upright_blend {
            if !(0.0..=1.0).contains(&b) {
                return Err(EnvError::BadSetting(format!(
                    "arm_upright_blend must be in [0, 1] (0 = the pose arm_behind_handle_m names, 1 = upright), got {b}"
                )));
            }
            if self.arm_behind_handle_m.is_none() {
                return Err(EnvError::BadSetting(
                    "arm_upright_blend blends the pose arm_behind_handle_m names with the upright one: set arm_behind_handle_m too".into(),
                ));
            }
        }
        if let Some(l) = self.claw_length_m {
            if !(CLAW_LENGTH_M..=MAX_CLAW_LENGTH_M).contains(&l) {
                return Err(EnvError::BadSetting(format!(
                    "claw_length_m must be in [{CLAW_LENGTH_M}, {MAX_CLAW_LENGTH_M}] m, got {l}"
                )));
            }
        }
        if let Some(w) = self.handle_width_m {
            if !(MIN_HANDLE_WIDTH_M..=TOOL_BAR_WIDTH_M).contains(&w) {
                return Err(EnvError::BadSetting(format!(
                    "handle_width_m must be in [{MIN_HANDLE_WIDTH_M}, {TOOL_BAR_WIDTH_M}] m, got {w}"
                )));
            }
        }
        if let Some(m) = self.arena_metres_per_pixel {
            if !(MIN_METRES_PER_PIXEL..=OBS_METRES_PER_PIXEL).contains(&m) {
                return Err(EnvError::BadSetting(format!(
                    "arena_metres_per_pixel must be in [{MIN_METRES_PER_PIXEL}, {OBS_METRES_PER_PIXEL}] m per pixel, got {m}"
                )));
            }
        }
        if let Some(o) = self.claw_max_opening_m {
            if !(CLAW_MAX_OPENING_M..=MAX_CLAW_OPENING_M).contains(&o) {
                return Err(EnvError::BadSetting(format!(
                    "claw_max_opening_m must be in [{CLAW_MAX_OPENING_M}, {MAX_CLAW_OPENING_M}] m, got {o}"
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
