//! Learning tests: small tasks that a working learner solves, each through the very update the
//! trainer runs ([`corvid_rl::learn::learn`]) on the paper's network. Unit tests of the pieces
//! (gradient checks, factor checks, resume) all passed while K-FAC's fast option was aliased
//! and no run learned; these test the learning itself. What they do not catch (measured): the
//! aliased stride learns the bar task as well as the fixed option does (its bars cross every
//! column, so the first grid column's statistics look like the others'); the aliasing itself is
//! caught by `tests/kfac_aliasing.rs`. A learner that does not learn at all (a sign error, a
//! step that is never applied, a gradient of the wrong layer) fails these.
//!
//! **The bar task** (a contextual bandit whose answer is only in the image): every image is dark
//! but for a bright vertical bar at a random column, anywhere across the whole width; the
//! reward of an action is −(a₀ − x)², with x ∈ [−1, 1] the bar's centre across the image. A
//! policy blind to the image can do no better than −Var(x) − σ² ≈ −0.33 − σ²; the untrained
//! policy gets ≈ −0.6. Each learner must bring the mean reward of its last updates above
//! [`BAR_PASS`] within its budget of updates.

use corvid_env::rng::Rng;
use corvid_rl::dagger::{DaggerDataset, KeepSteps};
use corvid_rl::kfac::StatSubsample;
use corvid_rl::learn::{imitate, learn, Batch, Optimizer};
use corvid_rl::network::{Forward, NetConfig, Network, ACTION_DIM, IMAGE_HW, PROPRIO_IN, STACK};
use corvid_rl::policy;
use corvid_rl::trainer::{ImitationLoss, Learner, TrainConfig, AUX_STATE_ENTRIES};

/// Samples per update.
const BAR_BATCH: usize = 64;
/// Bar width (pixels).
const BAR_WIDTH: usize = 4;
/// Mean reward over the last [`BAR_TAIL`] updates that passes: well above what any policy
/// blind to the image can get (≤ −0.33).
const BAR_PASS: f32 = -0.12;
/// Updates averaged for the final score.
const BAR_TAIL: usize = 20;

/// The network settings of a training config (as `Trainer::new` makes them).
fn net_config(config: &TrainConfig) -> NetConfig {
    config.net_config()
}

/// A batch of bar images and their targets x ∈ [−1, 1].
fn bar_batch(rng: &mut Rng) -> (Vec<u8>, Vec<f32>, Vec<f32>) {
    let (h, w) = IMAGE_HW;
    let mut px = vec![0u8; BAR_BATCH * STACK * h * w * 3];
    let mut target = Vec::with_capacity(BAR_BATCH);
    for b in 0..BAR_BATCH {
        let x0 = rng.below((w - BAR_WIDTH + 1) as u64) as usize;
        target.push(2.0 * (x0 as f32 + BAR_WIDTH as f32 / 2.0) / w as f32 - 1.0);
        for f in 0..STACK {
            for y in 0..h {
                for x in 0..w {
                    let v = if (x0..x0 + BAR_WIDTH).contains(&x) {
                        230
                    } else {
                        30
                    };
                    let at = (((b * STACK + f) * h + y) * w + x) * 3;
                    px[at..at + 3].fill(v);
                }
            }
        }
    }
    (px, vec![0.0; BAR_BATCH * PROPRIO_IN], target)
}

/// How the bar task's actions are drawn and what the learner is told of their noise.
#[derive(Clone, Copy, PartialEq, Debug)]
enum BarNoise {
    /// i.i.d. N(μ, σ²), the paper's.
    Iid,
    /// Correlated (`action_noise_correlation`): each batch slot is a worker whose noise
    /// follows the AR(1) process across updates, and the learner gets each action's previous
    /// noise.
    Correlated,
    /// Drawn as `Correlated`, but the learner is handed each action's *current* noise as its
    /// previous one (an off-by-one in the rollout's bookkeeping).
    CorrelatedOffByOne,
}

/// Trains on the bar task for `updates` updates with actions drawn as `noise` says; returns
/// each update's mean reward and measured KL.
fn train_bar_with(config: &TrainConfig, updates: usize, noise: BarNoise) -> (Vec<f32>, Vec<f32>) {
    let rho = config.action_noise_correlation;
    let mut noise_state: Vec<f32> = {
        let mut rng = Rng::new(config.seed ^ 0xA4);
        (0..BAR_BATCH * ACTION_DIM)
            .map(|_| policy::standard_normal(&mut rng))
            .collect()
    };
    let mut net = Network::new(net_config(config), config.seed);
    let mut opt = Optimizer::new(config, &net);
    let mut learn_rng = Rng::new(config.seed ^ 0xC0FFEE);
    let mut task_rng = Rng::new(config.seed.wrapping_mul(31) + 5);
    let mut patches = Vec::new();
    let mut rewards = Vec::with_capacity(updates);
    let mut kls = Vec::with_capacity(updates);
    for u in 0..updates {
        let (px, pr, target) = bar_batch(&mut task_rng);
        let f = net.forward(&px, &pr, BAR_BATCH);
        let (actions, noise_prev) = match noise {
            BarNoise::Iid => (policy::sample(&f.mean, &f.std, &mut task_rng), Vec::new()),
            _ => {
                let (a, next) =
                    policy::sample_ar1(&f.mean, &f.std, &noise_state, rho, &mut task_rng);
                let prev = std::mem::replace(&mut noise_state, next);
                match noise {
                    BarNoise::CorrelatedOffByOne => (a, noise_state.clone()),
                    _ => (a, prev),
                }
            }
        };
        let (batch, reward) = one_step_batch(f, pr, Vec::new(), actions, &target, noise_prev, None);
        rewards.push(reward);
        let report = learn(
            &mut net,
            &mut opt,
            &mut learn_rng,
            config,
            u as u64,
            batch,
            &mut patches,
        );
        kls.push(report.kl);
        if std::env::var("CORVID_TRACE_LEARNING").is_ok() && u % 10 == 0 {
            eprintln!(
                "  u {u:3} reward {:.3} kl {:.2e} kl_pred {:.2e} kl_value {:.2e} nu {:.3} entropy {:.3}",
                rewards[u], report.kl, report.kl_predicted, report.kl_value, report.kl_scale, report.entropy
            );
        }
    }
    (rewards, kls)
}

/// The batch of a one-step bandit whose reward is −(a₀ − target)²: each episode is one step,
/// so the return is the reward and the advantage r − v. Returns the batch and its mean reward.
fn one_step_batch(
    forward: Forward,
    proprio: Vec<f32>,
    critic_state: Vec<f32>,
    actions: Vec<f32>,
    target: &[f32],
    noise_prev: Vec<f32>,
    frame_stride: Option<usize>,
) -> (Batch, f32) {
    let reward: Vec<f32> = target
        .iter()
        .enumerate()
        .map(|(b, x)| -(actions[b * ACTION_DIM] - x).powi(2))
        .collect();
    let advantages = reward
        .iter()
        .zip(&forward.value)
        .map(|(r, v)| r - v)
        .collect();
    let mean = reward.iter().sum::<f32>() / reward.len() as f32;
    let batch = Batch {
        critic_state,
        proprio,
        forward,
        actions,
        advantages,
        returns: reward,
        expert_actions: Vec::new(),
        aux_targets: Vec::new(),
        noise_prev,
        noise_links: Vec::new(),
        frame_stride,
    };
    (batch, mean)
}

fn tail_mean(xs: &[f32]) -> f32 {
    let t = &xs[xs.len() - BAR_TAIL..];
    t.iter().sum::<f32>() / t.len() as f32
}

fn median(xs: &[f32]) -> f32 {
    let mut v: Vec<f32> = xs.iter().copied().filter(|x| x.is_finite()).collect();
    v.sort_by(f32::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f32::NAN)
}

/// The seed of a test: `default`, or `CORVID_LEARNING_SEED` to check the margins on other seeds
/// (`CORVID_LEARNING_SEED=7 cargo test --release --test learning`).
fn test_seed(default: u64) -> u64 {
    std::env::var("CORVID_LEARNING_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

/// The bar task's settings: the paper's learner, the batch of a small bandit.
fn bar_config(learner: Learner) -> TrainConfig {
    TrainConfig {
        seed: test_seed(3),
        learner,
        num_steps: 1,
        // The paper's clip. With 10× of it the bar is learnt in 150 updates instead of 220, but
        // the real KL runs 20–100× above the clip's target and one seed in five (ACKTR fast,
        // seed 1) collapsed to −1.37; with 0.001 seeds 1–5 all end at −0.006..−0.011.
        kfac_kl_clip: 0.001,
        ..TrainConfig::default()
    }
}

fn assert_learns_bar(name: &str, config: TrainConfig, updates: usize) {
    let (first, last, _) = bar_scores(name, &config, updates, BarNoise::Iid);
    assert!(
        last > BAR_PASS,
        "{name}: mean reward of the last {BAR_TAIL} updates {last:.3} ≤ {BAR_PASS} (first {first:.3})"
    );
}

fn bar_scores(
    name: &str,
    config: &TrainConfig,
    updates: usize,
    noise: BarNoise,
) -> (f32, f32, f32) {
    let (rewards, kls) = train_bar_with(config, updates, noise);
    let (first, last) = (
        rewards[..BAR_TAIL].iter().sum::<f32>() / BAR_TAIL as f32,
        tail_mean(&rewards),
    );
    eprintln!(
        "{name}: mean reward {first:.3} (first {BAR_TAIL}) -> {last:.3} (last {BAR_TAIL}) in {updates} updates; median KL {:.2e}",
        median(&kls)
    );
    (first, last, median(&kls))
}

#[test]
fn acktr_exact_learns_where_the_bar_is() {
    assert_learns_bar("ACKTR exact", bar_config(Learner::Acktr), 220);
}

#[test]
fn acktr_fast_learns_where_the_bar_is() {
    let config = TrainConfig {
        kfac_stat_rows_fraction: 0.125,
        kfac_stat_subsample: StatSubsample::RandomRows,
        kfac_stats_every: 2,
        ..bar_config(Learner::Acktr)
    };
    assert_learns_bar("ACKTR fast", config, 220);
}

/// The state-vector entry that holds the state bandit's target.
const STATE_BAR_ENTRY: usize = 10;

/// The bar task for a state policy (`actor_sees_state`): each sample's normalised state vector
/// is uniform in [−1, 1] and the reward is −(a₀ − s₁₀)². With `informative` false the network
/// is handed an independent draw in place of s₁₀ (the target it is scored on is unchanged), so
/// no policy can do better than a blind one (≤ −0.33). Returns each update's mean reward.
fn train_state_bar(config: &TrainConfig, updates: usize, informative: bool) -> Vec<f32> {
    use corvid_rl::network::CRITIC_STATE_IN;
    let mut net = Network::new(net_config(config), config.seed);
    let mut opt = Optimizer::new(config, &net);
    let mut learn_rng = Rng::new(config.seed ^ 0xC0FFEE);
    let mut task_rng = Rng::new(config.seed.wrapping_mul(31) + 5);
    let mut patches = Vec::new();
    let mut rewards = Vec::with_capacity(updates);
    for u in 0..updates {
        let mut state: Vec<f32> = (0..BAR_BATCH * CRITIC_STATE_IN)
            .map(|_| task_rng.uniform(-1.0, 1.0))
            .collect();
        let target: Vec<f32> = (0..BAR_BATCH)
            .map(|b| state[b * CRITIC_STATE_IN + STATE_BAR_ENTRY])
            .collect();
        if !informative {
            for b in 0..BAR_BATCH {
                state[b * CRITIC_STATE_IN + STATE_BAR_ENTRY] = task_rng.uniform(-1.0, 1.0);
            }
        }
        let pr = vec![0.0; BAR_BATCH * PROPRIO_IN];
        let mut f = net.forward(&[], &pr, BAR_BATCH);
        net.critic_from_state(&mut f, &state);
        let actions = policy::sample(&f.mean, &f.std, &mut task_rng);
        let (batch, reward) =
            one_step_batch(f, pr, state, actions, &target, Vec::new(), Some(BAR_BATCH));
        rewards.push(reward);
        learn(
            &mut net,
            &mut opt,
            &mut learn_rng,
            config,
            u as u64,
            batch,
            &mut patches,
        );
    }
    rewards
}

/// A state policy (the privileged teacher's network, `actor_sees_state`) learns the bandit
/// from the state vector with ACKTR over the dense blocks alone, and learns nothing when the
/// entry that holds the target is replaced by noise. Measured (220 updates, ≈ 1 s): seeds 3, 7
/// and 11 go −0.67 / −0.76 / −0.75 → −0.012 each; blind −0.39 / −0.38 / −0.39 at the end (the
/// blind optimum, a₀ = 0 without noise, is −0.33).
#[test]
fn acktr_state_policy_learns_the_bar_from_the_state_and_nothing_blind() {
    assert_state_bar_learns("state policy", Learner::Acktr, 220);
}

/// PPO (`learner = "ppo"`, a state policy's learner): the same state bandit, learnt through
/// its clipped surrogate over shuffled minibatches, and nothing when the target's entry is
/// noise. Measured (150 updates, ≈ 2 s): seeds 3 / 7 / 11 go −0.54 / −0.62 / −0.61 → −0.026 /
/// −0.025 / −0.023, blind −0.41 / −0.42 / −0.44. With the surrogate's weights' sign flipped
/// it goes −1.08 → −2.63 and fails; steps that are never applied fail it too.
#[test]
fn ppo_state_policy_learns_the_bar_from_the_state_and_nothing_blind() {
    assert_state_bar_learns("PPO state policy", Learner::Ppo, 150);
}

/// A state policy of `learner` learns the state bandit in `updates` updates, and its blind
/// control (the target's entry replaced by noise) does not.
fn assert_state_bar_learns(name: &str, learner: Learner, updates: usize) {
    let config = TrainConfig {
        critic_sees_state: true,
        actor_sees_state: true,
        ..bar_config(learner)
    };
    let score = |informative: bool| {
        let r = train_state_bar(&config, updates, informative);
        let (first, last) = (
            r[..BAR_TAIL].iter().sum::<f32>() / BAR_TAIL as f32,
            tail_mean(&r),
        );
        eprintln!("{name}, informative {informative}: mean reward {first:.3} -> {last:.3}");
        last
    };
    let (seeing, blind) = (score(true), score(false));
    assert!(
        seeing > BAR_PASS,
        "{name} did not learn: {seeing:.3} ≤ {BAR_PASS}"
    );
    assert!(
        blind < -0.25,
        "the blind control scored {blind:.3}: the test cannot fail"
    );
}

/// Correlated exploration (`action_noise_correlation` ρ = 0.9): each batch slot is a worker
/// whose noise drifts across updates, and the learner scores each action under its conditional
/// distribution given the worker's previous noise. It must learn the bar as the i.i.d. learner
/// does, and its trust region must hold: the real KL of its steps near the i.i.d. learner's.
/// The control hands the learner each action's current noise as the previous one (an
/// off-by-one in the rollout's bookkeeping): its Fisher then describes the wrong distribution
/// and its steps overshoot the trust region. Measured (seed 3, 220 updates, beside a training
/// run): right −0.424 → −0.019, median KL 1.6e-2 (the i.i.d. learner's 1.6e-2); off by one
/// −0.350 → −0.011 but median KL 1.0e-1. A learner that scores the correlated actions as
/// i.i.d. also learns this bandit (−0.238 → −0.007, KL 1.6e-2): in a one-step task the marginal
/// score is unbiased, so the bandit cannot tell it apart. Seeds 7 and 11 (`CORVID_LEARNING_SEED`):
/// right −0.085 and −0.036, KL 7.1e-3 and 2.4e-2; off by one KL 1.2e-1 and 9.1e-2 (17× and
/// 3.8×). About 45 s alone.
#[test]
fn correlated_exploration_scored_right_learns_the_bar_within_its_trust_region() {
    let var = |k: &str, d: f32| {
        std::env::var(format!("CORVID_BAR_{k}"))
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(d)
    };
    let config = TrainConfig {
        action_noise_correlation: var("RHO", 0.9),
        ..bar_config(Learner::Acktr)
    };
    let updates = var("UPDATES", 220.0) as usize;
    let (first, right, kl_right) =
        bar_scores("ACKTR, correlated", &config, updates, BarNoise::Correlated);
    assert!(
        right > BAR_PASS,
        "correlated: mean reward of the last {BAR_TAIL} updates {right:.3} ≤ {BAR_PASS} (first {first:.3})"
    );
    let (_, _, kl_off) = bar_scores(
        "ACKTR, correlated, off by one",
        &config,
        updates,
        BarNoise::CorrelatedOffByOne,
    );
    assert!(
        kl_right < 0.04 && kl_off > 3.0 * kl_right,
        "median real KL: right {kl_right:.2e} (the i.i.d. learner's ≈ 1.6e-2), off by one {kl_off:.2e}"
    );
}

#[test]
fn a2c_learns_where_the_bar_is() {
    assert_learns_bar("A2C", bar_config(Learner::A2c), 220);
}

// ── Imitation (DAgger's loss) on the bar task ───────────────────────────────────────────────
//
// The same images, but no reward: a label a* = (x, 0, 0, 0) per image, as DAgger's expert gives
// one per state, and the loss `dagger_imitation_coef`·(−mean log π(a*|s)) through the same
// `learn`. A policy blind to the image has a mean-squared error of the first mean ≥ Var(x) ≈
// 0.33; the imitation must bring it under [`IMITATION_PASS`].

/// Mean squared error of μ₀ against x over the last [`BAR_TAIL`] updates that passes.
const IMITATION_PASS: f32 = 0.05;

/// The learner's batch for an imitation step on the bar task: the forward pass `f` of the
/// images, actions sampled from it, the labels a* = (x, 0, 0, 0) of the bars' centres, no
/// advantages.
fn imitation_batch(f: Forward, proprio: Vec<f32>, target: &[f32], rng: &mut Rng) -> Batch {
    let actions = policy::sample(&f.mean, &f.std, rng);
    Batch {
        critic_state: Vec::new(),
        proprio,
        returns: f.value.clone(),
        forward: f,
        actions,
        advantages: vec![0.0; BAR_BATCH],
        expert_actions: target.iter().flat_map(|x| [*x, 0.0, 0.0, 0.0]).collect(),
        aux_targets: Vec::new(),
        noise_prev: Vec::new(),
        noise_links: Vec::new(),
        frame_stride: None,
    }
}

/// Trains the bar task by imitation for `updates` updates; returns each update's mean squared
/// error of the first action's mean against the label, before the step.
fn imitate_bar(config: &TrainConfig, updates: usize) -> Vec<f32> {
    let mut net = Network::new(net_config(config), config.seed);
    let mut opt = Optimizer::new(config, &net);
    let mut learn_rng = Rng::new(config.seed ^ 0xC0FFEE);
    let mut task_rng = Rng::new(config.seed.wrapping_mul(31) + 5);
    let mut patches = Vec::new();
    let mut errors = Vec::with_capacity(updates);
    for u in 0..updates {
        let (px, pr, target) = bar_batch(&mut task_rng);
        let f = net.forward(&px, &pr, BAR_BATCH);
        errors.push(
            (0..BAR_BATCH)
                .map(|b| (f.mean[b * ACTION_DIM] - target[b]).powi(2))
                .sum::<f32>()
                / BAR_BATCH as f32,
        );
        let batch = imitation_batch(f, pr, &target, &mut task_rng);
        learn(
            &mut net,
            &mut opt,
            &mut learn_rng,
            config,
            u as u64,
            batch,
            &mut patches,
        );
    }
    errors
}

/// DAgger's aggregated dataset on the bar task: a fixed dataset of [`REPLAY_SAMPLES`] labelled
/// images in a [`DaggerDataset`], minibatches drawn from it as the trainer draws them, each a
/// step of [`imitate`] (the trainer's own replay step); the error is measured on fresh images
/// the dataset does not hold. Returns that error after every step.
fn imitate_bar_from_a_dataset(config: &TrainConfig, steps: usize) -> Vec<f32> {
    let net = Network::new(net_config(config), config.seed);
    imitate_bar_from_a_dataset_into(config, steps, net).0
}

/// [`imitate_bar_from_a_dataset`] into a given network; returns the errors and the network.
fn imitate_bar_from_a_dataset_into(
    config: &TrainConfig,
    steps: usize,
    mut net: Network,
) -> (Vec<f32>, Network) {
    let Optimizer::Rmsprop(mut opt) = Optimizer::new(config, &net) else {
        panic!("the dataset's steps are RMSprop's")
    };
    let mut task_rng = Rng::new(config.seed.wrapping_mul(31) + 5);
    let dataset = bar_dataset(&mut task_rng, |x| ([x, 0.0, 0.0, 0.0], Vec::new()));
    let mut draw = Rng::new(config.seed ^ 0xC0FFEE);
    let mut errors = Vec::with_capacity(steps);
    for _ in 0..steps {
        let b = dataset.sample(&mut draw, BAR_BATCH);
        imitate(
            &mut net,
            &mut opt,
            config,
            &b.pixels,
            &b.proprio,
            &b.states,
            &b.labels,
            &b.aux,
            config.dagger_imitation_coef,
            BAR_BATCH,
        );
        let (px, pr, target) = bar_batch(&mut task_rng);
        let f = net.forward(&px, &pr, BAR_BATCH);
        errors.push(bar_error(&f.mean, ACTION_DIM, &target));
    }
    (errors, net)
}

/// Samples in the bar task's fixed dataset.
const REPLAY_SAMPLES: usize = 256;

/// A fixed dataset of [`REPLAY_SAMPLES`] bar images, each with the label and the auxiliary
/// targets that `sample_of` makes from its bar's centre.
fn bar_dataset(
    task_rng: &mut Rng,
    sample_of: impl Fn(f32) -> ([f32; 4], Vec<f32>),
) -> DaggerDataset {
    let mut dataset = DaggerDataset::new(REPLAY_SAMPLES, KeepSteps::ALL, vec![Rng::new(0)]);
    while dataset.len() < REPLAY_SAMPLES {
        let (px, pr, target) = bar_batch(task_rng);
        let (per_px, per_pr) = (px.len() / BAR_BATCH, pr.len() / BAR_BATCH);
        for b in 0..BAR_BATCH {
            let (label, aux) = sample_of(target[b]);
            dataset.push(
                0,
                &px[b * per_px..(b + 1) * per_px],
                &pr[b * per_pr..(b + 1) * per_pr],
                &[],
                &aux,
                label,
                [0.0; 4],
            );
        }
        dataset.end_episode(0, Rng::new(0));
    }
    dataset
}

/// The batch's mean of (values[b · stride] − target[b])²: the error of one output against the
/// bar's centre.
fn bar_error(values: &[f32], stride: usize, target: &[f32]) -> f32 {
    (0..BAR_BATCH)
        .map(|b| (values[b * stride] - target[b]).powi(2))
        .sum::<f32>()
        / BAR_BATCH as f32
}

/// The auxiliary head on the bar task: DAgger's dataset holds bar images whose first
/// auxiliary target is the bar's centre (the rest 0; with `bar_in_targets` false all are 0),
/// the imitation loss is off (its weight 0), so only the auxiliary loss can teach anything.
/// Returns, after every step of [`imitate`], the squared error of the head's first output
/// against the bar's centre on fresh images.
fn aux_head_on_the_bar(config: &TrainConfig, steps: usize, bar_in_targets: bool) -> Vec<f32> {
    let outputs = AUX_STATE_ENTRIES.len();
    let mut net = Network::new(net_config(config), config.seed);
    assert_eq!(net.aux.as_ref().map(|l| l.out_dim), Some(outputs));
    let Optimizer::Rmsprop(mut opt) = Optimizer::new(config, &net) else {
        panic!("the auxiliary head is trained by RMSprop")
    };
    let mut task_rng = Rng::new(config.seed.wrapping_mul(31) + 5);
    let dataset = bar_dataset(&mut task_rng, |x| {
        let mut aux = vec![0.0; outputs];
        if bar_in_targets {
            aux[0] = x;
        }
        ([0.0; 4], aux)
    });
    let mut draw = Rng::new(config.seed ^ 0xC0FFEE);
    let mut errors = Vec::with_capacity(steps);
    for _ in 0..steps {
        let b = dataset.sample(&mut draw, BAR_BATCH);
        assert_eq!(b.aux.len(), BAR_BATCH * outputs);
        imitate(
            &mut net, &mut opt, config, &b.pixels, &b.proprio, &b.states, &b.labels, &b.aux, 0.0,
            BAR_BATCH,
        );
        let (px, pr, target) = bar_batch(&mut task_rng);
        let f = net.forward(&px, &pr, BAR_BATCH);
        errors.push(bar_error(&f.aux, outputs, &target));
    }
    errors
}

/// The auxiliary head learns where the bar is from its targets alone, and with targets that do
/// not hold the bar it stays at the blind error (≈ Var(x) ≈ 0.33).
#[test]
fn the_auxiliary_head_learns_where_the_bar_is_and_nothing_without_it_in_its_targets() {
    let config = TrainConfig {
        aux_state_coef: 1.0,
        dagger_imitation_coef: 1.0,
        ..bar_config(Learner::A2c)
    };
    let steps = 400;
    let errors = aux_head_on_the_bar(&config, steps, true);
    let (first, last) = (
        errors[..BAR_TAIL].iter().sum::<f32>() / BAR_TAIL as f32,
        tail_mean(&errors),
    );
    eprintln!("auxiliary head: squared error {first:.3} (first {BAR_TAIL}) -> {last:.3} (last {BAR_TAIL}) in {steps} steps");
    assert!(
        last < IMITATION_PASS,
        "auxiliary head: squared error of the last {BAR_TAIL} steps {last:.3} ≥ {IMITATION_PASS} (first {first:.3})"
    );
    let blind = tail_mean(&aux_head_on_the_bar(&config, 60, false));
    eprintln!("  without the bar in its targets: {blind:.3}");
    assert!(
        blind > 0.2,
        "without the bar in its targets the error fell to {blind:.3}"
    );
}

/// Imitation learns the bar and nothing without its loss: `imitate(config, n)` gives the
/// squared errors of `n` steps. With the loss the last steps' error must be under
/// [`IMITATION_PASS`]; the control (coefficient 0, so the labels are unused) must stay above
/// 0.2 after 60 steps.
fn assert_imitation_learns(
    name: &str,
    config: TrainConfig,
    steps: usize,
    imitate: impl Fn(&TrainConfig, usize) -> Vec<f32>,
) {
    let errors = imitate(&config, steps);
    let (first, last) = (
        errors[..BAR_TAIL].iter().sum::<f32>() / BAR_TAIL as f32,
        tail_mean(&errors),
    );
    eprintln!("{name}: squared error {first:.3} (first {BAR_TAIL}) -> {last:.3} (last {BAR_TAIL}) in {steps} steps");
    assert!(
        last < IMITATION_PASS,
        "{name}: squared error of the last {BAR_TAIL} steps {last:.3} ≥ {IMITATION_PASS} (first {first:.3})"
    );
    let control = imitate(
        &TrainConfig {
            dagger_imitation_coef: 0.0,
            ..config
        },
        60,
    );
    let blind = tail_mean(&control);
    eprintln!("  without the imitation loss: {blind:.3}");
    assert!(
        blind > 0.2,
        "{name}: without the loss the error fell to {blind:.3}"
    );
}

#[test]
fn dagger_replay_learns_the_bar_from_a_dataset_and_nothing_without_its_loss() {
    let config = TrainConfig {
        dagger_imitation_coef: 1.0,
        ..bar_config(Learner::A2c)
    };
    // The error is measured on fresh images, not the dataset's.
    assert_imitation_learns(
        "dataset imitation (RMSprop)",
        config,
        400,
        imitate_bar_from_a_dataset,
    );
}

#[test]
fn dagger_replay_learns_the_bar_with_the_squared_error_loss_too() {
    let config = TrainConfig {
        dagger_imitation_coef: 1.0,
        dagger_imitation_loss: ImitationLoss::MeanSquaredError,
        ..bar_config(Learner::A2c)
    };
    assert_imitation_learns(
        "dataset imitation, squared error (RMSprop)",
        config,
        400,
        imitate_bar_from_a_dataset,
    );
}

/// The pixel trunk's parameters (`trunk.*`), by name.
fn trunk_params(net: &Network) -> Vec<(String, Vec<f32>)> {
    net.params()
        .into_iter()
        .filter(|(name, _)| name.starts_with("trunk."))
        .map(|(name, p)| (name, p.clone()))
        .collect()
}

/// `freeze_trunk`: DAgger's dataset steps (and the online step through `learn`) train the
/// heads on a frozen trunk. The trunk first learns where the bar is through the auxiliary head
/// (as a perception pretraining would), then the policy head learns the bar by imitation
/// through it, and every trunk parameter stays bit for bit what it was; without the option
/// the same imitation moves the trunk (so the check can fail), and a freeze that stopped the
/// heads too would leave the error at the blind ≈ 0.33.
#[test]
fn a_frozen_trunk_is_left_alone_while_the_heads_learn_the_bar_through_it() {
    let pretrain = TrainConfig {
        aux_state_coef: 1.0,
        dagger_imitation_coef: 1.0,
        ..bar_config(Learner::A2c)
    };
    let outputs = AUX_STATE_ENTRIES.len();
    let mut net = Network::new(net_config(&pretrain), pretrain.seed);
    let Optimizer::Rmsprop(mut opt) = Optimizer::new(&pretrain, &net) else {
        panic!("the auxiliary head is trained by RMSprop")
    };
    let mut task_rng = Rng::new(7);
    let dataset = bar_dataset(&mut task_rng, |x| {
        let mut aux = vec![0.0; outputs];
        aux[0] = x;
        ([0.0; 4], aux)
    });
    let mut draw = Rng::new(8);
    for _ in 0..300 {
        let b = dataset.sample(&mut draw, BAR_BATCH);
        imitate(
            &mut net, &mut opt, &pretrain, &b.pixels, &b.proprio, &b.states, &b.labels, &b.aux,
            0.0, BAR_BATCH,
        );
    }
    let before = trunk_params(&net);
    let frozen = TrainConfig {
        freeze_trunk: true,
        dagger_imitation_coef: 1.0,
        ..bar_config(Learner::A2c)
    };
    frozen.validate().unwrap();
    let (errors, after) = imitate_bar_from_a_dataset_into(&frozen, 400, net.clone());
    let last = tail_mean(&errors);
    eprintln!(
        "frozen trunk: squared error {:.3} (first {BAR_TAIL}) -> {last:.3} (last {BAR_TAIL})",
        errors[..BAR_TAIL].iter().sum::<f32>() / BAR_TAIL as f32
    );
    assert!(
        last < IMITATION_PASS,
        "frozen trunk: the heads did not learn the bar ({last:.3} ≥ {IMITATION_PASS})"
    );
    assert!(
        trunk_params(&after) == before,
        "frozen trunk: a trunk parameter moved in the dataset's steps"
    );
    assert!(
        after.pi[0].weight != net.pi[0].weight,
        "the policy head did not move"
    );
    // The online step (`learn`, as the trainer runs it before the dataset's steps).
    let mut online = after.clone();
    let mut opt = Optimizer::new(&frozen, &online);
    let (px, pr, target) = bar_batch(&mut task_rng);
    let f = online.forward(&px, &pr, BAR_BATCH);
    let batch = imitation_batch(f, pr, &target, &mut task_rng);
    learn(
        &mut online,
        &mut opt,
        &mut Rng::new(9),
        &frozen,
        0,
        batch,
        &mut Vec::new(),
    );
    assert!(
        trunk_params(&online) == before,
        "frozen trunk: a trunk parameter moved in the online step"
    );
    assert!(
        online.pi[2].weight != after.pi[2].weight,
        "the online step did not move the head"
    );
    // Without the option the same imitation trains the trunk.
    let unfrozen = TrainConfig {
        freeze_trunk: false,
        ..frozen.clone()
    };
    let (_, moved) = imitate_bar_from_a_dataset_into(&unfrozen, 5, net);
    assert!(
        trunk_params(&moved) != before,
        "without freeze_trunk the trunk did not move"
    );
    // Refused where it has no meaning.
    let err = TrainConfig {
        freeze_trunk: true,
        ..bar_config(Learner::Acktr)
    }
    .validate()
    .unwrap_err();
    assert!(err.contains("freeze_trunk"), "{err}");
}

/// DAgger's dataset teaching a state policy (`actor_sees_state`; the scripted expert's
/// labels for the privileged teacher): [`REPLAY_SAMPLES`] random state vectors whose label's
/// first entry is the state's entry [`STATE_BAR_ENTRY`], held in a [`DaggerDataset`] as the
/// trainer holds them (raw states, no pixels) and drawn, normalised and stepped on as
/// [`corvid_rl::trainer::Trainer`] does ([`imitate`] with the states). The error is measured
/// on fresh states. A learner that ignored the states (a pixel forward pass, or the states
/// dropped from the batch) has nothing that tells the label and stays at its variance.
fn imitate_state_bar_from_a_dataset(config: &TrainConfig, steps: usize) -> Vec<f32> {
    use corvid_rl::network::CRITIC_STATE_IN;
    let mut net = Network::new(net_config(config), config.seed);
    let Optimizer::Rmsprop(mut opt) = Optimizer::new(config, &net) else {
        panic!("the dataset's steps are RMSprop's")
    };
    let mut task_rng = Rng::new(config.seed.wrapping_mul(31) + 5);
    let random_states = |rng: &mut Rng, count: usize| -> Vec<f32> {
        (0..count * CRITIC_STATE_IN)
            .map(|_| rng.uniform(-1.0, 1.0))
            .collect()
    };
    let mut dataset = DaggerDataset::new(REPLAY_SAMPLES, KeepSteps::ALL, vec![Rng::new(0)]);
    while dataset.len() < REPLAY_SAMPLES {
        let states = random_states(&mut task_rng, BAR_BATCH);
        for st in states.chunks_exact(CRITIC_STATE_IN) {
            let label = [st[STATE_BAR_ENTRY], 0.0, 0.0, 0.0];
            dataset.push(0, &[], &[0.0; PROPRIO_IN], st, &[], label, [0.0; 4]);
        }
        dataset.end_episode(0, Rng::new(0));
    }
    // The trainer normalises the drawn states with its running normaliser; these are
    // already of unit scale.
    let mut draw = Rng::new(config.seed ^ 0xC0FFEE);
    let pr = vec![0.0; BAR_BATCH * PROPRIO_IN];
    let mut errors = Vec::with_capacity(steps);
    for _ in 0..steps {
        let b = dataset.sample(&mut draw, BAR_BATCH);
        assert!(b.pixels.is_empty());
        assert_eq!(b.states.len(), BAR_BATCH * CRITIC_STATE_IN);
        imitate(
            &mut net,
            &mut opt,
            config,
            &[],
            &b.proprio,
            &b.states,
            &b.labels,
            &[],
            config.dagger_imitation_coef,
            BAR_BATCH,
        );
        let fresh = random_states(&mut task_rng, BAR_BATCH);
        let target: Vec<f32> = fresh
            .chunks_exact(CRITIC_STATE_IN)
            .map(|st| st[STATE_BAR_ENTRY])
            .collect();
        let mut f = net.forward(&[], &pr, BAR_BATCH);
        net.critic_from_state(&mut f, &fresh);
        errors.push(bar_error(&f.mean, ACTION_DIM, &target));
    }
    errors
}

#[test]
fn dagger_replay_teaches_a_state_policy_the_bar_from_its_states_and_nothing_without_its_loss() {
    let config = TrainConfig {
        dagger_imitation_coef: 1.0,
        critic_sees_state: true,
        actor_sees_state: true,
        ..bar_config(Learner::A2c)
    };
    assert_imitation_learns(
        "dataset imitation of a state policy (RMSprop)",
        config,
        400,
        imitate_state_bar_from_a_dataset,
    );
}

#[test]
fn imitation_learns_where_the_bar_is_and_nothing_without_its_loss() {
    let config = TrainConfig {
        dagger_imitation_coef: 1.0,
        ..bar_config(Learner::Acktr)
    };
    assert_imitation_learns("ACKTR imitation", config, 100, imitate_bar);
}

// ── The reach task: real ReachDrag physics ──────────────────────────────────────────────────
//
// The arm starts as in ReachDrag-v0 (pointing straight up, the gripper's pinch point 0.36 m
// above the base, the tool and the object lying where the env put them, as distractors). A
// target is drawn into every frame as a bright 2 × 2-pixel square, up-left or up-right of
// the start (on the pinch point's circle, ±REACH_TARGET_DEG from straight up); only the image
// says which. Reward: the progress towards the target, 10·(d_{t−1} − d_t) with d = ‖p_G −
// target‖ in metres (returns stay small, as the paper's do: K-FAC's trust region covers the
// value head too, and large returns would spend it on the value); an episode of REACH_STEPS steps succeeds
// if the pinch point comes within REACH_SUCCESS_M of the target at some step. The torques come from the
// policy's first three actions through the env's own torque limits and joint damping.

use corvid_env::frame_stack::PAPER_STACK;
use corvid_env::params::{BASE_X_M, BASE_Y_M};
use corvid_env::render::Renderer;
use corvid_env::vec_env::VecEnv;
use corvid_env::ToolChoice;
use corvid_rl::gae::{gae, Transition};
use corvid_rl::normalizer::RunningNorm;

/// Parallel envs.
const REACH_ENVS: usize = 8;
/// Steps of an episode.
const REACH_STEPS: usize = 40;
/// Env steps per env per update (an episode spans several updates).
const REACH_STEPS_PER_UPDATE: usize = 10;
/// Target angle from straight up (degrees), left or right.
const REACH_TARGET_DEG: f32 = 50.0;
/// Radius of the target's circle around the base (m): the pinch point's at the start.
const REACH_RADIUS_M: f32 = 0.34;
/// Success: the pinch point within this of the target at some step (m).
const REACH_SUCCESS_M: f32 = 0.05;

fn reach_target(left: bool) -> [f32; 2] {
    let a = (90.0
        + if left {
            REACH_TARGET_DEG
        } else {
            -REACH_TARGET_DEG
        })
    .to_radians();
    [
        BASE_X_M + REACH_RADIUS_M * a.cos(),
        BASE_Y_M + REACH_RADIUS_M * a.sin(),
    ]
}

/// Distance from the start pose's pinch point (straight up from the base) to the target.
fn start_distance(target: [f32; 2]) -> f32 {
    let pinch = [BASE_X_M, BASE_Y_M + REACH_RADIUS_M];
    ((pinch[0] - target[0]).powi(2) + (pinch[1] - target[1]).powi(2)).sqrt()
}

/// Paints the target into every frame of a stacked observation.
fn draw_target(pixels: &mut [u8], target: [f32; 2], renderer: &Renderer) {
    let (cx, cy) = renderer.pixel_of(target);
    let (h, w) = IMAGE_HW;
    for frame in pixels.chunks_exact_mut(h * w * 3) {
        for y in cy.saturating_sub(1)..=cy.min(h as u32 - 1) {
            for x in cx.saturating_sub(1)..=cx.min(w as u32 - 1) {
                let at = ((y as usize) * w + x as usize) * 3;
                frame[at..at + 3].copy_from_slice(&[255, 0, 255]);
            }
        }
    }
}

/// Trains on the reach task; returns the success rate of each update's finished episodes
/// (NaN when none finished) and each update's measured KL. The actions are drawn with
/// correlated noise of `sample_rho` (0: i.i.d.), each env's noise drawn stationary at each
/// episode's start; the learner is told each action's previous noise when
/// `config.action_noise_correlation` > 0, and scores the actions as i.i.d. otherwise.
fn train_reach_with(config: &TrainConfig, updates: usize, sample_rho: f32) -> (Vec<f32>, Vec<f32>) {
    let renderer = Renderer::new(1);
    let mut noise: Vec<f32> = vec![0.0; REACH_ENVS * ACTION_DIM];
    let mut venv = VecEnv::new(
        vec![ToolChoice::Fixed(corvid_env::ToolKind::T); REACH_ENVS],
        PAPER_STACK,
    );
    let mut net = Network::new(net_config(config), config.seed);
    let mut opt = Optimizer::new(config, &net);
    let mut learn_rng = Rng::new(config.seed ^ 0xC0FFEE);
    let mut task_rng = Rng::new(config.seed.wrapping_mul(77) + 1);
    let mut closest: Vec<f32> = vec![f32::INFINITY; REACH_ENVS];
    let mut norm = RunningNorm::new(PROPRIO_IN);
    let mut patches = Vec::new();
    let (mut successes, mut kls) = (Vec::new(), Vec::new());
    let mut episode = 0u64;
    let mut obs: Vec<(Vec<u8>, Vec<f32>)> = Vec::new();
    let mut targets: Vec<[f32; 2]> = Vec::new();
    let mut dist: Vec<f32> = vec![0.0; REACH_ENVS];
    let mut t_in_episode = REACH_STEPS; // start with a reset
    for u in 0..updates {
        let n = REACH_ENVS;
        let (mut pr_all, mut act_all) = (Vec::new(), Vec::new());
        let mut prev_all: Vec<f32> = Vec::new();
        let mut passes: Vec<Forward> = Vec::new();
        let mut trans: Vec<Vec<Transition>> = vec![Vec::new(); n];
        let mut finished: Vec<bool> = Vec::new();
        for _ in 0..REACH_STEPS_PER_UPDATE {
            if t_in_episode == REACH_STEPS {
                let first = venv.reset(1000 + episode).expect("reset");
                episode += 1;
                targets = (0..n)
                    .map(|_| reach_target(task_rng.below(2) == 0))
                    .collect();
                obs = first
                    .into_iter()
                    .zip(&targets)
                    .map(|((s, _), t)| {
                        let mut p = s.pixels;
                        draw_target(&mut p, *t, &renderer);
                        (p, s.proprio)
                    })
                    .collect();
                t_in_episode = 0;
                dist = vec![f32::NAN; n];
                closest = vec![f32::INFINITY; n];
                if sample_rho > 0.0 {
                    for e in &mut noise {
                        *e = policy::standard_normal(&mut task_rng);
                    }
                }
            }
            let raw: Vec<f32> = obs.iter().flat_map(|o| o.1.iter().copied()).collect();
            norm.update(&raw);
            let px: Vec<u8> = obs.iter().flat_map(|o| o.0.iter().copied()).collect();
            let pr = norm.normalize(&raw);
            let f = net.forward(&px, &pr, n);
            let actions = if sample_rho > 0.0 {
                let (a, next) =
                    policy::sample_ar1(&f.mean, &f.std, &noise, sample_rho, &mut task_rng);
                if config.action_noise_correlation > 0.0 {
                    prev_all.extend_from_slice(&noise);
                }
                noise = next;
                a
            } else {
                policy::sample(&f.mean, &f.std, &mut task_rng)
            };
            let acts: Vec<[f32; 4]> = actions
                .chunks_exact(ACTION_DIM)
                .map(|a| [a[0], a[1], a[2], a[3]])
                .collect();
            let out = venv.step(&acts).expect("step");
            t_in_episode += 1;
            let last = t_in_episode == REACH_STEPS;
            let mut next: Vec<(Vec<u8>, Vec<f32>)> = Vec::with_capacity(n);
            for (i, o) in out.into_iter().enumerate() {
                let d = ((o.info.points.gripper[0] - targets[i][0]).powi(2)
                    + (o.info.points.gripper[1] - targets[i][1]).powi(2))
                .sqrt();
                // The env's own episode never ends within REACH_STEPS (no grasp, no success).
                let mut p = o.obs.pixels;
                draw_target(&mut p, targets[i], &renderer);
                next.push((p, o.obs.proprio));
                // The first step's progress is measured from the start pose's pinch point.
                let before = if dist[i].is_nan() {
                    start_distance(targets[i])
                } else {
                    dist[i]
                };
                dist[i] = d;
                closest[i] = closest[i].min(d);
                trans[i].push(Transition {
                    reward: 10.0 * (before - d),
                    value: f.value[i],
                    terminated: false,
                    truncated: last,
                    final_value: 0.0,
                });
                if last {
                    finished.push(closest[i] < REACH_SUCCESS_M);
                }
            }
            if last {
                // The time limit: bootstrap from the final observations' values.
                let raw: Vec<f32> = next.iter().flat_map(|o| o.1.iter().copied()).collect();
                let fpx: Vec<u8> = next.iter().flat_map(|o| o.0.iter().copied()).collect();
                let ff = net.forward(&fpx, &norm.normalize(&raw), n);
                for (i, tr) in trans.iter_mut().enumerate() {
                    tr.last_mut().unwrap().final_value = ff.value[i];
                }
            }
            obs = next;
            pr_all.extend_from_slice(&pr);
            act_all.extend_from_slice(&actions);
            passes.push(f);
        }
        // Returns, step-major like the forward passes.
        let raw: Vec<f32> = obs.iter().flat_map(|o| o.1.iter().copied()).collect();
        let lpx: Vec<u8> = obs.iter().flat_map(|o| o.0.iter().copied()).collect();
        let last_v = net.forward(&lpx, &norm.normalize(&raw), n).value;
        let steps = REACH_STEPS_PER_UPDATE;
        let (mut adv, mut ret) = (vec![0.0; n * steps], vec![0.0; n * steps]);
        for (i, tr) in trans.iter().enumerate() {
            let (a, r) = gae(tr, last_v[i], config.gamma, config.gae_lambda);
            for t in 0..steps {
                adv[t * n + i] = a[t];
                ret[t * n + i] = r[t];
            }
        }
        let batch = Batch {
            critic_state: Vec::new(),
            proprio: pr_all,
            forward: Forward::concat(passes),
            actions: act_all,
            advantages: adv,
            returns: ret,
            expert_actions: Vec::new(),
            aux_targets: Vec::new(),
            // Each env's step before, within the update (episodes reset only between updates).
            noise_links: if prev_all.is_empty() {
                Vec::new()
            } else {
                (0..n * steps)
                    .map(|k| if k < n { 0 } else { (k - n) as u32 + 1 })
                    .collect()
            },
            noise_prev: prev_all,
            // Step-major, like the trainer's rollout.
            frame_stride: Some(n),
        };
        let report = learn(
            &mut net,
            &mut opt,
            &mut learn_rng,
            config,
            u as u64,
            batch,
            &mut patches,
        );
        kls.push(report.kl);
        successes.push(if finished.is_empty() {
            f32::NAN
        } else {
            finished.iter().filter(|s| **s).count() as f32 / finished.len() as f32
        });
        if std::env::var("CORVID_TRACE_LEARNING").is_ok() && !finished.is_empty() {
            eprintln!(
                "  u {u:3} success {:.2} kl {:.2e} kl_pred {:.2e} scale {:.3} entropy {:.3}",
                successes[u], report.kl, report.kl_predicted, report.kl_scale, report.entropy
            );
        }
    }
    (successes, kls)
}

/// The reach task's settings: the paper's learner at its clip, with two guards and the
/// reference's state-independent log-std (the paper's tanh σ head saturates here; see the
/// test). Each can be changed by an environment variable to explore: `CORVID_REACH_SEED`,
/// `CORVID_REACH_CLIP` (kfac_kl_clip), `CORVID_REACH_ENTROPY` (entropy_coef),
/// `CORVID_REACH_WARMUP` (kfac_warmup_updates), and `CORVID_REACH_MEAN_START`,
/// `CORVID_REACH_NORM_ADV`, `CORVID_REACH_SIS` (state-independent log-std) and
/// `CORVID_REACH_PRE_LOGSTD` (precondition that log-std as a K-FAC block) and
/// `CORVID_REACH_BOUNDED` (project it into the paper head's σ range) and
/// `CORVID_REACH_VALUE_OWN` (the value head's own trust region) as 0 or 1.
fn reach_config(learner: Learner) -> TrainConfig {
    let var = |k: &str| std::env::var(format!("CORVID_REACH_{k}")).ok();
    let num = |k: &str, d: f32| var(k).and_then(|v| v.parse().ok()).unwrap_or(d);
    let on = |k: &str, d: bool| var(k).map(|v| v != "0").unwrap_or(d);
    TrainConfig {
        seed: num("SEED", 5.0) as u64,
        learner,
        num_steps: REACH_STEPS_PER_UPDATE,
        gamma: 0.95,
        kfac_kl_clip: num("CLIP", 0.001),
        entropy_coef: num("ENTROPY", 0.01),
        kfac_warmup_updates: num("WARMUP", 10.0) as u64,
        kfac_stat_mean_start: on("MEAN_START", true),
        normalize_advantages: on("NORM_ADV", false),
        state_independent_std: on("SIS", true),
        kfac_precondition_log_std: on("PRE_LOGSTD", true),
        log_std_bounded: on("BOUNDED", true),
        kfac_value_own_trust_region: on("VALUE_OWN", false),
        ..TrainConfig::default()
    }
}

/// ACKTR learns to reach a target that only the image shows, in the real ReachDrag physics.
/// Measured (seed 5, 480 updates, `reach_config`, beside a training run): success 0.27 in the
/// first quarter of the updates → 0.84 in the last, median real KL 1.7e-3; the untrained policy
/// (σ = 1) reaches the target in about 10 % of episodes by chance (seed 6: 0.20 → 0.85). The log-std is preconditioned
/// as its own K-FAC block and projected into [0.05, 1] (the defaults here). Left unbounded it
/// runs away at clip 0.01 (preconditioned: entropy 5.68 → 6.6, success 0.07 → 0.05; bounded:
/// 0.08 → 0.52); at clip 0.001 both variants learn (plain gradient 0.20 → 0.87, preconditioned
/// 0.12 → 0.85). With the paper's tanh σ head instead (`CORVID_REACH_SIS=0`) it fails (0.01 →
/// 0.32 at 240 updates): K-FAC collapses σ, then drives the tanh into saturation at σ_max,
/// where its gradient and Fisher vanish (entropy → 5.6 and stays). Without the guards
/// (`CORVID_REACH_WARMUP=0 CORVID_REACH_MEAN_START=0`) the first steps overshoot (real KL 0.2
/// at update 3, 440× the target). `docs/LEARNER_NOTES.md` has the tables. About 100 s alone on
/// 2 cores (190 s beside a training run).
#[test]
fn acktr_exact_learns_to_reach_a_target_drawn_in_the_image() {
    let num = |k: &str, d: f32| {
        std::env::var(format!("CORVID_REACH_{k}"))
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(d)
    };
    // CORVID_REACH_RHO draws the actions with correlated noise; CORVID_REACH_SCORE_IID=1 has
    // the learner score them as i.i.d. (to compare the two scores on a sequential task).
    let rho = num("RHO", 0.0);
    let scored_iid = num("SCORE_IID", 0.0) > 0.0;
    let config = TrainConfig {
        action_noise_correlation: if scored_iid { 0.0 } else { rho },
        kfac_sequence_fisher: rho > 0.0 && !scored_iid && num("SEQUENCE_FISHER", 0.0) > 0.0,
        // CORVID_REACH_A2C=1: the same task with A2C (RMSprop, no Fisher), to explore.
        ..reach_config(if num("A2C", 0.0) > 0.0 {
            Learner::A2c
        } else {
            Learner::Acktr
        })
    };
    let (succ, kls) = train_reach_with(&config, num("UPDATES", 480.0) as usize, rho);
    let done: Vec<f32> = succ.iter().copied().filter(|s| s.is_finite()).collect();
    let k = done.len() / 4;
    let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len() as f32;
    let (first, last) = (mean(&done[..k]), mean(&done[done.len() - k..]));
    eprintln!("reach, ACKTR exact: success {first:.2} (first quarter) -> {last:.2} (last quarter); median KL {:.2e}", median(&kls));
    assert!(
        last > 0.8,
        "success {last:.2} in the last quarter (first {first:.2})"
    );
}
