use corvid_env::{expert::Expert, render::Renderer, video, Env, ToolChoice, ToolKind};
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let k = ToolKind::parse(&a[1]).unwrap();
    let seed: u64 = a[2].parse().unwrap();
    let mut env = Env::new(ToolChoice::Fixed(k));
    let (_, mut info) = env.reset(Some(seed), None).unwrap();
    let shape = env.tool_shape().unwrap().clone();
    let mut ex = Expert::new();
    let mut r = Renderer::new(4);
    let mut frames = vec![r.render(&shape, &info.state)];
    let mut last = ex.phase();
    println!(
        "start obj {:?} handle {:?} tool {:?}",
        info.points.object, info.points.handle, info.state.tool_pose
    );
    loop {
        let act = ex.act(&info, &shape);
        if ex.phase() != last {
            println!(
                "step {} -> {:?} pinch {:?} handle {:?} obj {:?} grasp {}",
                info.step,
                ex.phase(),
                info.points.gripper,
                info.points.handle,
                info.points.object,
                info.grasping
            );
            last = ex.phase();
        }
        let st = env.step(&act).unwrap();
        info = st.info;
        if std::env::var("SLIP").is_ok() && info.step % 4 == 0 {
            let g = info.points.gripper;
            let h = info.points.handle;
            let a = corvid_env::kinematics::forward(info.state.joints).1;
            let (dx, dy) = (h[0] - g[0], h[1] - g[1]);
            println!(
                "slip {} {:?} axial {:.4} lateral {:.4} opening {:.4} contacts {} {} tv {:?}",
                info.step,
                ex.phase(),
                dx * a.cos() + dy * a.sin(),
                -dx * a.sin() + dy * a.cos(),
                info.state.claw_opening,
                info.contacts.left_claw_tool,
                info.contacts.right_claw_tool,
                info.state.tool_velocity
            );
        }
        if info.step % 2 == 0 {
            frames.push(r.render(&shape, &info.state));
        }
        if info.step % 50 == 0 {
            println!(
                "  {} q {:?} act {:?} pinch {:?} obj {:?} grasp {} req {:?}",
                info.step,
                info.state.joints,
                act,
                info.points.gripper,
                info.points.object,
                info.grasping,
                info.req
            );
        }
        if st.terminated || st.truncated {
            println!("end step {} success {}", info.step, st.terminated);
            break;
        }
    }
    video::write_gif(
        std::path::Path::new("/tmp/dbg.gif"),
        &frames,
        r.width(),
        r.height(),
        2,
    )
    .unwrap();
    let (a0, a1): (usize, usize) = (
        a.get(3).map(|x| x.parse().unwrap()).unwrap_or(0),
        a.get(4)
            .map(|x| x.parse().unwrap())
            .unwrap_or(frames.len() * 2 - 2),
    );
    let idx: Vec<usize> = (0..8)
        .map(|i| (a0 + i * (a1 - a0) / 7) / 2)
        .map(|i| i.min(frames.len() - 1))
        .collect();
    let panels: Vec<Vec<u8>> = idx.iter().map(|&i| frames[i].clone()).collect();
    let (s, w) = video::strip(&panels, r.width(), r.height(), 4);
    video::write_png(std::path::Path::new("/tmp/dbg.png"), &s, w, r.height()).unwrap();
}
