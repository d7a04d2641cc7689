//! The scripted expert: a controller that reads the true state (not pixels) and solves the task
//! with every tool variant. It proves the task can be done, gives the ceiling a learner is
//! compared with, and drives the demo and the tests.
//!
//! The plan, in phases (each a target pose of the gripper in polar coordinates about the arm's
//! base: radius ρ, bearing ψ, gripper angle θ):
//! 1. **Approach**: to a pre-grasp pose behind the handle, on the tool's axis, claws open.
//! 2. **Insert**: slide along the axis until the pinch point is on the handle.
//! 3. **Close**: close the claws and wait until they stop.
//! 4. **Retract**: pull the held tool in towards the base, so that the whole tool is inside the
//!    circle the object lies outside of.
//! 5. **Rotate**: at that small radius, turn the tool to point straight out from the base, on
//!    the bearing just behind the object (the side it will be swept from).
//! 6. **Extend**: push the tool out along that bearing until its end (a T crossbar or an L tip
//!    that bends towards the object) is past the object.
//! 7. **Sweep**: turn about the base, keeping the stem against the object, and sweep it along
//!    its arc down into the target strip: left of the base counter-clockwise, right clockwise.
//!
//! Motion: each step the set-point moves towards the phase's goal at a bounded speed; inverse
//! kinematics turns it into joint angles, and a PD law with velocity feed-forward gives torques.

use crate::env::Info;
use crate::kinematics;
use crate::params::*;
use crate::start::Arena;
use crate::tool::ToolShape;
use crate::world::P2;

/// Proportional gains of the joint PD law (N·m/rad).
pub const KP: [f32; 3] = [30.0, 20.0, 6.0];
/// Derivative gains (N·m·s/rad), on top of the joints' own damping.
pub const KD: [f32; 3] = [1.2, 0.6, 0.08];
/// Set-point speed limits: radius (m/s), bearing (rad/s), gripper angle (rad/s).
const SPEED: [f32; 3] = [0.8, 2.5, 3.5];
/// Set-point acceleration limits: radius (m/s²), bearing and gripper angle (rad/s²).
const ACCEL: [f32; 3] = [25.0, 80.0, 100.0];
/// Gentler limits while the tool is held: its inertia loads the grasp.
const ACCEL_HOLDING: [f32; 3] = [25.0, 20.0, 25.0];
/// Slow-down of the set-point while sliding onto the handle (a fraction of `SPEED`).
const INSERT_SPEED_SCALE: f32 = 0.3;
/// Give up sliding onto the handle after this many steps: close if the pinch is within req1 of
/// the handle, else approach again.
const INSERT_MAX_STEPS: u32 = 150;
/// When the chosen elbow side cannot reach the set-point, the empty gripper takes the other side
/// only if no joint's target moves more than this (rad): otherwise the arm swings round the
/// workspace at full torque and knocks the tool away (seen in inserts under the base).
const SWING_RAD: f32 = 0.3;
/// Insert: close once the pinch is within this distance of the aim point along the tool's
/// axis (m) ...
const INSERT_ALONG_TOL_M: f32 = 0.01;
/// ... and within this distance of the axis (m): the bar then lies between the claws' inner
/// faces (2.9 cm from the pinch when open) with room to spare.
const INSERT_LATERAL_TOL_M: f32 = 0.012;
/// A straight bar sweeps with the object this far along it from the pinch (a fraction of its
/// reach). The sweep carries the object out along the bar; with the pinch starting well inside
/// the arm's reach it can follow (0.45, the object near the middle, left the arm at full stretch
/// and the object slipping off the end or pinned at a wall: I 85.5 % → 89.5 % on seeds 0–199).
const BAR_OBJECT_FRACTION: f32 = 0.75;
/// Bearing rate of the sweep (rad/s).
const SWEEP_RATE: f32 = 3.0;
/// How far the sweep's set-point may run ahead of touching the object (rad): enough to
/// press the tool and the object along against the table's friction.
const SWEEP_LEAD_RAD: f32 = 0.2;
/// The insert aims this far short of the handle, along the tool's axis (m).
const INSERT_SHORT_M: f32 = 0.004;
/// Radius of the pinch point while the tool is turned (m): small enough that the whole tool
/// stays inside the circle the object starts outside of.
const RETRACT_RADIUS_M: f32 = 0.145;
/// Clearance kept between tool and object while moving into the sweep's start (m).
const CLEARANCE_M: f32 = 0.03;
/// A phase is reached when the pinch is this close to its goal (m)...
const POS_TOL_M: f32 = 0.015;
/// ... and the gripper angle this close (rad).
const ANGLE_TOL: f32 = 0.12;

/// Rate at which a hooked sweep draws the object in (m/s).
const SWEEP_PULL_M_S: f32 = 0.04;

/// Room kept between the far end of a tool with a crossbar or tip and a wall during the sweep
/// (m): they stick out sideways up to 6 cm.
const WALL_MARGIN_M: f32 = 0.06;

/// A sweep with such a tool draws in when any part of it is closer than this to a wall (m).
const WALL_GUARD_M: f32 = 0.03;

/// A straight bar sticks out sideways only by its half width: it may run this close to a wall
/// beyond that (m), so that it can still push an object that has been swept against the wall.
const BAR_WALL_MARGIN_M: f32 = 0.01;

/// A sweep with a straight bar draws in when any part of it is closer than this to a wall (m).
const BAR_WALL_GUARD_M: f32 = 0.005;

/// Smallest distance from any corner of the tool to a wall (m).
fn tool_wall_clearance(shape: &ToolShape, pose: [f32; 3], arena: &Arena) -> f32 {
    shape
        .corners()
        .map(|c| crate::sampler::tool_to_world([pose[0], pose[1]], pose[2], c))
        .map(|p| {
            (arena.width_m() / 2.0 - p[0].abs())
                .min(p[1])
                .min(arena.height_m() - p[1])
        })
        .fold(f32::MAX, f32::min)
}

/// Distance from the base to the arena's walls along `bearing` (m).
fn distance_to_walls(bearing: f32, arena: &Arena) -> f32 {
    let (c, s) = (bearing.cos(), bearing.sin());
    let mut t = f32::MAX;
    if c.abs() > 1e-6 {
        t = t.min((arena.width_m() / 2.0 - BASE_X_M * c.signum()) / c.abs());
    }
    if s < -1e-6 {
        t = t.min(BASE_Y_M / -s);
    } else if s > 1e-6 {
        t = t.min((arena.height_m() - BASE_Y_M) / s);
    }
    t
}

/// After this many steps without a grasp while holding the tool, let go and grasp it again.
const REGRASP_AFTER_STEPS: u32 = 5;

/// Re-plan the approach when the handle has moved this much since the plan (m).
const REPLAN_M: f32 = 0.02;

/// An approach route is taken when its set-point path keeps the open gripper this far from
/// the tool and the object (m). (0.03 changed nothing on seeds 0–199: when the first route
/// fails, usually every route does.)
const ROUTE_CLEARANCE_M: f32 = 0.01;

/// [`elbow_side_works`]: a solution this far (rad) onto the other elbow side counts as a flip.
const ELBOW_FLIP_RAD: f32 = 0.2;

/// A held tool turns through straight down only if it would stay this far above the floor (m).
const FLOOR_CLEARANCE_M: f32 = 0.02;

/// Circles covering the open gripper, as (offset along the gripper's axis from the pinch, radius).
const GRIPPER_CIRCLES: [(f32, f32); 3] = [(-0.04, 0.055), (0.0, 0.05), (0.02, 0.05)];

/// Smallest clearance (m) between the open gripper and the tool or object along a straight
/// set-point path from `a` to `b` (polar poses), or −1 if part of it is out of reach.
fn path_clearance(
    a: [f32; 3],
    b: [f32; 3],
    tool: &ToolShape,
    tool_pose: [f32; 3],
    object: P2,
) -> f32 {
    let n = 24;
    let mut worst = f32::MAX;
    let d = free_delta(a, b);
    let mut near = None;
    for k in 0..=n {
        let t = k as f32 / n as f32;
        let pose = [a[0] + t * d[0], a[1] + t * d[1], a[2] + t * d[2]];
        let pinch = from_polar(pose[0], pose[1]);
        let seed = near.unwrap_or(INITIAL_JOINTS_RAD);
        match kinematics::inverse(pinch, pose[2], seed) {
            Some(q) => near = Some(q),
            None => return -1.0,
        }
        for (off, r) in GRIPPER_CIRCLES {
            let c = [
                pinch[0] + off * pose[2].cos(),
                pinch[1] + off * pose[2].sin(),
            ];
            let to_tool = crate::sampler::distance_to_tool(
                tool,
                [tool_pose[0], tool_pose[1]],
                tool_pose[2],
                c,
            );
            let to_obj = dist(c, object) - OBJECT_RADIUS_M;
            worst = worst.min(to_tool - r).min(to_obj - r);
        }
    }
    worst
}

/// Waypoints from `current` to the pre-grasp pose behind the handle, avoiding the tool and the
/// object: the first of a few simple routes whose path is clear, else the clearest.
fn plan_approach(
    current: [f32; 3],
    handle: P2,
    tool_angle: f32,
    tool: &ToolShape,
    tool_pose: [f32; 3],
    object: P2,
) -> Vec<[f32; 3]> {
    let behind = |d: f32| {
        let p = [
            handle[0] - d * tool_angle.cos(),
            handle[1] - d * tool_angle.sin(),
        ];
        let (r, b) = polar(p);
        [r, b, tool_angle]
    };
    let pre = behind(PREGRASP_DISTANCE_M);
    let far = behind(2.0 * PREGRASP_DISTANCE_M);
    let tuck = |pose: [f32; 3]| [0.16, pose[1], pose[1]];
    let high = |pose: [f32; 3]| [ARM_REACH_M - 0.02, pose[1], pose[1]];
    let routes: Vec<Vec<[f32; 3]>> = vec![
        vec![pre],
        vec![far, pre],
        vec![tuck(current), tuck(far), far, pre],
        vec![high(current), high(far), far, pre],
        vec![tuck(current), tuck(pre), pre],
    ];
    let mut best = (f32::MIN, 0);
    for (i, route) in routes.iter().enumerate() {
        let mut from = current;
        let mut clear = f32::MAX;
        for (k, w) in route.iter().enumerate() {
            // The last leg ends next to the tool by design: check all but its final 30 %.
            let to = if k + 1 == route.len() {
                let d = free_delta(from, *w);
                [
                    from[0] + 0.7 * d[0],
                    from[1] + 0.7 * d[1],
                    from[2] + 0.7 * d[2],
                ]
            } else {
                *w
            };
            clear = clear.min(path_clearance(from, to, tool, tool_pose, object));
            from = *w;
        }
        if clear > ROUTE_CLEARANCE_M {
            return route.clone();
        }
        if clear > best.0 {
            best = (clear, i);
        }
    }
    routes[best.1].clone()
}

/// The pre-grasp pose must be reached this closely (m, rad) before sliding onto the handle:
/// the open claws clear the bar by 2.25 cm on each side.
const PREGRASP_POS_TOL_M: f32 = 0.008;
/// See [`PREGRASP_POS_TOL_M`].
const PREGRASP_ANGLE_TOL: f32 = 0.06;

/// The expert's phase.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Phase {
    /// Moving to the pre-grasp pose.
    Approach,
    /// Sliding onto the handle.
    Insert,
    /// Closing the claws.
    Close,
    /// Pulling the tool in.
    Retract,
    /// Turning the tool to the sweep's start bearing.
    Rotate,
    /// Pushing the tool out past the object.
    Extend,
    /// Sweeping the object down.
    Sweep,
    /// [`Mode::Hit`]: swinging the held tool into the object at full torque.
    Strike,
    /// [`Mode::Hit`]: swinging back after the strike.
    Recoil,
    /// [`Mode::Throw`]: the strike's swing, letting go on the way.
    Throw,
    /// [`Mode::Throw`]: claws open, arm stopped, the tool sliding free.
    Released,
    /// [`Mode::Correct`]: pushing the object away from the target with the tool's end.
    Poke,
}

/// A behaviour the expert performs on purpose, so that behaviour labels have ground truth.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub enum Mode {
    /// Solve the task: hook with a T or an L whose tip faces the object, sweep with a bar.
    #[default]
    Solve,
    /// Grasp, then swing the tool into the object at full torque and pull back.
    Hit,
    /// Grasp, swing the tool towards the object at full torque and open the claws on the
    /// way: the free tool flies on into the object.
    Throw,
    /// Grasp, first push the object away from the target with the tool's end, then solve.
    Correct,
}

/// Strike: full torque on j1 for at most this many steps, or until the tool touches the object.
const STRIKE_MAX_STEPS: u32 = 60;
/// Steps of reverse torque after a strike.
const RECOIL_STEPS: u32 = 12;
/// Throw: swing at least this many steps before letting go.
const THROW_MIN_SWING_STEPS: u32 = 8;
/// Throw: open the claws once the swinging tool is this fast (m/s).
const THROW_RELEASE_SPEED_M_S: f32 = 0.6;
/// Correct: how far past the object's near surface the tool's end pushes (m).
const POKE_DEPTH_M: f32 = 0.07;

/// The scripted controller. Create one per episode. It serialises (a DAgger run's checkpoint
/// keeps each worker's expert mid-episode).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Expert {
    phase: Phase,
    setpoint: Option<[f32; 3]>,
    last_q_target: Option<[f32; 3]>,
    /// The rate of the joint target at the last action (rad/s; 0 when it restarted).
    /// Defaulted: checkpoints of DAgger runs from before it hold their teachers without it.
    #[serde(default)]
    last_q_target_rate: [f32; 3],
    phase_steps: u32,
    sweep_sign: f32,
    sweep_bearing: f32,
    plan: Vec<[f32; 3]>,
    plan_handle: P2,
    sweep_radius: Option<f32>,
    ungrasped_steps: u32,
    setpoint_vel: [f32; 3],
    sweep_hooked: bool,
    mode: Mode,
    mode_done: bool,
    poke_bearing: f32,
    /// The elbow side the whole episode keeps (see [`kinematics::inverse_with_elbow`]): chosen
    /// once, from the sweep's direction, so that link 1 trails the pinch's bearing through the
    /// sweep and j1 stays clear of its limits (which bracket straight down). Changing sides
    /// while holding the tool would swing the arm through a large motion and shake it loose.
    elbow: Option<f32>,
    /// The tool's largest distance from its handle (m).
    tool_radius: f32,
    /// Neither elbow side can turn the tool the short way to the sweep's start (a handle under
    /// the base): turn the long way round instead (see [`plan_long_turn`]).
    long_turn_wanted: bool,
    /// The long turn's remaining set-point waypoints (ρ, ψ, θ, unwrapped); empty otherwise.
    long_turn: Vec<[f32; 3]>,
    /// A teacher for DAgger (see [`Expert::following_the_arm`]): when the joint target leads
    /// the arm by more than this (rad, any joint), the set-point restarts from the arm.
    #[serde(default)]
    follow_arm_rad: Option<f32>,
    /// Scale of the PD law's gains (see [`Expert::with_gain_scale`]); `None` is 1.
    #[serde(default)]
    gain_scale: Option<f32>,
    /// The insertion as a function of the state (see
    /// [`Expert::with_stateless_insert`]); off in the expert.
    #[serde(default)]
    stateless_insert: bool,
}

/// [`Expert::approach_label`]'s usual speed scale: the insertion's own (× the approach's
/// speed). Taken as the policy from the reset (200 episodes, seeds 0–199, the insertion's
/// domain 15 cm): 0.3 grasps in 94 %, 0.5 in 95 %, 1.0 in 77 % (a target 0.2 s ahead at
/// full speed overshoots and knocks the tool).
pub const APPROACH_LABEL_SPEED_SCALE: f32 = INSERT_SPEED_SCALE;

/// [`Expert::with_stateless_insert`]: how far ahead of the arm's pose the insertion's joint
/// target is put, as this many seconds of the insertion's speed. Measured with the funnel
/// taken from anywhere on the last leg (40 episodes a tool, seeds 0–39): 0.03 s 17.5–27.5 %
/// success, 0.05 s 50–57.5 %, 0.1 s 52.5–60 %, 0.2 s 65–72.5 %, 0.4 s 57.5–62.5 %.
pub const STATELESS_LOOKAHEAD_S: f32 = 0.2;
/// [`Expert::with_stateless_insert`]: the funnel takes over once the pinch is this close to the
/// pre-grasp point (m). Taken from anywhere on the approach's last leg, it heads straight for
/// the funnel point off the route `plan_approach` checked for clearance (65–72.5 % success);
/// measured over seeds 0–79, 40 a tool and seed
/// block: 6 cm 72.5–77.5 % (seeds 0–39), 3 cm 88.75–92.5 %, 1.5 cm 88.75–96.25 %, the expert
/// 90–96.25 %.
pub const STATELESS_ENTRY_M: f32 = 0.03;

impl Default for Expert {
    fn default() -> Self {
        Self::new()
    }
}

fn wrap(x: f32) -> f32 {
    let t = std::f32::consts::TAU;
    x - t * ((x + std::f32::consts::PI) / t).floor()
}

/// The signed turn from angle `from` to angle `to` that does not pass through straight down
/// (−π/2): the arm cannot point there, and a tool turned through it would hit the bottom wall.
fn turn(from: f32, to: f32) -> f32 {
    let lift = |a: f32| (a + std::f32::consts::FRAC_PI_2).rem_euclid(std::f32::consts::TAU);
    lift(to) - lift(from)
}

/// The change from pose `a` to pose `b` (ρ, ψ, θ) of an empty gripper's set-point: the bearing
/// the short way, and the gripper angle so that its angle *relative to the bearing* (θ − ψ)
/// turns the short way. Interpolating θ on its own can point the gripper back at the base
/// while the pinch is far out, which puts the wrist out of reach mid-path.
fn free_delta(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    let dpsi = wrap(b[1] - a[1]);
    let dalpha = wrap((b[2] - b[1]) - (a[2] - a[1]));
    [b[0] - a[0], dpsi, dpsi + dalpha]
}

/// The insertion's aim (a little short of the handle: the palm is only 5 mm behind the stem's
/// end when the pinch is on the handle, and overshooting pushes the tool away), the point the
/// set-point heads for, and whether the handle lies between the claws deep enough in to close
/// (chasing the last millimetres only pushes the tool about once a claw touches it). With
/// `funnel` (the stateless insertion) the point is further back, up to the pre-grasp point,
/// the more the gripper is out of line (the funnel of `task::insertion_distance`); else it
/// is the aim.
fn insertion_aim(
    pinch: P2,
    grip_angle: f32,
    handle: P2,
    tool_angle: f32,
    funnel: bool,
) -> (P2, P2, bool) {
    let axis = [tool_angle.cos(), tool_angle.sin()];
    let aim = [
        handle[0] - INSERT_SHORT_M * axis[0],
        handle[1] - INSERT_SHORT_M * axis[1],
    ];
    let goal_point = if funnel {
        let o = [pinch[0] - handle[0], pinch[1] - handle[1]];
        let lateral = (o[1] * axis[0] - o[0] * axis[1]).abs();
        let lever = crate::task::INSERTION_ANGLE_LEVER_M * wrap(grip_angle - tool_angle).abs();
        let m = ((lateral + lever) / crate::task::INSERTION_FUNNEL_M).clamp(0.0, 1.0);
        let back = INSERT_SHORT_M + (PREGRASP_DISTANCE_M - INSERT_SHORT_M) * m;
        [handle[0] - back * axis[0], handle[1] - back * axis[1]]
    } else {
        aim
    };
    let off = [aim[0] - pinch[0], aim[1] - pinch[1]];
    let along = off[0] * axis[0] + off[1] * axis[1];
    let lateral = (off[1] * axis[0] - off[0] * axis[1]).abs();
    let inside = along < INSERT_ALONG_TOL_M && lateral < INSERT_LATERAL_TOL_M;
    (aim, goal_point, inside)
}

/// What the stateless labels read from a state vector ([`crate::state_obs`]'s layout).
struct LabelState {
    q: [f32; 3],
    qd: [f32; 3],
    handle: P2,
    tool_angle: f32,
    pinch: P2,
    grip_angle: f32,
}

impl LabelState {
    /// `None` where the claws are shut on the bar (the pinch within a claw's length of the
    /// handle, the claw opening −4 mm to +12 mm of the bar's half-width: the expert's own test
    /// of a held bar), which no stateless label steers.
    fn unless_held(v: &[f32; crate::state_obs::STATE_DIM], bar_width_m: f32) -> Option<Self> {
        let q = [v[0], v[1], v[2]];
        let handle = [v[17], v[18]];
        let (pinch, grip_angle) = kinematics::forward(q);
        let half_bar = bar_width_m / 2.0;
        let on_the_bar = (half_bar - 0.004..half_bar + 0.012).contains(&v[3]);
        if dist(pinch, handle) < CLAW_LENGTH_M && on_the_bar {
            return None;
        }
        Some(LabelState {
            q,
            qd: [v[4], v[5], v[6]],
            handle,
            tool_angle: v[13].atan2(v[12]),
            pinch,
            grip_angle,
        })
    }
}

/// [`Expert::insertion_label`]'s answer: the joint target (rad) the insertion aims the arm at,
/// and its action (torque shares and the gripper's command, as [`Expert::act`]'s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InsertionLabel {
    /// The joint target (rad).
    pub joint_target: [f32; 3],
    /// The action: three torque shares and the gripper's command.
    pub action: [f32; 4],
}

/// Whether grasping on elbow side `side` lets the arm carry the tool through the plan without
/// changing sides: the pre-grasp and grasp poses are reachable on that side, and so is every
/// pose of the pull-in to [`RETRACT_RADIUS_M`] and the turn to the sweep's `start` bearing
/// (the set-point's path, checked kinematically with the nearest-solution IK the controller
/// uses).
fn elbow_side_works(side: f32, handle: P2, tool_angle: f32, start: f32, tool_radius: f32) -> bool {
    if !can_grasp_on_side(side, handle, tool_angle) {
        return false;
    }
    let seed = INITIAL_JOINTS_RAD;
    let Some(mut q) = kinematics::inverse_with_elbow(handle, tool_angle, seed, side) else {
        return false;
    };
    let (rho, psi) = polar(handle);
    let mut path = Vec::new();
    let n = 40;
    for k in 1..=n {
        let t = k as f32 / n as f32;
        path.push([rho + t * (RETRACT_RADIUS_M - rho), psi, tool_angle]);
    }
    let d_psi = turn(psi, start);
    let d_theta = held_angle_delta(
        [RETRACT_RADIUS_M, psi, tool_angle],
        [RETRACT_RADIUS_M, start, start],
        tool_radius,
    );
    for k in 1..=n {
        let t = k as f32 / n as f32;
        path.push([RETRACT_RADIUS_M, psi + t * d_psi, tool_angle + t * d_theta]);
    }
    for pose in path {
        match kinematics::inverse(from_polar(pose[0], pose[1]), pose[2], q) {
            Some(next) if next[1] * side > -ELBOW_FLIP_RAD => q = next,
            _ => return false,
        }
    }
    true
}

/// The long turn's set-point runs this much faster than a short turn's (a fraction of `SPEED`):
/// it is 4–5 rad of bearing, and at the usual speed it leaves too little time for the sweep.
const LONG_TURN_SPEED_SCALE: f32 = 2.2;
/// A long turn's waypoint is passed once the set-point's bearing is this close (rad).
const LONG_TURN_PASS_RAD: f32 = 0.25;
/// Bearing step (rad) of the long turn's search.
const LONG_TURN_STEP_RAD: f32 = 0.15;
/// Largest change of the held tool's angle relative to the bearing per search step (rad).
const LONG_TURN_MAX_DPHI_RAD: f32 = 0.4;
/// The held tool keeps this far (m) from the walls and the object during a long turn.
const LONG_TURN_MARGIN_M: f32 = 0.02;

/// Waypoints (ρ, ψ, θ in the frame of `from`, unwrapped) that turn a held tool from the
/// set-point pose `from` to the sweep's start bearing `start` the *long* way round the base
/// (through straight down, which [`turn`] never takes), at [`RETRACT_RADIUS_M`], on elbow side
/// `side`: the tool's angle relative to the bearing is chosen by dynamic programming over a grid
/// so that every pose is reachable on that side without j1 jumping across its limits, and the
/// tool (held at its handle) stays inside the arena and off the object. Empty if there is no
/// such turn.
fn plan_long_turn(
    side: f32,
    from: [f32; 3],
    start: f32,
    q: [f32; 3],
    (shape, object, arena): (&ToolShape, P2, &Arena),
) -> Vec<[f32; 3]> {
    use std::f32::consts::{PI, TAU};
    let short = turn(from[1], start);
    let long = short - TAU * short.signum();
    let n = (long.abs() / LONG_TURN_STEP_RAD).ceil() as usize;
    let m = 48;
    let phi_of = |j: usize| -PI + j as f32 * TAU / m as f32;
    let phi0 = wrap(from[2] - from[1]);
    let rho = RETRACT_RADIUS_M;
    // q of each (sample, φ) cell, if allowed.
    let mut cells: Vec<Vec<Option<[f32; 3]>>> = Vec::with_capacity(n + 1);
    let mut near = q;
    for k in 0..=n {
        let psi = from[1] + long * k as f32 / n as f32;
        let pinch = from_polar(rho, psi);
        let row: Vec<Option<[f32; 3]>> = (0..m)
            .map(|j| {
                let theta = psi + phi_of(j);
                let q = kinematics::inverse_with_elbow(pinch, theta, near, side)?;
                let origin = crate::sampler::tool_origin(shape, pinch, theta);
                let corners_inside = shape.corners().all(|c| {
                    let p = crate::sampler::tool_to_world(origin, theta, c);
                    p[0].abs() < arena.width_m() / 2.0 - LONG_TURN_MARGIN_M
                        && p[1] > LONG_TURN_MARGIN_M
                        && p[1] < arena.height_m() - LONG_TURN_MARGIN_M
                });
                let off_object = crate::sampler::distance_to_tool(shape, origin, theta, object)
                    > OBJECT_RADIUS_M + LONG_TURN_MARGIN_M;
                (corners_inside && off_object).then_some(q)
            })
            .collect();
        if let Some(q) = row.iter().flatten().next() {
            near = *q;
        }
        cells.push(row);
    }
    // Dynamic programming: cost = total |Δφ|; the first sample is the start's φ, the last φ = 0.
    let j0 = ((phi0 + PI) / (TAU / m as f32)).round() as usize % m;
    let j_end = m / 2;
    let mut cost = vec![vec![f32::INFINITY; m]; n + 1];
    let mut back = vec![vec![usize::MAX; m]; n + 1];
    if cells[0][j0].is_none() {
        return Vec::new();
    }
    cost[0][j0] = 0.0;
    let max_dj = (LONG_TURN_MAX_DPHI_RAD / (TAU / m as f32)).floor() as usize;
    for k in 1..=n {
        for j in 0..m {
            let Some(qj) = cells[k][j] else { continue };
            for i in j.saturating_sub(max_dj)..=(j + max_dj).min(m - 1) {
                let Some(qi) = cells[k - 1][i] else { continue };
                if !cost[k - 1][i].is_finite() || (qj[0] - qi[0]).abs() > 0.8 {
                    continue;
                }
                let c = cost[k - 1][i] + (phi_of(j) - phi_of(i)).abs();
                if c < cost[k][j] {
                    cost[k][j] = c;
                    back[k][j] = i;
                }
            }
        }
    }
    if !cost[n][j_end].is_finite() {
        return Vec::new();
    }
    let mut js = vec![j_end];
    for k in (1..=n).rev() {
        js.push(back[k][*js.last().expect("non-empty")]);
    }
    js.reverse();
    // Waypoints every few samples, in the unwrapped frame of `from`.
    let every = 4;
    (1..=n)
        .filter(|k| k % every == 0 || *k == n)
        .map(|k| {
            let psi = from[1] + long * k as f32 / n as f32;
            let phi = if k == n { 0.0 } else { phi_of(js[k]) };
            [rho, psi, from[2] + (psi - from[1]) + (phi - phi0)]
        })
        .collect()
}

/// Whether the pre-grasp and grasp poses are reachable on elbow side `side`.
fn can_grasp_on_side(side: f32, handle: P2, tool_angle: f32) -> bool {
    let pre = [
        handle[0] - PREGRASP_DISTANCE_M * tool_angle.cos(),
        handle[1] - PREGRASP_DISTANCE_M * tool_angle.sin(),
    ];
    let seed = INITIAL_JOINTS_RAD;
    kinematics::inverse_with_elbow(pre, tool_angle, seed, side).is_some()
        && kinematics::inverse_with_elbow(handle, tool_angle, seed, side).is_some()
}

/// The turn of a held tool's angle from pose `a` to pose `b` (ρ, ψ, θ): never through straight
/// down ([`turn`]) unless the tool clears the floor in every orientation at both poses, then the
/// short way (the long way round can run j3 into its limit).
fn held_angle_delta(a: [f32; 3], b: [f32; 3], tool_radius: f32) -> f32 {
    let lowest = from_polar(a[0], a[1])[1].min(from_polar(b[0], b[1])[1]);
    if lowest - tool_radius > FLOOR_CLEARANCE_M {
        wrap(b[2] - a[2])
    } else {
        turn(a[2], b[2])
    }
}

fn polar(p: P2) -> (f32, f32) {
    let (dx, dy) = (p[0] - BASE_X_M, p[1] - BASE_Y_M);
    ((dx * dx + dy * dy).sqrt(), dy.atan2(dx))
}

fn from_polar(rho: f32, psi: f32) -> P2 {
    [BASE_X_M + rho * psi.cos(), BASE_Y_M + rho * psi.sin()]
}

fn dist(a: P2, b: P2) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

impl Expert {
    /// A controller at the start of an episode.
    pub fn new() -> Expert {
        Expert {
            phase: Phase::Approach,
            setpoint: None,
            last_q_target: None,
            last_q_target_rate: [0.0; 3],
            phase_steps: 0,
            sweep_sign: 1.0,
            sweep_bearing: 0.0,
            plan: Vec::new(),
            plan_handle: [f32::MAX; 2],
            sweep_radius: None,
            ungrasped_steps: 0,
            setpoint_vel: [0.0; 3],
            sweep_hooked: true,
            mode: Mode::Solve,
            mode_done: false,
            poke_bearing: 0.0,
            elbow: None,
            tool_radius: f32::MAX,
            long_turn_wanted: false,
            long_turn: Vec::new(),
            follow_arm_rad: None,
            gain_scale: None,
            stateless_insert: false,
        }
    }

    /// The same controller with its insertion as a function of the state, from
    /// [`STATELESS_ENTRY_M`] of the pre-grasp point on (a teacher whose labels a policy could
    /// fit there; not the shipped expert; it solves 88.75–92.5 % of episodes per tool against
    /// the expert's 90–96.25 %, seeds 0–79): the goal is the funnel point of
    /// [`crate::task::insertion_distance`] — the handle itself once the gripper is in line
    /// with the tool's axis, up to the pre-grasp point behind it while it is not — heading
    /// along the axis, and the joint target is the inverse kinematics of a pose a bounded
    /// step from the arm's own towards it ([`STATELESS_LOOKAHEAD_S`] of the insertion's
    /// speed), with no set-point, velocity or target carried from step to step (the claws
    /// close on the expert's own test). The phases before and after are the expert's.
    pub fn with_stateless_insert(self) -> Expert {
        Expert {
            stateless_insert: true,
            ..self
        }
    }

    /// The same controller with its PD gains scaled by `scale` (1 is the expert).
    pub fn with_gain_scale(self, scale: f32) -> Expert {
        Expert {
            gain_scale: Some(scale),
            ..self
        }
    }

    /// The expert as a teacher of states it does not steer (DAgger): its set-point moves on
    /// from where it was, so when someone else's actions move the arm, its target runs ahead
    /// (a median lead of 0.9–1.5 rad under random torques, against 0.02–0.03 rad when it
    /// drives itself) and its labels become saturated torques towards a point the observation
    /// does not show. Following the arm, the set-point restarts from the arm's pose whenever
    /// the joint target leads it by more than `tolerance_rad`, so the label is the expert's
    /// next move from the state the student is in.
    pub fn following_the_arm(tolerance_rad: f32) -> Expert {
        Expert {
            follow_arm_rad: Some(tolerance_rad),
            ..Expert::new()
        }
    }

    /// A controller that performs `mode` (see [`Mode`]).
    pub fn with_mode(mode: Mode) -> Expert {
        Expert {
            mode,
            ..Expert::new()
        }
    }

    /// Restarts the set-point from the arm's actual pose (after a torque override).
    fn reset_setpoint(&mut self) {
        self.setpoint = None;
        self.last_q_target = None;
        self.setpoint_vel = [0.0; 3];
    }

    /// How far the arm is from the joint target the expert last aimed at (rad, per joint):
    /// the set-point's lead over the arm. None before the first action.
    pub fn joint_target_lead(&self, q: [f32; 3]) -> Option<[f32; 3]> {
        self.last_q_target.map(|t| [0, 1, 2].map(|i| t[i] - q[i]))
    }

    /// The action for `info`'s state as set-point offsets of the PD action mode (a learner's
    /// `joint_offset_actions`): each joint's offset `(θ* − θ + (K_D/K_P)·θ̇*)` in units of
    /// `offset_max_rad`, clamped to [−1, 1], where θ* is the joint target [`Expert::act`] aims
    /// at and θ̇* its rate, so that the PD law τ = K_P·offset − K_D·θ̇ gives the expert's own
    /// torque wherever neither is clamped; the gripper's command as [`Expert::act`]'s. A
    /// position-level label: where the torques of the expert change sign from step to step
    /// (its PD loop at the edge of stability), the target it tracks moves smoothly.
    pub fn act_as_joint_offsets(
        &mut self,
        info: &Info,
        shape: &ToolShape,
        offset_max_rad: f32,
    ) -> [f32; 4] {
        let (target, rate, gripper) = self.act_for_set_point(info, shape);
        let q = info.state.joints;
        let mut a = [0.0; 4];
        for i in 0..3 {
            let offset = target[i] - q[i] + KD[i] / KP[i] * rate[i];
            a[i] = (offset / offset_max_rad).clamp(-1.0, 1.0);
        }
        a[3] = gripper;
        a
    }

    /// The action for `info`'s state as absolute joint targets (rad) and the gripper's
    /// command: θ* + (K_D/K_P)·θ̇* per joint, with θ* the joint target [`Expert::act`] aims at
    /// and θ̇* its rate, so that the PD law τ = K_P·(target − θ) − K_D·θ̇ is the expert's own
    /// (wherever the torque is not clamped). For a learner's position-control action modes.
    pub fn act_as_joint_targets(&mut self, info: &Info, shape: &ToolShape) -> ([f32; 3], f32) {
        let (target, rate, gripper) = self.act_for_set_point(info, shape);
        (
            [0, 1, 2].map(|i| target[i] + KD[i] / KP[i] * rate[i]),
            gripper,
        )
    }

    /// Acts, and returns the joint target it aimed at (rad), that target's rate (rad/s) and
    /// the gripper's command.
    fn act_for_set_point(&mut self, info: &Info, shape: &ToolShape) -> ([f32; 3], [f32; 3], f32) {
        let torques = self.act(info, shape);
        // act() may restart the set-point (following the arm) before aiming: the rate is
        // the one it used, from the target before this step when there was one.
        let target = self.last_q_target.unwrap_or(info.state.joints);
        (target, self.last_q_target_rate, torques[3])
    }

    /// The current phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    fn enter(&mut self, phase: Phase) {
        self.phase = phase;
        self.phase_steps = 0;
        self.long_turn.clear();
    }

    /// The action for the state described by `info` (true state) with tool `shape`.
    pub fn act(&mut self, info: &Info, shape: &ToolShape) -> [f32; 4] {
        let s = &info.state;
        let pts = &info.points;
        let q = s.joints;
        if let (Some(tol), Some(lead)) = (self.follow_arm_rad, self.joint_target_lead(q)) {
            if lead.iter().any(|l| l.abs() > tol) {
                self.reset_setpoint();
            }
        }
        let tool_angle = s.tool_pose[2];
        let (pinch, grip_angle) = kinematics::forward(q);
        let current = {
            let (r, b) = polar(pinch);
            [r, b, grip_angle]
        };
        self.phase_steps += 1;
        let handle = pts.handle;
        let (rho_o, phi_o) = polar(pts.object);

        // Which way to sweep, how far the tool reaches past the pinch, and where to hold it.
        let sign = if pts.object[0] < BASE_X_M { 1.0 } else { -1.0 };
        let (left, right) = shape.lateral_extent();
        let toward = if sign > 0.0 { left } else { right };
        let bar_width = shape.handle_width_m();
        let hooked = toward > bar_width;
        let reach = shape.reach_beyond_handle();
        let (wall_margin, wall_guard) = if hooked {
            (WALL_MARGIN_M, WALL_GUARD_M)
        } else {
            (
                toward.max(bar_width / 2.0) + BAR_WALL_MARGIN_M,
                BAR_WALL_GUARD_M,
            )
        };
        // Radius of the pinch during the sweep: for a hook, the hook's inner face just past the
        // object; for a straight bar, the object at `BAR_OBJECT_FRACTION` of the bar.
        let hook_inner = reach - bar_width;
        let sweep_radius = |rho_obj: f32, bearing: f32| {
            let bar = rho_obj - BAR_OBJECT_FRACTION * reach;
            let hook = rho_obj + OBJECT_RADIUS_M + 0.012 - hook_inner;
            // Keep the tool's far end off the walls along this bearing.
            let max = distance_to_walls(bearing, &info.arena) - reach - wall_margin;
            let r = if hooked && hook <= max {
                hook
            } else {
                bar.min(max)
            };
            r.clamp(RETRACT_RADIUS_M, ARM_REACH_M - 0.01)
        };
        let start_gap = (toward.max(bar_width / 2.0) + OBJECT_RADIUS_M + CLEARANCE_M) / rho_o;
        // Once per episode: counter-clockwise sweeps (left of the base) raise the bearing
        // towards j1's upper limit, so keep j1 below the wrist's bearing (j2 ≥ 0), clockwise
        // ones the other way — unless only the other side can carry the tool through.
        if self.elbow.is_none() {
            self.tool_radius = shape.radius_about_handle();
            let start = phi_o - sign * start_gap;
            let ok =
                |side: f32| elbow_side_works(side, handle, tool_angle, start, self.tool_radius);
            let graspable = |side: f32| can_grasp_on_side(side, handle, tool_angle);
            // Neither side carries the tool through (a handle under the base): at least take
            // a side that can grasp it.
            self.elbow = Some(if ok(sign) {
                sign
            } else if ok(-sign) {
                -sign
            } else if graspable(sign) || !graspable(-sign) {
                sign
            } else {
                -sign
            });
            // Then the short turn runs that side into a joint limit: turn the long way round.
            self.long_turn_wanted = !ok(sign) && !ok(-sign);
        }

        // Recovery: a tool that slipped out of the grasp (or was dropped) is grasped again.
        let holding_phase = matches!(
            self.phase,
            Phase::Retract
                | Phase::Rotate
                | Phase::Extend
                | Phase::Sweep
                | Phase::Strike
                | Phase::Poke
        );
        // Physically held: both claws on the tool, closed to about its width. (req2 can fail
        // while the tool is still held, when it has crept forward more than half a claw
        // length; letting go then would only cost a regrasp.)
        let half_bar = bar_width / 2.0;
        let held = info.contacts.claws_tool()
            && (half_bar - 0.004..half_bar + 0.012).contains(&s.claw_opening);
        self.ungrasped_steps = if holding_phase && !held {
            self.ungrasped_steps + 1
        } else {
            0
        };
        if self.ungrasped_steps > REGRASP_AFTER_STEPS {
            self.plan.clear();
            self.sweep_radius = None;
            self.ungrasped_steps = 0;
            self.enter(Phase::Approach);
        }
        let (goal, close) = match self.phase {
            Phase::Approach => {
                if self.plan.is_empty() || dist(handle, self.plan_handle) > REPLAN_M {
                    self.plan =
                        plan_approach(current, handle, tool_angle, shape, s.tool_pose, pts.object);
                    self.plan_handle = handle;
                }
                let goal = self.plan[0];
                let at_setpoint = self.setpoint.is_some_and(|sp| {
                    (sp[0] - goal[0]).abs() < 1e-4 && wrap(sp[1] - goal[1]).abs() < 1e-4
                });
                let pinch_goal = from_polar(goal[0], goal[1]);
                if self.stateless_insert
                    && self.plan.len() == 1
                    && dist(pinch, pinch_goal) < STATELESS_ENTRY_M
                {
                    // Near the pre-grasp point: the insertion's funnel from the next step on.
                    self.enter(Phase::Insert);
                }
                if self.plan.len() > 1 {
                    if at_setpoint && dist(pinch, pinch_goal) < 0.04 {
                        self.plan.remove(0);
                    }
                } else if dist(pinch, pinch_goal) < PREGRASP_POS_TOL_M
                    && wrap(grip_angle - goal[2]).abs() < PREGRASP_ANGLE_TOL
                {
                    self.enter(Phase::Insert);
                }
                (goal, false)
            }
            Phase::Insert => {
                let (aim, goal_point, inside) =
                    insertion_aim(pinch, grip_angle, handle, tool_angle, self.stateless_insert);
                let (r, b) = polar(goal_point);
                if dist(pinch, aim) < 0.008 || inside {
                    self.enter(Phase::Close);
                } else if self.phase_steps > INSERT_MAX_STEPS {
                    if dist(pinch, handle) < HALF_CLAW_LENGTH_M {
                        self.enter(Phase::Close);
                    } else {
                        // The tool was pushed off: plan a new approach to where it lies now.
                        self.plan.clear();
                        self.enter(Phase::Approach);
                    }
                }
                ([r, b, tool_angle], false)
            }
            Phase::Close => {
                let settled = self.phase_steps > 4 && s.claw_opening_velocity.abs() < 0.01;
                if (settled && info.grasping) || self.phase_steps > 25 {
                    self.enter(Phase::Retract);
                }
                // Hold still where the insert ended: chasing the live handle would drag the
                // tool along while the claws close.
                (self.setpoint.unwrap_or(current), true)
            }
            Phase::Retract => {
                let goal = [RETRACT_RADIUS_M, current[1], current[2]];
                if (current[0] - RETRACT_RADIUS_M).abs() < POS_TOL_M * 2.0 || self.phase_steps > 80
                {
                    self.sweep_sign = sign;
                    self.enter(Phase::Rotate);
                }
                (goal, true)
            }
            Phase::Rotate if self.mode == Mode::Correct && !self.mode_done => {
                let goal = [RETRACT_RADIUS_M, phi_o, phi_o];
                if wrap(current[1] - phi_o).abs() < 0.05 && wrap(current[2] - phi_o).abs() < 0.08 {
                    self.poke_bearing = phi_o;
                    self.enter(Phase::Poke);
                }
                (goal, true)
            }
            Phase::Poke => {
                let b = self.poke_bearing;
                let r = (rho_o - OBJECT_RADIUS_M + POKE_DEPTH_M - reach).min(ARM_REACH_M - 0.01);
                if (current[0] - r).abs() < POS_TOL_M || self.phase_steps > 150 {
                    self.mode_done = true;
                    self.enter(Phase::Retract);
                }
                ([r, b, b], true)
            }
            Phase::Throw => {
                // The strike's swing, letting go once the tool is fast: it flies on into the
                // object.
                let tool_speed = (s.tool_velocity[0].powi(2) + s.tool_velocity[1].powi(2)).sqrt();
                let release = (self.phase_steps > THROW_MIN_SWING_STEPS
                    && tool_speed > THROW_RELEASE_SPEED_M_S)
                    || self.phase_steps > STRIKE_MAX_STEPS;
                if release {
                    self.mode_done = true;
                    self.enter(Phase::Released);
                }
                let mut a = self.torques(q, s.joint_velocities, current, current, true, 1.0);
                a[0] = self.sweep_sign;
                a[3] = if release { -1.0 } else { 1.0 };
                self.reset_setpoint();
                return a;
            }
            Phase::Released => {
                // Claws open; the arm holds where it is while the thrown tool slides on.
                (self.setpoint.unwrap_or(current), false)
            }
            Phase::Extend if matches!(self.mode, Mode::Hit | Mode::Throw) && !self.mode_done => {
                let start = phi_o - self.sweep_sign * start_gap;
                let r = sweep_radius(rho_o, start);
                if (current[0] - r).abs() < POS_TOL_M {
                    self.enter(if self.mode == Mode::Hit {
                        Phase::Strike
                    } else {
                        Phase::Throw
                    });
                }
                ([r, start, start], true)
            }
            Phase::Strike => {
                let touched = info.contacts.tool_object;
                if touched || self.phase_steps > STRIKE_MAX_STEPS {
                    self.mode_done = true;
                    self.enter(Phase::Recoil);
                }
                let mut a = self.torques(q, s.joint_velocities, current, current, true, 1.0);
                a[0] = self.sweep_sign;
                self.reset_setpoint();
                return a;
            }
            Phase::Recoil => {
                if self.phase_steps > RECOIL_STEPS {
                    self.reset_setpoint();
                    self.enter(Phase::Retract);
                }
                let mut a = self.torques(q, s.joint_velocities, current, current, true, 1.0);
                a[0] = -self.sweep_sign;
                self.reset_setpoint();
                return a;
            }
            Phase::Rotate => {
                let start = phi_o - self.sweep_sign * start_gap;
                if self.long_turn_wanted && self.phase_steps == 1 {
                    let from = self.setpoint.unwrap_or(current);
                    let obstacles = (shape, pts.object, &info.arena);
                    self.long_turn =
                        plan_long_turn(self.elbow.unwrap_or(1.0), from, start, q, obstacles);
                }
                // Along a long turn: the next waypoint, taken in the set-point's own unwrapped
                // frame (see `torques`), and passed through without stopping.
                let sp = self.setpoint.unwrap_or(current);
                if self.long_turn.len() > 1
                    && (sp[1] - self.long_turn[0][1]).abs() < LONG_TURN_PASS_RAD
                {
                    self.long_turn.remove(0);
                }
                if let [last] = self.long_turn[..] {
                    if (0..3).all(|i| (sp[i] - last[i]).abs() < 1e-3) {
                        self.long_turn.clear();
                    }
                }
                if let Some(&next) = self.long_turn.first() {
                    return self.torques(
                        q,
                        s.joint_velocities,
                        current,
                        next,
                        true,
                        LONG_TURN_SPEED_SCALE,
                    );
                }
                let goal = [RETRACT_RADIUS_M, start, start];
                let err = (
                    wrap(current[1] - start).abs(),
                    wrap(current[2] - start).abs(),
                );
                if err.0 < 0.08 && err.1 < ANGLE_TOL {
                    self.sweep_bearing = start;
                    self.enter(Phase::Extend);
                }
                (goal, true)
            }
            Phase::Extend => {
                let start = phi_o - self.sweep_sign * start_gap;
                let r = sweep_radius(rho_o, start);
                if (current[0] - r).abs() < POS_TOL_M {
                    self.sweep_bearing = start;
                    self.enter(Phase::Sweep);
                }
                ([r, start, start], true)
            }
            Phase::Sweep => {
                // Turn about the base with the stem radial. The set-point bearing runs ahead at
                // `SWEEP_RATE` but never more than `SWEEP_LEAD_RAD` past touching the object, so
                // the stem presses the object along instead of striking it. Pushing along the
                // arc carries the object outwards along the stem: a hook holds it (its radius
                // never grows, and is drawn in slowly); a straight bar follows the object out.
                let sg = self.sweep_sign;
                let hook = hooked && self.sweep_radius.is_none_or(|_| self.sweep_hooked);
                let contact = (bar_width / 2.0 + OBJECT_RADIUS_M) / rho_o;
                let limit = phi_o - sg * (contact - SWEEP_LEAD_RAD);
                let next = self.sweep_bearing + sg * SWEEP_RATE * STEP_DT_S;
                self.sweep_bearing = if sg > 0.0 {
                    next.min(limit)
                } else {
                    next.max(limit)
                };
                let b = self.sweep_bearing;
                let wanted = sweep_radius(rho_o, b);
                let r = match self.sweep_radius {
                    Some(prev) if hook => wanted
                        .min(prev - SWEEP_PULL_M_S * STEP_DT_S)
                        .max(RETRACT_RADIUS_M + 0.05),
                    _ => wanted,
                };
                // Feedback from the real tool: if any part of it nears a wall (the stem need not
                // be radial: the wrist lags under load), draw in by the shortfall.
                let clearance = tool_wall_clearance(shape, s.tool_pose, &info.arena);
                let r = if clearance < wall_guard {
                    r.min(current[0] - (wall_guard - clearance) - 0.005)
                } else {
                    r
                };
                self.sweep_radius = Some(r);
                self.sweep_hooked = hook;
                ([r, b, b], true)
            }
        };
        let speed = if self.phase == Phase::Insert {
            INSERT_SPEED_SCALE
        } else {
            1.0
        };
        if self.stateless_insert && self.phase == Phase::Insert {
            return self.stateless_torques(q, s.joint_velocities, current, goal, speed);
        }
        self.torques(q, s.joint_velocities, current, goal, close, speed)
    }

    /// [`Expert::with_stateless_insert`]'s law: the PD torques towards the inverse kinematics of
    /// a pose a bounded step from `current` towards `goal`, with no target rate (claws open).
    fn stateless_torques(
        &mut self,
        q: [f32; 3],
        qd: [f32; 3],
        current: [f32; 3],
        goal: [f32; 3],
        speed: f32,
    ) -> [f32; 4] {
        let (sp, target) = self.stateless_step(q, current, goal, speed);
        // Close holds the pose where the insertion ended.
        self.setpoint = Some(sp);
        self.setpoint_vel = [0.0; 3];
        self.last_q_target = Some(target);
        self.last_q_target_rate = [0.0; 3];
        self.pd_command(q, qd, target, [0.0; 3], false)
    }

    /// The stateless insertion's step: the pose a bounded step from `current` towards `goal`
    /// (at most [`STATELESS_LOOKAHEAD_S`] of each coordinate's speed × `speed`), and its joint
    /// target (the arm's own joints `q` where it has none).
    fn stateless_step(
        &self,
        q: [f32; 3],
        current: [f32; 3],
        goal: [f32; 3],
        speed: f32,
    ) -> ([f32; 3], [f32; 3]) {
        let delta = free_delta(current, goal);
        let mut f: f32 = 1.0;
        for i in 0..3 {
            let bound = speed * SPEED[i] * STATELESS_LOOKAHEAD_S;
            f = f.max(delta[i].abs() / bound);
        }
        let sp = [0, 1, 2].map(|i| current[i] + delta[i] / f);
        let target = self
            .joint_target_ik(from_polar(sp[0], sp[1]), sp[2], q, false)
            .unwrap_or(q);
        (sp, target)
    }

    /// The stateless insertion's label for a state vector (a learner's own state, for
    /// behaviour cloning on the states it visits; [`crate::state_obs`]'s layout), or `None`
    /// outside the insertion's domain: where the insertion's distance
    /// ([`crate::state_obs::insertion_distance_of_state`]) is above `max_distance_m`, or where
    /// the claws are already shut on the bar (the pinch within a claw's length of the handle
    /// and the claw opening within the expert's own test of a held bar, −4 mm to +12 mm of
    /// the bar's half-width `bar_width_m / 2`: a grasp, or its closing, which the insertion
    /// no longer steers; claws shut on nothing, narrower, are labelled "open"; a claw's length and not
    /// req1's half of it, since a held tool creeps forward in the claws, and labelling those
    /// states "open and insert" would teach the policy to let go of it). Inside, the label is the
    /// insertion's: the PD torques towards a bounded step along the funnel with the claws
    /// open, or, with the handle between the claws and deep enough in, the claws closing and
    /// the arm held still. The expert's gains (× its gain scale) and its elbow side if it
    /// has one, else the IK solution nearest the arm's pose.
    pub fn insertion_label(
        &self,
        v: &[f32; crate::state_obs::STATE_DIM],
        bar_width_m: f32,
        max_distance_m: f32,
    ) -> Option<InsertionLabel> {
        // (A NaN distance is outside too.)
        let distance = crate::state_obs::insertion_distance_of_state(v);
        if distance.is_nan() || distance > max_distance_m {
            return None;
        }
        let LabelState {
            q,
            qd,
            handle,
            tool_angle,
            pinch,
            grip_angle,
        } = LabelState::unless_held(v, bar_width_m)?;
        let (aim, goal_point, inside) = insertion_aim(pinch, grip_angle, handle, tool_angle, true);
        if dist(pinch, aim) < 0.008 || inside {
            return Some(InsertionLabel {
                joint_target: q,
                action: self.pd_command(q, qd, q, [0.0; 3], true),
            });
        }
        let current = {
            let (r, b) = polar(pinch);
            [r, b, grip_angle]
        };
        let (r, b) = polar(goal_point);
        let (_, target) = self.stateless_step(q, current, [r, b, tool_angle], INSERT_SPEED_SCALE);
        Some(InsertionLabel {
            joint_target: target,
            action: self.pd_command(q, qd, target, [0.0; 3], false),
        })
    }

    /// [`Expert::insertion_label`] with the expert's approach before it, both read from the
    /// state alone: outside the insertion's domain (`max_distance_m` of the insertion's
    /// distance; at most one claw length of the handle with the claws on the bar gives no
    /// label, as there), the route of the expert's approach planner is planned afresh from
    /// the arm's pose (the first of its routes whose path clears the tool and the object; the
    /// state vector's tool kind gives the shape, bar `bar_width_m`), and the label is a
    /// bounded step (the approach's speed × `speed_scale`) towards its first waypoint when the
    /// route has more than one; a direct route, or the insertion's domain, gives the
    /// insertion's label. `None` also for a custom tool (no kind in the state vector) outside
    /// the insertion's domain. Made for a learner whose approach knocks the tool away: the
    /// insertion's label alone, taken as the policy from the reset, grasps in 39 % of 200
    /// episodes and knocks the tool out of the pre-grasp pose's reach in the rest.
    pub fn approach_label(
        &self,
        v: &[f32; crate::state_obs::STATE_DIM],
        bar_width_m: f32,
        max_distance_m: f32,
        speed_scale: f32,
    ) -> Option<InsertionLabel> {
        let distance = crate::state_obs::insertion_distance_of_state(v);
        if distance.is_nan() || distance <= max_distance_m {
            return self.insertion_label(v, bar_width_m, max_distance_m);
        }
        let LabelState {
            q,
            qd,
            handle,
            tool_angle,
            pinch,
            grip_angle,
        } = LabelState::unless_held(v, bar_width_m)?;
        let kind = (0..4)
            .find(|&k| v[19 + k] > 0.5)
            .map(|k| crate::ToolKind::ALL[k])?;
        let shape = kind.shape_with_bar_width(bar_width_m);
        let current = {
            let (r, b) = polar(pinch);
            [r, b, grip_angle]
        };
        let route = plan_approach(
            current,
            handle,
            tool_angle,
            &shape,
            [v[10], v[11], tool_angle],
            [v[23], v[24]],
        );
        // Waypoints the pinch has reached (as the expert drops them, 4 cm) are behind it: a
        // route planned afresh from a waypoint would otherwise begin at the arm itself.
        let mut route = route.as_slice();
        while route.len() > 1 && dist(pinch, from_polar(route[0][0], route[0][1])) < 0.04 {
            route = &route[1..];
        }
        if route.len() < 2 {
            return self.insertion_label(v, bar_width_m, f32::INFINITY);
        }
        let (_, target) = self.stateless_step(q, current, route[0], speed_scale);
        Some(InsertionLabel {
            joint_target: target,
            action: self.pd_command(q, qd, target, [0.0; 3], false),
        })
    }

    /// The joints that put the pinch at `pinch` with heading `angle`, nearest `near`, on the
    /// episode's elbow side; the other side only while `holding`, or when reaching it moves no
    /// joint more than [`SWING_RAD`] (an empty gripper sweeping the workspace at full torque
    /// knocks the tool away).
    fn joint_target_ik(
        &self,
        pinch: P2,
        angle: f32,
        near: [f32; 3],
        holding: bool,
    ) -> Option<[f32; 3]> {
        match self.elbow {
            Some(e) => kinematics::inverse_with_elbow(pinch, angle, near, e).or_else(|| {
                kinematics::inverse(pinch, angle, near)
                    .filter(|t| holding || (0..3).all(|i| (t[i] - near[i]).abs() < SWING_RAD))
            }),
            None => kinematics::inverse(pinch, angle, near),
        }
    }

    /// The PD law towards `target` moving at `target_vel` (gains × the gain scale), as shares
    /// of each joint's maximum torque, and the gripper's command.
    fn pd_command(
        &self,
        q: [f32; 3],
        qd: [f32; 3],
        target: [f32; 3],
        target_vel: [f32; 3],
        close: bool,
    ) -> [f32; 4] {
        let mut a = [0.0; 4];
        for i in 0..3 {
            let g = self.gain_scale.unwrap_or(1.0);
            let tau = g * (KP[i] * (target[i] - q[i]) + KD[i] * (target_vel[i] - qd[i]));
            a[i] = (tau / MAX_JOINT_TORQUE_NM[i]).clamp(-1.0, 1.0);
        }
        a[3] = if close { 1.0 } else { -1.0 };
        a
    }

    fn torques(
        &mut self,
        q: [f32; 3],
        qd: [f32; 3],
        current: [f32; 3],
        goal: [f32; 3],
        close: bool,
        speed: f32,
    ) -> [f32; 4] {
        // Move the set-point towards the goal at bounded speed (angles the short way round).
        // All three coordinates arrive together, so the set-point runs on a straight line in
        // (ρ, ψ, θ) — the path `plan_approach` checked for collisions.
        let mut sp = self.setpoint.unwrap_or(current);
        // With a tool in hand, angles never turn through straight down (the tool would hit the
        // floor); an empty gripper takes the short way.
        let holding = matches!(
            self.phase,
            Phase::Retract
                | Phase::Rotate
                | Phase::Extend
                | Phase::Sweep
                | Phase::Strike
                | Phase::Recoil
                | Phase::Poke
                | Phase::Throw
        );
        let delta = if !self.long_turn.is_empty() {
            // A long turn's waypoints are in the set-point's unwrapped frame.
            [goal[0] - sp[0], goal[1] - sp[1], goal[2] - sp[2]]
        } else if holding {
            [
                goal[0] - sp[0],
                turn(sp[1], goal[1]),
                held_angle_delta(sp, goal, self.tool_radius),
            ]
        } else {
            free_delta(sp, goal)
        };
        // Speed: a trapezoid (bounded speed, bounded acceleration, braking in time to stop at
        // the goal), all coordinates scaled together so the path stays straight. Sudden
        // set-point accelerations shake the tool out of the claws.
        let accel = if holding { ACCEL_HOLDING } else { ACCEL };
        let mut f: f32 = 1.0;
        for i in 0..3 {
            let brake = (2.0 * accel[i] * delta[i].abs()).sqrt();
            let vmax = (speed * SPEED[i]).min(brake).max(1e-6);
            f = f.max(delta[i].abs() / (vmax * STEP_DT_S));
        }
        let mut vel = [0.0; 3];
        for i in 0..3 {
            let wanted = delta[i] / f / STEP_DT_S;
            let dv = accel[i] * STEP_DT_S;
            vel[i] = wanted.clamp(self.setpoint_vel[i] - dv, self.setpoint_vel[i] + dv);
            // Never step past the goal.
            if (vel[i] * STEP_DT_S).abs() > delta[i].abs() {
                vel[i] = delta[i] / STEP_DT_S;
            }
            sp[i] += vel[i] * STEP_DT_S;
        }
        self.setpoint_vel = vel;
        self.setpoint = Some(sp);
        let near = self.last_q_target.unwrap_or(q);
        let ik = |pinch: P2, angle: f32| self.joint_target_ik(pinch, angle, near, holding);
        let target = ik(from_polar(sp[0], sp[1]), sp[2])
            .or_else(|| {
                // Out of reach: aim at the nearest reachable radius on the same bearing.
                (1..40).find_map(|k| {
                    let dr = 0.005 * ((k + 1) / 2) as f32 * if k % 2 == 0 { -1.0 } else { 1.0 };
                    ik(from_polar(sp[0] + dr, sp[1]), sp[2])
                })
            })
            .unwrap_or(near);
        let target_vel = match self.last_q_target {
            Some(prev) => [0, 1, 2].map(|i| (target[i] - prev[i]) / STEP_DT_S),
            None => [0.0; 3],
        };
        self.last_q_target = Some(target);
        self.last_q_target_rate = target_vel;
        self.pd_command(q, qd, target, target_vel, close)
    }
}

/// The outcome of one expert episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeResult {
    /// req4 was reached.
    pub success: bool,
    /// Steps taken.
    pub steps: u32,
    /// Sum of rewards.
    pub reward: f32,
}

/// An expert handover needs the expert at the handle within this many steps.
pub const APPROACH_MAX_STEPS: u32 = 300;

/// Plays the expert on `env`, whose episode has just been reset (`info` is the reset's), until
/// it would start closing the claws on the handle, and returns the actions it took; `None` if it
/// does not get there within [`APPROACH_MAX_STEPS`] or the episode ends first. Leaves `env`
/// mid-episode. The start states of the training aid `vec_env::ExpertStarts` and of
/// `corvid eval --expert-handover`.
pub fn approach_actions(
    env: &mut crate::Env,
    mut info: Info,
) -> Result<Option<Vec<[f32; 4]>>, crate::EnvError> {
    let shape = env.tool_shape().cloned().ok_or(crate::EnvError::NotReset)?;
    let mut expert = Expert::new();
    let mut actions = Vec::new();
    loop {
        let action = expert.act(&info, &shape);
        match expert.phase() {
            Phase::Close => return Ok(Some(actions)),
            Phase::Approach | Phase::Insert if (actions.len() as u32) < APPROACH_MAX_STEPS => {}
            _ => return Ok(None),
        }
        let step = env.step(&action)?;
        if step.terminated || step.truncated {
            return Ok(None);
        }
        info = step.info;
        actions.push(action);
    }
}

/// Plays the expert on `env`, whose episode has just been reset (`info` is the reset's), to the
/// episode's end, and returns its actions if it succeeded (the last one reaches req4); `None` if
/// the episode ran out of time. Leaves `env` at the episode's end. The start states of the
/// reverse curriculum (`vec_env::StartAnchor::Success`).
pub fn solve_actions(
    env: &mut crate::Env,
    mut info: Info,
) -> Result<Option<Vec<[f32; 4]>>, crate::EnvError> {
    let shape = env.tool_shape().cloned().ok_or(crate::EnvError::NotReset)?;
    let mut expert = Expert::new();
    let mut actions = Vec::new();
    loop {
        let action = expert.act(&info, &shape);
        let step = env.step(&action)?;
        actions.push(action);
        info = step.info;
        if step.terminated {
            return Ok(Some(actions));
        }
        if step.truncated {
            return Ok(None);
        }
    }
}

/// Runs one expert episode on `env` from `seed`; with `record` the env keeps its trace.
pub fn run_episode(
    env: &mut crate::Env,
    seed: u64,
    record: bool,
) -> Result<EpisodeResult, crate::EnvError> {
    run_episode_with(env, seed, record, Mode::Solve)
}

/// [`run_episode`] with the expert performing `mode`.
pub fn run_episode_with(
    env: &mut crate::Env,
    seed: u64,
    record: bool,
    mode: Mode,
) -> Result<EpisodeResult, crate::EnvError> {
    env.set_recording(record);
    run_controller(env, seed, Expert::with_mode(mode)).map(|(result, _)| result)
}

/// One episode from seed `seed` steered by `expert` (a variant: [`Expert::with_gain_scale`],
/// [`Expert::following_the_arm`]), with the actions it took (clamped to [−1, 1] as the env
/// applies them).
pub fn run_controller(
    env: &mut crate::Env,
    seed: u64,
    mut expert: Expert,
) -> Result<(EpisodeResult, Vec<[f32; 4]>), crate::EnvError> {
    let (_, mut info) = env.reset(Some(seed), None)?;
    let shape = env.tool_shape().expect("reset makes an episode").clone(); // reset succeeded
    let mut reward = 0.0;
    let mut actions = Vec::new();
    loop {
        let action = expert.act(&info, &shape);
        actions.push(action.map(|v| v.clamp(-1.0, 1.0)));
        let step = env.step(&action)?;
        reward += step.reward;
        info = step.info;
        if step.terminated || step.truncated {
            let result = EpisodeResult {
                success: step.terminated,
                steps: info.step,
                reward,
            };
            return Ok((result, actions));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_teacher_following_the_arm_keeps_its_target_near_an_arm_it_does_not_steer() {
        // Random torques drive the arm; the expert only labels. As it is, its target runs
        // ahead along its own plan; following the arm, it stays within reach of the arm.
        let median_lead = |make: &dyn Fn() -> Expert| {
            let mut rng = crate::rng::Rng::new(5);
            let mut leads = Vec::new();
            for seed in 0..3 {
                let mut env = crate::Env::new(crate::ToolChoice::parse("T").unwrap());
                let (_, mut info) = env.reset(Some(seed), None).unwrap();
                let shape = env.tool_shape().unwrap().clone();
                let mut expert = make();
                for _ in 0..300 {
                    let a = expert.act(&info, &shape);
                    let lead = expert.joint_target_lead(info.state.joints).unwrap();
                    leads.push(lead.iter().fold(0.0f32, |m, l| m.max(l.abs())));
                    let random = [0, 1, 2].map(|_| rng.unit() * 2.0 - 1.0);
                    let step = env.step(&[random[0], random[1], random[2], a[3]]).unwrap();
                    info = step.info;
                    if step.terminated || step.truncated {
                        break;
                    }
                }
            }
            leads.sort_by(f32::total_cmp);
            leads[leads.len() / 2]
        };
        let (plain, following) = (
            median_lead(&Expert::new),
            median_lead(&|| Expert::following_the_arm(0.25)),
        );
        assert!(plain > 0.8, "plain expert's median lead {plain}");
        assert!(
            following < 0.4,
            "following expert's median lead {following}"
        );
        // It still solves the task when it drives.
        let mut env = crate::Env::new(crate::ToolChoice::parse("T").unwrap());
        let (_, mut info) = env.reset(Some(1), None).unwrap();
        let shape = env.tool_shape().unwrap().clone();
        let mut expert = Expert::following_the_arm(0.25);
        let solved = loop {
            let step = env.step(&expert.act(&info, &shape)).unwrap();
            info = step.info;
            if step.terminated || step.truncated {
                break step.terminated;
            }
        };
        assert!(solved);
    }

    #[test]
    fn the_stateless_insertion_acts_on_the_state_alone_and_still_solves() {
        let mut env = crate::Env::new(crate::ToolChoice::Fixed(crate::ToolKind::T));
        let mut solved = 0;
        let mut compared = 0;
        for seed in 0..6 {
            let (_, mut info) = env.reset(Some(seed), None).unwrap();
            let shape = env.tool_shape().unwrap().clone();
            let mut expert = Expert::new().with_stateless_insert();
            loop {
                if expert.phase() == Phase::Insert {
                    // What the expert carries between steps does not change its action.
                    let mut other = expert.clone();
                    other.setpoint = Some([0.3, 1.0, -2.0]);
                    other.setpoint_vel = [5.0, -5.0, 5.0];
                    other.last_q_target = Some([2.0, -2.0, 2.0]);
                    other.last_q_target_rate = [9.0; 3];
                    let mut same = expert.clone();
                    let (a, b) = (other.act(&info, &shape), same.act(&info, &shape));
                    // (On the step that closes, the claws' phase holds the last pose.)
                    if same.phase() == Phase::Insert {
                        assert_eq!(a, b);
                        compared += 1;
                    }
                }
                let a = expert.act(&info, &shape);
                let step = env.step(&a).unwrap();
                info = step.info;
                if step.terminated || step.truncated {
                    solved += step.terminated as u32;
                    break;
                }
            }
        }
        assert!(compared > 100, "{compared} insertion steps");
        assert!(solved >= 2, "solved {solved} of 6");
    }

    #[test]
    fn the_insertion_label_of_a_state_vector_is_the_stateless_insertions_action() {
        let mut env = crate::Env::new(crate::ToolChoice::Fixed(crate::ToolKind::I));
        let bar = crate::tool::ToolKind::I.shape().handle_width_m();
        let labeller = Expert::new().with_gain_scale(0.3);
        let (mut same, mut compared, mut far, mut held) = (0, 0, 0, 0);
        for seed in 0..4 {
            let (_, mut info) = env.reset(Some(seed), None).unwrap();
            let shape = env.tool_shape().unwrap().clone();
            let mut expert = Expert::new().with_gain_scale(0.3).with_stateless_insert();
            loop {
                let v = crate::state_obs::state_vector(&info);
                let label = labeller.insertion_label(&v, bar, 0.12);
                let before = expert.phase();
                let a = expert.act(&info, &shape);
                if before == Phase::Insert && expert.phase() == Phase::Insert {
                    // Read from the state vector alone, the label is what the expert did
                    // (where the nearest IK solution is the expert's elbow side; the expert
                    // also inserts from further out, where the label's domain ends).
                    if let Some(l) = label {
                        compared += 1;
                        // (To rounding: the tool's angle comes back through atan2 of
                        // its cosine and sine.)
                        same += (0..4).all(|j| (l.action[j] - a[j]).abs() < 1e-5) as u32;
                    }
                }
                if crate::state_obs::insertion_distance_of_state(&v) > 0.12 {
                    assert_eq!(label, None);
                    far += 1;
                }
                if info.grasping {
                    // A held tool is outside the insertion's domain.
                    assert_eq!(label, None, "seed {seed}");
                    held += 1;
                }
                let step = env.step(&a).unwrap();
                info = step.info;
                if step.terminated || step.truncated {
                    break;
                }
            }
        }
        assert!(compared > 50, "{compared} insertion steps");
        assert_eq!(same, compared, "{same} of {compared} the same");
        assert!(far > 100 && held > 100, "{far} far, {held} held");
    }

    #[test]
    fn the_approach_label_steers_round_the_tool_where_the_insertions_label_knocks_it_away() {
        // Both labels taken as the policy from the reset (the claws shut where there is no
        // label: a held tool), seeds 0–11: the insertion's label goes straight at the
        // pre-grasp point and knocks the tool away in most episodes (39 % grasp over 200
        // seeds); the approach's route goes round it (94 %).
        let bar = crate::params::TOOL_BAR_WIDTH_M;
        let labeller = Expert::new().with_gain_scale(0.3);
        let (mut inside, mut outside, mut held) = (0, 0, 0);
        let mut grasps = [0; 2];
        for seed in 0..12u64 {
            let tool = crate::ToolKind::ALL[seed as usize % 4];
            for (k, approach) in [false, true].into_iter().enumerate() {
                let mut env = crate::Env::new(crate::ToolChoice::Fixed(tool));
                env.set_obs_mode(crate::ObsMode::State);
                let (_, mut info) = env.reset(Some(seed), None).unwrap();
                for _ in 0..500 {
                    let v = crate::state_obs::state_vector(&info);
                    let label = if approach {
                        let l = labeller.approach_label(&v, bar, 0.15, APPROACH_LABEL_SPEED_SCALE);
                        // Inside the insertion's domain it is the insertion's label; outside,
                        // every state but a held tool's has one.
                        if crate::state_obs::insertion_distance_of_state(&v) <= 0.15 {
                            assert_eq!(l, labeller.insertion_label(&v, bar, 0.15));
                            inside += 1;
                        } else if info.grasping {
                            assert_eq!(l, None);
                            held += 1;
                        } else {
                            assert!(l.is_some(), "seed {seed}: {v:?}");
                            outside += 1;
                        }
                        l
                    } else {
                        labeller.insertion_label(&v, bar, f32::INFINITY)
                    };
                    let a = label.map_or([0.0, 0.0, 0.0, 1.0], |l| l.action);
                    let step = env.step(&a).unwrap();
                    info = step.info;
                    if info.req.grasp_tool {
                        grasps[k] += 1;
                        break;
                    }
                    if step.terminated || step.truncated {
                        break;
                    }
                }
            }
        }
        assert!(
            inside > 100 && outside > 100,
            "{inside} inside, {outside} outside, {held} held"
        );
        assert!(
            grasps[1] >= 10,
            "the approach's label grasped in {} of 12",
            grasps[1]
        );
        assert!(
            grasps[1] >= grasps[0] + 4,
            "the insertion's label grasped in {} of 12, the approach's in {}",
            grasps[0],
            grasps[1]
        );
    }

    #[test]
    fn a_long_turn_goes_round_through_straight_down_and_stays_reachable() {
        // Seed 60's geometry: a T grasped under the base on the side with j2 ≥ 0, pointing
        // right, to be turned to a sweep start at bearing 0.5 above an object on the right.
        let shape = crate::tool::ToolKind::T.shape();
        let from = [RETRACT_RADIUS_M, -1.33, 0.0];
        let q = kinematics::inverse_with_elbow(
            from_polar(from[0], from[1]),
            from[2],
            INITIAL_JOINTS_RAD,
            1.0,
        )
        .expect("the grasp side reaches the pull-in pose");
        let object = [0.42, 0.48];
        let turn_plan = plan_long_turn(1.0, from, 0.5, q, (&shape, object, &Arena::V0));
        assert!(turn_plan.len() > 3, "{turn_plan:?}");
        let last = turn_plan.last().unwrap();
        // Clockwise the long way: from −1.33 down to 0.5 − 2π.
        assert!(
            (last[1] - (0.5 - std::f32::consts::TAU)).abs() < 1e-4,
            "{last:?}"
        );
        assert!(wrap(last[2] - 0.5).abs() < 1e-4);
        let mut near = q;
        for w in &turn_plan {
            near = kinematics::inverse_with_elbow(from_polar(w[0], w[1]), w[2], near, 1.0)
                .unwrap_or_else(|| panic!("{w:?} is out of reach on the grasp side"));
        }
        // The short way does not exist on that side: the elbow check says so.
        assert!(!elbow_side_works(
            1.0,
            [0.04, 0.155],
            0.0,
            0.5,
            shape.radius_about_handle()
        ));
    }

    #[test]
    fn the_elbow_side_check_sees_joint_limits() {
        // A handle right above the base, the tool pointing up, swept to the upper right: the
        // arm can carry it there on either side.
        let up = std::f32::consts::FRAC_PI_2;
        let handle = from_polar(0.25, up);
        assert!(elbow_side_works(1.0, handle, up, 0.6, 0.2));
        assert!(elbow_side_works(-1.0, handle, up, 0.6, 0.2));
        // A handle below the base, the tool pointing right (seed 60's geometry): the side
        // with j2 ≤ 0 cannot reach the grasp, and from the other side j1 runs into its upper
        // limit before the tool points at the object on the right.
        let handle = [0.04, 0.155];
        assert!(!elbow_side_works(-1.0, handle, 0.0, 0.3, 0.25));
        assert!(!elbow_side_works(1.0, handle, 0.0, 0.3, 0.25));
    }
}
