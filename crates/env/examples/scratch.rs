use corvid_env::{kinematics, params::*, tool::ToolKind, world::*};
fn main() {
    let shape = ToolKind::T.shape();
    // Tool placed so the handle sits at the pinch point of the initial arm, axis along the gripper.
    let (pinch, ang) = kinematics::forward(INITIAL_JOINTS_RAD);
    let (c, s) = (ang.cos(), ang.sin());
    let tp = [
        pinch[0] - c * shape.handle[0],
        pinch[1] - s * shape.handle[0],
    ];
    let pl = Placement {
        joints: INITIAL_JOINTS_RAD,
        tool_position: tp,
        tool_angle: ang,
        object_position: [0.4, 0.9],
    };
    let mut w = World::new(&shape, &pl);
    println!(
        "pinch {:?} fk {:?}  handle {:?}",
        w.gripper_pinch(),
        pinch,
        w.tool_handle()
    );
    println!("joints {:?} open {:?}", w.joint_angles(), w.claw_opening());
    for i in 0..400 {
        let close = i > 20;
        let tq = if i > 80 { [0.6, -0.3, 0.0] } else { [0.0; 3] };
        w.step(tq, close);
        if i % 20 == 0 {
            let (l, r) = w.claw_tips();
            println!(
                "{i} joints {:?} open {:?} tips_d {:.4} pinch {:?} handle {:?} contacts {:?}",
                w.joint_angles(),
                w.claw_opening(),
                ((l[0] - r[0]).powi(2) + (l[1] - r[1]).powi(2)).sqrt(),
                w.gripper_pinch(),
                w.tool_handle(),
                w.contacts()
            );
        }
    }
}
