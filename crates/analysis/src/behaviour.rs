//! Behaviour labels read off an episode trace, each with its evidence. The written
//! definitions, with every threshold, are in `docs/BEHAVIOURS.md`; the constants here are
//! those thresholds.

use serde::Serialize;

use corvid_env::env::Half;
use corvid_env::params::{ARM_REACH_M, BASE_X_M, BASE_Y_M, OBJECT_RADIUS_M};
use corvid_env::trace::Trace;
use corvid_env::ToolKind;

/// A contact run shorter than this is not "sustained" (steps; 0.08 s).
pub const SUSTAINED_CONTACT_STEPS: usize = 8;
/// The tip zone: the object is within tip_length/2 + object radius + this of p_E (m).
pub const TIP_ZONE_MARGIN_M: f32 = 0.02;
/// Sweep: the tool's end turns about the arm's base by at least this during the contact (rad).
pub const SWEEP_MIN_TURN_RAD: f32 = 0.15;
/// Hook or sweep: the object moves at least this far during the contact (a tool resting
/// against a still object is neither) (m).
pub const USE_MIN_TRAVEL_M: f32 = 0.03;
/// Hitting: the object's speed right after a contact begins (m/s).
pub const HIT_MIN_SPEED_M_S: f32 = 0.25;
/// Hitting: and at least this many times its speed just before.
pub const HIT_SPEED_RATIO: f32 = 3.0;
/// Hitting: steps after the contact's onset in which the speed jump must happen.
pub const HIT_WINDOW_STEPS: usize = 4;
/// Hitting: the contact ends within this many steps while the object travels on (0.2 s).
pub const HIT_MAX_CONTACT_STEPS: usize = 20;
/// Hitting: after the contact the object slides at least this far before any new contact,
/// or reaches the target on its own (m).
pub const HIT_MIN_TRAVEL_M: f32 = 0.02;
/// Throwing: the tool's speed when the claws let go (m/s).
pub const THROW_MIN_TOOL_SPEED_M_S: f32 = 0.3;
/// Throwing: the free tool must touch the object within this many steps of the release.
pub const THROW_WINDOW_STEPS: usize = 150;
/// Correcting: after the first tool–object contact the object's distance to the target grows
/// by at least this above its value at that contact (m).
pub const CORRECT_MARGIN_M: f32 = 0.04;
/// A grasp shorter than this is not counted as held (steps).
pub const MIN_GRASP_STEPS: usize = 5;
/// Flailing: a joint faster than this (rad/s)…
pub const FLAIL_JOINT_SPEED_RAD_S: f32 = 5.0;
/// …in at least this share of the steps, in a failed episode.
pub const FLAIL_MIN_FRACTION: f32 = 0.3;

/// The labels.
pub const LABELS: [&str; 10] = [
    "hook",
    "sweep",
    "hitting",
    "throwing",
    "correcting",
    "tip_away",
    "never_grasped",
    "grasp_lost",
    "object_out_of_reach",
    "flailing",
];

/// One label on an episode.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Label {
    /// One of [`LABELS`].
    pub label: &'static str,
    /// The steps it covers, [from, to] (1-based step numbers, inclusive).
    pub steps: [usize; 2],
    /// What in the trace shows it.
    pub evidence: String,
}

/// An analysed episode.
#[derive(Debug, Clone, Serialize)]
pub struct EpisodeLabels {
    /// The trace's file name.
    pub trace: String,
    /// `T`, `L`, `I` or the custom tool's name.
    pub tool: String,
    /// Where the object started.
    pub half: Half,
    /// req4 was reached.
    pub success: bool,
    /// The labels, in order of their first step.
    pub labels: Vec<Label>,
}

impl EpisodeLabels {
    /// Whether the episode carries `label`.
    pub fn has(&self, label: &str) -> bool {
        self.labels.iter().any(|l| l.label == label)
    }
}

/// The Table group of a trace's tool.
pub fn tool_group(trace: &Trace) -> String {
    match trace.tool {
        Some(ToolKind::T) => "T".into(),
        Some(ToolKind::LLeft | ToolKind::LRight) => "L".into(),
        Some(ToolKind::I) => "I".into(),
        None => trace.tool_shape.name.clone(),
    }
}

fn dist(a: [f32; 2], b: [f32; 2]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

fn norm(v: [f32; 2]) -> f32 {
    (v[0] * v[0] + v[1] * v[1]).sqrt()
}

/// Maximal runs `[from, to]` (0-based indices into the steps, inclusive) where `f` holds.
fn runs(n: usize, f: impl Fn(usize) -> bool) -> Vec<[usize; 2]> {
    let mut out = Vec::new();
    let mut start = None;
    for i in 0..n {
        match (f(i), start) {
            (true, None) => start = Some(i),
            (false, Some(s)) => {
                out.push([s, i - 1]);
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        out.push([s, n - 1]);
    }
    out
}

/// How far from the arm's base the tool can reach the object: the arm's reach plus the tool's
/// farthest point from its handle, plus the object's radius (m).
pub fn tool_reach_limit(trace: &Trace) -> f32 {
    let s = &trace.tool_shape;
    let far = s
        .rects
        .iter()
        .flat_map(|r| {
            [(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)]
                .map(|(a, b)| [r.cx + a * r.hx, r.cy + b * r.hy])
        })
        .map(|p| dist(p, s.handle))
        .fold(0.0, f32::max);
    ARM_REACH_M + far + OBJECT_RADIUS_M
}

/// Labels one episode (see `docs/BEHAVIOURS.md`).
pub fn label(trace: &Trace, name: &str) -> EpisodeLabels {
    let steps = &trace.steps;
    let n = steps.len();
    let info = |i: usize| &steps[i].info;
    let success = steps.last().is_some_and(|s| s.terminated);
    let mut labels = Vec::new();
    let shape = &trace.tool_shape;
    let tip_zone = shape.tip_length / 2.0 + OBJECT_RADIUS_M + TIP_ZONE_MARGIN_M;
    let in_tip = |i: usize| dist(info(i).points.object, info(i).points.tool_end) < tip_zone;
    let obj_speed = |i: usize| norm(info(i).state.object_velocity);
    let tool_speed = |i: usize| {
        let v = info(i).state.tool_velocity;
        norm([v[0], v[1]])
    };
    let bearing = |i: usize| {
        let e = info(i).points.tool_end;
        (e[1] - BASE_Y_M).atan2(e[0] - BASE_X_M)
    };
    let to_target = |i: usize| dist(info(i).points.object, info(i).points.target);
    let step_no = |r: [usize; 2]| [r[0] + 1, r[1] + 1];

    // ── grasping ──
    let grasps: Vec<[usize; 2]> = runs(n, |i| info(i).grasping)
        .into_iter()
        .filter(|r| r[1] - r[0] + 1 >= MIN_GRASP_STEPS)
        .collect();
    if grasps.is_empty() {
        let (k, d) = (0..n)
            .map(|i| (i, dist(info(i).points.gripper, info(i).points.handle)))
            .fold((0, f32::INFINITY), |a, b| if b.1 < a.1 { b } else { a });
        labels.push(Label {
            label: "never_grasped",
            steps: [1, n.max(1)],
            evidence: format!(
                "req2 with both claws on the tool never held for {MIN_GRASP_STEPS} steps; closest p_G–p_H {:.3} m at step {}",
                d,
                k + 1
            ),
        });
    }

    // ── tool–object contact runs ──
    let contacts = runs(n, |i| info(i).contacts.tool_object);
    let sustained: Vec<[usize; 2]> = contacts
        .iter()
        .copied()
        .filter(|r| r[1] - r[0] + 1 >= SUSTAINED_CONTACT_STEPS)
        .collect();
    // ── hitting ── (a run that is a hit is not also a hook or a sweep)
    let mut hit_runs: Vec<[usize; 2]> = Vec::new();
    for (k, r) in contacts.iter().enumerate() {
        let len = r[1] - r[0] + 1;
        if len > HIT_MAX_CONTACT_STEPS {
            continue;
        }
        let before = if r[0] > 0 { obj_speed(r[0] - 1) } else { 0.0 };
        let window = r[0]..(r[0] + HIT_WINDOW_STEPS).min(n);
        let (peak_i, peak) =
            window
                .map(|i| (i, obj_speed(i)))
                .fold((r[0], 0.0), |a, b| if b.1 > a.1 { b } else { a });
        if peak < HIT_MIN_SPEED_M_S || peak < HIT_SPEED_RATIO * before {
            continue;
        }
        let next = contacts.get(k + 1).map(|c| c[0]).unwrap_or(n);
        let travel = dist(info(r[1]).points.object, info(next - 1).points.object);
        let free_success = next == n && success && !info(n - 1).contacts.tool_object;
        if travel >= HIT_MIN_TRAVEL_M || free_success {
            hit_runs.push(*r);
            labels.push(Label {
                label: "hitting",
                steps: [r[0] + 1, next],
                evidence: format!(
                    "contact of {len} steps at step {}: object speed {before:.2} → {peak:.2} m/s (step {}), then {travel:.3} m without contact",
                    r[0] + 1,
                    peak_i + 1
                ),
            });
        }
    }

    let is_bar = trace.tool == Some(ToolKind::I);
    for r in sustained.iter().filter(|r| !hit_runs.contains(r)) {
        let len = r[1] - r[0] + 1;
        let tip_steps = (r[0]..=r[1]).filter(|&i| in_tip(i)).count();
        let mut lo = f32::INFINITY;
        let mut hi = f32::NEG_INFINITY;
        let mut acc = 0.0;
        let mut prev = bearing(r[0]);
        for i in r[0]..=r[1] {
            let b = bearing(i);
            let mut d = b - prev;
            while d > std::f32::consts::PI {
                d -= std::f32::consts::TAU;
            }
            while d < -std::f32::consts::PI {
                d += std::f32::consts::TAU;
            }
            acc += d;
            prev = b;
            lo = lo.min(acc);
            hi = hi.max(acc);
        }
        let turn = hi - lo;
        let moved = dist(info(r[0]).points.object, info(r[1]).points.object);
        let at_tip = 2 * tip_steps > len;
        let held = (r[0]..=r[1]).filter(|&i| info(i).grasping).count();
        if 2 * held <= len || moved < USE_MIN_TRAVEL_M {
            continue; // a tool used while held, not one lying free; and the object moved
        }
        if at_tip && !is_bar {
            labels.push(Label {
                label: "hook",
                steps: step_no(*r),
                evidence: format!(
                    "sustained contact of {len} steps, the object in the tip zone (< {tip_zone:.3} m from p_E) in {tip_steps}; object moved {moved:.3} m"
                ),
            });
        } else if turn >= SWEEP_MIN_TURN_RAD {
            labels.push(Label {
                label: "sweep",
                steps: step_no(*r),
                evidence: format!(
                    "sustained contact of {len} steps along the {} while p_E turned {turn:.2} rad about the base; object moved {moved:.3} m",
                    if at_tip { "tip" } else { "shaft" }
                ),
            });
        }
    }

    // ── throwing ──
    // A release: the gripper command turns from close to open while the tool is held.
    let mut i = 1;
    while i < n {
        let held = info(i - 1).grasping || info(i - 1).contacts.claws_tool();
        if !(info(i - 1).gripper_closing && !info(i).gripper_closing && held) {
            i += 1;
            continue;
        }
        let v = tool_speed(i).max(tool_speed(i - 1));
        let stop = (i + THROW_WINDOW_STEPS).min(n);
        let hit = (i..stop).find(|&k| info(k).contacts.tool_object && !info(k).grasping);
        match hit {
            Some(h) if v >= THROW_MIN_TOOL_SPEED_M_S => {
                labels.push(Label {
                    label: "throwing",
                    steps: [i + 1, h + 1],
                    evidence: format!(
                        "claws opened at step {} with the tool at {v:.2} m/s; the free tool touched the object at step {}",
                        i + 1,
                        h + 1
                    ),
                });
                i = stop;
            }
            _ => i += 1,
        }
    }

    // ── correcting ──
    if let (true, Some(first)) = (success, contacts.first()) {
        let d0 = to_target(first[0]);
        if let Some((k, d)) = (first[0]..n).map(|i| (i, to_target(i))).fold(
            None,
            |a: Option<(usize, f32)>, b| match a {
                Some(a) if a.1 >= b.1 => Some(a),
                _ => Some(b),
            },
        ) {
            if d >= d0 + CORRECT_MARGIN_M {
                labels.push(Label {
                    label: "correcting",
                    steps: [first[0] + 1, k + 1],
                    evidence: format!(
                        "object–target distance {d0:.3} m at the first contact (step {}) grew to {d:.3} m (step {}); the episode still succeeded",
                        first[0] + 1,
                        k + 1
                    ),
                });
            }
        }
    }

    // ── L with the tip facing away from the object at the start ──
    if matches!(trace.tool, Some(ToolKind::LLeft | ToolKind::LRight)) {
        let [x, y, a] = trace.initial.tool_pose;
        let side = shape.end_effector[1].signum();
        let tip_dir = [-a.sin() * side, a.cos() * side];
        let e = shape.end_effector;
        let pe = [
            x + a.cos() * e[0] - a.sin() * e[1],
            y + a.sin() * e[0] + a.cos() * e[1],
        ];
        let o = trace.initial.object_position;
        let dot = tip_dir[0] * (o[0] - pe[0]) + tip_dir[1] * (o[1] - pe[1]);
        if dot < 0.0 {
            labels.push(Label {
                label: "tip_away",
                steps: [0, 0],
                evidence: format!(
                    "at reset the tip points away from the object (tip direction · (p_O − p_E) = {dot:.3} m)"
                ),
            });
        }
    }

    // ── failure modes ──
    if !success {
        if let Some(last) = grasps.last() {
            let end = last[1];
            if end + 1 < n && info(end + 1).gripper_closing {
                labels.push(Label {
                    label: "grasp_lost",
                    steps: [last[0] + 1, end + 2],
                    evidence: format!(
                        "grasp held steps {}–{}, lost at step {} with the claws still closing, never regained",
                        last[0] + 1,
                        end + 1,
                        end + 2
                    ),
                });
            }
        }
        let limit = tool_reach_limit(trace);
        let from_base = |i: usize| dist(info(i).points.object, [BASE_X_M, BASE_Y_M]);
        if n > 0 && from_base(n - 1) > limit {
            let k = (0..n)
                .rev()
                .take_while(|&i| from_base(i) > limit)
                .last()
                .unwrap_or(n - 1);
            labels.push(Label {
                label: "object_out_of_reach",
                steps: [k + 1, n],
                evidence: format!(
                    "object {:.3} m from the base from step {} on; the held tool reaches {limit:.3} m",
                    from_base(n - 1),
                    k + 1
                ),
            });
        }
        let fast = (0..n)
            .filter(|&i| {
                info(i)
                    .state
                    .joint_velocities
                    .iter()
                    .any(|w| w.abs() > FLAIL_JOINT_SPEED_RAD_S)
            })
            .count();
        if n > 0 && fast as f32 >= FLAIL_MIN_FRACTION * n as f32 {
            labels.push(Label {
                label: "flailing",
                steps: [1, n],
                evidence: format!(
                    "a joint above {FLAIL_JOINT_SPEED_RAD_S} rad/s in {fast} of {n} steps"
                ),
            });
        }
    }
    labels.sort_by_key(|l| l.steps[0]);
    EpisodeLabels {
        trace: name.into(),
        tool: tool_group(trace),
        half: trace.start_half,
        success,
        labels,
    }
}
