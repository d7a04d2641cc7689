//! Starts with the open gripper near the handle (`StartSettings::arm_behind_handle_m` below
//! `COVER_CLEAR_BEHIND_HANDLE_M`, issue 15's start-pose setting): the claws straddle the stem's
//! end, aligned with its axis, touching nothing, so the first physics steps leave the tool where
//! it was placed; the object still starts beyond the gripper's reach.

use corvid_env::kinematics;
use corvid_env::params::*;
use corvid_env::rng::Rng;
use corvid_env::start::{StartSettings, MIN_BEHIND_HANDLE_M};
use corvid_env::world::World;
use corvid_env::{sampler, ToolKind};

fn near(d: f32) -> StartSettings {
    StartSettings {
        arm_behind_handle_m: Some(d),
        ..StartSettings::V0
    }
}

#[test]
fn the_open_gripper_starts_aligned_behind_the_handle_and_touches_nothing() {
    let mut rng = Rng::new(21);
    for d in [MIN_BEHIND_HANDLE_M, 0.06, 0.08] {
        let start = near(d);
        start.validate().unwrap();
        for kind in ToolKind::ALL {
            let shape = kind.shape();
            for _ in 0..25 {
                let p = sampler::sample_with(&mut rng, &shape, &start).expect("placement");
                let handle = sampler::tool_to_world(p.tool_position, p.tool_angle, shape.handle);
                let (pinch, a) = kinematics::forward(p.joints);
                let turn = (a - p.tool_angle + std::f32::consts::PI)
                    .rem_euclid(std::f32::consts::TAU)
                    - std::f32::consts::PI;
                assert!(
                    turn.abs() < 1e-3,
                    "{}: gripper {turn} rad off the axis",
                    kind.name()
                );
                let behind = [
                    handle[0] - d * p.tool_angle.cos(),
                    handle[1] - d * p.tool_angle.sin(),
                ];
                let miss = ((pinch[0] - behind[0]).powi(2) + (pinch[1] - behind[1]).powi(2)).sqrt();
                assert!(
                    miss < 1e-3,
                    "{}: pinch {miss} m from its start",
                    kind.name()
                );
                // Tool use is still needed: the object starts beyond the gripper's reach.
                let r = sampler::radius_from_base(p.object_position);
                assert!(r > ARM_REACH_M + OBJECT_OUT_OF_REACH_MARGIN_M - 1e-6);
                // Nothing touches: ten steps with the arm at rest leave the tool where it lay
                // (a claw or the palm overlapping it would push it away at once).
                let mut world = World::new(&shape, &p);
                let (before, turn_before) = world.tool_pose();
                for _ in 0..10 {
                    world.step([0.0; 3], false);
                }
                let (after, turn_after) = world.tool_pose();
                let moved =
                    ((after[0] - before[0]).powi(2) + (after[1] - before[1]).powi(2)).sqrt();
                assert!(
                    moved < 1e-4 && (turn_after - turn_before).abs() < 1e-3,
                    "{} at {d} m: the tool moved {moved} m, turned {} rad",
                    kind.name(),
                    turn_after - turn_before
                );
            }
        }
    }
}

#[test]
fn nearer_than_the_smallest_distance_is_refused_by_name() {
    for bad in [MIN_BEHIND_HANDLE_M - 0.005, 0.02, f32::NAN] {
        let err = near(bad).validate().unwrap_err().to_string();
        assert!(err.contains("arm_behind_handle_m"), "{err}");
    }
}

#[test]
fn near_starts_are_drawn_the_same_from_the_same_seed() {
    let shape = ToolKind::LRight.shape();
    let (mut a, mut b) = (Rng::new(7), Rng::new(7));
    for _ in 0..20 {
        assert_eq!(
            sampler::sample_with(&mut a, &shape, &near(0.06)),
            sampler::sample_with(&mut b, &shape, &near(0.06))
        );
    }
}

/// `arm_upright_blend`: the start pose moves joint by joint from the aligned pose (0, the same
/// draws as without it) to v0's upright one (1, exactly), touching nothing on the way, with the
/// object still beyond reach; out of range, or without `arm_behind_handle_m`, it is refused.
#[test]
fn the_blended_start_runs_from_the_aligned_pose_to_upright_and_touches_nothing() {
    let blended = |d: f32, b: f32| StartSettings {
        arm_upright_blend: Some(b),
        ..near(d)
    };
    for kind in ToolKind::ALL {
        let shape = kind.shape();
        // 0 draws what the aligned start draws.
        let (mut a, mut b) = (Rng::new(5), Rng::new(5));
        for _ in 0..10 {
            let plain = sampler::sample_with(&mut a, &shape, &near(0.06)).unwrap();
            let zero = sampler::sample_with(&mut b, &shape, &blended(0.06, 0.0)).unwrap();
            assert_eq!(plain, zero, "{}", kind.name());
        }
        let mut rng = Rng::new(8);
        for blend in [0.25, 0.5, 1.0] {
            let start = blended(0.06, blend);
            start.validate().unwrap();
            for _ in 0..15 {
                let p = sampler::sample_with(&mut rng, &shape, &start).expect("placement");
                // The pose the same placement would start aligned in, solved again.
                let handle = sampler::tool_to_world(p.tool_position, p.tool_angle, shape.handle);
                let pinch = [
                    handle[0] - 0.06 * p.tool_angle.cos(),
                    handle[1] - 0.06 * p.tool_angle.sin(),
                ];
                let aligned = kinematics::inverse_with_margin(
                    pinch,
                    p.tool_angle,
                    INITIAL_JOINTS_RAD,
                    sampler::GRASP_JOINT_MARGIN_RAD,
                )
                .expect("the aligned pose exists");
                for j in 0..3 {
                    let want = (1.0 - blend) * aligned[j] + blend * INITIAL_JOINTS_RAD[j];
                    assert!((p.joints[j] - want).abs() < 1e-5, "joint {j}: {p:?}");
                }
                if blend == 1.0 {
                    assert_eq!(p.joints, INITIAL_JOINTS_RAD);
                }
                let r = sampler::radius_from_base(p.object_position);
                assert!(r > ARM_REACH_M + OBJECT_OUT_OF_REACH_MARGIN_M - 1e-6);
                let mut world = World::new(&shape, &p);
                let (before, _) = world.tool_pose();
                for _ in 0..10 {
                    world.step([0.0; 3], false);
                }
                let (after, _) = world.tool_pose();
                let moved =
                    ((after[0] - before[0]).powi(2) + (after[1] - before[1]).powi(2)).sqrt();
                assert!(
                    moved < 1e-4,
                    "{} at blend {blend}: the tool moved {moved} m",
                    kind.name()
                );
            }
        }
    }
    for bad in [-0.1, 1.5, f32::NAN] {
        let err = blended(0.06, bad).validate().unwrap_err().to_string();
        assert!(err.contains("arm_upright_blend"), "{err}");
    }
    let alone = StartSettings {
        arm_upright_blend: Some(0.5),
        ..StartSettings::V0
    };
    let err = alone.validate().unwrap_err().to_string();
    assert!(err.contains("arm_behind_handle_m"), "{err}");
}
