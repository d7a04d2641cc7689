//! The README documents the environment's numbers; keep them equal to the code's.

use corvid_env::params::*;

#[test]
fn readme_numbers_match_the_code() {
    let readme =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../README.md")).unwrap();
    let expect = [
        format!(
            "{:.2} m wide and {:.3} m tall",
            ARENA_WIDTH_M, ARENA_HEIGHT_M
        ),
        format!("{:.2} m above the bottom", BASE_Y_M),
        format!("× {:.1} N·m", MAX_JOINT_TORQUE_NM[0]),
        format!("× {:.1} N·m", MAX_JOINT_TORQUE_NM[1]),
        format!("× {:.1} N·m", MAX_JOINT_TORQUE_NM[2]),
        format!("{} N per claw", CLAW_FORCE_N),
        format!("[{}, {}]", J1_LIMITS_RAD[0], J1_LIMITS_RAD[1]),
        format!("[{}, {}]", J23_LIMITS_RAD[0], J23_LIMITS_RAD[1]),
        format!("[{}, {}]", CLAW_MIN_OPENING_M, CLAW_MAX_OPENING_M),
        format!(
            "{} m < ‖p_L − p_R‖ < {:.3} m",
            CLOSE_THRESHOLD_M, OPEN_THRESHOLD_M
        ),
        format!(
            "({:.2} m; the strip is {:.2} m)",
            HALF_BOUNDARY_THICKNESS_M, TARGET_STRIP_THICKNESS_M
        ),
        format!("distance / {:.2} m", ARENA_WIDTH_M),
        format!(
            "{:.2}–{:.2} m from the base",
            HANDLE_MIN_RADIUS_M, HANDLE_MAX_RADIUS_M
        ),
        format!(
            "{:.2}–{:.2} m from the base (the gripper reaches {:.2} m)",
            ARM_REACH_M + OBJECT_OUT_OF_REACH_MARGIN_M,
            ARM_REACH_M + OBJECT_MAX_BEYOND_REACH_M,
            ARM_REACH_M
        ),
        format!(
            "at least {:.2} m from the side walls",
            OBJECT_SIDE_WALL_CLEARANCE_M
        ),
        format!("truncated after {} steps", MAX_EPISODE_STEPS),
        format!("({} physics substeps)", PHYSICS_SUBSTEPS),
    ];
    for e in expect {
        assert!(readme.contains(&e), "README does not say `{e}`");
    }
}
