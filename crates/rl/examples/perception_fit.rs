//! Can the paper's trunk see the scene to the centimetre? Supervised regression of the
//! auxiliary head (`scene_and_pinch`, 14 targets) on frames of the scripted expert's episodes
//! (its torques perturbed in half of them, so the states spread), Adam on the
//! auxiliary loss alone, and the held-out error every 2,000 steps, binned by the pinch's
//! distance from the handle. A diagnostic for issue 12 (session 25): DAgger's pixel students
//! encode the handle to ≈ 6-9 cm (`corvid-analysis`'s `perception_error` example), while the
//! state teacher needs its scene to ≈ 5 mm (`corvid eval --state-noise-m`). The same fit is a
//! training phase since session 26 (`perception_pretrain_steps`, `corvid_rl::perception`);
//! this example runs it alone.
//!
//!     RAYON_NUM_THREADS=1 cargo run --release -p corvid-rl --example perception_fit -- [TRAIN_EPISODES] [STEPS] [LR] [cosine] [arena=M]
//!
//! With `cosine` the learning rate falls from LR to 0 along a half cosine over the steps
//! (without it, it stays at LR). With `arena=M` the episodes run in the arena variant of M
//! metres per pixel (`StartSettings::arena_metres_per_pixel`: the same arm and scene drawn
//! larger), so that the errors, in metres as v0's, show what a finer pixel buys the trunk. The frames are the phase's (`perception::expert_frames` with
//! the default config, seed 1): session 25's figures in `results/pixel_perception` were made
//! with the example's own earlier frames (env seeds 0..TRAIN_EPISODES), so they differ in the
//! draw, not in kind.

use corvid_env::rng::Rng;
use corvid_rl::aux_state::AuxTargetSet;
use corvid_rl::network::{NetConfig, Network};
use corvid_rl::perception::{self, ERROR_BINS};
use corvid_rl::trainer::TrainConfig;

fn report(
    net: &Network,
    norm: &corvid_rl::normalizer::RunningNorm,
    frames: &[perception::Frame],
    step: u64,
    what: &str,
) {
    let e = perception::perception_errors(net, norm, frames, AuxTargetSet::SceneAndPinch);
    let mut line = format!("step {step:>6} {what}:");
    for (b, (_, _, name)) in ERROR_BINS.iter().enumerate() {
        line += &format!(
            "  {name}: gap {:.2} cm, handle {:.2} cm (n {})",
            e.gap_cm[b], e.handle_cm[b], e.frames[b]
        );
    }
    println!("{line}");
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let train_eps: u64 = args.get(1).map_or(80, |a| a.parse().unwrap());
    let steps: u64 = args.get(2).map_or(3000, |a| a.parse().unwrap());
    let lr: f32 = args.get(3).map_or(3e-4, |a| a.parse().unwrap());
    let cosine = args.get(4).is_some_and(|a| a == "cosine");
    let arena: Option<f32> = args
        .iter()
        .find_map(|a| a.strip_prefix("arena="))
        .map(|m| m.parse().expect("arena=M takes metres per pixel"));
    let config = TrainConfig {
        env_arena_metres_per_pixel: arena,
        aux_state_coef: 1.0,
        aux_state_targets: AuxTargetSet::SceneAndPinch,
        learner: corvid_rl::trainer::Learner::A2c,
        ..TrainConfig::default()
    };
    let t0 = std::time::Instant::now();
    let train = perception::expert_frames(
        &config,
        0,
        train_eps,
        perception::Thinning::every(perception::KEEP_EVERY),
    )
    .unwrap();
    let test = perception::expert_frames(
        &config,
        10_000,
        16,
        perception::Thinning::every(2 * perception::KEEP_EVERY),
    )
    .unwrap();
    println!(
        "{} training and {} held-out frames in {:.0} s; Adam lr {lr}{}, batch 32; arena {} m per pixel",
        train.len(),
        test.len(),
        t0.elapsed().as_secs_f32(),
        if cosine { " (cosine decay)" } else { "" },
        config.start_settings().arena().metres_per_pixel
    );
    let norm = perception::proprio_norm(&train);
    let net_config = NetConfig {
        aux_outputs: AuxTargetSet::SceneAndPinch.outputs(),
        ..NetConfig::default()
    };
    let mut net = Network::new(net_config, 1);
    let mut rng = Rng::new(7);
    report(&net, &norm, &test, 0, "held-out");
    let mut pool = perception::FramePool::from_frames(train.clone());
    let settings = perception::FitSettings {
        steps,
        lr,
        cosine,
        batch: 32,
        new_episode_every: 0,
        gap_weight: 1.0,
    };
    perception::fit(
        &mut net,
        &norm,
        &mut pool,
        &config,
        settings,
        &mut rng,
        |step, net| {
            if step % 2000 == 0 || step == steps {
                report(net, &norm, &test, step, "held-out");
                report(
                    net,
                    &norm,
                    &train[..test.len().min(train.len())],
                    step,
                    "training",
                );
                println!("    ({:.0} s)", t0.elapsed().as_secs_f32());
            }
        },
    )
    .unwrap();
}
