//! The task of the paper: the sub-task predicates req1…req4 and the staged reward, as pure
//! functions of the task's points, so each branch is testable on constructed states.
//!
//! r = 300 + k_s·(s_max − s)   if req4 (the episode ends: success)
//!   = 1.5 + 1.5·r_c3          if req3
//!   = 0.25 + 1.25·r_c2        if req2
//!   = 0.125                   if req1
//!   = 0.125·r_c1              otherwise,
//! with r_c1 = 1 − tanh²(‖p_G − p_H‖/k_w), r_c2 = 1 − tanh²(‖p_E − p_O‖/k_w),
//! r_c3 = 1 − tanh²(‖p_O − p_T‖/k_w), k_s = 3, s_max = 500 and k_w the arena width.
//!
//! [`reward`] is the paper's. [`reward_with_scale`] takes k_w as an argument: with the arena's
//! width (1.15 m) the reaching term is nearly flat over the distances that matter (r_c1 is 0.98
//! at 16 cm from the handle and 0.9993 at the 3 cm of req1), so a learner may opt into a
//! shorter scale ([`Env::set_shaping_scale`](crate::Env::set_shaping_scale)); it is reported as
//! a deviation wherever it is used.

use serde::{Deserialize, Serialize};

use crate::params::*;
use crate::world::{Contacts, P2};

/// k_s: reward per step left when the object reaches the target.
pub const K_S: f32 = 3.0;
/// Base reward of success (req4).
pub const SUCCESS_REWARD: f32 = 300.0;
/// k_w: distance scale of the shaping terms (m) — the arena's width.
pub const K_W_M: f32 = ARENA_WIDTH_M;

/// The points the reward is defined on (m).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TaskPoints {
    /// p_G: the gripper's pinch point.
    pub gripper: P2,
    /// p_L: the left claw's tip.
    pub left_claw: P2,
    /// p_R: the right claw's tip.
    pub right_claw: P2,
    /// p_H: the tool's handle.
    pub handle: P2,
    /// p_E: the tool's end-effector.
    pub tool_end: P2,
    /// p_O: the object.
    pub object: P2,
    /// p_T: the target, the object's projection onto the target strip's centre line.
    pub target: P2,
}

/// Which sub-tasks hold.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Requirements {
    /// req1 reach-tool: ‖p_G − p_H‖ < ½ claw length.
    pub reach_tool: bool,
    /// req2 grasp-tool: req1 ∧ close threshold < ‖p_L − p_R‖ < open threshold.
    pub grasp_tool: bool,
    /// req3 tool-reach-object: req2 ∧ ‖p_E − p_O‖ < ½ tool-tip length.
    pub tool_reach_object: bool,
    /// req4 object-reach-target: ‖p_O − p_T‖ < ½ boundary thickness.
    pub object_reach_target: bool,
}

/// The terms of one step's reward.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct RewardTerms {
    /// r_c1 = 1 − tanh²(‖p_G − p_H‖/k_w).
    pub r_c1: f32,
    /// r_c2 = 1 − tanh²(‖p_E − p_O‖/k_w).
    pub r_c2: f32,
    /// r_c3 = 1 − tanh²(‖p_O − p_T‖/k_w).
    pub r_c3: f32,
    /// The reward given.
    pub reward: f32,
    /// The stage that gave it: 0 none, 1…4 the highest req that holds in the reward's order.
    pub stage: u8,
}

fn dist(a: P2, b: P2) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

fn closeness(d: f32, k_w: f32) -> f32 {
    let t = (d / k_w).tanh();
    1.0 - t * t
}

/// p_T for an object at `object`: its projection onto the target strip's centre line.
pub fn target_point(object: P2) -> P2 {
    [object[0], TARGET_LINE_Y_M]
}

/// Evaluates req1…req4 for a tool whose tip is `tip_length` long (m), with v0's claws.
pub fn requirements(pts: &TaskPoints, tip_length: f32) -> Requirements {
    requirements_with_reach(pts, tip_length, HALF_CLAW_LENGTH_M)
}

/// As [`requirements`], with req1's radius `reach_radius` (m): half the claw length of the
/// gripper in use.
pub fn requirements_with_reach(
    pts: &TaskPoints,
    tip_length: f32,
    reach_radius: f32,
) -> Requirements {
    let reach_tool = dist(pts.gripper, pts.handle) < reach_radius;
    let claw_gap = dist(pts.left_claw, pts.right_claw);
    let grasp_tool = reach_tool && CLOSE_THRESHOLD_M < claw_gap && claw_gap < OPEN_THRESHOLD_M;
    let tool_reach_object = grasp_tool && dist(pts.tool_end, pts.object) < tip_length / 2.0;
    let object_reach_target = dist(pts.object, pts.target) < HALF_BOUNDARY_THICKNESS_M;
    Requirements {
        reach_tool,
        grasp_tool,
        tool_reach_object,
        object_reach_target,
    }
}

/// The paper's staged reward at step `step` (1-based: the number of steps taken including this
/// one), with k_w = [`K_W_M`].
pub fn reward(pts: &TaskPoints, req: &Requirements, step: u32) -> RewardTerms {
    reward_with_scale(pts, req, step, K_W_M)
}

/// The staged reward with the shaping terms' distance scale `k_w` (m) given; the paper's is
/// [`K_W_M`]. Only r_c1, r_c2 and r_c3 depend on it.
pub fn reward_with_scale(pts: &TaskPoints, req: &Requirements, step: u32, k_w: f32) -> RewardTerms {
    let r_c1 = closeness(dist(pts.gripper, pts.handle), k_w);
    let r_c2 = closeness(dist(pts.tool_end, pts.object), k_w);
    let r_c3 = closeness(dist(pts.object, pts.target), k_w);
    let steps_left = MAX_EPISODE_STEPS.saturating_sub(step) as f32;
    let (reward, stage) = if req.object_reach_target {
        (SUCCESS_REWARD + K_S * steps_left, 4)
    } else if req.tool_reach_object {
        (1.5 + 1.5 * r_c3, 3)
    } else if req.grasp_tool {
        (0.25 + 1.25 * r_c2, 2)
    } else if req.reach_tool {
        (0.125, 1)
    } else {
        (0.125 * r_c1, 0)
    };
    RewardTerms {
        r_c1,
        r_c2,
        r_c3,
        reward,
        stage,
    }
}

/// Offset of the insertion's target from the handle per unit of misalignment: how far behind
/// the handle (m, along the tool's axis) the gripper is drawn while it is out of line. The
/// scripted expert's pre-grasp pose is this far behind.
pub const INSERTION_PREGRASP_M: f32 = PREGRASP_DISTANCE_M;
/// Lever of the gripper's angle error in [`insertion_distance`] (m per rad): an error of
/// 0.1 rad adds 5 mm, and opens the funnel as 5 mm of lateral offset would (at the handle
/// itself D is then ≈ 4.5 cm).
pub const INSERTION_ANGLE_LEVER_M: f32 = 0.05;
/// Misalignment (m: lateral offset plus the angle's lever) at which the insertion's path runs
/// all the way back through the pre-grasp point: within it the bar lies between the open
/// claws (2.25 cm of clearance each side of the 2.5 cm bar).
pub const INSERTION_FUNNEL_M: f32 = 0.02;

/// A training aid, not the paper's: how far the gripper is from sliding onto the handle
/// (m). The paper's r_c1 reads only ‖p_G − p_H‖, which is as small for a pinch beside the bar
/// or across it as for one behind it in line; but the open claws can only slide onto the
/// stem's end along the tool's axis (as the scripted expert does: its pre-grasp pose is
/// [`INSERTION_PREGRASP_M`] behind the handle, in line, then it slides in). With o the pinch's
/// offset from the handle, v its part across the tool's axis, e the gripper's angle error
/// against the axis and p the pre-grasp point, D is the length of the path through p while
/// the gripper is out of line, the straight distance once it is in line, and a blend between:
///
/// m = clamp((|v| + L·|e|) / W, 0, 1), D = m·(‖o − p‖ + d) + (1 − m)·‖o‖ + L·|e|,
///
/// with L = [`INSERTION_ANGLE_LEVER_M`], W = [`INSERTION_FUNNEL_M`], d =
/// [`INSERTION_PREGRASP_M`]. D is continuous, 0 only at the handle in line, falls along the
/// expert's insertion, and is larger beside the bar or across it than behind it in line.
/// `grip_angle` is the gripper's heading (j1 + j2 + j3) and `tool_angle` the tool's (its axis
/// points from the stem's end through the handle), in radians.
pub fn insertion_distance(pts: &TaskPoints, grip_angle: f32, tool_angle: f32) -> f32 {
    insertion_distance_at(pts.gripper, pts.handle, grip_angle, tool_angle)
}

/// [`insertion_distance`] of a pinch point `pinch` and a handle `handle` (m).
pub fn insertion_distance_at(pinch: P2, handle: P2, grip_angle: f32, tool_angle: f32) -> f32 {
    let (c, s) = (tool_angle.cos(), tool_angle.sin());
    let o = [pinch[0] - handle[0], pinch[1] - handle[1]];
    let v = -o[0] * s + o[1] * c;
    let e = (grip_angle - tool_angle)
        .sin()
        .atan2((grip_angle - tool_angle).cos());
    let lever = INSERTION_ANGLE_LEVER_M * e.abs();
    let m = ((v.abs() + lever) / INSERTION_FUNNEL_M).clamp(0.0, 1.0);
    let d = INSERTION_PREGRASP_M;
    let via_pregrasp = ((o[0] + d * c).powi(2) + (o[1] + d * s).powi(2)).sqrt() + d;
    let direct = (o[0] * o[0] + o[1] * o[1]).sqrt();
    m * via_pregrasp + (1.0 - m) * direct + lever
}

/// r_ins = 1 − tanh²(D / k_w) of [`insertion_distance`]: the closeness that an insertion-shaped
/// reward puts in r_c1's place (a training aid; see the trainer's `reward_insertion_shaping`).
pub fn insertion_closeness(pts: &TaskPoints, grip_angle: f32, tool_angle: f32, k_w: f32) -> f32 {
    closeness(insertion_distance(pts, grip_angle, tool_angle), k_w)
}

/// The staged reward of a step whose terms are `terms`, with the insertion-shaped reach
/// term in place of r_c1: 0.125·r_ins where the paper gives 0.125·r_c1 (stage 0), the paper's
/// reward at every other stage. A training aid (see [`insertion_distance`]); `k_w` is the
/// shaping scale the terms were computed with.
pub fn insertion_shaped_reward(
    terms: &RewardTerms,
    pts: &TaskPoints,
    grip_angle: f32,
    tool_angle: f32,
    k_w: f32,
) -> f32 {
    if terms.stage == 0 {
        0.125 * insertion_closeness(pts, grip_angle, tool_angle, k_w)
    } else {
        terms.reward
    }
}

/// Whether the gripper holds the tool: both claws touch it and req2 holds.
pub fn is_grasping(req: &Requirements, contacts: &Contacts) -> bool {
    req.grasp_tool && contacts.claws_tool()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A state where nothing holds: the gripper far from the handle, claws open.
    fn far() -> TaskPoints {
        TaskPoints {
            gripper: [0.0, 0.6],
            left_claw: [-0.04, 0.65],
            right_claw: [0.04, 0.65],
            handle: [0.3, 0.6],
            tool_end: [0.5, 0.6],
            object: [0.4, 0.9],
            target: target_point([0.4, 0.9]),
        }
    }

    /// The same with the gripper at the handle and the claws closed on it.
    fn grasped() -> TaskPoints {
        let mut p = far();
        p.gripper = [0.3, 0.6];
        p.left_claw = [0.3, 0.618];
        p.right_claw = [0.3, 0.582]; // gap 0.036
        p
    }

    /// The task points with the pinch at `pinch` and the handle at the origin region.
    fn pinch_at(pinch: P2) -> TaskPoints {
        let mut p = far();
        p.handle = [0.5, 0.5];
        p.gripper = pinch;
        p
    }

    #[test]
    fn the_insertion_distance_is_zero_only_in_line_at_the_handle_and_falls_along_the_insertion() {
        // A tool pointing along +x (θ = 0): the stem's end is at −x of the handle, the
        // gripper slides on heading +x from behind.
        let h = [0.5f32, 0.5];
        let d = |pinch: P2, grip: f32| insertion_distance(&pinch_at(pinch), grip, 0.0);
        assert!(d(h, 0.0) < 1e-6);
        // In line, the distance is the distance to the handle, falling as the gripper slides in.
        let mut last = f32::MAX;
        for k in 0..=16 {
            let behind = 0.16 - 0.01 * k as f32;
            let now = d([h[0] - behind, h[1]], 0.0);
            assert!((now - behind).abs() < 1e-5, "{behind}: {now}");
            assert!(now < last);
            last = now;
        }
        // Beside the bar, as near the handle as the pre-grasp point: far worse than in line.
        let beside = d([h[0], h[1] + 0.04], 0.0);
        let pregrasp = d([h[0] - INSERTION_PREGRASP_M, h[1]], 0.0);
        assert!(beside > pregrasp + 0.03, "{beside} vs {pregrasp}");
        // Sliding across onto the handle from beside it is worse than sliding in along the axis
        // from as far.
        assert!(d([h[0], h[1] + 0.05], 0.0) > d([h[0] - 0.05, h[1]], 0.0) + 0.05);
        // At the handle with the gripper turned 0.5 rad: worse than the pre-grasp in line.
        assert!(d(h, 0.5) > pregrasp, "{}", d(h, 0.5));
        // The angle error wraps: 2π is none, and −0.3 counts as 0.3.
        assert!((d([h[0] - 0.05, h[1]], std::f32::consts::TAU) - 0.05).abs() < 1e-5);
        assert!((d(h, -0.3) - d(h, 0.3)).abs() < 1e-6);
        // The frame turns with the tool: a tool along +y is slid onto from below.
        let up = insertion_distance(
            &pinch_at([h[0], h[1] - 0.05]),
            std::f32::consts::FRAC_PI_2,
            std::f32::consts::FRAC_PI_2,
        );
        assert!((up - 0.05).abs() < 1e-5, "{up}");
    }

    #[test]
    fn the_insertion_distance_is_continuous_across_the_funnels_edge() {
        // Across the misalignment at which the target reaches the pre-grasp point, and across
        // the axis itself, small moves make small changes.
        let h = [0.5f32, 0.5];
        for grip in [0.0f32, 0.2, -0.4] {
            let mut prev: Option<f32> = None;
            for k in 0..=1200 {
                let v = -0.06 + 0.0001 * k as f32;
                let now = insertion_distance(&pinch_at([h[0] - 0.03, h[1] + v]), grip, 0.0);
                if let Some(p) = prev {
                    assert!((now - p).abs() < 0.0015, "{grip} {v}: {p} -> {now}");
                }
                prev = Some(now);
            }
        }
        let r = insertion_closeness(&pinch_at(h), 0.0, 0.0, 0.1);
        assert!((r - 1.0).abs() < 1e-6);
    }

    #[test]
    fn the_insertion_shaped_reward_changes_only_the_reach_stage() {
        let p = far();
        let req = requirements(&p, 0.12);
        let r = reward_with_scale(&p, &req, 1, 0.1);
        let shaped = insertion_shaped_reward(&r, &p, 0.3, 0.0, 0.1);
        assert!((shaped - 0.125 * insertion_closeness(&p, 0.3, 0.0, 0.1)).abs() < 1e-7);
        assert!(shaped != r.reward);
        let g = grasped();
        let rg = reward_with_scale(&g, &requirements(&g, 0.12), 10, 0.1);
        assert_eq!(rg.stage, 2);
        assert_eq!(insertion_shaped_reward(&rg, &g, 2.0, 0.0, 0.1), rg.reward);
    }

    #[test]
    fn branch_none() {
        let p = far();
        let req = requirements(&p, 0.12);
        assert_eq!(req, Requirements::default());
        let r = reward(&p, &req, 1);
        assert_eq!(r.stage, 0);
        let expect = 0.125 * (1.0 - (0.3f32 / K_W_M).tanh().powi(2));
        assert!((r.reward - expect).abs() < 1e-6);
    }

    #[test]
    fn shaping_scale_changes_only_the_shaping_terms() {
        let p = far();
        let req = requirements(&p, 0.12);
        let r = reward_with_scale(&p, &req, 1, 0.2);
        assert!((r.r_c1 - (1.0 - (0.3f32 / 0.2).tanh().powi(2))).abs() < 1e-6);
        assert!((r.reward - 0.125 * r.r_c1).abs() < 1e-6);
        assert_eq!(reward_with_scale(&p, &req, 1, K_W_M), reward(&p, &req, 1));
        // Stage rewards that do not use a shaping term are the paper's at any scale.
        let g = grasped();
        let mut req = requirements(&g, 0.12);
        req.grasp_tool = false;
        assert_eq!(reward_with_scale(&g, &req, 5, 0.05).reward, 0.125);
        let mut done = req;
        done.object_reach_target = true;
        assert_eq!(
            reward_with_scale(&g, &done, 100, 0.05).reward,
            reward(&g, &done, 100).reward
        );
    }

    #[test]
    fn branch_reach_tool_only_with_open_claws() {
        let mut p = grasped();
        p.left_claw = [0.3, 0.64];
        p.right_claw = [0.3, 0.56]; // gap 0.08: open
        let req = requirements(&p, 0.12);
        assert!(req.reach_tool && !req.grasp_tool);
        assert_eq!(reward(&p, &req, 10).reward, 0.125);
        // Claws shut on nothing: gap below the close threshold, still only req1.
        p.left_claw = [0.3, 0.61];
        p.right_claw = [0.3, 0.59];
        assert!(!requirements(&p, 0.12).grasp_tool);
        // Just outside half a claw length: req1 fails.
        p.gripper = [0.3 + HALF_CLAW_LENGTH_M + 1e-3, 0.6];
        assert!(!requirements(&p, 0.12).reach_tool);
    }

    #[test]
    fn branch_grasp() {
        let p = grasped();
        let req = requirements(&p, 0.12);
        assert!(req.grasp_tool && !req.tool_reach_object);
        let r = reward(&p, &req, 10);
        let d = ((0.1f32).powi(2) + (0.3f32).powi(2)).sqrt();
        assert_eq!(r.stage, 2);
        assert!((r.reward - (0.25 + 1.25 * closeness(d, K_W_M))).abs() < 1e-6);
    }

    #[test]
    fn branch_tool_reaches_object_needs_grasp() {
        let mut p = grasped();
        p.object = [0.52, 0.64];
        p.target = target_point(p.object);
        let req = requirements(&p, 0.12);
        assert!(req.tool_reach_object);
        let r = reward(&p, &req, 10);
        assert_eq!(r.stage, 3);
        assert!((r.reward - (1.5 + 1.5 * closeness(0.64 - TARGET_LINE_Y_M, K_W_M))).abs() < 1e-6);
        // Without the grasp, the tip touching the object is not req3.
        let mut q = p;
        q.gripper = [0.0, 0.0];
        assert!(!requirements(&q, 0.12).tool_reach_object);
        // A shorter tip threshold fails: ‖p_E − p_O‖ ≈ 0.045 ≥ 0.08 / 2.
        assert!(!requirements(&p, 0.08).tool_reach_object);
    }

    #[test]
    fn branch_success_pays_remaining_steps_without_a_grasp() {
        let mut p = far();
        p.object = [0.3, TARGET_LINE_Y_M + HALF_BOUNDARY_THICKNESS_M - 1e-3];
        p.target = target_point(p.object);
        let req = requirements(&p, 0.12);
        assert!(req.object_reach_target && !req.grasp_tool);
        let r = reward(&p, &req, 200);
        assert_eq!(r.stage, 4);
        assert_eq!(r.reward, 300.0 + 3.0 * 300.0);
        assert_eq!(reward(&p, &req, 500).reward, 300.0);
        p.object[1] = TARGET_LINE_Y_M + HALF_BOUNDARY_THICKNESS_M + 1e-3;
        p.target = target_point(p.object);
        assert!(!requirements(&p, 0.12).object_reach_target);
    }
}
