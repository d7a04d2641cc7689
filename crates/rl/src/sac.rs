//! Soft actor-critic (Haarnoja et al. 2018, "Soft Actor-Critic Algorithms and Applications"),
//! for a state policy (`actor_sees_state`): not the paper's learner, a fourth beside ACKTR, A2C
//! and PPO, for the privileged teacher of issue 12. The on-policy learners learnt the teacher's
//! approach and grasp at one pace per env step whatever their settings (LEARNER_NOTES, sessions
//! 16–17); an off-policy learner reuses each env step many times from a replay buffer.
//!
//! The parts, each as in the paper's second version unless said:
//! - the actor is the run's own [`Network`] policy head (the state policy the rest of Corvid
//!   evaluates, hands to DAgger and checkpoints): a Gaussian with its mean in [−1, 1] (the
//!   head's tanh) and σ in [STD_MIN, STD_MAX]. *Not* the paper's tanh-squashed sample: the env
//!   clips the sampled action to [−1, 1], the critics score the sample itself (their gradient
//!   is then flat beyond ±1, where the clipped actions are alike), and log π is the Gaussian's;
//! - twin critics Q₁, Q₂ (MLPs, state ⊕ action → ReLU hidden layers → 1) and their Polyak
//!   targets (τ); the critics' target is r·scale + γ·(1 − terminated)·(min Qₜ(s′, a′) − α log π(a′|s′)),
//!   a′ drawn from the current policy; a truncated episode bootstraps from its final state;
//! - the actor minimises mean(α log π(a|s) − min Q(s, a)) through the reparameterised sample
//!   a = μ + σ·ε (∂/∂μ = −∂Q/∂a, ∂/∂σ = −ε·∂Q/∂a − α/σ);
//! - α is tuned automatically towards a target entropy (default −dim A = −4): the loss
//!   −log α · mean(log π + H̄);
//! - Adam for the critics, the actor and log α; the replay buffer is a FIFO ring of raw
//!   (unnormalised) transitions, normalised with the run's state normaliser when sampled.

use corvid_env::rng::Rng;
use corvid_env::scene_noise::{SceneError, SCENE_ERROR_DIM};
use corvid_env::STATE_DIM;

use crate::layers::Linear;
use crate::network::{Network, ACTION_DIM, CRITIC_STATE_IN, PROPRIO_IN};
use crate::policy;
use crate::state_input::StateNorm;

/// Width of a critic's input: the normalised state and the action (without
/// [`crate::network::NetConfig::state_features`]; with them the state part is
/// [`crate::network::NetConfig::state_in`] wide).
pub const Q_IN: usize = CRITIC_STATE_IN + ACTION_DIM;

/// SAC's settings (the trainer's `sac_*` fields).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SacConfig {
    /// Discount per decision.
    pub gamma: f32,
    /// Polyak rate of the target critics.
    pub tau: f32,
    /// Adam's learning rate, for the critics, the actor and log α.
    pub lr: f32,
    /// Transitions per gradient step.
    pub batch: usize,
    /// Units of each of the critics' two hidden layers.
    pub hidden: usize,
    /// Target entropy of the policy (nats); the paper's −dim A by default.
    pub target_entropy: f32,
    /// α at the start.
    pub init_alpha: f32,
    /// The env's rewards are multiplied by this in the critics' target.
    pub reward_scale: f32,
    /// Transitions the replay buffer holds (the oldest go first).
    pub capacity: usize,
    /// The critics' target includes the next state's entropy bonus −α log π(a′|s′) (the
    /// paper's soft Q). Off, the critics learn the plain return of the current policy and the
    /// entropy enters only the actor's loss (jaxrl's `backup_entropy = False`): in a task that
    /// ends on success, the soft Q pays the policy α·H per step for staying alive, which can
    /// outweigh the success itself (the line task in `tests/sac_learning.rs`).
    pub backup_entropy: bool,
    /// Demonstration transitions ([`Sac::demos`]) drawn into each gradient step, beside
    /// `batch` from the replay buffer: into the critics' batch, and into the actor's
    /// behaviour-cloning term (0 = none).
    pub demo_batch: usize,
    /// Weight of the behaviour-cloning term (0 = off): the actor's loss gains
    /// `bc_coef · mean over the demonstrations of 1[Q(s, a_E) > Q(s, μ(s))]·‖μ(s) − a_E‖²`
    /// (Q the minimum of the twin critics). An absolute weight, not one relative to the
    /// critics' scale as TD3+BC's: while the policy finds no reward, Q is near 0 everywhere
    /// and a relative weight would switch the term off exactly when it is needed (the far
    /// line in `tests/sac_learning.rs`).
    pub bc_coef: f32,
    /// The behaviour-cloning term counts only the demonstrations whose expert action the
    /// critics rate above the policy's mean (Nair et al.'s Q-filter); off, all of them.
    pub bc_q_filter: bool,
    /// Weight of the cloning on the replay buffer's own states towards a state teacher's
    /// labels ([`Sac::step_with_teacher`]; 0 = off): the actor's loss gains
    /// `relabel_coef · mean over the batch's states that the teacher labels of ‖μ(s) − a_T(s)‖²`.
    /// DAgger's relabelling inside SAC: the labels are on the states the policy reaches, not
    /// only on the demonstrations' (whose states a learned policy drifts away from).
    pub relabel_coef: f32,
    /// The relabelled cloning reads the true state rows, not the actor's (perceived or noised)
    /// ones: a second actor pass on the replay batch's true rows carries that term alone,
    /// while the Q step and the α step still read what the actor saw. Off (the default), the
    /// cloning fits the teacher's labels from the actor's rows — a regression with errors in
    /// its inputs, whose fitted response is attenuated. Without an actor that reads other
    /// rows than the critics it changes nothing.
    pub relabel_reads_truth: bool,
}

impl Default for SacConfig {
    fn default() -> Self {
        SacConfig {
            gamma: 0.99,
            tau: 0.005,
            lr: 3e-4,
            batch: 256,
            hidden: 256,
            target_entropy: -(ACTION_DIM as f32),
            init_alpha: 0.1,
            reward_scale: 1.0,
            capacity: 200_000,
            backup_entropy: false,
            demo_batch: 0,
            bc_coef: 0.0,
            bc_q_filter: true,
            relabel_coef: 0.0,
            relabel_reads_truth: false,
        }
    }
}

/// Adam (Kingma & Ba 2015) over named parameters, β = (0.9, 0.999), ε = 1e-8, no clipping.
#[derive(Debug, Clone, PartialEq)]
pub struct Adam {
    /// Learning rate.
    pub lr: f32,
    /// Steps taken (for the bias corrections).
    pub t: u64,
    /// First moments by parameter name.
    pub m: Vec<(String, Vec<f32>)>,
    /// Second moments by parameter name.
    pub v: Vec<(String, Vec<f32>)>,
}

const ADAM_B1: f32 = 0.9;
const ADAM_B2: f32 = 0.999;
const ADAM_EPS: f32 = 1e-8;

impl Adam {
    /// Fresh moments for parameters of these names and lengths.
    pub fn new(lr: f32, params: &[(String, usize)]) -> Adam {
        let zeros = || {
            params
                .iter()
                .map(|(n, l)| (n.clone(), vec![0.0; *l]))
                .collect()
        };
        Adam {
            lr,
            t: 0,
            m: zeros(),
            v: zeros(),
        }
    }

    /// One step on `grads` (by name; names it does not hold are skipped); `apply(name,
    /// delta)` adds `delta` to the named parameter.
    pub fn step(&mut self, grads: &[(String, Vec<f32>)], mut apply: impl FnMut(&str, &[f32])) {
        self.t += 1;
        let c1 = 1.0 - ADAM_B1.powi(self.t.min(i32::MAX as u64) as i32);
        let c2 = 1.0 - ADAM_B2.powi(self.t.min(i32::MAX as u64) as i32);
        for (name, g) in grads {
            let Some(k) = self.m.iter().position(|(n, _)| n == name) else {
                continue;
            };
            let (m, v) = (&mut self.m[k].1, &mut self.v[k].1);
            let delta: Vec<f32> = g
                .iter()
                .zip(m.iter_mut().zip(v.iter_mut()))
                .map(|(g, (m, v))| {
                    *m = ADAM_B1 * *m + (1.0 - ADAM_B1) * g;
                    *v = ADAM_B2 * *v + (1.0 - ADAM_B2) * g * g;
                    -self.lr * (*m / c1) / ((*v / c2).sqrt() + ADAM_EPS)
                })
                .collect();
            apply(name, &delta);
        }
    }
}

/// A critic: `state input ⊕ action → hidden → hidden → 1`, ReLU between.
#[derive(Debug, Clone, PartialEq)]
pub struct Critic {
    /// The three layers.
    pub layers: [Linear; 3],
}

/// What a critic's forward pass keeps for its backward pass.
struct CriticPass {
    inputs: [Vec<f32>; 3],
    q: Vec<f32>,
}

impl Critic {
    fn new(in_dim: usize, hidden: usize, rng: &mut Rng) -> Critic {
        Critic {
            layers: [
                Linear::new(in_dim, hidden, rng),
                Linear::new(hidden, hidden, rng),
                Linear::new(hidden, 1, rng),
            ],
        }
    }

    /// Parameters as (name within the critic, values): `0.weight`, `0.bias`, …
    pub fn params(&self) -> Vec<(String, &Vec<f32>)> {
        self.layers
            .iter()
            .enumerate()
            .flat_map(|(i, l)| {
                [
                    (format!("{i}.weight"), &l.weight),
                    (format!("{i}.bias"), &l.bias),
                ]
            })
            .collect()
    }

    /// The named parameter, mutably.
    pub fn param_mut(&mut self, name: &str) -> Option<&mut Vec<f32>> {
        let (i, what) = name.split_once('.')?;
        let l = self.layers.get_mut(i.parse::<usize>().ok()?)?;
        match what {
            "weight" => Some(&mut l.weight),
            "bias" => Some(&mut l.bias),
            _ => None,
        }
    }

    fn shapes(&self) -> Vec<(String, usize)> {
        self.params()
            .into_iter()
            .map(|(n, p)| (n, p.len()))
            .collect()
    }

    fn forward(&self, x: Vec<f32>, batch: usize) -> CriticPass {
        let mut inputs: [Vec<f32>; 3] = Default::default();
        let mut a = x;
        for (i, l) in self.layers.iter().enumerate() {
            let mut z = l.forward(&a, batch);
            if i < 2 {
                for v in &mut z {
                    *v = v.max(0.0);
                }
            }
            inputs[i] = std::mem::replace(&mut a, z);
        }
        CriticPass { inputs, q: a }
    }

    /// The parameters' gradients (if `params`) and the input's (if `input`, else empty), from
    /// d loss / d q. The critics' own step needs only the first, the actor's only the second:
    /// each skips the other's products (the same products as [`Linear::backward`] otherwise).
    fn backward(
        &self,
        pass: &CriticPass,
        dq: &[f32],
        batch: usize,
        params: bool,
        input: bool,
    ) -> (Vec<(String, Vec<f32>)>, Vec<f32>) {
        use crate::linalg::{matmul, Mat};
        let mut named = Vec::with_capacity(6);
        let mut dy = dq.to_vec();
        for i in (0..3).rev() {
            let l = &self.layers[i];
            let x = &pass.inputs[i];
            if params {
                let mut dw = vec![0.0; l.out_dim * l.in_dim];
                matmul(
                    &mut dw,
                    Mat::new(&dy, batch, l.out_dim).t(),
                    Mat::new(x, batch, l.in_dim),
                    false,
                );
                let mut db = vec![0.0; l.out_dim];
                for row in dy.chunks_exact(l.out_dim) {
                    for (d, g) in db.iter_mut().zip(row) {
                        *d += g;
                    }
                }
                named.push((format!("{i}.bias"), db));
                named.push((format!("{i}.weight"), dw));
            }
            if i == 0 && !input {
                break;
            }
            let mut dx = vec![0.0; batch * l.in_dim];
            matmul(
                &mut dx,
                Mat::new(&dy, batch, l.out_dim),
                Mat::new(&l.weight, l.out_dim, l.in_dim),
                false,
            );
            if i > 0 {
                // The ReLU of layer i − 1: its output is this layer's input. A select, not a
                // branch, so that it vectorises (the branch cost 12 % of a run's time).
                for (d, x) in dx.iter_mut().zip(x) {
                    *d = if *x <= 0.0 { 0.0 } else { *d };
                }
            }
            dy = dx;
        }
        named.reverse();
        (named, if input { dy } else { Vec::new() })
    }

    fn values(&self, x: Vec<f32>, batch: usize) -> Vec<f32> {
        self.forward(x, batch).q
    }
}

/// The replay buffer: a FIFO ring of raw transitions.
#[derive(Debug, Clone, PartialEq)]
pub struct Replay {
    /// Transitions it holds at most.
    pub capacity: usize,
    /// Raw states `[len, STATE_DIM]`.
    pub states: Vec<f32>,
    /// Actions as sampled (before the env's clip) `[len, 4]`.
    pub actions: Vec<f32>,
    /// Rewards as the env gave them `[len]`.
    pub rewards: Vec<f32>,
    /// Raw next states (a finished episode's final state) `[len, STATE_DIM]`.
    pub next_states: Vec<f32>,
    /// 1 where the episode terminated (success) with the transition, else 0 `[len]`.
    pub terminated: Vec<f32>,
    /// The actor's scene error of each transition's episode (`actor_state_noise_m`;
    /// [`corvid_env::scene_noise::SceneError::to_row`]) `[len, SCENE_ERROR_DIM]`, or empty
    /// when the actor reads the true state. The states above are always the true ones.
    pub scene_errors: Vec<f32>,
    /// The states as the actor read them (`actor_perceived_by`: the scene as a perceiver saw
    /// it) `[len, STATE_DIM]`, or empty when the actor reads the true state.
    pub actor_states: Vec<f32>,
    /// The next states as the actor reads them, `[len, STATE_DIM]` (empty likewise).
    pub actor_next_states: Vec<f32>,
    /// Where the next transition goes once the ring is full.
    pub head: usize,
}

impl Replay {
    /// An empty buffer of `capacity` transitions.
    pub fn new(capacity: usize) -> Replay {
        Replay {
            capacity,
            states: Vec::new(),
            actions: Vec::new(),
            rewards: Vec::new(),
            next_states: Vec::new(),
            terminated: Vec::new(),
            scene_errors: Vec::new(),
            actor_states: Vec::new(),
            actor_next_states: Vec::new(),
            head: 0,
        }
    }

    /// Transitions held.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// Whether it holds none.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// Adds a transition, dropping the oldest when full.
    pub fn push(&mut self, s: &[f32], a: &[f32], r: f32, s2: &[f32], terminated: bool) {
        debug_assert_eq!(
            (s.len(), a.len(), s2.len()),
            (STATE_DIM, ACTION_DIM, STATE_DIM)
        );
        let t = if terminated { 1.0 } else { 0.0 };
        if self.len() < self.capacity {
            self.states.extend_from_slice(s);
            self.actions.extend_from_slice(a);
            self.rewards.push(r);
            self.next_states.extend_from_slice(s2);
            self.terminated.push(t);
            return;
        }
        let i = self.head;
        self.states[i * STATE_DIM..(i + 1) * STATE_DIM].copy_from_slice(s);
        self.actions[i * ACTION_DIM..(i + 1) * ACTION_DIM].copy_from_slice(a);
        self.rewards[i] = r;
        self.next_states[i * STATE_DIM..(i + 1) * STATE_DIM].copy_from_slice(s2);
        self.terminated[i] = t;
        self.head = (self.head + 1) % self.capacity;
    }

    /// [`Replay::push`] of a transition whose actor saw the scene through `error` (a buffer
    /// holds errors for all its transitions or for none).
    pub fn push_seen(
        &mut self,
        s: &[f32],
        a: &[f32],
        r: f32,
        s2: &[f32],
        terminated: bool,
        error: &SceneError,
    ) {
        const W: usize = SCENE_ERROR_DIM;
        assert_eq!(
            self.scene_errors.len(),
            self.len() * W,
            "a replay buffer holds scene errors for all its transitions or none"
        ); // caller bug
        let slot = self.next_slot();
        self.push(s, a, r, s2, terminated);
        put_row(&mut self.scene_errors, slot, &error.to_row());
    }

    /// Where the next transition goes: `None` while the buffer grows (appended), else the
    /// oldest transition's index.
    fn next_slot(&self) -> Option<usize> {
        (self.len() >= self.capacity).then_some(self.head)
    }

    /// [`Replay::push`] of a transition whose actor read the states `seen` and `seen2` (a
    /// perceiver's scene; a buffer holds them for all its transitions or for none).
    #[allow(clippy::too_many_arguments)]
    pub fn push_perceived(
        &mut self,
        s: &[f32],
        a: &[f32],
        r: f32,
        s2: &[f32],
        terminated: bool,
        seen: &[f32],
        seen2: &[f32],
    ) {
        const D: usize = STATE_DIM;
        assert!(
            self.actor_states.len() == self.len() * D && seen.len() == D && seen2.len() == D,
            "a replay buffer holds the actor's states for all its transitions or none"
        ); // caller bug
        let slot = self.next_slot();
        self.push(s, a, r, s2, terminated);
        put_row(&mut self.actor_states, slot, seen);
        put_row(&mut self.actor_next_states, slot, seen2);
    }
}

/// Writes `row` as row `slot` of `buf` (rows of `row.len()`), or appends it (`None`).
fn put_row(buf: &mut Vec<f32>, slot: Option<usize>, row: &[f32]) {
    match slot {
        None => buf.extend_from_slice(row),
        Some(i) => buf[i * row.len()..(i + 1) * row.len()].copy_from_slice(row),
    }
}

/// What one gradient step measured.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SacReport {
    /// The critics' mean squared error against their target (mean of the two).
    pub critic_loss: f32,
    /// The actor's loss mean(α log π − min Q).
    pub actor_loss: f32,
    /// The policy's mean entropy per sample (the Gaussian's, nats).
    pub entropy: f32,
    /// α after the step.
    pub alpha: f32,
    /// The mean of min Q over the batch's states and fresh actions.
    pub q_mean: f32,
    /// With demonstrations: the mean ‖μ(s) − a_E‖² / 4 over the step's demonstration states
    /// (before the step), else NaN.
    pub demo_mse: f32,
    /// With demonstrations: the share of them that pass the Q-filter, else NaN.
    pub demo_filter_share: f32,
    /// With a teacher: the mean ‖μ(s) − a_T(s)‖² / 4 over the replay states it labels
    /// (before the step; NaN where it labels none), else NaN.
    pub relabel_mse: f32,
    /// With a teacher: the share of the replay batch's states it labels, else NaN.
    pub relabel_share: f32,
}

/// A state teacher for [`Sac::step_with_teacher`]: the label (an action of the policy's action
/// mode) of a raw state vector, or `None` where it has none.
pub type StateTeacher<'a> = &'a (dyn Fn(&[f32; STATE_DIM]) -> Option<[f32; ACTION_DIM]> + Sync);

/// SAC's state beside the run's network: the critics, their targets, the optimisers, α and
/// the replay buffer.
#[derive(Debug, Clone, PartialEq)]
pub struct Sac {
    /// Settings.
    pub config: SacConfig,
    /// The twin critics.
    pub critics: [Critic; 2],
    /// Their Polyak averages.
    pub targets: [Critic; 2],
    /// Each critic's Adam.
    pub critic_adam: [Adam; 2],
    /// The actor's Adam (over the network's parameters; only the policy head's move).
    pub actor_adam: Adam,
    /// log α.
    pub log_alpha: f32,
    /// log α's Adam (one parameter named `log_alpha`).
    pub alpha_adam: Adam,
    /// The replay buffer.
    pub replay: Replay,
    /// Demonstrations (empty without them): fixed for the run, rebuilt from the config
    /// rather than checkpointed ([`crate::demos`]). Their actions are the executed ones (what
    /// the critics score).
    pub demos: Replay,
    /// The behaviour-cloning targets of the demonstrations, ACTION_DIM each, where they
    /// differ from the executed actions (the expert's own action under executed noise,
    /// DART's labels); empty: the executed actions are the targets.
    pub demo_targets: Vec<f32>,
    /// Gradient steps taken.
    pub steps: u64,
}

/// Mixed into the run's seed for the critics' initial weights.
const CRITIC_SEED_SALT: u64 = 0x5AC0_C817_1C50_0001;

impl Sac {
    /// Fresh critics (their targets equal to them), optimisers for them and for `net`.
    pub fn new(config: SacConfig, net: &Network, seed: u64) -> Sac {
        let mut rng = Rng::new(seed ^ CRITIC_SEED_SALT);
        let critics = [
            Critic::new(net.config.state_in() + ACTION_DIM, config.hidden, &mut rng),
            Critic::new(net.config.state_in() + ACTION_DIM, config.hidden, &mut rng),
        ];
        let shapes = critics[0].shapes();
        let net_shapes: Vec<(String, usize)> = net
            .params()
            .into_iter()
            .filter(|(n, _)| n.starts_with("policy."))
            .map(|(n, p)| (n, p.len()))
            .collect();
        assert!(
            !net_shapes.is_empty(),
            "the network has no policy.* parameters for SAC's actor to step"
        ); // a renamed head would otherwise leave the actor frozen
        Sac {
            config,
            targets: critics.clone(),
            critics,
            critic_adam: [Adam::new(config.lr, &shapes), Adam::new(config.lr, &shapes)],
            actor_adam: Adam::new(config.lr, &net_shapes),
            log_alpha: config.init_alpha.ln(),
            alpha_adam: Adam::new(config.lr, &[("log_alpha".into(), 1)]),
            replay: Replay::new(config.capacity),
            demos: Replay::new(usize::MAX),
            demo_targets: Vec::new(),
            steps: 0,
        }
    }

    /// α.
    pub fn alpha(&self) -> f32 {
        self.log_alpha.exp()
    }

    /// One gradient step of the critics, the actor and α on a minibatch drawn uniformly (with
    /// replacement) from the buffer. `norm` normalises the states as the policy sees them.
    /// Returns `None` while the buffer is empty.
    pub fn step(
        &mut self,
        net: &mut Network,
        norm: &StateNorm,
        rng: &mut Rng,
    ) -> Option<SacReport> {
        self.step_with_teacher(net, norm, rng, None)
    }

    /// [`Sac::step`], and with `teacher` (and `relabel_coef` > 0) a cloning term on the replay
    /// batch's states towards the teacher's labels (see [`SacConfig::relabel_coef`]). The
    /// teacher draws no random numbers: without it, or with it, the step's draws are the same.
    pub fn step_with_teacher(
        &mut self,
        net: &mut Network,
        norm: &StateNorm,
        rng: &mut Rng,
        teacher: Option<StateTeacher>,
    ) -> Option<SacReport> {
        if self.replay.is_empty() {
            return None;
        }
        let c = self.config;
        // Raw rows are STATE_DIM wide; the normalised input rows `ds` (the state vector, and
        // the insertion's features if the network reads them).
        let d = STATE_DIM;
        let ds = net.config.state_in();
        let q_in = ds + ACTION_DIM;
        assert_eq!(ds, norm.dim(), "the normaliser's width is the network's"); // caller bug
                                                                               // The replay buffer's `batch` transitions, then the demonstrations' `demo_batch`
                                                                               // (their rows last: [nb, b)).
        let nb = c.batch;
        let nd = if self.demos.is_empty() {
            0
        } else {
            c.demo_batch
        };
        let b = nb + nd;
        let idx: Vec<usize> = (0..nb)
            .map(|_| rng.below(self.replay.len() as u64) as usize)
            .collect();
        let demo_idx: Vec<usize> = (0..nd)
            .map(|_| rng.below(self.demos.len() as u64) as usize)
            .collect();
        let gather = |pick: fn(&Replay) -> &Vec<f32>, w: usize| -> Vec<f32> {
            let rows = |buf: &Replay, idx: &[usize]| -> Vec<f32> {
                let src = pick(buf);
                idx.iter()
                    .flat_map(|&i| &src[i * w..(i + 1) * w])
                    .copied()
                    .collect()
            };
            let mut v = rows(&self.replay, &idx);
            v.extend(rows(&self.demos, &demo_idx));
            v
        };
        let s_raw = gather(|r| &r.states, d);
        let s2_raw = gather(|r| &r.next_states, d);
        let s = norm.normalize(&s_raw);
        let s2 = norm.normalize(&s2_raw);
        // What the actor reads (`actor_state_noise_m`): the replay's states through their
        // episodes' scene errors (the demonstrations' rows true); the critics read the truth.
        // With `actor_perceived_by`, the rows the actor read, kept beside the true ones.
        let seen = |raw: &[f32], perceived: &[f32]| -> Option<Vec<f32>> {
            if !perceived.is_empty() {
                let mut v: Vec<f32> = idx
                    .iter()
                    .flat_map(|&i| &perceived[i * d..(i + 1) * d])
                    .copied()
                    .collect();
                v.extend_from_slice(&raw[idx.len() * d..]); // the demonstrations' true rows
                return Some(norm.normalize(&v));
            }
            let errors = &self.replay.scene_errors;
            if errors.is_empty() {
                return None;
            }
            let mut v = raw.to_vec();
            for (k, &i) in idx.iter().enumerate() {
                let e =
                    SceneError::from_row(&errors[i * SCENE_ERROR_DIM..(i + 1) * SCENE_ERROR_DIM]);
                e.apply(&mut v[k * d..(k + 1) * d]);
            }
            Some(norm.normalize(&v))
        };
        // Without scene errors the actor reads the critics' rows themselves (no copy).
        let (seen_s, seen_s2) = (
            seen(&s_raw, &self.replay.actor_states),
            seen(&s2_raw, &self.replay.actor_next_states),
        );
        let s_actor: &[f32] = seen_s.as_deref().unwrap_or(&s);
        let s2_actor: &[f32] = seen_s2.as_deref().unwrap_or(&s2);
        let a = gather(|r| &r.actions, ACTION_DIM);
        let r = gather(|r| &r.rewards, 1);
        let term = gather(|r| &r.terminated, 1);
        let alpha = self.alpha();

        // ── the critics' target, from the next states and fresh actions ──
        let (a2, logp2, _) = policy_sample(net, s2_actor, b, rng);
        let x2 = concat_rows(&s2, ds, &a2, ACTION_DIM);
        let q1t = self.targets[0].values(x2.clone(), b);
        let q2t = self.targets[1].values(x2, b);
        let y: Vec<f32> = (0..b)
            .map(|i| {
                let bonus = if c.backup_entropy {
                    alpha * logp2[i]
                } else {
                    0.0
                };
                let soft = q1t[i].min(q2t[i]) - bonus;
                c.reward_scale * r[i] + c.gamma * (1.0 - term[i]) * soft
            })
            .collect();

        // ── the critics ──
        let x = concat_rows(&s, ds, &a, ACTION_DIM);
        let mut critic_loss = 0.0;
        for k in 0..2 {
            let pass = self.critics[k].forward(x.clone(), b);
            let dq: Vec<f32> = pass
                .q
                .iter()
                .zip(&y)
                .map(|(q, y)| (q - y) / b as f32)
                .collect();
            critic_loss += pass
                .q
                .iter()
                .zip(&y)
                .map(|(q, y)| 0.5 * (q - y).powi(2))
                .sum::<f32>()
                / b as f32
                / 2.0;
            let (grads, _) = self.critics[k].backward(&pass, &dq, b, true, false);
            let critic = &mut self.critics[k];
            self.critic_adam[k].step(&grads, |name, delta| {
                if let Some(p) = critic.param_mut(name) {
                    for (p, d) in p.iter_mut().zip(delta) {
                        *p += d;
                    }
                }
            });
        }

        // ── the actor, through the reparameterised sample ──
        let pr = vec![0.0; b * PROPRIO_IN];
        let mut f = net.forward(&[], &pr, b);
        net.critic_from_state(&mut f, s_actor);
        let eps: Vec<f32> = (0..b * ACTION_DIM)
            .map(|_| policy::standard_normal(rng))
            .collect();
        let act: Vec<f32> = (0..b * ACTION_DIM)
            .map(|j| f.mean[j] + f.std[j] * eps[j])
            .collect();
        let logp = policy::log_prob(&f.mean, &f.std, &act, ACTION_DIM);
        let xa = concat_rows(&s, ds, &act, ACTION_DIM);
        let p1 = self.critics[0].forward(xa.clone(), b);
        let p2 = self.critics[1].forward(xa, b);
        // d(−min Q)/dq of the critic that is the minimum, per sample.
        let pick1: Vec<bool> = (0..b).map(|i| p1.q[i] <= p2.q[i]).collect();
        let dq1: Vec<f32> = pick1
            .iter()
            .map(|&p| if p { -1.0 / b as f32 } else { 0.0 })
            .collect();
        let dq2: Vec<f32> = pick1
            .iter()
            .map(|&p| if p { 0.0 } else { -1.0 / b as f32 })
            .collect();
        let (_, dx1) = self.critics[0].backward(&p1, &dq1, b, false, true);
        let (_, dx2) = self.critics[1].backward(&p2, &dq2, b, false, true);
        let mut d_mean = vec![0.0; b * ACTION_DIM];
        let mut d_std = vec![0.0; b * ACTION_DIM];
        for i in 0..b {
            for j in 0..ACTION_DIM {
                let k = i * ACTION_DIM + j;
                let da = dx1[i * q_in + ds + j] + dx2[i * q_in + ds + j];
                d_mean[k] = da;
                // log π = Σ −½ε² − ln σ − ½ ln 2π with ε held: ∂/∂σ = −1/σ.
                d_std[k] = da * eps[k] - alpha / (b as f32 * f.std[k]);
            }
        }
        let q_min: Vec<f32> = (0..b).map(|i| p1.q[i].min(p2.q[i])).collect();
        let mut actor_loss = (0..b).map(|i| alpha * logp[i] - q_min[i]).sum::<f32>() / b as f32;
        // Behaviour cloning on the demonstrations, where the critics rate the expert's action
        // above the policy's mean.
        let (mut demo_mse, mut demo_filter_share) = (f32::NAN, f32::NAN);
        if nd > 0 {
            let rows = nb..b;
            let s_d = &s[nb * ds..];
            // The targets: DART's clean labels where there are any, else the actions taken.
            let a_d: Vec<f32> = if self.demo_targets.is_empty() {
                a[nb * ACTION_DIM..].to_vec()
            } else {
                demo_idx
                    .iter()
                    .flat_map(|&i| &self.demo_targets[i * ACTION_DIM..(i + 1) * ACTION_DIM])
                    .copied()
                    .collect()
            };
            let a_d = &a_d[..];
            let mu_d = &f.mean[nb * ACTION_DIM..];
            let q_of = |acts: &[f32]| -> Vec<f32> {
                let x = concat_rows(s_d, ds, acts, ACTION_DIM);
                let q1 = self.critics[0].values(x.clone(), nd);
                let q2 = self.critics[1].values(x, nd);
                q1.iter().zip(&q2).map(|(a, b)| a.min(*b)).collect()
            };
            let (q_expert, q_policy) = (q_of(a_d), q_of(mu_d));
            let w = c.bc_coef / nd as f32;
            let (mut sq, mut passed, mut bc) = (0.0f32, 0usize, 0.0f32);
            for (k, i) in rows.enumerate() {
                let e: f32 = (0..ACTION_DIM)
                    .map(|j| (mu_d[k * ACTION_DIM + j] - a_d[k * ACTION_DIM + j]).powi(2))
                    .sum();
                sq += e;
                if !c.bc_q_filter || q_expert[k] > q_policy[k] {
                    passed += 1;
                    bc += w * e;
                    for j in 0..ACTION_DIM {
                        let m = i * ACTION_DIM + j;
                        d_mean[m] += w * 2.0 * (f.mean[m] - a_d[k * ACTION_DIM + j]);
                    }
                }
            }
            actor_loss += bc;
            demo_mse = sq / (nd * ACTION_DIM) as f32;
            demo_filter_share = passed as f32 / nd as f32;
        }
        // Cloning towards the teacher on the replay's own states (not the demonstrations').
        // With `relabel_reads_truth` (and an actor that reads other rows) on its own pass of
        // the true rows, whose gradient joins the step's.
        let (mut relabel_mse, mut relabel_share) = (f32::NAN, f32::NAN);
        let mut true_pass: Option<(crate::network::Forward, Vec<f32>)> = None;
        if let (Some(teach), true) = (teacher, c.relabel_coef > 0.0) {
            let labels: Vec<(usize, [f32; ACTION_DIM])> = (0..nb)
                .filter_map(|i| {
                    let st: &[f32; STATE_DIM] = s_raw[i * d..(i + 1) * d]
                        .try_into()
                        .expect("a state row is STATE_DIM wide");
                    teach(st).map(|l| (i, l))
                })
                .collect();
            relabel_share = labels.len() as f32 / nb as f32;
            if !labels.is_empty() {
                if c.relabel_reads_truth && seen_s.is_some() {
                    let mut ft = net.forward(&[], &vec![0.0; nb * PROPRIO_IN], nb);
                    net.critic_from_state(&mut ft, &s[..nb * ds]);
                    true_pass = Some((ft, vec![0.0; nb * ACTION_DIM]));
                }
                let w = c.relabel_coef / labels.len() as f32;
                let mut sq = 0.0f32;
                for (i, label) in &labels {
                    for (j, target) in label.iter().enumerate() {
                        let m = i * ACTION_DIM + j;
                        let (mean, d) = match &mut true_pass {
                            Some((ft, dt)) => (ft.mean[m], &mut dt[m]),
                            None => (f.mean[m], &mut d_mean[m]),
                        };
                        let diff = mean - target;
                        sq += diff * diff;
                        *d += w * 2.0 * diff;
                    }
                }
                actor_loss += w * sq;
                relabel_mse = sq / (labels.len() * ACTION_DIM) as f32;
            }
        }
        let mut grads = net.backward(&f, &d_mean, &d_std, &vec![0.0; b]);
        if let Some((ft, dt)) = &true_pass {
            let extra = net.backward(ft, dt, &vec![0.0; nb * ACTION_DIM], &vec![0.0; nb]);
            for ((name, g), (extra_name, e)) in grads.named.iter_mut().zip(&extra.named) {
                debug_assert_eq!(name, extra_name); // the same network's order
                for (g, e) in g.iter_mut().zip(e) {
                    *g += e;
                }
            }
        }
        self.actor_adam.step(&grads.named, |name, delta| {
            if let Some(p) = net.param_mut(name) {
                for (p, d) in p.iter_mut().zip(delta) {
                    *p += d;
                }
            }
        });
        if net.config.state_independent_std {
            net.project_log_std();
        }

        // ── α ──
        let mean_logp = logp.iter().sum::<f32>() / b as f32;
        let g_alpha = -(mean_logp + c.target_entropy);
        let mut log_alpha = self.log_alpha;
        self.alpha_adam
            .step(&[("log_alpha".into(), vec![g_alpha])], |_, delta| {
                log_alpha += delta[0];
            });
        self.log_alpha = log_alpha;

        // ── the targets ──
        for k in 0..2 {
            let (src, dst) = (&self.critics[k], &mut self.targets[k]);
            for (ls, ld) in src.layers.iter().zip(dst.layers.iter_mut()) {
                for (s, t) in ls.weight.iter().zip(ld.weight.iter_mut()) {
                    *t += c.tau * (s - *t);
                }
                for (s, t) in ls.bias.iter().zip(ld.bias.iter_mut()) {
                    *t += c.tau * (s - *t);
                }
            }
        }
        self.steps += 1;
        Some(SacReport {
            critic_loss,
            actor_loss,
            entropy: policy::entropy(&f.std, ACTION_DIM).iter().sum::<f32>() / b as f32,
            alpha: self.alpha(),
            q_mean: q_min.iter().sum::<f32>() / b as f32,
            demo_mse,
            demo_filter_share,
            relabel_mse,
            relabel_share,
        })
    }
}

/// Actions drawn from `net`'s policy at the normalised states `s` `[batch, STATE_DIM]`, their
/// log-probabilities, and the forward pass.
fn policy_sample(
    net: &Network,
    s: &[f32],
    batch: usize,
    rng: &mut Rng,
) -> (Vec<f32>, Vec<f32>, crate::network::Forward) {
    let mut f = net.forward(&[], &vec![0.0; batch * PROPRIO_IN], batch);
    net.critic_from_state(&mut f, s);
    let a = policy::sample(&f.mean, &f.std, rng);
    let logp = policy::log_prob(&f.mean, &f.std, &a, ACTION_DIM);
    (a, logp, f)
}

/// Rows of `x` (width `wx`) joined with the rows of `y` (width `wy`).
fn concat_rows(x: &[f32], wx: usize, y: &[f32], wy: usize) -> Vec<f32> {
    x.chunks_exact(wx)
        .zip(y.chunks_exact(wy))
        .flat_map(|(a, b)| a.iter().chain(b))
        .copied()
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::layers::tests::rel_err;

    /// Central differences with a small step (the ReLUs' kinks make the shared helper's
    /// 1e-2 too coarse for a 5-sample batch).
    fn numeric_grad(params: &mut [f32], loss: &mut dyn FnMut(&[f32]) -> f64) -> Vec<f32> {
        let eps = 1e-3f32;
        (0..params.len())
            .map(|i| {
                let orig = params[i];
                params[i] = orig + eps;
                let up = loss(params);
                params[i] = orig - eps;
                let down = loss(params);
                params[i] = orig;
                ((up - down) / (2.0 * eps as f64)) as f32
            })
            .collect()
    }

    #[test]
    fn the_critics_backward_pass_matches_finite_differences() {
        let mut rng = Rng::new(3);
        let critic = Critic::new(Q_IN, 8, &mut rng);
        let b = 5;
        let x: Vec<f32> = (0..b * Q_IN).map(|_| rng.uniform(-1.0, 1.0)).collect();
        let w: Vec<f32> = (0..b).map(|_| rng.uniform(-1.0, 1.0)).collect();
        let pass = critic.forward(x.clone(), b);
        let (grads, dx) = critic.backward(&pass, &w, b, true, true);
        let loss = |c: &Critic, x: &[f32]| -> f64 {
            c.values(x.to_vec(), b)
                .iter()
                .zip(&w)
                .map(|(q, w)| (*q * *w) as f64)
                .sum()
        };
        let mut xs = x.clone();
        let num_dx = numeric_grad(&mut xs, &mut |xv| loss(&critic, xv));
        assert!(rel_err(&dx, &num_dx) < 1e-2, "dx {}", rel_err(&dx, &num_dx));
        for (name, g) in &grads {
            let mut c = critic.clone();
            let mut p = c.param_mut(name).unwrap().clone();
            let num = numeric_grad(&mut p, &mut |pv| {
                let mut c2 = c.clone();
                c2.param_mut(name).unwrap().copy_from_slice(pv);
                loss(&c2, &x)
            });
            assert!(rel_err(g, &num) < 1e-2, "{name}: {}", rel_err(g, &num));
            c.param_mut(name).unwrap().copy_from_slice(&p);
        }
    }

    #[test]
    fn the_replay_buffer_drops_its_oldest_transition_when_full() {
        let mut r = Replay::new(3);
        for k in 0..5 {
            let s = [k as f32; STATE_DIM];
            r.push(&s, &[0.0; 4], k as f32, &s, k == 4);
        }
        assert_eq!(r.len(), 3);
        // 0 and 1 were overwritten by 3 and 4, in ring order.
        assert_eq!(r.rewards, vec![3.0, 4.0, 2.0]);
        assert_eq!(r.terminated, vec![0.0, 1.0, 0.0]);
        assert_eq!(r.head, 2);
    }
}
