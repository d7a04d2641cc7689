//! Initial states by rejection sampling: the tool's handle within the gripper's reach (and
//! graspable from behind, along the tool's axis), the object beyond the gripper's reach by a
//! clear margin but within the reach of the tool held at its handle and within a set distance of
//! the tool, nothing overlapping anything or a wall.

use crate::kinematics;
use crate::params::*;
use crate::render::{arm_parts_at, Placed};
use crate::rng::Rng;
use crate::start::{Arena, Gripper, StartSettings, COVER_CLEAR_BEHIND_HANDLE_M};
use crate::tool::ToolShape;
use crate::world::{Placement, P2};

/// Rejection sampling gives up after this many tries (a shape that never fits is an error).
const MAX_TRIES: usize = 20_000;

/// The grasp poses must be reachable with every joint this far inside its limits (rad), so a
/// controller is not asked to grasp at the edge of the workspace.
pub const GRASP_JOINT_MARGIN_RAD: f32 = 0.4;

/// Radius of a circle (m), centred between palm and claw tips, that covers the open gripper.
pub const GRIPPER_COVER_RADIUS_M: f32 = 0.065;

/// Centre of the circle covering the gripper for joint angles `q`.
pub fn gripper_cover_centre(q: [f32; 3]) -> P2 {
    let (pinch, a) = kinematics::forward(q);
    let back = HALF_CLAW_LENGTH_M + PALM_DEPTH_M / 2.0;
    let c = (back - CLAW_LENGTH_M / 2.0) / 2.0;
    [pinch[0] - c * a.cos(), pinch[1] - c * a.sin()]
}

/// Distance from the base (m).
pub fn radius_from_base(p: P2) -> f32 {
    ((p[0] - BASE_X_M).powi(2) + (p[1] - BASE_Y_M).powi(2)).sqrt()
}

/// Tool frame pose from a handle position and tool angle.
pub fn tool_origin(shape: &ToolShape, handle: P2, angle: f32) -> P2 {
    let (c, s) = (angle.cos(), angle.sin());
    let [hx, hy] = shape.handle;
    [handle[0] - (c * hx - s * hy), handle[1] - (s * hx + c * hy)]
}

/// A tool-frame point in the world.
pub fn tool_to_world(origin: P2, angle: f32, local: P2) -> P2 {
    let (c, s) = (angle.cos(), angle.sin());
    [
        origin[0] + c * local[0] - s * local[1],
        origin[1] + s * local[0] + c * local[1],
    ]
}

/// Distance from a world point to the tool's surface (0 inside).
pub fn distance_to_tool(shape: &ToolShape, origin: P2, angle: f32, p: P2) -> f32 {
    let (c, s) = (angle.cos(), angle.sin());
    let (dx, dy) = (p[0] - origin[0], p[1] - origin[1]);
    let (lx, ly) = (c * dx + s * dy, -s * dx + c * dy);
    shape
        .rects
        .iter()
        .map(|r| {
            let ex = ((lx - r.cx).abs() - r.hx).max(0.0);
            let ey = ((ly - r.cy).abs() - r.hy).max(0.0);
            (ex * ex + ey * ey).sqrt()
        })
        .fold(f32::MAX, f32::min)
}

/// Whether the arm's links at joint angles `q` keep clear of the tool and inside the arena
/// (points along each link's centre line, with half the link's width and the reset clearance).
fn arm_clear_of_tool(
    q: [f32; 3],
    shape: &ToolShape,
    origin: P2,
    angle: f32,
    arena: &Arena,
) -> bool {
    let (a1, a2, a3) = (q[0], q[0] + q[1], q[0] + q[1] + q[2]);
    let j2 = [
        BASE_X_M + LINK1_LENGTH_M * a1.cos(),
        BASE_Y_M + LINK1_LENGTH_M * a1.sin(),
    ];
    let j3 = [
        j2[0] + LINK2_LENGTH_M * a2.cos(),
        j2[1] + LINK2_LENGTH_M * a2.sin(),
    ];
    let palm = [
        j3[0] + LINK3_TO_PALM_M * a3.cos(),
        j3[1] + LINK3_TO_PALM_M * a3.sin(),
    ];
    let margin = LINK_WIDTH_M / 2.0 + RESET_CLEARANCE_M;
    [([BASE_X_M, BASE_Y_M], j2), (j2, j3), (j3, palm)]
        .iter()
        .all(|(a, b)| {
            (0..=8).all(|k| {
                let t = k as f32 / 8.0;
                let p = [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])];
                arena.holds(p, LINK_WIDTH_M / 2.0)
                    && distance_to_tool(shape, origin, angle, p) > margin
            })
        })
}

/// Whether two placed rectangles overlap (separating axes: a rectangle's two edge normals each).
fn rects_overlap(a: &Placed, b: &Placed) -> bool {
    let axes = [
        a.angle,
        a.angle + std::f32::consts::FRAC_PI_2,
        b.angle,
        b.angle + std::f32::consts::FRAC_PI_2,
    ];
    axes.iter().all(|&t| {
        let (c, s) = (t.cos(), t.sin());
        // A rectangle's half extent along the axis, and the centres' distance along it.
        let reach = |r: &Placed| {
            let (dc, ds) = ((r.angle - t).cos().abs(), (r.angle - t).sin().abs());
            r.hx * dc + r.hy * ds
        };
        let d = ((b.centre[0] - a.centre[0]) * c + (b.centre[1] - a.centre[1]) * s).abs();
        d < reach(a) + reach(b)
    })
}

/// Whether the open gripper's palm and claws at joint angles `q` keep `RESET_CLEARANCE_M` clear of
/// the tool (each part grown by the clearance on every side, against each of the tool's
/// rectangles). Used for starts behind the handle nearer than the covering circle allows.
fn gripper_clear_of_tool(
    q: [f32; 3],
    gripper: &Gripper,
    shape: &ToolShape,
    origin: P2,
    angle: f32,
) -> bool {
    let tool: Vec<Placed> = shape
        .rects
        .iter()
        .map(|r| Placed {
            centre: tool_to_world(origin, angle, [r.cx, r.cy]),
            angle,
            hx: r.hx,
            hy: r.hy,
        })
        .collect();
    // The last three parts: the palm and the two claws.
    let parts = arm_parts_at(q, gripper.claw_max_opening_m, gripper);
    parts[parts.len() - 3..].iter().all(|(p, _)| {
        let grown = Placed {
            centre: p.centre,
            angle: p.angle,
            hx: p.hx + RESET_CLEARANCE_M,
            hy: p.hy + RESET_CLEARANCE_M,
        };
        tool.iter().all(|t| !rects_overlap(&grown, t))
    })
}

/// Draws an initial placement for `shape` with ReachDrag-v0's start settings, consuming random
/// numbers from `rng`. `None` only if no placement was found in `MAX_TRIES` tries (a tool too
/// big for the arena).
pub fn sample(rng: &mut Rng, shape: &ToolShape) -> Option<Placement> {
    sample_with(rng, shape, &StartSettings::V0)
}

/// [`sample`] with other start settings (see [`StartSettings`]); v0's draw the same numbers.
pub fn sample_with(rng: &mut Rng, shape: &ToolShape, start: &StartSettings) -> Option<Placement> {
    let upright = INITIAL_JOINTS_RAD;
    let [r_min, r_max] = start.handle_radius_m;
    // A variant's longer or wider claws need a larger clear circle (v0's grows by 0).
    let cover_radius = GRIPPER_COVER_RADIUS_M + start.gripper().cover_radius_growth_m();
    // ... and the object starts further out, so that the claws alone still cannot touch it.
    let object_growth = start.gripper().object_margin_growth_m();
    let arena = start.arena();
    let half_width = arena.width_m() / 2.0;
    for _ in 0..MAX_TRIES {
        // The handle: uniform over the part of the annulus inside the arena.
        let handle = [
            rng.uniform(-half_width, half_width),
            rng.uniform(0.0, BASE_Y_M + HANDLE_MAX_RADIUS_M),
        ];
        let angle = if start.uniform_angle() {
            rng.uniform(-std::f32::consts::PI, std::f32::consts::PI)
        } else {
            // The grasp axis (the tool's x) points away from the base, give or take the spread.
            let radial = (handle[1] - BASE_Y_M).atan2(handle[0] - BASE_X_M);
            let s = start.tool_angle_spread_rad;
            radial + rng.uniform(-s, s)
        };
        let rho = radius_from_base(handle);
        if !(r_min..=r_max).contains(&rho) {
            continue;
        }
        let origin = tool_origin(shape, handle, angle);
        if !shape
            .corners()
            .all(|c| arena.holds(tool_to_world(origin, angle, c), RESET_CLEARANCE_M))
        {
            continue;
        }
        // Graspable from behind: the pinch at the handle and a pre-grasp point behind it, both
        // with the gripper along the tool's axis, are reachable and clear of the walls.
        let behind = [
            handle[0] - PREGRASP_DISTANCE_M * angle.cos(),
            handle[1] - PREGRASP_DISTANCE_M * angle.sin(),
        ];
        if !arena.holds(behind, cover_radius)
            || kinematics::inverse_with_margin(handle, angle, upright, GRASP_JOINT_MARGIN_RAD)
                .is_none()
            || kinematics::inverse_with_margin(behind, angle, upright, GRASP_JOINT_MARGIN_RAD)
                .is_none()
        {
            continue;
        }
        let joints = match start.arm_behind_handle_m {
            None => upright,
            Some(d) => {
                let pinch = [handle[0] - d * angle.cos(), handle[1] - d * angle.sin()];
                let aligned =
                    kinematics::inverse_with_margin(pinch, angle, upright, GRASP_JOINT_MARGIN_RAD);
                let q = match (aligned, start.arm_upright_blend) {
                    (None, _) => continue,
                    (Some(q), None) => q,
                    // Joint by joint towards upright; both ends lie within the joints' limits.
                    (Some(q), Some(b)) => {
                        std::array::from_fn(|j| (1.0 - b) * q[j] + b * upright[j])
                    }
                };
                if !arm_clear_of_tool(q, shape, origin, angle, &arena) {
                    continue;
                }
                q
            }
        };
        let gripper_clear = match start.arm_behind_handle_m {
            // So near the handle the covering circle would overlap the stem: the claws straddle it.
            Some(d) if d < COVER_CLEAR_BEHIND_HANDLE_M => {
                gripper_clear_of_tool(joints, &start.gripper(), shape, origin, angle)
            }
            _ => {
                distance_to_tool(shape, origin, angle, gripper_cover_centre(joints))
                    >= cover_radius + RESET_CLEARANCE_M
            }
        };
        if !gripper_clear {
            continue;
        }
        let tool_end = tool_to_world(origin, angle, shape.end_effector);
        let reach_min = ARM_REACH_M + OBJECT_OUT_OF_REACH_MARGIN_M + object_growth;
        let reach_max = ARM_REACH_M + OBJECT_MAX_BEYOND_REACH_M;
        let y_min = TARGET_STRIP_THICKNESS_M + OBJECT_MIN_HEIGHT_ABOVE_STRIP_M;
        for _ in 0..64 {
            let object = [
                rng.uniform(-half_width, half_width),
                rng.uniform(y_min, BASE_Y_M + reach_max),
            ];
            let r = radius_from_base(object);
            let to_tool =
                ((object[0] - tool_end[0]).powi(2) + (object[1] - tool_end[1]).powi(2)).sqrt();
            if (reach_min..=reach_max).contains(&r)
                && object[1] >= y_min
                && to_tool <= OBJECT_MAX_DISTANCE_TO_TOOL_M
                && arena.holds(object, OBJECT_RADIUS_M + RESET_CLEARANCE_M)
                && object[0].abs() <= half_width - OBJECT_SIDE_WALL_CLEARANCE_M
                && distance_to_tool(shape, origin, angle, object)
                    > OBJECT_RADIUS_M + RESET_CLEARANCE_M
            {
                return Some(Placement {
                    joints,
                    tool_position: origin,
                    tool_angle: angle,
                    object_position: object,
                });
            }
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tool::ToolKind;

    #[test]
    fn start_settings_place_the_tool_as_they_say_and_v0s_draw_as_before() {
        for k in ToolKind::ALL {
            let shape = k.shape();
            let (mut a, mut b) = (Rng::new(11), Rng::new(11));
            for _ in 0..50 {
                assert_eq!(
                    sample(&mut a, &shape),
                    sample_with(&mut b, &shape, &StartSettings::V0)
                );
            }
            let start = StartSettings {
                tool_angle_spread_rad: 0.3,
                handle_radius_m: [0.20, 0.26],
                ..StartSettings::V0
            };
            start.validate().unwrap();
            let mut rng = Rng::new(5);
            for _ in 0..100 {
                let p = sample_with(&mut rng, &shape, &start).expect("built-in tools fit");
                let handle = tool_to_world(p.tool_position, p.tool_angle, shape.handle);
                let r = radius_from_base(handle);
                assert!((0.20..=0.26).contains(&r), "{} handle at {r}", k.name());
                let radial = (handle[1] - BASE_Y_M).atan2(handle[0] - BASE_X_M);
                let off = (p.tool_angle - radial + std::f32::consts::PI)
                    .rem_euclid(std::f32::consts::TAU)
                    - std::f32::consts::PI;
                assert!(
                    off.abs() <= 0.3 + 1e-4,
                    "{} angle {off} off radial",
                    k.name()
                );
            }
        }
        for bad in [
            StartSettings {
                tool_angle_spread_rad: -0.1,
                ..StartSettings::V0
            },
            StartSettings {
                handle_radius_m: [0.25, 0.2],
                ..StartSettings::V0
            },
            StartSettings {
                handle_radius_m: [0.05, 0.2],
                ..StartSettings::V0
            },
            StartSettings {
                arm_behind_handle_m: Some(0.02),
                ..StartSettings::V0
            },
            StartSettings {
                claw_length_m: Some(0.05),
                ..StartSettings::V0
            },
            StartSettings {
                claw_length_m: Some(f32::NAN),
                ..StartSettings::V0
            },
            StartSettings {
                claw_max_opening_m: Some(0.07),
                handle_width_m: None,
                ..StartSettings::V0
            },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
    }

    #[test]
    fn rectangles_overlap_when_they_do_turned_or_not() {
        let r = |x: f32, y: f32, angle: f32, hx: f32, hy: f32| Placed {
            centre: [x, y],
            angle,
            hx,
            hy,
        };
        let bar = r(0.0, 0.0, 0.0, 0.10, 0.0125);
        assert!(rects_overlap(&bar, &r(0.05, 0.02, 0.0, 0.03, 0.01)));
        assert!(!rects_overlap(&bar, &r(0.05, 0.03, 0.0, 0.03, 0.01)));
        // Turned 45°: a square whose corner reaches the bar, and one whose corner stops short.
        let h = 0.01;
        let corner = h * std::f32::consts::SQRT_2;
        let q = std::f32::consts::FRAC_PI_4;
        assert!(rects_overlap(
            &bar,
            &r(0.0, 0.0125 + corner - 0.002, q, h, h)
        ));
        assert!(!rects_overlap(
            &bar,
            &r(0.0, 0.0125 + corner + 0.002, q, h, h)
        ));
        // Beyond the bar's end along its axis.
        assert!(!rects_overlap(&bar, &r(0.12, 0.0, 0.3, 0.01, 0.01)));
    }

    #[test]
    fn the_gripper_check_sees_a_claw_on_the_stem() {
        let shape = ToolKind::I.shape();
        let start = StartSettings {
            arm_behind_handle_m: Some(0.06),
            ..StartSettings::V0
        };
        let mut rng = Rng::new(4);
        let p = sample_with(&mut rng, &shape, &start).expect("placement");
        let g = start.gripper();
        assert!(gripper_clear_of_tool(
            p.joints,
            &g,
            &shape,
            p.tool_position,
            p.tool_angle
        ));
        // The tool slid 2 cm sideways puts the stem against a claw.
        let side = [-p.tool_angle.sin(), p.tool_angle.cos()];
        let moved = [
            p.tool_position[0] + 0.02 * side[0],
            p.tool_position[1] + 0.02 * side[1],
        ];
        assert!(!gripper_clear_of_tool(
            p.joints,
            &g,
            &shape,
            moved,
            p.tool_angle
        ));
        // Turned a quarter about the handle, the stem lies across the claws.
        let handle = tool_to_world(p.tool_position, p.tool_angle, shape.handle);
        let turned = p.tool_angle + std::f32::consts::FRAC_PI_2;
        let origin = tool_origin(&shape, handle, turned);
        assert!(!gripper_clear_of_tool(p.joints, &g, &shape, origin, turned));
    }

    #[test]
    fn placements_meet_every_constraint() {
        let mut rng = Rng::new(3);
        let mut upper = 0;
        for k in ToolKind::ALL {
            let shape = k.shape();
            for _ in 0..200 {
                let p = sample(&mut rng, &shape).expect("built-in tools fit");
                let handle = tool_to_world(p.tool_position, p.tool_angle, shape.handle);
                let r_h = radius_from_base(handle);
                assert!(r_h <= ARM_REACH_M - 0.04, "handle within reach");
                let r_o = radius_from_base(p.object_position);
                // Tool necessity: out of the gripper's reach by a clear margin...
                assert!(r_o >= ARM_REACH_M + OBJECT_OUT_OF_REACH_MARGIN_M - 1e-5);
                // ...but within the reach of the tool held at its handle.
                assert!(r_o + OBJECT_RADIUS_M < ARM_REACH_M + shape.reach_beyond_handle());
                let gap =
                    distance_to_tool(&shape, p.tool_position, p.tool_angle, p.object_position);
                assert!(gap > OBJECT_RADIUS_M, "object clear of tool");
                upper += (p.object_position[1] > ARENA_MID_Y_M) as usize;
            }
        }
        // Both halves of the arena occur.
        assert!(
            upper > 80 && upper < 720,
            "upper-half starts: {upper} of 800"
        );
    }
}
