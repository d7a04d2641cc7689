use corvid_env::{kinematics, params::*, tool::ToolKind, world::*};
fn main() {
    for f in [0.2f32, 0.5, 1.0, 2.0, 4.0, 8.0] {
        let shape = ToolKind::T.shape();
        let q0 = [1.2f32, 0.5, -0.2];
        let (pinch, ang) = kinematics::forward(q0);
        let (c, s) = (ang.cos(), ang.sin());
        let tp = [
            pinch[0] - c * shape.handle[0],
            pinch[1] - s * shape.handle[0],
        ];
        let pl = Placement {
            joints: q0,
            tool_position: tp,
            tool_angle: ang,
            object_position: [0.45, 0.9],
        };
        let mut w = World::new(&shape, &pl);
        let hold = |w: &World| {
            let q = w.joint_angles();
            let qd = w.joint_velocities();
            [0, 1, 2].map(|i| (30.0 * (q0[i] - q[i]) - 1.0 * qd[i]).clamp(-2.0, 2.0))
        };
        for _ in 0..30 {
            let t = hold(&w);
            w.step(t, true);
        }
        let slip0 = {
            let g = w.gripper_pinch();
            let h = w.tool_handle();
            (h[0] - g[0]) * c + (h[1] - g[1]) * s
        };
        for _ in 0..50 {
            let t = hold(&w);
            w.push_tool([f * c, f * s]);
            w.step(t, true);
        }
        let slip1 = {
            let g = w.gripper_pinch();
            let h = w.tool_handle();
            (h[0] - g[0]) * c + (h[1] - g[1]) * s
        };
        println!(
            "axial force {f} N: slip over 0.5 s {:.4} m  opening {:.4}",
            slip1 - slip0,
            w.claw_opening().0
        );
    }
}
