//! Can the paper's trunk see the scene to the centimetre? Supervised regression of the
//! auxiliary head (`scene_and_pinch`, 14 targets) on frames of the scripted expert's episodes
//! (its torques perturbed, so the states spread), Adam on the auxiliary loss alone, and the
//! held-out error every few hundred steps, binned by the pinch's distance from the handle. A
//! diagnostic for issue 12 (session 25): DAgger's pixel students encode the handle to ≈ 6-9 cm
//! (`corvid-analysis`'s `perception_error` example), while the state teacher needs its scene to
//! ≈ 5 mm (`corvid eval --state-noise-m`). This says whether the trunk can do better when
//! perception is all it is trained for.
//!
//!     RAYON_NUM_THREADS=1 cargo run --release -p corvid-rl --example perception_fit -- [TRAIN_EPISODES] [STEPS] [LR] [cosine]
//!
//! With `cosine` the learning rate falls from LR to 0 along a half cosine over the steps.

use corvid_env::expert::Expert;
use corvid_env::frame_stack::{FrameStack, PAPER_STACK};
use corvid_env::rng::Rng;
use corvid_env::state_obs::state_vector;
use corvid_env::{Env, ToolChoice, ToolKind};
use corvid_rl::aux_state::{AuxTargetSet, AuxTargets};
use corvid_rl::network::{NetConfig, Network, ACTION_DIM, PROPRIO_IN};
use corvid_rl::normalizer::RunningNorm;
use corvid_rl::policy;
use corvid_rl::sac::Adam;

struct Sample {
    pixels: Vec<u8>,
    proprio: Vec<f32>,
    targets: Vec<f32>,
    /// The pinch's distance from the handle (m), or −1 with the tool held.
    gap: f32,
}

fn collect(seeds: std::ops::Range<u64>, keep_every: u32, targets: &AuxTargets) -> Vec<Sample> {
    let tools = [ToolKind::T, ToolKind::LLeft, ToolKind::LRight, ToolKind::I];
    let mut out = Vec::new();
    for seed in seeds {
        let mut env = Env::new(ToolChoice::Fixed(tools[seed as usize % 4]));
        let (obs, mut info) = env.reset(Some(seed), None).unwrap();
        let shape = env.tool_shape().unwrap().clone();
        let mut stack = FrameStack::new(PAPER_STACK);
        let mut stacked = stack.reset(&obs);
        let mut expert = Expert::new();
        let mut rng = Rng::new(seed ^ 0xFEED);
        // Half the episodes perturbed (the torques plus N(0, 0.5²)): states off the expert's path.
        let sd = if seed % 2 == 0 { 0.0 } else { 0.5 };
        loop {
            if info.step % keep_every == 0 {
                let v = state_vector(&info);
                out.push(Sample {
                    pixels: stacked.pixels.clone(),
                    proprio: stacked.proprio.clone(),
                    targets: targets.targets(&v),
                    gap: if info.grasping {
                        -1.0
                    } else {
                        (v[17] - v[8]).hypot(v[18] - v[9])
                    },
                });
            }
            let mut a = expert.act(&info, &shape);
            for x in &mut a[..3] {
                *x = (*x + sd * policy::standard_normal(&mut rng)).clamp(-1.0, 1.0);
            }
            let step = env.step(&a).unwrap();
            stacked = stack.push(&step.obs);
            info = step.info;
            if step.terminated || step.truncated {
                break;
            }
        }
    }
    out
}

fn report(net: &Network, norm: &RunningNorm, test: &[Sample], step: usize, what: &str) {
    let bins = [(0.0, 0.03), (0.03, 0.10), (0.10, 9.0), (-2.0, -0.5)];
    let names = ["< 3 cm", "3-10 cm", "> 10 cm", "held"];
    let mut line = format!("step {step:>6} {what}:");
    for (name, (lo, hi)) in names.iter().zip(bins) {
        let mut e_gap = Vec::new();
        let mut e_handle = Vec::new();
        for chunk in test.chunks(64) {
            let s: Vec<&Sample> = chunk.iter().filter(|s| s.gap >= lo && s.gap < hi).collect();
            if s.is_empty() {
                continue;
            }
            let px: Vec<u8> = s.iter().flat_map(|s| s.pixels.iter().copied()).collect();
            let pr: Vec<f32> = s.iter().flat_map(|s| norm.normalize(&s.proprio)).collect();
            let f = net.forward(&px, &pr, s.len());
            let k = net.config.aux_outputs;
            for (i, smp) in s.iter().enumerate() {
                let p = &f.aux[i * k..(i + 1) * k];
                let t = &smp.targets;
                e_gap.push(10.0 * (p[10] - t[10]).hypot(p[11] - t[11]));
                e_handle.push(100.0 * (p[4] - t[4]).hypot(p[5] - t[5]));
            }
        }
        let med = |v: &mut Vec<f32>| {
            v.sort_by(|a, b| a.total_cmp(b));
            v.get(v.len() / 2).copied().unwrap_or(f32::NAN)
        };
        line += &format!(
            "  {name}: gap {:.2} cm, handle {:.2} cm (n {})",
            med(&mut e_gap),
            med(&mut e_handle),
            e_gap.len()
        );
    }
    println!("{line}");
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let train_eps: u64 = args.get(1).map_or(80, |a| a.parse().unwrap());
    let steps: usize = args.get(2).map_or(3000, |a| a.parse().unwrap());
    let lr: f32 = args.get(3).map_or(3e-4, |a| a.parse().unwrap());
    let cosine = args.get(4).is_some_and(|a| a == "cosine");
    let targets = AuxTargets::new(AuxTargetSet::SceneAndPinch);
    let t0 = std::time::Instant::now();
    let train = collect(0..train_eps, 4, &targets);
    let test = collect(10_000..10_016, 8, &targets);
    println!(
        "{} training and {} held-out frames in {:.0} s; Adam lr {lr}{}, batch 32",
        train.len(),
        test.len(),
        t0.elapsed().as_secs_f32(),
        if cosine { " (cosine decay)" } else { "" }
    );
    let mut norm = RunningNorm::new(PROPRIO_IN);
    for s in &train {
        norm.update(&s.proprio);
    }
    let config = NetConfig {
        aux_outputs: AuxTargetSet::SceneAndPinch.outputs(),
        ..NetConfig::default()
    };
    let mut net = Network::new(config, 1);
    let shapes: Vec<(String, usize)> = net
        .params()
        .into_iter()
        .map(|(n, p)| (n, p.len()))
        .collect();
    let mut adam = Adam::new(lr, &shapes);
    let mut rng = Rng::new(7);
    let b = 32;
    let k = config.aux_outputs;
    report(&net, &norm, &test, 0, "held-out");
    for step in 1..=steps {
        if cosine {
            let done = (step - 1) as f32 / steps as f32;
            adam.lr = lr * 0.5 * (1.0 + (std::f32::consts::PI * done).cos());
        }
        let idx: Vec<usize> = (0..b)
            .map(|_| rng.below(train.len() as u64) as usize)
            .collect();
        let px: Vec<u8> = idx
            .iter()
            .flat_map(|&i| train[i].pixels.iter().copied())
            .collect();
        let pr: Vec<f32> = idx
            .iter()
            .flat_map(|&i| norm.normalize(&train[i].proprio))
            .collect();
        let f = net.forward(&px, &pr, b);
        let mut d_aux = vec![0.0; b * k];
        for (r, &i) in idx.iter().enumerate() {
            for j in 0..k {
                d_aux[r * k + j] = 2.0 * (f.aux[r * k + j] - train[i].targets[j]) / b as f32;
            }
        }
        let zeros = vec![0.0; b * ACTION_DIM];
        let grads = net.backward_with_aux(&f, &zeros, &zeros, &vec![0.0; b], &d_aux);
        adam.step(&grads.named, |name, delta| {
            if let Some(p) = net.param_mut(name) {
                for (p, d) in p.iter_mut().zip(delta) {
                    *p += d;
                }
            }
        });
        if step % 2000 == 0 || step == steps {
            report(&net, &norm, &test, step, "held-out");
            report(
                &net,
                &norm,
                &train[..test.len().min(train.len())],
                step,
                "training",
            );
            println!("    ({:.0} s)", t0.elapsed().as_secs_f32());
        }
    }
}
