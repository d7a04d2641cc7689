//! The table's friction against Coulomb's law, static friction, and tool necessity.

use corvid_env::params::*;
use corvid_env::rng::Rng;
use corvid_env::start::{StartSettings, MAX_CLAW_LENGTH_M, MAX_CLAW_OPENING_M};
use corvid_env::world::{Placement, World};
use corvid_env::{sampler, ToolKind};

/// A world with the arm folded away, the tool in a corner and the object free in the open.
fn free_world() -> World {
    let placement = Placement {
        joints: INITIAL_JOINTS_RAD,
        tool_position: [-0.55, 1.25],
        tool_angle: 0.0,
        object_position: [0.35, 0.9],
    };
    World::new(&ToolKind::I.shape(), &placement)
}

#[test]
fn object_slides_the_coulomb_distance_v2_over_2_mu_g_and_never_reverses() {
    for v0 in [0.3f32, 0.6, 1.0] {
        let mut w = free_world();
        let start = w.object_position();
        w.set_free_body_velocities([0.0; 3], [-v0, 0.0]);
        let mut last_vx = -v0;
        for _ in 0..300 {
            w.step([0.0; 3], false);
            let vx = w.object_velocity()[0];
            assert!(vx <= 1e-6, "friction reversed the motion: vx = {vx}");
            assert!(vx >= last_vx - 1e-6, "friction sped the object up");
            last_vx = vx;
        }
        let travelled = start[0] - w.object_position()[0];
        let expected = v0 * v0 / (2.0 * TABLE_FRICTION_OBJECT * GRAVITY_M_S2);
        let err = (travelled - expected).abs() / expected;
        assert!(
            err < 0.03,
            "v0 {v0}: slid {travelled:.4} m, Coulomb says {expected:.4} m ({:.1} %)",
            err * 100.0
        );
        assert!(
            w.object_velocity()[0].abs() < 1e-4,
            "the object comes to rest"
        );
    }
}

#[test]
fn friction_is_isotropic_for_diagonal_slides() {
    let v0 = 0.6f32;
    let mut w = free_world();
    let start = w.object_position();
    let d = std::f32::consts::FRAC_1_SQRT_2;
    w.set_free_body_velocities([0.0; 3], [-v0 * d, v0 * d]);
    for _ in 0..200 {
        w.step([0.0; 3], false);
    }
    let p = w.object_position();
    let travelled = ((p[0] - start[0]).powi(2) + (p[1] - start[1]).powi(2)).sqrt();
    let expected = v0 * v0 / (2.0 * TABLE_FRICTION_OBJECT * GRAVITY_M_S2);
    assert!(
        (travelled - expected).abs() / expected < 0.03,
        "diagonal slide {travelled} vs {expected}"
    );
}

#[test]
fn tool_slides_its_coulomb_distance_and_spin_stops() {
    let mut w = free_world();
    let (start, _) = w.tool_pose();
    w.set_free_body_velocities([0.5, 0.0, 3.0], [0.0, 0.0]);
    for _ in 0..200 {
        w.step([0.0; 3], false);
    }
    let s = w.body_state();
    assert!(
        s.tool_velocity.iter().all(|v| v.abs() < 1e-3),
        "tool at rest: {:?}",
        s.tool_velocity
    );
    let travelled = s.tool_pose[0] - start[0];
    let expected = 0.5f32.powi(2) / (2.0 * TABLE_FRICTION_TOOL * GRAVITY_M_S2);
    // Spin and slide share the friction budget in reality; the model treats them apart, so the
    // distance is the pure-slide one within a few percent.
    assert!(
        (travelled - expected).abs() / expected < 0.05,
        "tool slid {travelled} vs {expected}"
    );
}

#[test]
fn static_friction_holds_below_mu_m_g() {
    let mut w = free_world();
    let p0 = w.tool_pose().0;
    let cap = TABLE_FRICTION_TOOL * TOOL_MASS_KG * GRAVITY_M_S2;
    for _ in 0..100 {
        w.push_tool([0.8 * cap, 0.0]);
        w.step([0.0; 3], false);
    }
    let p1 = w.tool_pose().0;
    assert!(
        (p1[0] - p0[0]).abs() < 1e-3,
        "a push of 0.8 μmg moved the tool {} m",
        p1[0] - p0[0]
    );
    for _ in 0..50 {
        w.push_tool([1.5 * cap, 0.0]);
        w.step([0.0; 3], false);
    }
    assert!(
        w.tool_pose().0[0] - p1[0] > 0.01,
        "a push of 1.5 μmg moves it"
    );
}

#[test]
fn object_starts_beyond_a_variant_grippers_reach_but_within_the_tools() {
    let widest = StartSettings {
        claw_length_m: Some(MAX_CLAW_LENGTH_M),
        claw_max_opening_m: Some(MAX_CLAW_OPENING_M),
        handle_width_m: None,
        ..StartSettings::V0
    };
    let g = widest.gripper();
    let mut rng = Rng::new(7);
    for kind in ToolKind::ALL {
        let shape = kind.shape();
        for _ in 0..250 {
            let p = sampler::sample_with(&mut rng, &shape, &widest).expect("placement");
            let r = sampler::radius_from_base(p.object_position);
            assert!(
                r - OBJECT_RADIUS_M > g.farthest_from_base_m() + 0.01,
                "object at {r:.3} m touchable by the variant's claws"
            );
            assert!(r < ARM_REACH_M + shape.reach_beyond_handle());
        }
    }
}

#[test]
fn a_variant_gripper_keeps_the_pinch_point_and_opens_as_wide_as_set() {
    let shape = ToolKind::T.shape();
    let start = StartSettings {
        claw_length_m: Some(0.08),
        claw_max_opening_m: Some(0.05),
        handle_width_m: None,
        ..StartSettings::V0
    };
    let mut rng = Rng::new(3);
    let p = sampler::sample_with(&mut rng, &shape, &start).expect("placement");
    let v0 = World::new(&shape, &p);
    let mut w = World::with_gripper(&shape, &p, start.gripper());
    let (a, b) = (v0.gripper_pinch(), w.gripper_pinch());
    assert!((a[0] - b[0]).abs() < 1e-5 && (a[1] - b[1]).abs() < 1e-5);
    for _ in 0..30 {
        w.step([0.0; 3], false);
    }
    let (open, _) = w.claw_opening();
    assert!(
        (open - 0.05).abs() < 2e-3,
        "open claws at {open} m, want 0.05"
    );
    let (l, r) = w.claw_tips();
    let pinch = w.gripper_pinch();
    let tip_mid = [(l[0] + r[0]) / 2.0, (l[1] + r[1]) / 2.0];
    let ahead = ((tip_mid[0] - pinch[0]).powi(2) + (tip_mid[1] - pinch[1]).powi(2)).sqrt();
    assert!(
        (ahead - 0.04).abs() < 2e-3,
        "claw tips {ahead} m ahead of the pinch, want 0.04"
    );
    for _ in 0..50 {
        w.step([0.0; 3], true);
    }
    assert!(
        w.claw_opening().0 < CLAW_MIN_OPENING_M + 2e-3,
        "the claws close"
    );
}

#[test]
fn object_starts_beyond_the_grippers_reach_but_within_the_tools() {
    let mut rng = Rng::new(2024);
    for kind in ToolKind::ALL {
        let shape = kind.shape();
        for _ in 0..250 {
            let p = sampler::sample(&mut rng, &shape).expect("placement");
            let r = sampler::radius_from_base(p.object_position);
            // The farthest any part of the gripper can get from the base: reach plus the claws'
            // half length, plus the open claws' sideways extent.
            let claw_far = ARM_REACH_M + HALF_CLAW_LENGTH_M;
            let gripper_far =
                (claw_far.powi(2) + (CLAW_MAX_OPENING_M + CLAW_THICKNESS_M).powi(2)).sqrt();
            assert!(
                r - OBJECT_RADIUS_M > gripper_far + 0.01,
                "object at {r:.3} m touchable without a tool"
            );
            assert!(
                r < ARM_REACH_M + shape.reach_beyond_handle(),
                "object out of the tool's reach"
            );
        }
    }
}

#[test]
fn a_narrower_handle_narrows_every_bar_and_the_expert_still_grasps_it() {
    use corvid_env::expert::Expert;
    use corvid_env::start::MIN_HANDLE_WIDTH_M;
    use corvid_env::{Env, ToolChoice};
    let w = MIN_HANDLE_WIDTH_M;
    let start = StartSettings {
        handle_width_m: Some(w),
        ..StartSettings::V0
    };
    for kind in ToolKind::ALL {
        let shape = kind.shape_with_bar_width(w);
        assert!((shape.handle_width_m() - w).abs() < 1e-7);
        assert_eq!(kind.shape_with_bar_width(TOOL_BAR_WIDTH_M), kind.shape());
        // Every rectangle is a bar of that width (its narrow side), the handle point v0's.
        assert!(shape
            .rects
            .iter()
            .all(|r| (r.hx.min(r.hy) - w / 2.0).abs() < 1e-7));
        assert_eq!(shape.handle, kind.shape().handle);
        let mut env = Env::new(ToolChoice::Fixed(kind));
        env.set_start_settings(start).unwrap();
        let mut grasped = 0;
        for seed in 0..4 {
            let (_, mut info) = env.reset(Some(seed), None).unwrap();
            assert_eq!(env.tool_shape(), Some(&shape));
            let mut expert = Expert::new();
            loop {
                let step = env.step(&expert.act(&info, &shape)).unwrap();
                info = step.info;
                if info.req.grasp_tool {
                    grasped += 1;
                    break;
                }
                if step.terminated || step.truncated {
                    break;
                }
            }
        }
        assert!(grasped >= 3, "{kind:?}: the expert grasped {grasped} of 4");
    }
    // A custom tool brings its own width; out of range is an error too.
    let mut env = Env::new(ToolChoice::Custom(ToolKind::I.shape()));
    env.set_start_settings(start).unwrap();
    let err = env.reset(Some(0), None).unwrap_err().to_string();
    assert!(err.contains("handle_width_m"), "{err}");
    for bad in [0.01, 0.03, f32::NAN] {
        let s = StartSettings {
            handle_width_m: Some(bad),
            ..StartSettings::V0
        };
        assert!(s
            .validate()
            .unwrap_err()
            .to_string()
            .contains("handle_width_m"));
    }
}
