//! The perception pretraining learns (`perception_pretrain_steps`, `corvid_rl::perception`):
//! fitted on a few scripted-expert episodes, the auxiliary head predicts held-out episodes'
//! scene far better than the best constant does (the targets' mean), which a trunk that does
//! not read the image cannot beat by much: the handle's and the object's positions and the
//! tool's pose differ from episode to episode, and only the pixels show them.

use corvid_env::rng::Rng;
use corvid_rl::aux_state::AuxTargetSet;
use corvid_rl::network::Network;
use corvid_rl::perception::{self, Frame};
use corvid_rl::trainer::{Learner, TrainConfig};

/// The mean squared error per target of predicting every frame's targets by `mean`.
fn constant_mse(frames: &[Frame], mean: &[f32]) -> f32 {
    let mut sum = 0.0f64;
    for f in frames {
        for (t, m) in f.targets.iter().zip(mean) {
            sum += ((t - m) as f64).powi(2);
        }
    }
    (sum / (frames.len() * mean.len()) as f64) as f32
}

#[test]
fn the_pretrained_head_sees_held_out_scenes_better_than_the_best_constant() {
    let config = TrainConfig {
        learner: Learner::A2c,
        aux_state_coef: 1.0,
        aux_state_targets: AuxTargetSet::Scene,
        ..TrainConfig::default()
    };
    let train = perception::expert_frames(
        &config,
        0,
        24,
        perception::Thinning::every(perception::KEEP_EVERY),
    )
    .unwrap();
    let test = perception::expert_frames(
        &config,
        1000,
        8,
        perception::Thinning::every(2 * perception::KEEP_EVERY),
    )
    .unwrap();
    let k = AuxTargetSet::Scene.outputs();
    let mut mean = vec![0.0f32; k];
    for f in &train {
        for (m, t) in mean.iter_mut().zip(&f.targets) {
            *m += t / train.len() as f32;
        }
    }
    let baseline = constant_mse(&test, &mean);
    let norm = perception::proprio_norm(&train);
    let mut net = Network::new(config.net_config(), 3);
    let untrained = perception::aux_mse(&net, &norm, &test);
    let mut rng = Rng::new(5);
    let settings = perception::FitSettings {
        steps: 3000,
        lr: 1e-3,
        cosine: true,
        batch: 16,
        new_episode_every: 0,
        gap_weight: 1.0,
    };
    let mut pool = perception::FramePool::from_frames(train.clone());
    perception::fit(
        &mut net,
        &norm,
        &mut pool,
        &config,
        settings,
        &mut rng,
        |_, _| {},
    )
    .unwrap();
    let fitted = perception::aux_mse(&net, &norm, &test);
    println!(
        "{} training, {} held-out frames: held-out mse untrained {untrained:.4}, the targets' mean {baseline:.4}, fitted {fitted:.4}",
        train.len(),
        test.len()
    );
    // Measured (AMD EPYC, December 2026): untrained 1.47, the targets' mean 0.161, fitted 0.046
    // (0.12-0.20 after 300-900 steps: the trunk learns late).
    assert!(
        fitted < 0.4 * baseline,
        "fitted {fitted}, constant {baseline}"
    );
}
