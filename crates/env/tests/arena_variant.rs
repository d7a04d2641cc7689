//! The arena variant (`StartSettings::arena_metres_per_pixel`): a finer scale brings the walls
//! in around an arm of the same size and draws it larger; the placements, the walls, the
//! picture, the paper's k_w and the scripted expert all follow it, and v0 is untouched.

use corvid_env::expert::Expert;
use corvid_env::params::*;
use corvid_env::render::{colours, Renderer};
use corvid_env::rng::Rng;
use corvid_env::start::{Arena, StartSettings, MIN_METRES_PER_PIXEL};
use corvid_env::world::{Placement, World};
use corvid_env::{sampler, Env, ToolChoice, ToolKind};

const SCALE: f32 = 0.02;

fn variant() -> StartSettings {
    StartSettings {
        arena_metres_per_pixel: Some(SCALE),
        ..StartSettings::V0
    }
}

fn close(a: &[u8], b: [u8; 3]) -> bool {
    a.iter()
        .zip(b)
        .all(|(x, y)| (*x as i32 - y as i32).abs() <= 2)
}

#[test]
fn v0s_arena_is_the_constants_and_the_setting_is_checked() {
    let a = StartSettings::V0.arena();
    assert!(a.is_v0());
    assert_eq!(a.width_m(), ARENA_WIDTH_M);
    assert_eq!(a.height_m(), ARENA_HEIGHT_M);
    assert_eq!(a.wall_m(), WALL_THICKNESS_M);
    assert_eq!(a.mid_y_m(), ARENA_MID_Y_M);
    assert!(!variant().is_v0());
    let v = variant().arena();
    assert!((v.width_m() - 46.0 * SCALE).abs() < 1e-6);
    assert!((v.height_m() - 53.0 * SCALE).abs() < 1e-6);
    for bad in [0.01, MIN_METRES_PER_PIXEL - 1e-4, 0.03, f32::NAN] {
        let s = StartSettings {
            arena_metres_per_pixel: Some(bad),
            ..StartSettings::V0
        };
        let err = s.validate().unwrap_err().to_string();
        assert!(err.contains("arena_metres_per_pixel"), "{err}");
        let mut env = Env::new(ToolChoice::Fixed(ToolKind::T));
        assert!(env.set_start_settings(s).is_err());
    }
}

#[test]
fn placements_keep_inside_the_smaller_arena_and_the_object_out_of_reach() {
    let arena = variant().arena();
    let mut rng = Rng::new(11);
    let mut highest = 0.0f32;
    for kind in ToolKind::ALL {
        let shape = kind.shape();
        for _ in 0..100 {
            let p = sampler::sample_with(&mut rng, &shape, &variant()).expect("placement");
            let o = p.object_position;
            assert!(
                arena.holds(o, OBJECT_RADIUS_M + RESET_CLEARANCE_M),
                "object {o:?} outside the arena"
            );
            assert!(o[0].abs() <= arena.width_m() / 2.0 - OBJECT_SIDE_WALL_CLEARANCE_M);
            let r = sampler::radius_from_base(o);
            assert!(r > ARM_REACH_M + OBJECT_OUT_OF_REACH_MARGIN_M - 1e-6);
            for c in shape.corners() {
                let w = sampler::tool_to_world(p.tool_position, p.tool_angle, c);
                assert!(arena.holds(w, 0.0), "tool corner {w:?} outside the arena");
            }
            highest = highest.max(o[1]);
        }
    }
    // v0's arena reaches 1.325 m; this one's top wall is at 1.06 m.
    assert!(highest < arena.height_m());
}

#[test]
fn the_walls_stand_where_the_arena_ends_and_the_picture_draws_them_there() {
    let arena = variant().arena();
    let placement = Placement {
        joints: INITIAL_JOINTS_RAD,
        tool_position: [-0.10, 0.20],
        tool_angle: 0.0,
        object_position: [0.30, 0.85],
    };
    let shape = ToolKind::T.shape();
    let mut world = World::with_variant(&shape, &placement, StartSettings::V0.gripper(), arena);
    assert_eq!(world.arena(), arena);
    // The object, kicked towards the right wall, stops at the variant's wall (0.46 m), far
    // inside v0's (0.575 m).
    world.set_free_body_velocities([0.0; 3], [3.0, 0.0]);
    for _ in 0..200 {
        world.step([0.0; 3], false);
    }
    let x = world.object_position()[0];
    let wall = arena.width_m() / 2.0 - OBJECT_RADIUS_M;
    assert!(
        x <= wall + 0.005,
        "object at {x} m passed the wall at {wall}"
    );
    assert!(x > 0.30, "the object moved ({x} m)");

    let state = world.body_state();
    for scale in [1u32, 8] {
        let mut r = Renderer::new(scale);
        r.set_arena(arena);
        let img = r.render(&shape, &state);
        let at = |p: [f32; 2]| {
            let (x, y) = r.pixel_of(p);
            let i = ((y * r.width() + x) * 3) as usize;
            img[i..i + 3].to_vec()
        };
        let wall_x = arena.width_m() / 2.0 + arena.wall_m() / 2.0;
        assert!(close(&at([wall_x, 0.6]), colours::WALL), "right wall");
        assert!(close(&at([-wall_x, 0.6]), colours::WALL), "left wall");
        let top = arena.height_m() + arena.wall_m() / 2.0;
        assert!(close(&at([0.0, top]), colours::WALL), "top wall");
        assert!(close(&at([0.2, 0.5]), colours::FLOOR), "floor");
        // One observation pixel is SCALE metres: the pixel grid follows the arena.
        // (Points a quarter pixel inside, so that rounding cannot move them across an edge.)
        let (x0, _) = r.pixel_of([0.25 * SCALE, 0.5]);
        let (x1, _) = r.pixel_of([10.25 * SCALE, 0.5]);
        assert_eq!(x1 - x0, 10 * scale);
        if scale == 8 {
            assert!(
                close(&at(world.object_position()), colours::OBJECT),
                "object"
            );
        }
    }
}

#[test]
fn the_env_draws_the_variant_and_its_k_w_is_the_variant_arenas_width() {
    let mut v0 = Env::new(ToolChoice::Fixed(ToolKind::I));
    let mut var = Env::new(ToolChoice::Fixed(ToolKind::I));
    assert_eq!(v0.shaping_scale(), corvid_env::task::K_W_M);
    var.set_start_settings(variant()).unwrap();
    assert!((var.shaping_scale() - 46.0 * SCALE).abs() < 1e-6);
    // An explicit k_w wins over the arena's.
    let mut set = Env::new(ToolChoice::Fixed(ToolKind::I));
    set.set_shaping_scale(0.2).unwrap();
    set.set_start_settings(variant()).unwrap();
    assert_eq!(set.shaping_scale(), 0.2);

    let (o0, _) = v0.reset(Some(5), None).unwrap();
    let (o1, i1) = var.reset(Some(5), None).unwrap();
    assert_eq!(o1.pixels.len(), o0.pixels.len(), "the image keeps its size");
    assert_ne!(o1.pixels, o0.pixels);
    assert_eq!(i1.arena, variant().arena());
    // The same seed gives the same episode.
    let mut twin = Env::new(ToolChoice::Fixed(ToolKind::I));
    twin.set_start_settings(variant()).unwrap();
    let (o2, _) = twin.reset(Some(5), None).unwrap();
    assert_eq!(o1.pixels, o2.pixels);
    // A trace records the arena and its infos carry it; v0's infos serialise without it.
    let v0_info = serde_json::to_string(&v0.reset(Some(5), None).unwrap().1).unwrap();
    assert!(!v0_info.contains("arena"), "{v0_info}");
    let var_info = serde_json::to_string(&i1).unwrap();
    let back: corvid_env::Info = serde_json::from_str(&var_info).unwrap();
    assert_eq!(back.arena, variant().arena());
}

#[test]
fn new_settings_take_effect_at_the_next_reset_in_the_picture_too() {
    let mut changed = Env::new(ToolChoice::Fixed(ToolKind::T));
    let mut kept = Env::new(ToolChoice::Fixed(ToolKind::T));
    changed.reset(Some(3), None).unwrap();
    kept.reset(Some(3), None).unwrap();
    // Mid-episode: the episode under way is simulated with v0's walls, so it is drawn with them.
    changed.set_start_settings(variant()).unwrap();
    let action = [0.3, -0.2, 0.1, 0.0];
    let a = changed.step(&action).unwrap();
    let b = kept.step(&action).unwrap();
    assert_eq!(a.obs.pixels, b.obs.pixels);
    // From the next reset on, the variant's arena is simulated and drawn.
    let (o, info) = changed.reset(Some(3), None).unwrap();
    assert_eq!(info.arena, variant().arena());
    let mut fresh = Env::new(ToolChoice::Fixed(ToolKind::T));
    fresh.set_start_settings(variant()).unwrap();
    let (o_fresh, _) = fresh.reset(Some(3), None).unwrap();
    assert_eq!(o.pixels, o_fresh.pixels);
}

#[test]
fn the_scripted_expert_still_solves_the_variant() {
    let mut solved = 0;
    let mut episodes = 0;
    for kind in ToolKind::ALL {
        let mut env = Env::new(ToolChoice::Fixed(kind));
        env.set_start_settings(variant()).unwrap();
        for seed in 0..2 {
            episodes += 1;
            let (_, mut info) = env.reset(Some(seed), None).unwrap();
            let shape = env.tool_shape().cloned().unwrap();
            let mut expert = Expert::new();
            loop {
                let step = env.step(&expert.act(&info, &shape)).unwrap();
                info = step.info;
                if step.terminated || step.truncated {
                    solved += info.success as usize;
                    break;
                }
            }
        }
    }
    // `corvid expert --episodes 40 --metres-per-pixel 0.02`: 82.5–95 % per tool.
    assert!(solved >= 6, "the expert solved {solved} of {episodes}");
}

#[test]
fn a_world_without_the_variant_is_v0s() {
    let p = sampler::sample(&mut Rng::new(1), &ToolKind::T.shape()).unwrap();
    assert!(World::new(&ToolKind::T.shape(), &p).arena().is_v0());
    assert_eq!(Arena::default(), Arena::V0);
}
