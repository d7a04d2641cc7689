//! How well a pixel policy's auxiliary head sees the scene: the centimetres between what it
//! predicts and the truth, on the scripted expert's episodes (so the states are the ones a
//! grasp passes through), binned by the pinch's distance from the handle. A diagnostic for
//! issue 12: `corvid eval --state-noise-m` says how precisely a state teacher needs its scene;
//! this says how precisely a pixel student's trunk encodes it.
//!
//!     cargo run --release -p corvid-analysis --example perception_error -- CHECKPOINT [EPISODES]
//!
//! The checkpoint must have the auxiliary head on `scene_and_pinch` (14 targets).

use corvid_env::expert::Expert;
use corvid_env::frame_stack::{FrameStack, PAPER_STACK};
use corvid_env::state_obs::state_vector;
use corvid_env::{Env, ToolChoice, ToolKind};
use corvid_rl::aux_state::{AuxTargetSet, AuxTargets};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let dir = std::path::PathBuf::from(
        args.get(1)
            .expect("usage: perception_error CHECKPOINT [EPISODES]"),
    );
    let episodes: u64 = args
        .get(2)
        .map_or(24, |e| e.parse().expect("EPISODES is a number"));
    let dir = corvid_rl::checkpoint::resolve(&dir).expect("a checkpoint");
    let (config, net, norm) = corvid_rl::checkpoint::load_policy(&dir).expect("a policy");
    assert_eq!(
        config.aux_state_targets,
        AuxTargetSet::SceneAndPinch,
        "the auxiliary head must predict scene_and_pinch"
    );
    assert!(
        config.aux_state_coef > 0.0,
        "the checkpoint has no auxiliary head"
    );
    let targets = AuxTargets::new(AuxTargetSet::SceneAndPinch);
    // Bins of the pinch's true distance from the handle (m), and a last bin for a held tool.
    let edges = [0.03, 0.06, 0.10, 0.20, f32::INFINITY];
    let names = ["< 3 cm", "3-6 cm", "6-10 cm", "10-20 cm", "> 20 cm", "held"];
    // Per bin: errors of the tool's centre, the handle, the handle minus the pinch (cm), the
    // tool's angle (deg), the object (cm).
    let mut errs: Vec<[Vec<f32>; 5]> = (0..names.len()).map(|_| Default::default()).collect();
    let tools = [ToolKind::T, ToolKind::LLeft, ToolKind::LRight, ToolKind::I];
    for seed in 0..episodes {
        let mut env = Env::new(ToolChoice::Fixed(tools[seed as usize % 4]));
        // The checkpoint's own env (a variant's arena or gripper if it was trained in one).
        env.set_start_settings(config.start_settings()).unwrap();
        let (obs, mut info) = env.reset(Some(1000 + seed), None).unwrap();
        let shape = env.tool_shape().unwrap().clone();
        let mut stack = FrameStack::new(PAPER_STACK);
        let mut stacked = stack.reset(&obs);
        let mut expert = Expert::new();
        loop {
            let f = net.forward(&stacked.pixels, &norm.normalize(&stacked.proprio), 1);
            let v = state_vector(&info);
            let truth = targets.targets(&v);
            let p = &f.aux;
            let cm = |i: usize, j: usize, scale: f32| {
                100.0 * (p[i] - truth[i]).hypot(p[j] - truth[j]) / scale
            };
            let d = (v[17] - v[8]).hypot(v[18] - v[9]);
            let bin = if info.grasping {
                names.len() - 1
            } else {
                edges.iter().position(|e| d < *e).unwrap()
            };
            let angle = |c: usize| p[c + 1].atan2(p[c]) - truth[c + 1].atan2(truth[c]);
            let e = &mut errs[bin];
            e[0].push(cm(0, 1, 1.0));
            e[1].push(cm(4, 5, 1.0));
            e[2].push(cm(10, 11, 10.0));
            e[3].push(angle(12).sin().asin().abs().to_degrees());
            e[4].push(cm(6, 7, 1.0));
            let step = env.step(&expert.act(&info, &shape)).unwrap();
            stacked = stack.push(&step.obs);
            info = step.info;
            if step.terminated || step.truncated {
                break;
            }
        }
    }
    println!(
        "{} ({episodes} expert episodes): median [90th percentile] error",
        dir.display()
    );
    println!(
        "{:<10} {:>6} {:>14} {:>14} {:>16} {:>18} {:>14}",
        "pinch",
        "steps",
        "tool (cm)",
        "handle (cm)",
        "handle-pinch",
        "tool-heading (deg)",
        "object (cm)"
    );
    for (name, e) in names.iter().zip(&mut errs) {
        if e[0].is_empty() {
            continue;
        }
        let q = |v: &mut Vec<f32>| {
            v.sort_by(|a, b| a.total_cmp(b));
            let at = |f: f32| v[((v.len() - 1) as f32 * f) as usize];
            format!("{:.1} [{:.1}]", at(0.5), at(0.9))
        };
        let n = e[0].len();
        let [a, b, c, d, o] = e;
        println!(
            "{name:<10} {n:>6} {:>14} {:>14} {:>16} {:>18} {:>14}",
            q(a),
            q(b),
            q(c),
            q(d),
            q(o)
        );
    }
}
