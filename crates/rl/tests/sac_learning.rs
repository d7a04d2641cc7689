//! SAC's learning tests (`learner = "sac"`, [`corvid_rl::sac`]): small tasks that the right
//! learner solves through the very gradient step the trainer runs ([`Sac::step`]) on the
//! state policy's network, each beside a control that must fail, so that the test can.
//!
//! - **The state bar** (as in `learning.rs`): a one-step bandit whose answer is one entry of
//!   the state, reward −(a₀ − s₁₀)². The critics must learn the reward's shape in a₀ and the
//!   actor must follow their gradient; blind (the entry replaced by noise), nothing can.
//! - **The line**: a point x on a line moved by 0.1·a₀ per step, reward 1 only on reaching
//!   x ≥ 0.3 (the episode then terminates), nothing before, truncated after 30 steps. The
//!   reward reaches the start states only through the critics' bootstrap, γ·min Qₜ(s′, a′):
//!   with γ = 0 (a critic that does not bootstrap) the policy learns nothing away from the goal.
//! - **The insertion bar**: the state bar whose answer is the handle's offset along the tool's
//!   axis (× 10), a product of the state's entries (the handle less the pinch, and the tool's
//!   cos, sin), which `state_insertion_features` gives the network as one input. With the
//!   features SAC learns it; from the plain state vector, in as many rounds, it does not.

use std::f32::consts::PI;

use corvid_env::rng::Rng;
use corvid_env::STATE_DIM;
use corvid_rl::network::{Network, ACTION_DIM, PROPRIO_IN};
use corvid_rl::policy;
use corvid_rl::sac::{Sac, StateTeacher};
use corvid_rl::state_input::{insertion_features, StateNorm};
use corvid_rl::trainer::{Learner, TrainConfig};

/// The seed of a test: `default`, or `CORVID_LEARNING_SEED` to check the margins on others.
fn test_seed(default: u64) -> u64 {
    std::env::var("CORVID_LEARNING_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

/// A small SAC: the trainer's defaults but narrow critics, a small batch and a faster rate.
fn config(gamma: f32) -> TrainConfig {
    TrainConfig {
        seed: test_seed(3),
        learner: Learner::Sac,
        critic_sees_state: true,
        actor_sees_state: true,
        gamma,
        sac_hidden: 64,
        sac_batch: 128,
        sac_lr: 1e-3,
        sac_buffer_capacity: 20_000,
        ..TrainConfig::default()
    }
}

fn sac_for(config: &TrainConfig) -> (Network, Sac) {
    config.validate().expect("a valid SAC config");
    let net = Network::new(config.net_config(), config.seed);
    let sac = Sac::new(config.sac_config(), &net, config.seed);
    (net, sac)
}

/// The policy's means and σ at the normalised state inputs `s` `[n, state_in]` (most tasks
/// pass their states unnormalised: they are already of unit scale).
fn policy_at(net: &Network, s: &[f32]) -> (Vec<f32>, Vec<f32>) {
    let n = s.len() / net.config.state_in();
    let mut f = net.forward(&[], &vec![0.0; n * PROPRIO_IN], n);
    net.critic_from_state(&mut f, s);
    (f.mean, f.std)
}

const BAR_ENTRY: usize = 10;

/// The state bar: `iterations` rounds of 32 fresh one-step episodes and one gradient step.
/// Returns the mean reward of the mean action over 256 fresh states at the end.
fn train_state_bar(config: &TrainConfig, iterations: usize, informative: bool) -> f32 {
    let (mut net, mut sac) = sac_for(config);
    let norm = StateNorm::new(false);
    let mut rng = Rng::new(config.seed ^ 0xC0FFEE);
    let mut task = Rng::new(config.seed.wrapping_mul(31) + 5);
    let draw = |task: &mut Rng, n: usize, informative: bool| {
        let mut s: Vec<f32> = (0..n * STATE_DIM)
            .map(|_| task.uniform(-1.0, 1.0))
            .collect();
        let target: Vec<f32> = (0..n).map(|b| s[b * STATE_DIM + BAR_ENTRY]).collect();
        if !informative {
            for b in 0..n {
                s[b * STATE_DIM + BAR_ENTRY] = task.uniform(-1.0, 1.0);
            }
        }
        (s, target)
    };
    for _ in 0..iterations {
        let (s, target) = draw(&mut task, 32, informative);
        let (mean, std) = policy_at(&net, &s);
        let a = policy::sample(&mean, &std, &mut task);
        for b in 0..32 {
            let st = &s[b * STATE_DIM..(b + 1) * STATE_DIM];
            let act = &a[b * ACTION_DIM..(b + 1) * ACTION_DIM];
            let r = -(act[0].clamp(-1.0, 1.0) - target[b]).powi(2);
            sac.replay.push(st, act, r, st, true);
        }
        sac.step(&mut net, &norm, &mut rng);
    }
    let (s, target) = draw(&mut task, 256, informative);
    let (mean, _) = policy_at(&net, &s);
    (0..256)
        .map(|b| -(mean[b * ACTION_DIM] - target[b]).powi(2))
        .sum::<f32>()
        / 256.0
}

/// SAC learns the state bar from the state, and nothing when the target's entry is noise.
/// Measured (400 rounds, ≈ 2 s): see the assertion messages' figures in the notes.
#[test]
fn sac_learns_the_state_bar_and_nothing_blind() {
    let cfg = config(0.99);
    let seeing = train_state_bar(&cfg, 400, true);
    let blind = train_state_bar(&cfg, 400, false);
    eprintln!("SAC state bar: seeing {seeing:.3}, blind {blind:.3}");
    assert!(
        seeing > -0.03,
        "SAC did not learn the state bar: {seeing:.3}"
    );
    assert!(
        blind < -0.25,
        "the blind control scored {blind:.3}: the test cannot fail"
    );
}

/// The insertion bar: `iterations` rounds of 32 fresh one-step episodes and one gradient
/// step, the normaliser updated on each round's states as the trainer's is. A state has the
/// pinch in [0.3, 0.7]² m, the handle within 10 cm of it, a uniform tool angle, the other
/// entries uniform in ±1; the answer is 10 × the handle's offset along the tool's axis.
/// Returns the mean reward of the mean action over 256 fresh states at the end.
fn train_insertion_bar(config: &TrainConfig, iterations: usize) -> f32 {
    let (mut net, mut sac) = sac_for(config);
    let mut norm = StateNorm::new(config.state_insertion_features);
    let mut rng = Rng::new(config.seed ^ 0xC0FFEE);
    let mut task = Rng::new(config.seed.wrapping_mul(31) + 7);
    let draw = |task: &mut Rng, n: usize| {
        let mut s: Vec<f32> = (0..n * STATE_DIM)
            .map(|_| task.uniform(-1.0, 1.0))
            .collect();
        let mut target = Vec::with_capacity(n);
        for row in s.chunks_exact_mut(STATE_DIM) {
            let (px, py) = (task.uniform(0.3, 0.7), task.uniform(0.3, 0.7));
            let (r, phi) = (0.1 * task.unit().sqrt(), task.uniform(-PI, PI));
            let theta = task.uniform(-PI, PI);
            (row[8], row[9]) = (px, py);
            (row[17], row[18]) = (px + r * phi.cos(), py + r * phi.sin());
            (row[12], row[13]) = (theta.cos(), theta.sin());
            let v: &[f32; STATE_DIM] = (&*row).try_into().unwrap();
            target.push((10.0 * insertion_features(v)[0]).clamp(-1.0, 1.0));
        }
        (s, target)
    };
    for _ in 0..iterations {
        let (s, target) = draw(&mut task, 32);
        norm.update(&s);
        let (mean, std) = policy_at(&net, &norm.normalize(&s));
        let a = policy::sample(&mean, &std, &mut task);
        for b in 0..32 {
            let st = &s[b * STATE_DIM..(b + 1) * STATE_DIM];
            let act = &a[b * ACTION_DIM..(b + 1) * ACTION_DIM];
            let r = -(act[0].clamp(-1.0, 1.0) - target[b]).powi(2);
            sac.replay.push(st, act, r, st, true);
        }
        sac.step(&mut net, &norm, &mut rng);
    }
    let (s, target) = draw(&mut task, 256);
    let (mean, _) = policy_at(&net, &norm.normalize(&s));
    (0..256)
        .map(|b| -(mean[b * ACTION_DIM] - target[b]).powi(2))
        .sum::<f32>()
        / 256.0
}

/// SAC reads `state_insertion_features` (through the trainer's normaliser, its actor and its
/// critics) and learns the insertion bar with them; without them it does not in as many
/// rounds. Measured (800 rounds, seed 3): with the features −0.016, plain −0.277 (with
/// 400 rounds, a slightly different draw: −0.073 and −0.259).
#[test]
fn sac_learns_the_insertion_bar_from_the_features_and_not_from_the_plain_state() {
    let plain_cfg = config(0.99);
    let cfg = TrainConfig {
        state_insertion_features: true,
        ..plain_cfg.clone()
    };
    let with = train_insertion_bar(&cfg, 800);
    let plain = train_insertion_bar(&plain_cfg, 800);
    eprintln!("SAC insertion bar: with the features {with:.3}, plain state {plain:.3}");
    assert!(
        with > -0.05,
        "SAC did not learn the insertion bar from the features: {with:.3}"
    );
    assert!(
        plain < -0.1,
        "the plain-state control scored {plain:.3}: the test cannot fail"
    );
}

/// The line's settings.
const LINE_GOAL: f32 = 0.3;
const LINE_SPEED: f32 = 0.1;
const LINE_HORIZON: usize = 30;
const LINE_ENVS: usize = 16;

fn line_state(x: f32, t: usize) -> [f32; STATE_DIM] {
    let mut s = [0.0; STATE_DIM];
    s[0] = x / LINE_GOAL;
    s[1] = t as f32 / LINE_HORIZON as f32;
    s
}

fn line_start(task: &mut Rng) -> f32 {
    task.uniform(-0.3, 0.0)
}

/// The line: `iterations` rounds of one step in each of 16 envs and one gradient step.
/// Returns (share of 32 fresh starts that reach the goal, mean steps they take) with mean
/// actions.
fn train_line(config: &TrainConfig, iterations: usize) -> (f32, f32) {
    let (mut net, mut sac) = sac_for(config);
    let norm = StateNorm::new(false);
    let mut rng = Rng::new(config.seed ^ 0xC0FFEE);
    let mut task = Rng::new(config.seed.wrapping_mul(17) + 1);
    let mut x: Vec<f32> = (0..LINE_ENVS).map(|_| line_start(&mut task)).collect();
    let mut t = [0usize; LINE_ENVS];
    for _ in 0..iterations {
        let s: Vec<f32> = (0..LINE_ENVS)
            .flat_map(|i| line_state(x[i], t[i]))
            .collect();
        let (mean, std) = policy_at(&net, &s);
        let a = policy::sample(&mean, &std, &mut task);
        for i in 0..LINE_ENVS {
            let act = &a[i * ACTION_DIM..(i + 1) * ACTION_DIM];
            let next_x = (x[i] + LINE_SPEED * act[0].clamp(-1.0, 1.0)).clamp(-1.0, 1.0);
            let reached = next_x >= LINE_GOAL;
            let next = line_state(next_x, t[i] + 1);
            let r = if reached { 1.0 } else { 0.0 };
            sac.replay.push(
                &s[i * STATE_DIM..(i + 1) * STATE_DIM],
                act,
                r,
                &next,
                reached,
            );
            if reached || t[i] + 1 >= LINE_HORIZON {
                x[i] = line_start(&mut task);
                t[i] = 0;
            } else {
                x[i] = next_x;
                t[i] += 1;
            }
        }
        if sac.replay.len() >= 500 {
            sac.step(&mut net, &norm, &mut rng);
        }
    }
    let (mut reached, mut steps) = (0, 0);
    for _ in 0..32 {
        let mut x = line_start(&mut task);
        for k in 0..LINE_HORIZON {
            let (mean, _) = policy_at(&net, &line_state(x, k));
            x = (x + LINE_SPEED * mean[0]).clamp(-1.0, 1.0);
            if x >= LINE_GOAL {
                reached += 1;
                steps += k + 1;
                break;
            }
        }
    }
    (reached as f32 / 32.0, steps as f32 / reached.max(1) as f32)
}

/// SAC learns the line's delayed reward through its critics' bootstrap: with γ = 0.99 every
/// fresh start reaches the goal with mean actions; with γ = 0 (the same learner whose target
/// does not bootstrap) few do. Measured (seed 3, 1,500 rounds): γ 0.99 reaches 1.00 of the
/// starts in 4.8 steps (the fastest is 3–6); γ 0 reaches 0.00. With the paper's soft target
/// (`sac_backup_entropy = true`, α from 0.1) the policy first learns to go right, then, as
/// the soft Q's entropy bonus for staying alive (α·H per step, H ≈ 5.7 nats at σ 1) outgrows
/// the goal's reward of 1, turns away from the goal at ≈ 1,000 gradient steps and reaches
/// 0.00: why SAC here leaves the entropy out of the critics' target by default.
#[test]
fn sac_learns_a_delayed_reward_through_its_bootstrap_and_not_without_it() {
    let (right, right_steps) = train_line(&config(0.99), 1500);
    let (myopic, myopic_steps) = train_line(&config(0.0), 1500);
    eprintln!(
        "SAC line: γ 0.99 reaches {right:.2} in {right_steps:.1} steps; γ 0 reaches {myopic:.2} in {myopic_steps:.1}"
    );
    assert!(
        right >= 0.95,
        "SAC did not learn the line: {right:.2} of the starts reach the goal"
    );
    assert!(
        myopic <= 0.5,
        "the control without the bootstrap reached {myopic:.2}: the test cannot fail"
    );
}

/// The far line: the line's task with the goal at x ≥ [`FAR_GOAL`] (from starts in
/// [−0.3, 0], at most 0.1 a step, 30 steps), and a gate: x moves only on steps whose a₁ lies
/// within [`FAR_GATE`] of 0.5 (a combination the policy's noise hits on ≈ 8 % of its steps at
/// σ 1), so the goal needs at least 10 such steps in 30 — which the noise alone never takes.
/// `demos` successful episodes of a demonstrator that pushes right through the gate
/// (a = (1, 0.5, 0, 0)) are in SAC's demonstration buffer.
const FAR_GOAL: f32 = 1.2;
const FAR_GATE: f32 = 0.1;

fn far_state(x: f32, t: usize) -> [f32; STATE_DIM] {
    let mut s = [0.0; STATE_DIM];
    s[0] = x / FAR_GOAL;
    s[1] = t as f32 / LINE_HORIZON as f32;
    s
}

/// One step of the far line from `x` with action `a`: (next x, reached).
fn far_step(x: f32, a: &[f32]) -> (f32, bool) {
    if (a[1] - 0.5).abs() > FAR_GATE {
        return (x, false);
    }
    let next = (x + LINE_SPEED * a[0].clamp(-1.0, 1.0)).clamp(-2.0, 2.0);
    (next, next >= FAR_GOAL)
}

/// SAC on the far line, `iterations` rounds of one step in 16 envs and one gradient step,
/// with `demos` demonstration episodes. Returns (share of 32 fresh starts that reach the goal
/// with mean actions, the share of the training episodes that reached it).
fn train_far_line(config: &TrainConfig, iterations: usize, demos: usize) -> (f32, f32) {
    train_far_line_taught(config, iterations, demos, None)
}

/// [`train_far_line`] with a state teacher for SAC's relabelled cloning
/// ([`Sac::step_with_teacher`]).
fn train_far_line_taught(
    config: &TrainConfig,
    iterations: usize,
    demos: usize,
    teacher: Option<StateTeacher>,
) -> (f32, f32) {
    let (mut net, mut sac) = sac_for(config);
    let norm = StateNorm::new(false);
    let mut rng = Rng::new(config.seed ^ 0xC0FFEE);
    let mut task = Rng::new(config.seed.wrapping_mul(17) + 1);
    for _ in 0..demos {
        let mut x = line_start(&mut task);
        for t in 0..LINE_HORIZON {
            let act = [1.0, 0.5, 0.0, 0.0];
            let (next, reached) = far_step(x, &act);
            let r = if reached { 1.0 } else { 0.0 };
            sac.demos
                .push(&far_state(x, t), &act, r, &far_state(next, t + 1), reached);
            if reached {
                break;
            }
            x = next;
        }
    }
    let mut x: Vec<f32> = (0..LINE_ENVS).map(|_| line_start(&mut task)).collect();
    let mut t = [0usize; LINE_ENVS];
    let (mut episodes, mut reached_in_training) = (0, 0);
    for _ in 0..iterations {
        let s: Vec<f32> = (0..LINE_ENVS).flat_map(|i| far_state(x[i], t[i])).collect();
        let (mean, std) = policy_at(&net, &s);
        let a = policy::sample(&mean, &std, &mut task);
        for i in 0..LINE_ENVS {
            let act = &a[i * ACTION_DIM..(i + 1) * ACTION_DIM];
            let (next_x, reached) = far_step(x[i], act);
            let r = if reached { 1.0 } else { 0.0 };
            let next = far_state(next_x, t[i] + 1);
            sac.replay.push(
                &s[i * STATE_DIM..(i + 1) * STATE_DIM],
                act,
                r,
                &next,
                reached,
            );
            if reached || t[i] + 1 >= LINE_HORIZON {
                episodes += 1;
                reached_in_training += reached as usize;
                x[i] = line_start(&mut task);
                t[i] = 0;
            } else {
                x[i] = next_x;
                t[i] += 1;
            }
        }
        if sac.replay.len() >= 500 {
            sac.step_with_teacher(&mut net, &norm, &mut rng, teacher);
        }
    }
    let mut reached = 0;
    for _ in 0..32 {
        let mut x = line_start(&mut task);
        for k in 0..LINE_HORIZON {
            let (mean, _) = policy_at(&net, &far_state(x, k));
            let (next, hit) = far_step(x, &mean[..ACTION_DIM]);
            x = next;
            if hit {
                reached += 1;
                break;
            }
        }
    }
    (
        reached as f32 / 32.0,
        reached_in_training as f32 / episodes.max(1) as f32,
    )
}

/// Demonstrations with the Q-filtered behaviour-cloning term (`sac_demo_episodes`,
/// `sac_bc_coef`) solve a task whose reward the policy's own exploration does not find: the
/// far line. Without demonstrations the same learner reaches the goal from few or none of
/// the starts. Measured (seed 3, 1,500 rounds): see the assertions' figures in the notes.
#[test]
fn sac_demonstrations_solve_a_task_its_exploration_does_not() {
    let with = TrainConfig {
        sac_demo_episodes: 1, // the trainer's own demonstrations are not used here
        sac_demo_batch: 32,
        sac_bc_coef: 1.0,
        ..config(0.99)
    };
    let (solved, _) = train_far_line(&with, 1500, 20);
    let (alone, found) = train_far_line(&config(0.99), 1500, 0);
    eprintln!(
        "SAC far line: with demonstrations {solved:.2} of the starts reach the goal; without {alone:.2} (its training episodes reached it {found:.4})"
    );
    assert!(
        solved >= 0.95,
        "SAC with demonstrations did not learn the far line: {solved:.2}"
    );
    assert!(
        alone <= 0.25,
        "SAC without demonstrations reached {alone:.2}: the task is not hard to explore"
    );
}

/// SAC's relabelled cloning (`sac_bc_relabel_coef`: a teacher's labels on the replay buffer's
/// own states, DAgger inside SAC) solves the far line with no demonstration at all, where the
/// same learner alone does not; a teacher that labels no state leaves the run exactly as it
/// is without one (it draws no random numbers). Measured (seed 3, 1,500 rounds): see the
/// assertions' figures in the notes.
#[test]
fn sac_relabelled_cloning_on_its_own_states_solves_the_far_line() {
    let taught = TrainConfig {
        sac_bc_relabel_coef: 1.0,
        ..config(0.99)
    };
    let right = |_: &[f32; STATE_DIM]| Some([1.0, 0.5, 0.0, 0.0]);
    let silent = |_: &[f32; STATE_DIM]| None;
    let (solved, _) = train_far_line_taught(&taught, 1500, 0, Some(&right));
    let (unlabelled, found) = train_far_line_taught(&taught, 1500, 0, Some(&silent));
    let (alone, alone_found) = train_far_line(&config(0.99), 1500, 0);
    eprintln!(
        "SAC far line, relabelled: with the teacher {solved:.2} of the starts reach the goal; with a teacher of no state {unlabelled:.2} (training {found:.4}); alone {alone:.2}"
    );
    assert!(
        solved >= 0.95,
        "SAC with the teacher's labels did not learn the far line: {solved:.2}"
    );
    assert!(
        unlabelled <= 0.25,
        "SAC with a teacher of no state reached {unlabelled:.2}: the test cannot fail"
    );
    assert_eq!(
        (unlabelled, found),
        (alone, alone_found),
        "a teacher that labels nothing changed the run"
    );
}

/// The relabelling teacher reads the replay batch's own raw states (not the normalised ones
/// the networks see, not the demonstrations'), and the step reports the share it labelled.
#[test]
fn the_relabelling_teacher_reads_the_replay_batchs_raw_states() {
    let cfg = TrainConfig {
        sac_bc_relabel_coef: 1.0,
        sac_batch: 16,
        ..config(0.99)
    };
    let (mut net, mut sac) = sac_for(&cfg);
    let mut norm = StateNorm::new(false);
    let mut task = Rng::new(9);
    let rows: Vec<[f32; STATE_DIM]> = (0..40)
        .map(|k| {
            let mut s = [0.0; STATE_DIM];
            for v in s.iter_mut() {
                *v = 5.0 + task.uniform(-1.0, 1.0);
            }
            s[0] = k as f32;
            s
        })
        .collect();
    for s in &rows {
        norm.update(s);
        sac.replay.push(s, &[0.0; ACTION_DIM], 0.0, s, false);
    }
    let demo = [-100.0; STATE_DIM];
    sac.demos.push(&demo, &[0.0; ACTION_DIM], 0.0, &demo, false);
    let seen = std::sync::Mutex::new(Vec::new());
    let teacher = |s: &[f32; STATE_DIM]| {
        seen.lock().unwrap().push(*s);
        (s[0] < 20.0).then_some([1.0, 0.0, 0.0, 0.0])
    };
    let mut rng = Rng::new(1);
    let report = sac
        .step_with_teacher(&mut net, &norm, &mut rng, Some(&teacher))
        .expect("a step on a filled buffer");
    let seen = seen.into_inner().unwrap();
    assert_eq!(seen.len(), 16, "one question per replay row of the batch");
    assert!(
        seen.iter().all(|s| rows.contains(s)),
        "a state not in the buffer"
    );
    let labelled = seen.iter().filter(|s| s[0] < 20.0).count();
    assert!(labelled > 0 && labelled < 16, "{labelled}");
    assert_eq!(report.relabel_share, labelled as f32 / 16.0);
    assert!(report.relabel_mse.is_finite());
}

/// The relabelled cloning through a perception's error (`sac_bc_relabel_true_state`): the
/// replay holds true states and, beside them, the rows the actor read, whose entry
/// [`BAR_ENTRY`] carries an error N(0, 0.6²); the teacher's label is that entry of the true
/// state. Rewards are 0, so the Q step has nothing to teach. Cloning from the actor's rows is
/// a regression with errors in its input: its fitted response to the entry is attenuated to
/// Var(x) / (Var(x) + 0.36) ≈ 0.48 (x uniform in ±1). Reading the true rows for the cloning
/// alone, the actor's response is the label's own slope, 1. Returns the slope of μ₀ against
/// the entry, the policy read on true states.
fn cloning_slope_through_noise(reads_truth: bool, steps: usize) -> f32 {
    let cfg = TrainConfig {
        sac_bc_relabel_coef: 1.0,
        ..config(0.99)
    };
    let net_config = cfg.net_config();
    let mut net = Network::new(net_config, cfg.seed);
    let sac_config = corvid_rl::sac::SacConfig {
        relabel_reads_truth: reads_truth,
        ..cfg.sac_config()
    };
    let mut sac = Sac::new(sac_config, &net, cfg.seed);
    let norm = StateNorm::new(false);
    let mut task = Rng::new(cfg.seed.wrapping_mul(31) + 5);
    let state =
        |task: &mut Rng| -> Vec<f32> { (0..STATE_DIM).map(|_| task.uniform(-1.0, 1.0)).collect() };
    for _ in 0..4_000 {
        let s = state(&mut task);
        let mut seen = s.clone();
        seen[BAR_ENTRY] += 0.6 * policy::standard_normal(&mut task);
        sac.replay
            .push_perceived(&s, &[0.0; ACTION_DIM], 0.0, &s, true, &seen, &seen);
    }
    let teacher = |s: &[f32; STATE_DIM]| Some([s[BAR_ENTRY], 0.0, 0.0, 0.0]);
    let mut rng = Rng::new(cfg.seed ^ 0xC0FFEE);
    for _ in 0..steps {
        sac.step_with_teacher(&mut net, &norm, &mut rng, Some(&teacher));
    }
    let probe: Vec<Vec<f32>> = (0..512).map(|_| state(&mut task)).collect();
    let (mean, _) = policy_at(&net, &probe.concat());
    let x: Vec<f32> = probe.iter().map(|s| s[BAR_ENTRY]).collect();
    let mu: Vec<f32> = (0..512).map(|b| mean[b * ACTION_DIM]).collect();
    let avg = |v: &[f32]| v.iter().sum::<f32>() / v.len() as f32;
    let (mx, mm) = (avg(&x), avg(&mu));
    let cov: f32 = x.iter().zip(&mu).map(|(a, b)| (a - mx) * (b - mm)).sum();
    let var: f32 = x.iter().map(|a| (a - mx).powi(2)).sum();
    cov / var
}

/// Cloning on the actor's noisy rows attenuates the response (≈ 0.48); the same cloning on
/// the true rows does not (≈ 1). The option is refused where it has nothing to do.
#[test]
fn the_relabelled_cloning_on_the_true_rows_is_not_attenuated_by_the_actors_noise() {
    let steps = 600;
    let truth = cloning_slope_through_noise(true, steps);
    let seen = cloning_slope_through_noise(false, steps);
    eprintln!("cloning's slope against the entry: true rows {truth:.3}, the actor's rows {seen:.3} (attenuation predicts 0.48)");
    assert!(
        truth > 0.85 && truth < 1.15,
        "the cloning on the true rows fitted a slope of {truth:.3}, not ≈ 1"
    );
    assert!(
        seen < 0.7 && seen > 0.3,
        "the cloning on the actor's rows fitted {seen:.3}, not the attenuated ≈ 0.48: the test cannot tell the options apart"
    );
    for (cfg, what) in [
        (
            TrainConfig {
                sac_bc_relabel_true_state: true,
                sac_bc_relabel_coef: 1.0,
                ..config(0.99)
            },
            "the true state already",
        ),
        (
            TrainConfig {
                sac_bc_relabel_true_state: true,
                ..config(0.99)
            },
            "sac_bc_relabel_coef > 0",
        ),
    ] {
        let err = cfg.validate().unwrap_err();
        assert!(
            err.contains("sac_bc_relabel_true_state") && err.contains(what),
            "{err}"
        );
    }
}
