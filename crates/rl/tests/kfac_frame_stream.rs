//! K-FAC's exact conv1 factor on a rollout: sharing the frames that consecutive stacks have in
//! common (`frame_stride`) gives the same statistics as the tiled product of every sample's
//! patches, up to rounding.
//!
//! The batch is what the trainer feeds the learner: workers' stacked observations of the real
//! env, step-major, with resets (a stack refilled with copies of one frame) at the rollout's
//! start, in its middle and on consecutive steps.

use corvid_env::frame_stack::FrameStack;
use corvid_env::rng::Rng;
use corvid_env::{Env, ToolChoice, ToolKind};
use corvid_rl::kfac::{Kfac, KfacConfig};
use corvid_rl::network::{Grads, Network, ACTION_DIM, STACK};
use corvid_rl::policy;

const WORKERS: usize = 6;
const STEPS: usize = 30;

#[test]
fn sharing_a_rollouts_frames_leaves_conv1s_factor_as_it_is() {
    let mut rng = Rng::new(11);
    let resets = [(1, 9), (2, 14), (2, 15), (4, 29)];
    let mut envs: Vec<(Env, FrameStack)> = (0..WORKERS)
        .map(|i| {
            let tool = [ToolKind::T, ToolKind::LLeft, ToolKind::LRight, ToolKind::I][i % 4];
            (Env::new(ToolChoice::Fixed(tool)), FrameStack::new(STACK))
        })
        .collect();
    let mut pixels = vec![Vec::new(); STEPS * WORKERS];
    let mut proprio = vec![Vec::new(); STEPS * WORKERS];
    for t in 0..STEPS {
        for (w, (env, stack)) in envs.iter_mut().enumerate() {
            let stacked = if t == 0 || resets.contains(&(w, t)) {
                let (obs, _) = env.reset(Some(100 + (w * STEPS + t) as u64), None).unwrap();
                stack.reset(&obs)
            } else {
                let a: Vec<f32> = (0..ACTION_DIM).map(|_| rng.uniform(-1.0, 1.0)).collect();
                stack.push(&env.step(&a).unwrap().obs)
            };
            pixels[t * WORKERS + w] = stacked.pixels;
            proprio[t * WORKERS + w] = stacked.proprio;
        }
    }
    let px: Vec<u8> = pixels.concat();
    let pr: Vec<f32> = proprio.concat();
    let net = Network::new(Default::default(), 5);
    let batch = STEPS * WORKERS;
    let f = net.forward(&px, &pr, batch);
    let n = batch as f32;
    let sampled = policy::sample(&f.mean, &f.std, &mut rng);
    let (dm, ds) = policy::log_prob_grads(&f.mean, &f.std, &sampled, &vec![-1.0 / n; batch], 4);
    let dv: Vec<f32> = (0..batch)
        .map(|_| policy::standard_normal(&mut rng) / n)
        .collect();
    let g: Grads = net.backward_layer_outputs(&f, &dm, &ds, &dv);
    let factor = |frame_stride: Option<usize>| {
        let mut kfac = Kfac::new(KfacConfig::default(), &net);
        kfac.update_stats(&net.layer_inputs(&f, frame_stride), &g, batch);
        let b = kfac
            .blocks
            .iter()
            .find(|b| b.param == "trunk.conv1.weight")
            .unwrap();
        b.a.running.clone()
    };
    let tiled = factor(None);
    let shared = factor(Some(WORKERS));
    let scale = tiled.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    let mut worst = 0.0f32;
    for (s, t) in shared.iter().zip(&tiled) {
        worst = worst.max((s - t).abs());
    }
    assert!(
        worst <= 1e-5 * scale,
        "largest difference {worst} against the factor's largest entry {scale}"
    );
    // And it is not the same computation by accident: the frame layout ran (its rounding
    // differs somewhere).
    assert!(shared != tiled, "the frame-stream product did not run");
}
