//! The renderer draws each part in its colour where the part is.

use corvid_env::params::*;
use corvid_env::render::{colours, Renderer};
use corvid_env::world::{Placement, World};
use corvid_env::ToolKind;

fn close(a: &[u8], b: [u8; 3]) -> bool {
    a.iter()
        .zip(b)
        .all(|(x, y)| (*x as i32 - y as i32).abs() <= 2)
}

#[test]
fn each_part_has_its_colour_at_its_place() {
    let placement = Placement {
        joints: INITIAL_JOINTS_RAD,
        tool_position: [-0.45, 0.9],
        tool_angle: 0.0,
        object_position: [0.35, 0.9],
    };
    let shape = ToolKind::T.shape();
    let world = World::new(&shape, &placement);
    let state = world.body_state();
    for scale in [1u32, 8] {
        let mut r = Renderer::new(scale);
        let img = r.render(&shape, &state);
        let at = |p: [f32; 2]| {
            let (x, y) = r.pixel_of(p);
            let i = ((y * r.width() + x) * 3) as usize;
            img[i..i + 3].to_vec()
        };
        // Large parts are exact even at 48×55; thin ones are checked at scale 8.
        assert!(close(&at([0.2, 1.1]), colours::FLOOR), "floor");
        assert!(
            close(&at([0.0, TARGET_STRIP_THICKNESS_M / 2.0]), colours::TARGET),
            "target strip"
        );
        assert!(
            close(
                &at([-ARENA_WIDTH_M / 2.0 - WALL_THICKNESS_M / 2.0, 0.6]),
                colours::WALL
            ),
            "wall"
        );
        if scale == 8 {
            assert!(
                close(&at(world.object_position()), colours::OBJECT),
                "object"
            );
            assert!(close(&at([-0.45 + 0.13, 0.9]), colours::TOOL), "tool stem");
            assert!(
                close(&at([BASE_X_M, BASE_Y_M + 0.08]), colours::ARM),
                "link 1"
            );
            let (claw, _) = world.claw_pose(0);
            assert!(close(&at(claw), colours::CLAW), "left claw");
        }
    }
}

#[test]
fn colours_are_distinct() {
    let all = [
        colours::FLOOR,
        colours::TARGET,
        colours::WALL,
        colours::ARM,
        colours::CLAW,
        colours::TOOL,
        colours::OBJECT,
    ];
    for (i, a) in all.iter().enumerate() {
        for b in &all[i + 1..] {
            let d: i32 = a
                .iter()
                .zip(b)
                .map(|(x, y)| (*x as i32 - *y as i32).abs())
                .sum();
            assert!(d > 90, "{a:?} and {b:?} are too alike");
        }
    }
}
