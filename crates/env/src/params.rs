//! Every physical and task constant of ReachDrag-v0, with its unit.
//!
//! The world frame: metres, x to the right, y up (towards the top of the image), origin at the
//! middle of the arena's bottom edge (the inner face of the bottom wall). Angles in radians,
//! counter-clockwise from +x. Changing any value here changes the dynamics or the reward, and so
//! bumps the environment's version (see `CHANGELOG.md`).
//!
//! Why this geometry (see also the README): the arm's base sits on the arena's centre line,
//! [`BASE_Y_M`] above the bottom, so a tool held straight out from the gripper can sweep an object
//! along an arc around the base and down past the base's height into the target strip. With the
//! base on the bottom wall a straight pull leaves the object about a tool length above the bottom
//! (DECISIONS.md §1); with the base this high, every start in the sampled annulus can be finished
//! by one sweep of under half a turn.

/// Standard gravity used for the table's Coulomb friction (m/s²). The table is the xy-plane, so
/// gravity only enters through the normal force m·g of sliding bodies.
pub const GRAVITY_M_S2: f32 = 9.81;

// ───────────────────────────── time ─────────────────────────────

/// Simulated time of one environment step (s): the paper's 10 ms.
pub const STEP_DT_S: f32 = 0.010;
/// Physics substeps per environment step (rapier's `num_solver_iterations`): at least 2 keep
/// the multibody grasp from slipping (DECISIONS.md §1).
pub const PHYSICS_SUBSTEPS: usize = 4;
/// Maximum steps of an episode (the paper's s_max); reaching it truncates.
pub const MAX_EPISODE_STEPS: u32 = 500;

// ───────────────────────────── arena ─────────────────────────────

/// Metres per pixel of the 48×55 observation: the image covers the arena and its walls exactly.
pub const OBS_METRES_PER_PIXEL: f32 = 0.025;
/// Observation image width (pixels).
pub const OBS_WIDTH: usize = 48;
/// Observation image height (pixels).
pub const OBS_HEIGHT: usize = 55;
/// Wall thickness (m): one observation pixel, so the walls show as a one-pixel frame.
pub const WALL_THICKNESS_M: f32 = OBS_METRES_PER_PIXEL;
/// Inner width of the arena between the side walls (m); this is also k_w of the reward.
pub const ARENA_WIDTH_M: f32 = OBS_WIDTH as f32 * OBS_METRES_PER_PIXEL - 2.0 * WALL_THICKNESS_M;
/// Inner height of the arena between the bottom and top walls (m).
pub const ARENA_HEIGHT_M: f32 = OBS_HEIGHT as f32 * OBS_METRES_PER_PIXEL - 2.0 * WALL_THICKNESS_M;
/// Thickness of the target strip along the bottom edge (m): the paper's "arena boundary
/// thickness". req4 holds when the object's centre is inside the strip.
pub const TARGET_STRIP_THICKNESS_M: f32 = 0.10;
/// Half the boundary thickness (m): the req4 threshold on ‖p_O − p_T‖.
pub const HALF_BOUNDARY_THICKNESS_M: f32 = TARGET_STRIP_THICKNESS_M / 2.0;
/// y of the target strip's centre line (m); p_T is the object's projection onto it.
pub const TARGET_LINE_Y_M: f32 = TARGET_STRIP_THICKNESS_M / 2.0;

// ───────────────────────────── arm ─────────────────────────────

/// Arm base (the revolute joint j1) position (m).
pub const BASE_X_M: f32 = 0.0;
/// Arm base height above the bottom of the arena (m). See the module docs for why.
pub const BASE_Y_M: f32 = 0.32;
/// Length of link 1, from j1 to j2 (m).
pub const LINK1_LENGTH_M: f32 = 0.15;
/// Length of link 2, from j2 to j3 (m).
pub const LINK2_LENGTH_M: f32 = 0.13;
/// Distance from j3 to the palm's front face (m); the claws start there.
pub const LINK3_TO_PALM_M: f32 = 0.05;
/// Width of the drawn links (m). Links ride above the table and collide with nothing: only the
/// gripper (palm and claws) reaches down to the table's plane, as a real overhead arm's would.
pub const LINK_WIDTH_M: f32 = 0.03;
/// Mass of link 1 (kg).
pub const LINK1_MASS_KG: f32 = 0.40;
/// Mass of link 2 (kg).
pub const LINK2_MASS_KG: f32 = 0.30;
/// Mass of link 3 with the palm (kg).
pub const LINK3_MASS_KG: f32 = 0.20;
/// Maximum torque of j1, j2, j3 (N·m): an action of ±1 applies this much.
pub const MAX_JOINT_TORQUE_NM: [f32; 3] = [2.0, 1.5, 0.8];
/// Viscous damping of j1, j2, j3 (N·m·s/rad): real joint damping, integrated implicitly by the
/// multibody solver (explicit damping at 100 Hz goes unstable, DECISIONS.md §1).
pub const JOINT_DAMPING_NMS: [f32; 3] = [0.25, 0.15, 0.06];
/// Joint limits of j1 (absolute angle of link 1; rad).
pub const J1_LIMITS_RAD: [f32; 2] = [-1.4, 4.55];
/// Joint limits of j2 and j3 (relative angles; rad).
pub const J23_LIMITS_RAD: [f32; 2] = [-2.8, 2.8];
/// Initial joint angles (rad): the arm points straight up.
pub const INITIAL_JOINTS_RAD: [f32; 3] = [std::f32::consts::FRAC_PI_2, 0.0, 0.0];

// ───────────────────────────── gripper ─────────────────────────────

/// Palm depth along the gripper's forward axis (m).
pub const PALM_DEPTH_M: f32 = 0.02;
/// Palm width across the gripper (m).
pub const PALM_WIDTH_M: f32 = 0.10;
/// Claw length along the gripper's forward axis (m). req1's threshold is half of it.
pub const CLAW_LENGTH_M: f32 = 0.06;
/// Claw thickness across the gripper (m).
pub const CLAW_THICKNESS_M: f32 = 0.012;
/// Mass of each claw (kg).
pub const CLAW_MASS_KG: f32 = 0.03;
/// Smallest opening: distance from the gripper's centre line to each claw's inner face (m).
pub const CLAW_MIN_OPENING_M: f32 = 0.004;
/// Largest opening, same measure (m).
pub const CLAW_MAX_OPENING_M: f32 = 0.035;
/// Force limit of each claw's motor (N): the grasp is only as strong as this and friction.
pub const CLAW_FORCE_N: f32 = 5.0;
/// Stiffness of the claws' position motors (N/m) and their damping (N·s/m).
pub const CLAW_MOTOR_STIFFNESS: f32 = 2000.0;
/// Damping of the claws' position motors (N·s/m).
pub const CLAW_MOTOR_DAMPING: f32 = 20.0;
/// Half the claw length (m): req1 holds when ‖p_G − p_H‖ is below it.
pub const HALF_CLAW_LENGTH_M: f32 = CLAW_LENGTH_M / 2.0;
/// Distance from j3 to the pinch point p_G, the middle of the claws (m).
pub const J3_TO_PINCH_M: f32 = LINK3_TO_PALM_M + HALF_CLAW_LENGTH_M;
/// Reach of the pinch point from the base with the arm straight (m).
pub const ARM_REACH_M: f32 = LINK1_LENGTH_M + LINK2_LENGTH_M + J3_TO_PINCH_M;
/// req2 lower bound on the claw-tip distance ‖p_L − p_R‖ (m): below it the claws closed on nothing.
pub const CLOSE_THRESHOLD_M: f32 = 0.028;
/// req2 upper bound on the claw-tip distance ‖p_L − p_R‖ (m): above it the claws are open.
pub const OPEN_THRESHOLD_M: f32 = 0.050;

// ───────────────────────────── tool and object ─────────────────────────────

/// Width of every tool bar (m).
pub const TOOL_BAR_WIDTH_M: f32 = 0.025;
/// Tool mass (kg), spread over its rectangles by area.
pub const TOOL_MASS_KG: f32 = 0.15;
/// Object (disk) radius (m).
pub const OBJECT_RADIUS_M: f32 = 0.03;
/// Object mass (kg).
pub const OBJECT_MASS_KG: f32 = 0.05;
/// Coulomb friction coefficient of the table under the tool (dimensionless).
pub const TABLE_FRICTION_TOOL: f32 = 0.3;
/// Coulomb friction coefficient of the table under the object (dimensionless).
pub const TABLE_FRICTION_OBJECT: f32 = 0.3;
/// Contact friction of the claws' rubber pads (the larger coefficient of a contact rules).
pub const CLAW_FRICTION: f32 = 1.6;
/// Contact friction between the tool and the object, and everything else.
pub const CONTACT_FRICTION: f32 = 0.3;
/// Restitution of every contact (dimensionless): slightly bouncy, so hits carry momentum.
pub const CONTACT_RESTITUTION: f32 = 0.1;

// ───────────────────────────── initial-state sampler ─────────────────────────────

/// The tool's handle is placed at least this far from the base (m).
pub const HANDLE_MIN_RADIUS_M: f32 = 0.16;
/// ... and at most this far (m): inside the arm's reach by a margin.
pub const HANDLE_MAX_RADIUS_M: f32 = ARM_REACH_M - 0.05;
/// The object's centre is at least this much beyond the arm's reach (m): tool use is necessary.
pub const OBJECT_OUT_OF_REACH_MARGIN_M: f32 = 0.08;
/// ... and at most this much beyond it (m), so the tool held at its handle reaches it.
pub const OBJECT_MAX_BEYOND_REACH_M: f32 = 0.12;
/// Largest distance between the object and the tool's end-effector at reset (m): the paper's
/// "within a certain distance of the tool".
pub const OBJECT_MAX_DISTANCE_TO_TOOL_M: f32 = 0.45;
/// Minimum clearance between any two bodies, or a body and a wall, at reset (m).
pub const RESET_CLEARANCE_M: f32 = 0.02;
/// Minimum distance from the object's centre to the side walls at reset (m): room for a tool's
/// hook to pass beyond it.
pub const OBJECT_SIDE_WALL_CLEARANCE_M: f32 = 0.12;
/// Minimum height of the object's centre above the target strip at reset (m).
pub const OBJECT_MIN_HEIGHT_ABOVE_STRIP_M: f32 = 0.06;
/// Distance behind the handle, along the tool's axis, of the pre-grasp pinch position that the
/// sampler checks is reachable (m).
pub const PREGRASP_DISTANCE_M: f32 = 0.08;

/// y dividing the arena's upper and lower halves (m); the paper's tables split on it.
pub const ARENA_MID_Y_M: f32 = ARENA_HEIGHT_M / 2.0;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn image_covers_arena_and_walls_with_square_pixels() {
        let w = ARENA_WIDTH_M + 2.0 * WALL_THICKNESS_M;
        let h = ARENA_HEIGHT_M + 2.0 * WALL_THICKNESS_M;
        assert!((w / OBS_WIDTH as f32 - h / OBS_HEIGHT as f32).abs() < 1e-6);
    }

    #[test]
    fn thresholds_are_ordered() {
        let closed_on_nothing = 2.0 * (CLAW_MIN_OPENING_M + CLAW_THICKNESS_M / 2.0);
        let closed_on_bar = 2.0 * (TOOL_BAR_WIDTH_M / 2.0 + CLAW_THICKNESS_M / 2.0);
        let open = 2.0 * (CLAW_MAX_OPENING_M + CLAW_THICKNESS_M / 2.0);
        assert!(closed_on_nothing < CLOSE_THRESHOLD_M);
        assert!(CLOSE_THRESHOLD_M < closed_on_bar && closed_on_bar < OPEN_THRESHOLD_M);
        assert!(OPEN_THRESHOLD_M < open);
        const { assert!(TOOL_BAR_WIDTH_M / 2.0 < CLAW_MAX_OPENING_M) };
        // The narrowest handle variant still reads as a grasp when the claws close on it.
        let on_narrowest = crate::start::MIN_HANDLE_WIDTH_M + CLAW_THICKNESS_M;
        assert!(CLOSE_THRESHOLD_M < on_narrowest, "{on_narrowest}");
    }
}
