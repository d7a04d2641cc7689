//! The training loop, top to bottom: rollout, returns, update, metrics (CleanRL's order).
//!
//! 12 workers as the paper split them (3 T, 3 L tip-right, 3 L tip-left, 3 I), 30 steps per
//! update, GAE(γ 0.99, λ 0.95) with truncations bootstrapped from the final observation's value,
//! the loss 0.5·mean((R − v)²) − mean(adv·log π(a|s)) − 0.01·entropy, and ACKTR (K-FAC, with
//! the Fisher loss −mean log π(ã|s) − mean (v − t)², ã ~ π, t = v + N(0, 1)) or A2C (RMSprop).

use serde::{Deserialize, Serialize};

use corvid_env::expert::Expert;
use corvid_env::frame_stack::PAPER_STACK;
use corvid_env::rng::Rng;
use corvid_env::start::StartSettings;
use corvid_env::task;
use corvid_env::vec_env::{ExpertStarts, VecEnv};
use corvid_env::{EnvError, ObsMode, ToolChoice, ToolKind, STATE_DIM};

use crate::curriculum::Curriculum;
use crate::dagger::{DaggerDataset, KeepSteps, StatePolicyTeacher, Teacher};
use crate::gae::{gae, Transition};
use crate::kfac::StatSubsample;
pub use crate::learn::Optimizer;
use crate::learn::{self, mean, Batch, LearnReport};
use crate::network::{Forward, NetConfig, Network, ACTION_DIM, PROPRIO_IN};
use crate::normalizer::RunningNorm;
use crate::policy;
use crate::state_input::StateNorm;

pub use crate::aux_state::{AuxTargetSet, AuxTargets, AUX_STATE_ENTRIES};

/// Which learner updates the network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Learner {
    /// Synchronous ACKTR: K-FAC natural gradient (the paper).
    Acktr,
    /// A2C with RMSprop (the baseline).
    A2c,
    /// PPO (Schulman et al. 2017; not the paper's): the clipped surrogate, `ppo_epochs` passes
    /// over each update's batch in `ppo_minibatches` shuffled minibatches, each step RMSprop's
    /// at `ppo_lr`. A state policy's only (`actor_sees_state`): the minibatches are forwarded
    /// again from the states, and the rollout keeps no pixels for that.
    Ppo,
    /// Soft actor-critic (Haarnoja et al. 2018; not the paper's, see [`crate::sac`]): twin
    /// critics, their Polyak targets, α tuned towards a target entropy, Adam, a replay buffer
    /// of the rollouts' transitions; each update takes `sac_gradient_steps` steps. A state
    /// policy's only (`actor_sees_state`): the buffer holds states, not frames.
    Sac,
}

/// DAgger's imitation loss.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ImitationLoss {
    /// −mean log π(a*|s): the mean and σ both fit the labels; the mean's gradient is scaled
    /// by 1/σ², so it shrinks as σ grows.
    #[default]
    Likelihood,
    /// mean ‖μ(s) − a*‖² for the mean, with a gradient that σ does not scale; σ still
    /// follows the likelihood's gradient, so it fits the residual as before.
    MeanSquaredError,
}

/// Every setting of a training run. `configs/paper.toml` holds the paper's values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Seed of the network, the policy's sampling and the environments.
    pub seed: u64,
    /// Number of updates (the paper: 19,000).
    pub updates: u64,
    /// Environment steps per worker per update (the paper: 30).
    pub num_steps: usize,
    /// Tool of each worker (`T`, `L_left`, `L_right`, `I`, `random`); the paper: 3 of each.
    pub workers: Vec<String>,
    /// Discount γ.
    pub gamma: f32,
    /// GAE λ.
    pub gae_lambda: f32,
    /// Weight of the value loss.
    pub value_coef: f32,
    /// Weight of the entropy bonus.
    pub entropy_coef: f32,
    /// `acktr`, `a2c`, `ppo` or `sac`.
    pub learner: Learner,
    /// K-FAC learning rate.
    pub kfac_lr: f32,
    /// K-FAC momentum.
    pub kfac_momentum: f32,
    /// K-FAC running-factor decay.
    pub kfac_stat_decay: f32,
    /// K-FAC damping λ.
    pub kfac_damping: f32,
    /// K-FAC KL clip.
    pub kfac_kl_clip: f32,
    /// Eigendecompose K-FAC's factors every this many updates.
    pub kfac_eig_every: u64,
    /// "Fast" K-FAC option: share of conv patch rows used for the factor statistics (1.0 = all,
    /// the reference's exact computation), drawn as `kfac_stat_subsample` says.
    pub kfac_stat_rows_fraction: f32,
    /// How the fast option draws its rows: `random_rows` (the default: rows drawn uniformly
    /// without replacement, afresh every update), `whole_samples` (whole samples, every
    /// position of each) or `aliased_stride` (every k-th row: the broken option of the runs
    /// made before the fix, kept only to reproduce them; its factors never see most of the
    /// image).
    #[serde(default)]
    pub kfac_stat_subsample: StatSubsample,
    /// Measure the real KL(π_old ‖ π_new) of the step (a second forward pass of the batch
    /// after it) every this many updates; 0 = never. Logged as `kl` and `kl_value` beside
    /// K-FAC's prediction `kl_predicted`.
    #[serde(default = "one")]
    pub kl_every: u64,
    /// "Fast" K-FAC option: fold in new factor statistics (and run the Fisher pass they need)
    /// only every this many updates (1 = every update, the reference's exact computation).
    #[serde(default = "one")]
    pub kfac_stats_every: u64,
    /// K-FAC guard, not the paper's (0 = off): the first this many updates only gather factor
    /// statistics and leave the network as it is (OpenAI baselines' cold iterations).
    #[serde(default)]
    pub kfac_warmup_updates: u64,
    /// K-FAC guard, not the paper's (off): the first batches' statistics are averaged with
    /// equal weights before the exponential average takes over.
    #[serde(default)]
    pub kfac_stat_mean_start: bool,
    /// K-FAC guard, not the paper's (off): clip the whole step, momentum included, to the KL
    /// target ½·kfac_kl_clip by the factors' own prediction (ν alone clips only the new
    /// gradient's share).
    #[serde(default)]
    pub kfac_clip_total_step: bool,
    /// With `state_independent_std`: precondition the log-std as its own K-FAC block (the
    /// reference's `AddBias`: A = 1, G from the per-sample log-σ scores) and count it in the
    /// trust region's prediction. Off (the default, and what older runs did), it is stepped by
    /// its plain gradient.
    #[serde(default)]
    pub kfac_precondition_log_std: bool,
    /// With `state_independent_std`: after every step, project each log σ back into
    /// [ln 0.05, ln 1], the σ range of the paper's head. Unbounded (the default, and what older
    /// runs did), the entropy bonus can drive σ far above the action range, where the clipped
    /// actions make a wide σ nearly free. A projection, not a squashing function: at the bound
    /// the gradient still acts, so σ leaves it as soon as the policy gradient asks.
    #[serde(default)]
    pub log_std_bounded: bool,
    /// Not the paper's (off): the value head gets a KL clip of its own, so the policy's step
    /// is not scaled down for the value's sake (`kfac::KfacConfig::value_own_trust_region`).
    #[serde(default)]
    pub kfac_value_own_trust_region: bool,
    /// How the tool lies at reset (`corvid_env::start::StartSettings`; the defaults are
    /// ReachDrag-v0's): the spread of the tool's angle around the radial direction (rad; π or
    /// more = v0's uniform angle) ...
    #[serde(default = "v0_tool_angle_spread")]
    pub start_tool_angle_spread_rad: f32,
    /// ... and the handle's distance from the base, [min, max] (m; v0's whole range by default).
    #[serde(default = "v0_handle_radius")]
    pub start_handle_radius_m: [f32; 2],
    /// ... and the arm's start pose: absent for v0's (upright), or the distance (m) behind the
    /// handle, along its grasp axis, at which the open gripper starts aligned with it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start_arm_behind_handle_m: Option<f32>,
    /// ... blended this fraction of the way, joint by joint, towards v0's upright pose
    /// (`StartSettings::arm_upright_blend`; absent = 0, the aligned pose).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start_arm_upright_blend: Option<f32>,
    /// A variant's gripper (`StartSettings::claw_length_m`; absent for v0's 6 cm): the claws'
    /// length (m), req1's radius being half of it ...
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub env_claw_length_m: Option<f32>,
    /// ... and the open claws' distance from the centre line to each inner face (m; absent for
    /// v0's 3.5 cm).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub env_claw_max_opening_m: Option<f32>,
    /// A tool variant (`StartSettings::handle_width_m`; absent for v0's 2.5 cm): the width of
    /// the built-in tools' bars, the handle's included (m, 0.017–0.025).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub env_handle_width_m: Option<f32>,
    /// An arena variant (`StartSettings::arena_metres_per_pixel`; absent for v0's 0.025): the
    /// arena's scale, metres per observation pixel (0.016–0.025), the arm, tools and object
    /// keeping their sizes, so a finer scale shrinks the arena around the arm and draws it
    /// larger. The paper's k_w is the arena's width, so `reward_shaping_scale_m` must be set
    /// with it (to the variant's width, `46 × scale`, for the paper's reward).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub env_arena_metres_per_pixel: Option<f32>,
    /// Initialisation of the weights: `glorot` (Glorot-uniform, zero biases; the paper says
    /// nothing) or `orthogonal` (the reference ACKTR's: orthogonal with gain √2 for the trunk
    /// and hidden layers, 0.01 for the policy's output layer, 1 for the value's).
    #[serde(default)]
    pub init: crate::network::Init,
    /// RMSprop learning rate (A2C).
    pub a2c_lr: f32,
    /// RMSprop's square averages start at each tensor's first squared gradient, not at 0 (off:
    /// PyTorch's and the reference's start, `crate::rmsprop`). With the start at 0 the first
    /// updates move every parameter by ≈ 10 × `a2c_lr` in its gradient's sign; after a
    /// perception pretraining that raised the auxiliary head's error from 0.015 to 0.51 in
    /// three updates (LEARNER_NOTES, session 26). For warm-started or pretrained networks.
    #[serde(default)]
    pub a2c_rmsprop_warm_start: bool,
    /// The pixel trunk (conv1–3 and its FC layer, `trunk.*`) is not trained: RMSprop steps the
    /// policy and value heads (and the auxiliary head) only, and the gradient-norm clip counts
    /// only those. For DAgger into a pretrained perceiver, so the imitation cannot wear its
    /// perception down (LEARNER_NOTES, session 28: 25.8 % → 0 % through the trunk). Only with
    /// `learner = "a2c"` on a pixel policy. Off by default (off is the same bits).
    #[serde(default)]
    pub freeze_trunk: bool,
    /// PPO's RMSprop learning rate (`learner = "ppo"`).
    #[serde(default = "ppo_default_lr")]
    pub ppo_lr: f32,
    /// PPO: passes over each update's batch.
    #[serde(default = "ppo_default_epochs")]
    pub ppo_epochs: usize,
    /// PPO: shuffled minibatches per pass (each of about batch / this many samples).
    #[serde(default = "ppo_default_minibatches")]
    pub ppo_minibatches: usize,
    /// PPO: the probability ratio's clip ε (the surrogate is flat outside [1 − ε, 1 + ε]).
    #[serde(default = "ppo_default_clip")]
    pub ppo_clip: f32,
    /// SAC (`learner = "sac"`): Adam's learning rate for the critics, the actor and log α.
    #[serde(default = "sac_default_lr")]
    pub sac_lr: f32,
    /// SAC: transitions per gradient step.
    #[serde(default = "sac_default_batch")]
    pub sac_batch: usize,
    /// SAC: units of each of the critics' two hidden layers.
    #[serde(default = "sac_default_hidden")]
    pub sac_hidden: usize,
    /// SAC: the target critics' Polyak rate τ.
    #[serde(default = "sac_default_tau")]
    pub sac_tau: f32,
    /// SAC: the entropy α is tuned towards (nats per decision; −4 = −dim A, the paper's).
    #[serde(default = "sac_default_target_entropy")]
    pub sac_target_entropy: f32,
    /// SAC: α at the start.
    #[serde(default = "sac_default_init_alpha")]
    pub sac_init_alpha: f32,
    /// SAC: the env's rewards are multiplied by this in the critics' target.
    #[serde(default = "one_f32")]
    pub sac_reward_scale: f32,
    /// SAC: transitions the replay buffer holds (FIFO). A checkpoint stores the buffer
    /// raw, 240 bytes per transition.
    #[serde(default = "sac_default_capacity")]
    pub sac_buffer_capacity: usize,
    /// SAC: the critics' target includes the next state's entropy bonus (the paper's soft Q;
    /// off by default: see [`crate::sac::SacConfig::backup_entropy`]).
    #[serde(default)]
    pub sac_backup_entropy: bool,
    /// SAC: no gradient step until the buffer holds this many transitions.
    #[serde(default = "sac_default_learning_starts")]
    pub sac_learning_starts: usize,
    /// SAC: gradient steps per update (each update adds num_steps × workers transitions).
    #[serde(default = "sac_default_gradient_steps")]
    pub sac_gradient_steps: usize,
    /// SAC with demonstrations, a declared training aid that copies the expert (0 = off):
    /// this many successful scripted-expert episodes from the reset, their tools taken in
    /// turn from `workers`, held apart from the replay buffer for the whole run
    /// ([`crate::demos`]; rebuilt from the config on resume, not checkpointed).
    #[serde(default)]
    pub sac_demo_episodes: usize,
    /// SAC: demonstration transitions drawn into each gradient step beside `sac_batch`
    /// (the critics' batch and the behaviour-cloning term).
    #[serde(default = "sac_default_demo_batch")]
    pub sac_demo_batch: usize,
    /// SAC: the weight of the Q-filtered behaviour-cloning term on the demonstrations (see
    /// [`crate::sac::SacConfig::bc_coef`]; 0 = the demonstrations only enter the critics'
    /// batch).
    #[serde(default)]
    pub sac_bc_coef: f32,
    /// SAC: the behaviour-cloning term counts only the demonstrations whose action the
    /// critics rate above the policy's mean (the Q-filter; on by default); off, all of them.
    #[serde(default = "yes")]
    pub sac_bc_q_filter: bool,
    /// SAC: the demonstrating expert's PD gains scaled by this (1 = the expert; 0.3 gives
    /// torques that do not chatter, [`Expert::with_gain_scale`]).
    #[serde(default = "one_f32")]
    pub sac_demo_gain_scale: f32,
    /// SAC: the demonstrating expert inserts with its stateless law
    /// ([`Expert::with_stateless_insert`]: from 3 cm of the pre-grasp point on, its action is
    /// a function of the state, with no set-point memory), so that the demonstrations' slide
    /// onto the handle is a label a policy of the state can fit (off = the expert's own
    /// set-point insertion).
    #[serde(default)]
    pub sac_demo_stateless_insert: bool,
    /// SAC: the weight of a cloning term on the replay buffer's own states towards the
    /// stateless insertion's labels (0 = off; [`crate::sac::SacConfig::relabel_coef`]):
    /// wherever a stored state lies inside the insertion's domain
    /// ([`Expert::insertion_label`]: the insertion's distance at most
    /// `sac_bc_relabel_max_distance_m`, the claws not yet shut on the bar), the policy's mean
    /// is pulled towards what the stateless insertion does there, in the run's action mode.
    /// DAgger inside SAC, for the slide onto the handle: the demonstrations show it only from
    /// the expert's own, aligned pre-grasp pose, which the learned teachers reach out of line
    /// (LEARNER_NOTES, session 21).
    #[serde(default)]
    pub sac_bc_relabel_coef: f32,
    /// SAC: where the relabelled cloning's domain ends (m of the insertion's distance,
    /// `corvid_env::task::insertion_distance`: 8 cm at the pre-grasp point in line, plus
    /// 5 cm per radian of heading error).
    #[serde(default = "sac_default_relabel_max_distance_m")]
    pub sac_bc_relabel_max_distance_m: f32,
    /// SAC: the relabelled cloning reads the true state rows where the actor reads perceived or
    /// noised ones (`actor_perceived_by`, `actor_state_noise_m`): a second actor pass on the
    /// true rows ([`crate::sac::SacConfig::relabel_reads_truth`]). Off, the default: it reads
    /// the actor's rows. The separating test of session 28's fine-tune, where the cloning on
    /// the perceived rows unlearnt the teacher: does the cloning's attenuation do it, or the
    /// Q step on those rows?
    #[serde(default)]
    pub sac_bc_relabel_true_state: bool,
    /// SAC: the relabelled cloning labels the approach too (off = the insertion's domain
    /// only): outside `sac_bc_relabel_max_distance_m`, the label is the expert's approach
    /// planned afresh from the stored state ([`Expert::approach_label`]: the first of the
    /// planner's routes that clears the tool and the object, a bounded step to its next
    /// waypoint), so every state but a held tool's has a label. Taken as the policy from the
    /// reset, the insertion's label alone grasps in 39 % of 200 episodes (it knocks the tool
    /// out of reach in the rest), with the approach 94 % (`corvid probe grasp --policy
    /// stateless-insertion`, `stateless-approach`). The labels are a function of the state,
    /// memoised per stored state (a planned route costs ≈ 0.1 ms).
    #[serde(default)]
    pub sac_bc_relabel_approach: bool,
    /// SAC: the actor reads the scene through a perception's error (σ in metres, 0 = off;
    /// [`corvid_env::scene_noise`]): in each episode the tool and the object are seen shifted,
    /// and the tool turned, by one draw (N(0, σ²) per axis, the turn N(0, (σ / 0.1 m)²) rad),
    /// as a pixel student's perception would see them. The critics, the relabelling's labels
    /// and the demonstrations read the true state (an asymmetric actor-critic). Why: a teacher
    /// trained on the exact scene needs it to the millimetre — the session-24 teacher, 62 %
    /// from the reset, falls to 47 % at σ = 5 mm and to 7 % at 2 cm (`corvid eval
    /// --state-noise-m`), which no student that sees 2.5 cm pixels can match.
    #[serde(default)]
    pub actor_state_noise_m: f32,
    /// SAC: the actor reads the scene as a pixel network's auxiliary head sees it (a
    /// checkpoint or run folder; `None` = the true state): every step the envs render their
    /// frames, the frozen perceiver's head predicts the tool's pose, the handle and the
    /// object, and those replace the scene entries of the actor's state
    /// ([`crate::perception::ScenePerceiver`]; the arm's entries and every speed stay true).
    /// The critics, the relabelling's labels and the demonstrations read the true state; the
    /// replay keeps the actor's rows beside the true ones. Why: a teacher trained on the exact
    /// scene falls from 62 % to 6–8 % steered by the best pretrained trunk (`corvid eval
    /// --perceived-by`), so a pixel student that copies it cannot do better; a teacher that
    /// learns on what the student's trunk sees is one a student with that trunk can copy
    /// (LEARNER_NOTES, sessions 26–27). Not with `actor_state_noise_m`.
    #[serde(default)]
    pub actor_perceived_by: Option<String>,
    /// SAC: DART's noise on the demonstrations' torques (σ, 0 = off): the executed torques
    /// are the expert's plus N(0, σ²), clamped; the behaviour-cloning target stays the
    /// expert's own action ([`crate::demos`]).
    #[serde(default)]
    pub sac_demo_action_noise: f32,
    /// SAC: the chance per step, while the expert keeps the claws open (before its grasp),
    /// that the demonstration's claws are shut for the next
    /// [`crate::demos::GRIPPER_FLIP_STEPS`] steps (0 = off), the target staying the
    /// expert's: the demonstrations then show claws shut away from the handle, and the
    /// expert opening them again (the learned teachers close them early and never reopen).
    #[serde(default)]
    pub sac_demo_gripper_flip: f32,
    /// Standard deviations from a state-independent log-std (the reference) instead of the
    /// policy head (the paper).
    pub state_independent_std: bool,
    /// The state-independent log-std's starting value (natural log of σ; 0 = σ 1, the
    /// reference's). Needs `state_independent_std`; with `log_std_bounded` it must lie in
    /// [ln 0.05, 0].
    #[serde(default)]
    pub log_std_init: f32,
    /// An exploration aid, not the paper's (0 = off, the paper's i.i.d. Gaussian noise):
    /// temporally correlated action noise. Each worker's standardised noise follows
    /// ε_t = ρ·ε_{t−1} + √(1 − ρ²)·ξ_t and the action is μ + σ·ε_t, so each step is still
    /// N(μ, σ²) marginally but the noise drifts over ≈ 1/(1 − ρ) steps, the kind of exploration
    /// that reaches and grasps the handle where white noise does not (`corvid probe grasp
    /// --policy correlated`, ENV_NOTES). The learner scores the whole action sequence: each
    /// action under its conditional distribution given the previous noise
    /// (`policy::ar1_condition`), and that previous noise as (a − μ)/σ of the step before
    /// (`policy::ar1_link_grads`), so the score-function gradient stays unbiased; the value
    /// function does not see the noise. A fresh stationary draw starts each episode.
    /// Checkpoints carry the noise; evaluation's sampled actions use it too. Caveat (measured
    /// on the reach learning test, LEARNER_NOTES session 13): K-FAC's Fisher treats the samples
    /// as independent, and consecutive samples' scores are strongly anti-correlated here, so it
    /// overestimates the curvature and ACKTR's steps are smaller than with i.i.d. noise.
    #[serde(default)]
    pub action_noise_correlation: f32,
    /// With `action_noise_correlation` ρ > 0 and ACKTR: K-FAC's Fisher of the whole action
    /// sequence, not of each step's conditional score taken as independent (the caveat above).
    /// For a policy whose mean and σ change smoothly from step to step (the network's
    /// do: consecutive observations differ by one frame) the sequence's Fisher is the i.i.d.
    /// one with the mean's part scaled by (1 − ρ)/(1 + ρ) and the σ's unchanged; the Fisher
    /// pass scores the taken actions under the marginal N(μ, σ) so, and the measured KL is the
    /// sequence's (each step's previous noise recomputed from the step before under the new
    /// parameters). Off by default (the runs before it).
    #[serde(default)]
    pub kfac_sequence_fisher: bool,
    /// Leaky ReLU on the value output (the paper).
    pub value_output_leaky: bool,
    /// A training aid, not the paper's (off): an asymmetric critic (Pinto et al. 2018). The
    /// value head reads the env's privileged state vector (27 entries, `corvid_env::STATE_NAMES`,
    /// normalised by running statistics) instead of the trunk ⊕ proprio; the policy still sees
    /// only pixels and proprioception, and the trained policy needs no state at test time.
    #[serde(default)]
    pub critic_sees_state: bool,
    /// A privileged teacher, not the paper's (off; needs `critic_sees_state`): the policy too
    /// reads the normalised state vector instead of pixels and proprioception, the envs render
    /// nothing (`ObsMode::State`) and the conv trunk is not built into the model, so an update
    /// costs the physics and two small MLPs. Such a policy needs the state at test time: it is
    /// a teacher for the pixel policy (DAgger) or a measure of what RL can learn here, never
    /// the study's result.
    #[serde(default)]
    pub actor_sees_state: bool,
    /// The state heads' input carries the insertion's geometry after the state vector (off;
    /// needs `critic_sees_state`; not the paper's): the handle seen from the claws in the
    /// tool's and the gripper's frames, the heading error, the insertion's distance
    /// ([`crate::state_input::insertion_features`]). A state MLP fits the stateless insertion's
    /// labels about 2.5× better with them (`crates/rl/examples/relabel_fit.rs`). The replay
    /// buffer and every dataset still hold the plain state vector; the normaliser appends the
    /// features ([`crate::state_input::StateNorm`]).
    #[serde(default)]
    pub state_insertion_features: bool,
    /// The PD action mode for a state policy (off; needs `actor_sees_state`): the policy's
    /// three joint outputs are set-point offsets (±1 = ±`policy::PD_OFFSET_MAX_RAD`) and the
    /// env gets the scripted expert's PD torques towards them ([`policy::pd_torques`]), so a
    /// zero action brakes the arm. The learner scores the policy's own outputs; DAgger's
    /// labels from such a teacher (`dagger_teacher_checkpoint`) are the torques it commands.
    /// With DAgger from the scripted expert, the expert labels in offsets
    /// ([`Expert::act_as_joint_offsets`]) at its own gains.
    #[serde(default)]
    pub joint_offset_actions: bool,
    /// The joint-target action mode for a state policy (off; needs `actor_sees_state`; not
    /// with `joint_offset_actions`): the policy's three joint outputs are absolute joint
    /// targets, ±1 at each joint's limits, and the env gets the scripted expert's PD torques
    /// towards them ([`policy::joint_target_torques`]): position control, where a held action
    /// holds a pose. SAC's demonstrations are then the expert's own targets
    /// ([`Expert::act_as_joint_targets`]). A DAgger student of such a teacher copies the
    /// torques it commands.
    #[serde(default)]
    pub joint_target_actions: bool,
    /// A training aid, not the paper's (1 = off): the policy decides every this many env
    /// steps and its action is held between (`VecEnv::set_action_repeat`; rewards summed over
    /// the held steps), so a rollout step is this many env steps (`global_step` counts env
    /// steps) and γ discounts per decision. Evaluation holds the action likewise
    /// (`NetConfig::action_repeat`). Measured: the scripted expert's PD law still solves the
    /// task with its command held for 2 steps at half its gains (`corvid expert --hold-steps`).
    /// Not with the PD action mode (its torques are computed once per decision) nor DAgger
    /// (its labels are per env step). At most `corvid_env::vec_env::MAX_ACTION_REPEAT`.
    #[serde(default = "one_step")]
    pub action_repeat: u32,
    /// A training aid, not the paper's (0 = off): an auxiliary head on the trunk predicts the
    /// scene's privileged positions ([`AUX_STATE_ENTRIES`]: the tool's pose, its handle and
    /// the object, in metres and as cos/sin), and this weight times their mean squared error
    /// joins the loss, on the rollout's batch and on DAgger's dataset. The trunk must then
    /// encode where the tool lies, which a policy at the reset pose needs and a clone does not
    /// learn by itself (LEARNER_NOTES session 11). The policy does not read the head, and the
    /// trained policy needs no state at test time. Needs `learner = "a2c"` (K-FAC has no
    /// block for the head). `metrics.csv` logs `aux_mse`.
    #[serde(default)]
    pub aux_state_coef: f32,
    /// Which targets the auxiliary head predicts (`"scene"`, the default: the tool's pose, its
    /// handle and the object; `"scene_and_pinch"`: those and the pinch point, the handle
    /// relative to the pinch in dm and the tool's angle relative to the gripper's heading as
    /// cos/sin, `crate::aux_state`). Only with `aux_state_coef` > 0.
    #[serde(default)]
    pub aux_state_targets: AuxTargetSet,
    /// Scale the rewards the learner sees by the running standard deviation of each worker's
    /// discounted return, clipped to ±10 (Gymnasium's `NormalizeReward`, the reference's
    /// `VecNormalize`). Off in the paper's config; metrics always report the raw rewards.
    #[serde(default)]
    pub normalize_rewards: bool,
    /// Standardise the advantages of each update's batch to mean 0 and standard deviation 1
    /// before the policy loss (as PPO implementations do). Off in the paper's config.
    #[serde(default)]
    pub normalize_advantages: bool,
    /// k_w, the distance scale of the reward's shaping terms (m). The paper's is the arena
    /// width, 1.15 m (`corvid_env::task::K_W_M`, the default), over which the reaching term is
    /// nearly flat; a shorter scale is a deviation from the paper, and the metrics then report
    /// the paper's reward beside the one trained on (`mean_episode_reward_paper`).
    #[serde(default = "paper_shaping_scale")]
    pub reward_shaping_scale_m: f32,
    /// A training aid, not the paper's (off by default): the learner's reward takes the
    /// insertion-shaped reach term, 0.125·r_ins (`corvid_env::task::insertion_distance`: the
    /// path onto the handle along the tool's axis, through a pre-grasp point behind it while
    /// the gripper is out of line), where the paper's gives 0.125·r_c1; every other stage is
    /// the paper's, at `reward_shaping_scale_m`. The env's own reward, the metrics' episode
    /// rewards and evaluation are unchanged. SAC's demonstrations are scored the same way.
    /// Needs `action_repeat = 1`.
    #[serde(default)]
    pub reward_insertion_shaping: bool,
    /// A training aid, not the paper's (0 = off): potential-based shaping (Ng et al. 1999) on
    /// the insertion's distance D (`corvid_env::task::insertion_distance`, read from the
    /// state vectors), Φ(s) = −c·D(s) with c this many reward units per metre, so the learner's
    /// reward gains γ·Φ(s′) − Φ(s) (Φ = 0 after a success). It leaves the optimal policy
    /// unchanged and pays for progress onto the handle along the tool's axis: at c = 10 a
    /// centimetre is 0.1, against the reach term's 0.125 per step at most. The env's reward,
    /// the metrics and evaluation are unchanged; SAC's demonstrations get it too.
    #[serde(default)]
    pub reward_insertion_potential_per_m: f32,
    /// A training aid, not the paper's (0 = off): the share of episodes in which the scripted
    /// expert plays the approach and the learner takes over shortly before the expert would close
    /// the claws on the handle (`corvid_env::vec_env::ExpertStarts`). The metrics split grasp and
    /// success rates by start (`*_expert_start`, `grasp_rate_from_reset`).
    #[serde(default)]
    pub expert_start_probability: f32,
    /// The handover is uniformly 0 to this many steps before the expert's closing step.
    #[serde(default)]
    pub expert_start_max_rewind_steps: u32,
    /// A training aid, not the paper's (off = `false`): the reverse curriculum over the expert's
    /// whole successful episode (`crate::curriculum`). It replaces `expert_start_*`: episodes
    /// start k steps before the expert's success, the frontier k moving back along the episode
    /// as the success rate from it holds. `metrics.csv` logs `curriculum_k`.
    #[serde(default)]
    pub curriculum: bool,
    /// A training aid, not the paper's (off = `false`): the start-pose curriculum
    /// (`crate::start_curriculum`). Needs `start_arm_behind_handle_m`: episodes start with the
    /// arm blended `start_arm_upright_blend` (the first rung) of the way from that near-handle
    /// pose to v0's upright one, the rung moving towards upright as the rung's grasp (or
    /// success) rate holds, while `start_curriculum_reset_share` of the episodes start from
    /// v0's upright arm (the run's other start settings kept); past blend 1 only that start
    /// remains. `metrics.csv` logs `start_blend` and the rates by start.
    #[serde(default)]
    pub start_curriculum: bool,
    /// How far the rung moves on an advance (and back on a retreat), in (0, 1]. Default 0.02:
    /// random exploration's grasp rate falls from 8.7 % to 0.3 % between blends 0.06 and 0.1
    /// (docs/ENV_NOTES.md), and rungs of 0.1 lost the grasp at the first move.
    #[serde(default = "start_curriculum_default_step")]
    pub start_curriculum_blend_step: f32,
    /// Episodes of the current rung its rate is measured over.
    #[serde(default = "start_curriculum_default_window")]
    pub start_curriculum_window_episodes: u32,
    /// Rate over the window that moves the rung towards upright.
    #[serde(default = "start_curriculum_default_advance")]
    pub start_curriculum_advance_threshold: f32,
    /// Rate over the window below which the rung moves back.
    #[serde(default = "start_curriculum_default_retreat")]
    pub start_curriculum_retreat_threshold: f32,
    /// Share of episodes that always start from the upright arm, in [0, 1).
    #[serde(default = "start_curriculum_default_reset_share")]
    pub start_curriculum_reset_share: f32,
    /// What the rung's rate counts: "grasp" (req2 at some step; the default) or "success".
    #[serde(default)]
    pub start_curriculum_measure: crate::start_curriculum::StartMeasure,
    /// The first frontier (steps before the expert's success).
    #[serde(default = "curriculum_default_k")]
    pub curriculum_start_k: u32,
    /// Steps the frontier moves per advance or retreat.
    #[serde(default = "curriculum_default_k")]
    pub curriculum_step_k: u32,
    /// Width of the window of rewinds below the frontier.
    #[serde(default = "curriculum_default_width")]
    pub curriculum_width: u32,
    /// Expert-start episodes the success rate is judged on.
    #[serde(default = "curriculum_default_window")]
    pub curriculum_window_episodes: u32,
    /// Success rate over the window that moves the frontier back.
    #[serde(default = "curriculum_default_advance")]
    pub curriculum_advance_threshold: f32,
    /// Success rate below which the frontier moves forward again.
    #[serde(default = "curriculum_default_retreat")]
    pub curriculum_retreat_threshold: f32,
    /// Share of episodes that always start from the reset.
    #[serde(default = "curriculum_default_reset_share")]
    pub curriculum_reset_share: f32,
    /// Frontier past which only the reset remains (the expert's episodes are shorter).
    #[serde(default = "curriculum_default_max_k")]
    pub curriculum_max_k: u32,
    /// A share of the curriculum's expert starts (0 = none) that are pre-grasp hand-overs
    /// instead (`expert_start_*`'s kind: 0 to `curriculum_grasp_max_rewind_steps` steps before
    /// the expert would close the claws), whatever the frontier; the frontier is judged on the
    /// success-anchored starts only, and so are the `*_expert_start` metrics (the
    /// grasp-anchored episodes count in the all-episode columns). Until the curriculum's
    /// reset-only phase, which has no expert starts. The grasp is where the frontier stalls,
    /// and the state policy learns it from such hand-overs (`results/state_teacher_grasp_seed1`).
    #[serde(default)]
    pub curriculum_grasp_share: f32,
    /// The grasp-anchored starts' largest rewind (steps before the expert's closing step).
    #[serde(default = "curriculum_default_grasp_rewind")]
    pub curriculum_grasp_max_rewind_steps: u32,
    /// The curriculum graduates to the reset alone only once the episodes started from the
    /// reset succeed this often over `curriculum_window_episodes` of them (0 = off: the
    /// frontier's own success is enough); until then the frontier holds where one more step
    /// would pass
    /// `curriculum_max_k`. Needs `curriculum_reset_share` > 0.
    #[serde(default)]
    pub curriculum_graduation_reset_success: f32,
    /// A training aid, not the paper's (0 = off): DAgger from the scripted expert (Ross et al.
    /// 2011). Each worker runs an expert that follows the worker's own episode and labels every
    /// visited state with its action a*; the loss gains this weight times −mean log π(a*|s), so
    /// the pixel policy learns the expert's actions on the states it visits itself (the expert
    /// sees the true state; the policy only pixels and proprioception). The policy-gradient term
    /// is dropped unless `dagger_policy_gradient`; the value head learns as usual. Not with
    /// expert starts or the curriculum. `metrics.csv` logs `imitation_mse`.
    #[serde(default)]
    pub dagger_imitation_coef: f32,
    /// DAgger's β: the probability that a step executes the expert's action instead of the
    /// policy's sample, at the first update ...
    #[serde(default = "dagger_default_expert_action_prob")]
    pub dagger_expert_action_prob: f32,
    /// ... falling linearly to 0 over this many updates (0: β stays at its first value).
    /// `metrics.csv` logs it as `expert_action_prob`.
    #[serde(default)]
    pub dagger_expert_action_decay_updates: u64,
    /// β holds at its first value for this many updates before it starts to fall (0, the
    /// default: it falls from the first update).
    #[serde(default)]
    pub dagger_expert_action_hold_updates: u64,
    /// Keep the policy-gradient term beside the imitation loss (valid only once β is 0: a step
    /// executed by the expert is not the policy's).
    #[serde(default)]
    pub dagger_policy_gradient: bool,
    /// DAgger's imitation loss: "likelihood" (the default) or "mean_squared_error" (see
    /// [`ImitationLoss`]); the online step and the dataset's steps both use it.
    #[serde(default)]
    pub dagger_imitation_loss: ImitationLoss,
    /// DAgger's teacher is the expert with its three torques low-pass filtered: label_t =
    /// (1 − α)·label_{t−1} + α·a*_t, restarting from 0 each episode (the gripper's command is
    /// not filtered). 1 (the default) is the expert itself. The expert's torques chatter (their
    /// step-to-step change exceeds their spread), and a chattering label is not a function of
    /// the observation; with α = 0.3 the filtered expert still solves 36 of 40 episodes
    /// (38 of 40 unfiltered).
    #[serde(default = "dagger_default_label_smoothing")]
    pub dagger_label_smoothing: f32,
    /// DAgger's aggregated dataset (0 = off, the online DAgger above): keep up to this many
    /// labelled samples of the workers' own states (≈ 31.7 KB of memory each; the oldest
    /// episodes leave first) and, after each update's step, take `dagger_replay_steps`
    /// RMSprop steps of the imitation loss alone on minibatches drawn from it. Needs
    /// `learner = "a2c"`. Checkpoints keep the dataset as episode logs and re-simulate its
    /// frames on load. `metrics.csv` logs `imitation_replay_mse`.
    #[serde(default)]
    pub dagger_replay_capacity: usize,
    /// DAgger's teacher follows the arm (0 = off): when the expert's joint target leads the arm
    /// by more than this (rad, any joint), its set-point restarts from the arm's pose
    /// ([`Expert::following_the_arm`]). Without it, on the student's states the expert's
    /// set-point runs ahead along its own plan (median lead 0.9–1.5 rad under random torques,
    /// 0.02–0.03 rad when it drives), and its labels are saturated torques towards a point the
    /// observation does not show. At 0.25 the expert alone solves 34 of 40 episodes (35 as
    /// it is), and with half its actions replaced by random ones 18 of 40 (12 as it is).
    #[serde(default)]
    pub dagger_teacher_follows_arm_rad: f32,
    /// DAgger's teacher is the expert with its PD gains scaled by this (1 = the expert;
    /// [`Expert::with_gain_scale`]); the executed expert actions (β) are the same teacher's.
    /// The expert's torques chatter: over 40 episodes their mean squared step-to-step change
    /// per joint is 1.13, more than their variance (0.45), because its gains put the loop at
    /// the edge of stability at 10 ms steps. At 0.3 they are smooth without any filter over
    /// time (0.017 against a variance of 0.12), so the label stays a function of the state,
    /// and the expert still solves 36 of 40 episodes (35 at 1).
    #[serde(default = "one_f32")]
    pub dagger_teacher_gain_scale: f32,
    /// DART (Laskey et al. 2017): the executed expert actions (those β picks) get i.i.d.
    /// Gaussian noise of this standard deviation on the three torques, clamped to [−1, 1];
    /// the labels stay the teacher's, and the gripper's command is not perturbed. The data
    /// then covers the states around the teacher's path, where a student that drifts needs
    /// its corrections, and not the path alone: on the teacher's path a clone generalises to
    /// new episodes (held-out error 0.046), on a drifting student's states it does not (0.43;
    /// LEARNER_NOTES session 11). 0 = off.
    #[serde(default)]
    pub dagger_teacher_action_noise: f32,
    /// Steps on the dataset after each update.
    #[serde(default = "dagger_default_replay_steps")]
    pub dagger_replay_steps: u32,
    /// Samples per step on the dataset (drawn uniformly, with replacement).
    #[serde(default = "dagger_default_replay_batch")]
    pub dagger_replay_batch: usize,
    /// DAgger's teacher is a trained state policy (`actor_sees_state`) instead of the scripted
    /// expert: a checkpoint folder, or a run folder (its latest checkpoint), relative to where
    /// `corvid train` runs. It labels each state with its mean action ([`StatePolicyTeacher`]);
    /// the executed teacher actions (β) are its labels. The scripted expert's own settings
    /// (`dagger_label_smoothing`, `dagger_teacher_follows_arm_rad`,
    /// `dagger_teacher_gain_scale`) do not apply. A resumed run reloads it from the same path:
    /// keep that checkpoint as it is.
    #[serde(default)]
    pub dagger_teacher_checkpoint: Option<String>,
    /// A warm start (not the paper's; none = random weights): the network, the
    /// proprioception normaliser and a state policy's state normaliser start as in this
    /// checkpoint (a checkpoint folder, or a run folder's latest checkpoint, relative to where
    /// `corvid train` runs), whose network settings must be this run's. Everything else — the
    /// optimizer, the return normaliser, the envs, the curriculum — starts fresh, and the
    /// checkpoint's log-std replaces `log_std_init`. A resumed run reads it again before its
    /// own checkpoint replaces it: keep that checkpoint as it is.
    #[serde(default)]
    pub init_checkpoint: Option<String>,
    /// With `init_checkpoint` and `state_independent_std`: the checkpoint may be a policy
    /// with the paper's σ head (`state_independent_std = false`, all else as this run's).
    /// Its network loads unchanged and σ becomes this run's state-independent log-std at
    /// `log_std_init` (0 = σ 1, the head's ceiling, where the paper's entropy bonus holds
    /// every run of its recipe: so the switch leaves the policy as it was). Why: at that
    /// ceiling the head's tanh is saturated and σ cannot fall even with the bonus off
    /// (results/acktr_paper_near_handle_entropy0_from6000_seed1); a log-std keeps its
    /// gradient. Off (the default), the network settings must match exactly.
    #[serde(default)]
    pub init_std_from_head: bool,
    /// The dataset keeps, of each episode, the observations of its first
    /// `dagger_replay_keep_first` steps and then of one step in `dagger_replay_keep_every`
    /// (1 = every step, as before), so the same capacity holds that many times more episodes
    /// and the reset pose's steps are sampled that many times more often than the rest.
    /// Labels and actions of every step are kept (the episode must re-simulate). Why: a
    /// student's states within one episode are alike, and the fits of LEARNER_NOTES
    /// session 11 generalised with the number of distinct episodes (80 → 400: held-out
    /// 0.37–0.44 → 0.20–0.28), while the run's 60,000 samples held only ≈ 120 of them and
    /// each sample was drawn ≈ 1.4 times before it left.
    #[serde(default = "one_u32")]
    pub dagger_replay_keep_every: u32,
    /// See `dagger_replay_keep_every` (0 = no steps kept beyond the thinning's).
    #[serde(default)]
    pub dagger_replay_keep_first: u32,
    /// Perception pretraining (a training aid, not the paper's; 0 = off): before the first
    /// update, this many Adam steps fit the pixel trunk and the auxiliary head
    /// (`aux_state_coef` > 0, `aux_state_targets`) to the auxiliary targets alone, on frames
    /// of `perception_pretrain_episodes` scripted-expert episodes (every 4th step; every other
    /// round of the workers' tools with N(0, 0.5²) on the torques), the rate falling from `perception_pretrain_lr`
    /// to 0 along a half cosine (`crate::perception`). Why: DAgger's students see the
    /// handle-to-pinch gap to 4–6 cm, the teacher needs ≈ 5 mm, and the trunk trained for
    /// perception alone reached ≈ 1.5 cm (LEARNER_NOTES, session 25). It runs once, when the
    /// run is created; the run's checkpoint at update 0 holds its result and the run folder's
    /// `perception_pretrain.csv` its held-out errors.
    #[serde(default)]
    pub perception_pretrain_steps: u64,
    /// See `perception_pretrain_steps`: the expert episodes whose frames are fitted (1 in 64,
    /// at least 2, more are held out for the report). ≈ 84 frames an episode, 32 KB each.
    #[serde(default)]
    pub perception_pretrain_episodes: u64,
    /// See `perception_pretrain_steps`: Adam's learning rate at the first step.
    #[serde(default = "perception_default_lr")]
    pub perception_pretrain_lr: f32,
    /// See `perception_pretrain_steps`: frames per Adam step.
    #[serde(default = "perception_default_batch")]
    pub perception_pretrain_batch: usize,
    /// See `perception_pretrain_steps` (0 = off: the fit draws from the same frames
    /// throughout): streaming, a fresh expert episode's frames replace the oldest episode's
    /// every this many Adam steps, so a long fit sees more distinct frames than memory holds
    /// (each Adam step draws 32; an episode gives ≈ 84). Why: session 25's fits overfitted
    /// (training-set errors ⅔ of the held-out ones) and each ×4 in frames bought precision.
    #[serde(default)]
    pub perception_pretrain_new_episode_every: u64,
    /// See `perception_pretrain_steps` (0 = off): the pool's episodes give a frame at every
    /// step, not every 4th, while the pinch is within this distance of the handle (m), unheld.
    /// Why: the handle-to-pinch gap before the grasp is the perception a teacher steered by the
    /// trunk misses most (`corvid eval --perceived-parts`, LEARNER_NOTES session 27), and an
    /// episode spends few steps there. The held-out frames stay every 8th step.
    #[serde(default)]
    pub perception_pretrain_dense_within_m: f32,
    /// See `perception_pretrain_steps` (1 = off): the weight of the two handle-minus-pinch
    /// targets' squared errors in the pretraining's loss, the others' 1 (`aux_state_targets =
    /// "scene_and_pinch"` only). The run's auxiliary loss after the phase is unweighted.
    #[serde(default = "one_f32")]
    pub perception_pretrain_gap_weight: f32,
    /// See `perception_pretrain_steps` (off by default): the phase goes on fitting the network
    /// `init_checkpoint` loads (a perceiver already pretrained) instead of refusing it: a warm
    /// restart, with a fresh Adam and its own cosine from `perception_pretrain_lr`, on the pool
    /// this config draws (the same pool as the loaded fit's when its episodes and seed are
    /// the same). The proprioception normaliser is refitted to the pool. Why: the phase cannot
    /// resume mid-way, and 120,000 more steps after a 120,000-step fit fit into a session
    /// where a 240,000-step fit does not (LEARNER_NOTES, session 28).
    #[serde(default)]
    pub perception_pretrain_from_init: bool,
    /// SAC with `init_checkpoint` (off by default: fresh critics): the two critics, their
    /// targets and the temperature start as in that checkpoint too (a SAC run's whose critics
    /// read the same inputs); their optimizers and the replay start fresh. Why: a fine-tune of
    /// a trained teacher under a changed actor input (`actor_perceived_by`) keeps critics that
    /// already value the true state, instead of a dip while fresh ones learn.
    #[serde(default)]
    pub sac_init_critics: bool,
}

fn perception_default_lr() -> f32 {
    1e-3
}

fn perception_default_batch() -> usize {
    32
}

fn one_u32() -> u32 {
    1
}

fn dagger_default_replay_steps() -> u32 {
    4
}

fn dagger_default_replay_batch() -> usize {
    360
}

fn dagger_default_label_smoothing() -> f32 {
    1.0
}

fn dagger_default_expert_action_prob() -> f32 {
    1.0
}

fn one_f32() -> f32 {
    1.0
}
fn yes() -> bool {
    true
}

fn one() -> u64 {
    1
}
fn ppo_default_lr() -> f32 {
    3e-4
}
fn ppo_default_epochs() -> usize {
    4
}
fn ppo_default_minibatches() -> usize {
    4
}
fn ppo_default_clip() -> f32 {
    0.2
}
fn sac_default_lr() -> f32 {
    3e-4
}
fn sac_default_batch() -> usize {
    256
}
fn sac_default_hidden() -> usize {
    256
}
fn sac_default_tau() -> f32 {
    0.005
}
fn sac_default_target_entropy() -> f32 {
    -(ACTION_DIM as f32)
}
fn sac_default_init_alpha() -> f32 {
    0.1
}
fn sac_default_capacity() -> usize {
    200_000
}
fn sac_default_learning_starts() -> usize {
    5_000
}
fn sac_default_relabel_max_distance_m() -> f32 {
    0.15
}

/// A state teacher of SAC's relabelled cloning ([`crate::sac::StateTeacher`]), owned.
type InsertionTeacher<'a> = dyn Fn(&[f32; STATE_DIM]) -> Option<[f32; ACTION_DIM]> + Sync + 'a;

/// The relabelling teacher's answers by the state's bits (`sac_bc_relabel_approach`): the
/// label is a pure function of the state, a replay state is drawn ≈ 20 times in its life, and
/// a planned route costs ≈ 0.1 ms. Emptied when it holds [`LABEL_MEMO_MAX`] states; it changes
/// no result, so checkpoints do not keep it.
#[derive(Default)]
pub(crate) struct LabelMemo(
    std::sync::Mutex<std::collections::HashMap<[u32; STATE_DIM], Option<[f32; ACTION_DIM]>>>,
);

/// [`LabelMemo`]'s size limit (states; ≈ 100 MB): 3 × the default replay's capacity.
const LABEL_MEMO_MAX: usize = 600_000;

impl LabelMemo {
    fn get_or(
        &self,
        v: &[f32; STATE_DIM],
        label: impl FnOnce() -> Option<[f32; ACTION_DIM]>,
    ) -> Option<[f32; ACTION_DIM]> {
        let key = v.map(f32::to_bits);
        let mut m = self.0.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(l) = m.get(&key) {
            return *l;
        }
        let l = label();
        if m.len() >= LABEL_MEMO_MAX {
            m.clear();
        }
        m.insert(key, l);
        l
    }
}

/// The state teacher of `sac_bc_relabel_coef`: the stateless insertion's label
/// ([`Expert::insertion_label`]; a fresh expert, so the IK solution nearest the arm's pose)
/// of a raw state vector, as an action of `net`'s action mode — torque shares (the expert's
/// gains × `sac_demo_gain_scale`), PD set-point offsets (the joint target less the joints, in
/// units of [`policy::PD_OFFSET_MAX_RAD`]) or joint targets (the PD modes apply the expert's
/// own gains, as their demonstrations do) — with the gripper's command. With
/// `sac_bc_relabel_approach`, the approach's label ([`Expert::approach_label`]) outside the
/// insertion's domain, memoised in `memo`.
fn insertion_teacher<'a>(
    config: &TrainConfig,
    net: NetConfig,
    memo: &'a LabelMemo,
) -> Box<InsertionTeacher<'a>> {
    let expert = Expert::new().with_gain_scale(config.sac_demo_gain_scale);
    let bar = config
        .start_settings()
        .handle_width_m
        .unwrap_or(corvid_env::params::TOOL_BAR_WIDTH_M);
    let max_distance = config.sac_bc_relabel_max_distance_m;
    let approach = config.sac_bc_relabel_approach;
    let label = move |v: &[f32; STATE_DIM]| {
        let l = if approach {
            expert.approach_label(
                v,
                bar,
                max_distance,
                corvid_env::expert::APPROACH_LABEL_SPEED_SCALE,
            )?
        } else {
            expert.insertion_label(v, bar, max_distance)?
        };
        let gripper = l.action[3];
        let joints = if net.joint_target_actions {
            policy::action_of_joint_target(l.joint_target)
        } else if net.joint_offset_actions {
            [0, 1, 2]
                .map(|i| ((l.joint_target[i] - v[i]) / policy::PD_OFFSET_MAX_RAD).clamp(-1.0, 1.0))
        } else {
            [l.action[0], l.action[1], l.action[2]]
        };
        Some([joints[0], joints[1], joints[2], gripper])
    };
    if approach {
        Box::new(move |v: &[f32; STATE_DIM]| memo.get_or(v, || label(v)))
    } else {
        Box::new(label)
    }
}

fn sac_default_demo_batch() -> usize {
    64
}
fn sac_default_gradient_steps() -> usize {
    1
}
fn curriculum_default_k() -> u32 {
    20
}
fn curriculum_default_width() -> u32 {
    40
}
fn curriculum_default_window() -> u32 {
    100
}
fn curriculum_default_advance() -> f32 {
    0.5
}
fn curriculum_default_retreat() -> f32 {
    0.1
}
fn curriculum_default_reset_share() -> f32 {
    0.2
}
fn curriculum_default_max_k() -> u32 {
    500
}

fn curriculum_default_grasp_rewind() -> u32 {
    20
}
fn start_curriculum_default_step() -> f32 {
    0.02
}
fn start_curriculum_default_window() -> u32 {
    200
}
fn start_curriculum_default_advance() -> f32 {
    0.1
}
fn start_curriculum_default_retreat() -> f32 {
    0.02
}
fn start_curriculum_default_reset_share() -> f32 {
    0.25
}

fn one_step() -> u32 {
    1
}

fn paper_shaping_scale() -> f32 {
    task::K_W_M
}
fn v0_tool_angle_spread() -> f32 {
    StartSettings::V0.tool_angle_spread_rad
}
fn v0_handle_radius() -> [f32; 2] {
    StartSettings::V0.handle_radius_m
}

impl Default for TrainConfig {
    fn default() -> Self {
        let workers = ["T", "L_right", "L_left", "I"]
            .iter()
            .flat_map(|t| [t.to_string(), t.to_string(), t.to_string()])
            .collect();
        TrainConfig {
            seed: 1,
            updates: 19_000,
            num_steps: 30,
            workers,
            gamma: 0.99,
            gae_lambda: 0.95,
            value_coef: 0.5,
            entropy_coef: 0.01,
            learner: Learner::Acktr,
            kfac_lr: 0.25,
            kfac_momentum: 0.9,
            kfac_stat_decay: 0.99,
            kfac_damping: 1e-2,
            kfac_kl_clip: 1e-3,
            kfac_eig_every: 10,
            kfac_stat_rows_fraction: 1.0,
            kfac_stat_subsample: StatSubsample::RandomRows,
            kl_every: 1,
            kfac_stats_every: 1,
            kfac_warmup_updates: 0,
            kfac_stat_mean_start: false,
            kfac_clip_total_step: false,
            kfac_precondition_log_std: false,
            log_std_bounded: false,
            kfac_value_own_trust_region: false,
            critic_sees_state: false,
            actor_sees_state: false,
            state_insertion_features: false,
            joint_offset_actions: false,
            joint_target_actions: false,
            action_repeat: 1,
            aux_state_coef: 0.0,
            aux_state_targets: AuxTargetSet::Scene,
            start_tool_angle_spread_rad: v0_tool_angle_spread(),
            start_handle_radius_m: v0_handle_radius(),
            start_arm_behind_handle_m: None,
            start_arm_upright_blend: None,
            env_claw_length_m: None,
            env_claw_max_opening_m: None,
            env_handle_width_m: None,
            env_arena_metres_per_pixel: None,
            init: crate::network::Init::Glorot,
            a2c_lr: 7e-4,
            a2c_rmsprop_warm_start: false,
            freeze_trunk: false,
            ppo_lr: ppo_default_lr(),
            ppo_epochs: ppo_default_epochs(),
            ppo_minibatches: ppo_default_minibatches(),
            ppo_clip: ppo_default_clip(),
            sac_lr: sac_default_lr(),
            sac_batch: sac_default_batch(),
            sac_hidden: sac_default_hidden(),
            sac_tau: sac_default_tau(),
            sac_target_entropy: sac_default_target_entropy(),
            sac_init_alpha: sac_default_init_alpha(),
            sac_reward_scale: 1.0,
            sac_buffer_capacity: sac_default_capacity(),
            sac_learning_starts: sac_default_learning_starts(),
            sac_backup_entropy: false,
            sac_gradient_steps: sac_default_gradient_steps(),
            sac_demo_episodes: 0,
            sac_demo_batch: sac_default_demo_batch(),
            sac_bc_coef: 0.0,
            sac_bc_q_filter: true,
            sac_demo_gain_scale: 1.0,
            sac_demo_stateless_insert: false,
            sac_bc_relabel_coef: 0.0,
            sac_bc_relabel_max_distance_m: sac_default_relabel_max_distance_m(),
            sac_bc_relabel_approach: false,
            sac_bc_relabel_true_state: false,
            actor_state_noise_m: 0.0,
            actor_perceived_by: None,
            sac_demo_action_noise: 0.0,
            sac_demo_gripper_flip: 0.0,
            state_independent_std: false,
            log_std_init: 0.0,
            action_noise_correlation: 0.0,
            kfac_sequence_fisher: false,
            value_output_leaky: true,
            normalize_rewards: false,
            normalize_advantages: false,
            reward_shaping_scale_m: task::K_W_M,
            reward_insertion_shaping: false,
            reward_insertion_potential_per_m: 0.0,
            expert_start_probability: 0.0,
            expert_start_max_rewind_steps: 0,
            curriculum: false,
            curriculum_start_k: curriculum_default_k(),
            curriculum_step_k: curriculum_default_k(),
            curriculum_width: curriculum_default_width(),
            curriculum_window_episodes: curriculum_default_window(),
            curriculum_advance_threshold: curriculum_default_advance(),
            curriculum_retreat_threshold: curriculum_default_retreat(),
            curriculum_reset_share: curriculum_default_reset_share(),
            curriculum_max_k: curriculum_default_max_k(),
            curriculum_grasp_share: 0.0,
            curriculum_grasp_max_rewind_steps: curriculum_default_grasp_rewind(),
            curriculum_graduation_reset_success: 0.0,
            start_curriculum: false,
            start_curriculum_blend_step: start_curriculum_default_step(),
            start_curriculum_window_episodes: start_curriculum_default_window(),
            start_curriculum_advance_threshold: start_curriculum_default_advance(),
            start_curriculum_retreat_threshold: start_curriculum_default_retreat(),
            start_curriculum_reset_share: start_curriculum_default_reset_share(),
            start_curriculum_measure: crate::start_curriculum::StartMeasure::Grasp,
            dagger_imitation_coef: 0.0,
            dagger_expert_action_prob: dagger_default_expert_action_prob(),
            dagger_expert_action_decay_updates: 0,
            dagger_expert_action_hold_updates: 0,
            dagger_policy_gradient: false,
            dagger_imitation_loss: ImitationLoss::Likelihood,
            dagger_label_smoothing: dagger_default_label_smoothing(),
            dagger_replay_capacity: 0,
            dagger_teacher_follows_arm_rad: 0.0,
            dagger_teacher_gain_scale: 1.0,
            dagger_teacher_action_noise: 0.0,
            dagger_teacher_checkpoint: None,
            init_checkpoint: None,
            init_std_from_head: false,
            dagger_replay_steps: dagger_default_replay_steps(),
            dagger_replay_batch: dagger_default_replay_batch(),
            dagger_replay_keep_every: 1,
            dagger_replay_keep_first: 0,
            perception_pretrain_steps: 0,
            perception_pretrain_episodes: 0,
            perception_pretrain_lr: perception_default_lr(),
            perception_pretrain_batch: perception_default_batch(),
            perception_pretrain_new_episode_every: 0,
            perception_pretrain_dense_within_m: 0.0,
            perception_pretrain_gap_weight: 1.0,
            perception_pretrain_from_init: false,
            sac_init_critics: false,
        }
    }
}

impl TrainConfig {
    /// The reward the learner trains on for an env step that gave `env_reward` and ended in
    /// `info`: the env's, or with `reward_insertion_shaping` the insertion-shaped one
    /// (`corvid_env::task::insertion_shaped_reward`).
    pub fn learner_reward(&self, env_reward: f32, info: &corvid_env::Info) -> f32 {
        if !self.reward_insertion_shaping {
            return env_reward;
        }
        let q = info.state.joints;
        task::insertion_shaped_reward(
            &info.terms,
            &info.points,
            q[0] + q[1] + q[2],
            info.state.tool_pose[2],
            self.reward_shaping_scale_m,
        )
    }

    /// The potential-based shaping term of a transition from the raw state `before` to
    /// `after` (`reward_insertion_potential_per_m`; 0 when off): γ·Φ(after) − Φ(before) with
    /// Φ = −c·D, and Φ(after) = 0 when the transition `terminated` (a success).
    pub fn insertion_potential_term(
        &self,
        before: &[f32; STATE_DIM],
        after: &[f32; STATE_DIM],
        terminated: bool,
    ) -> f32 {
        let c = self.reward_insertion_potential_per_m;
        if c == 0.0 {
            return 0.0;
        }
        let d_before = corvid_env::state_obs::insertion_distance_of_state(before);
        let d_after = if terminated {
            0.0
        } else {
            corvid_env::state_obs::insertion_distance_of_state(after)
        };
        c * (d_before - self.gamma * d_after)
    }

    /// Checks the values; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        if self.workers.is_empty() {
            return Err("workers: at least one worker is needed".into());
        }
        for w in &self.workers {
            ToolChoice::parse(w).map_err(|e| format!("workers: {e}"))?;
        }
        let positive = [
            ("num_steps", self.num_steps as f32),
            ("kfac_lr", self.kfac_lr),
            ("kfac_kl_clip", self.kfac_kl_clip),
            ("kfac_damping", self.kfac_damping),
            ("a2c_lr", self.a2c_lr),
            ("ppo_lr", self.ppo_lr),
            ("ppo_clip", self.ppo_clip),
            ("ppo_epochs", self.ppo_epochs as f32),
            ("ppo_minibatches", self.ppo_minibatches as f32),
            ("sac_lr", self.sac_lr),
            ("sac_batch", self.sac_batch as f32),
            ("sac_hidden", self.sac_hidden as f32),
            ("sac_tau", self.sac_tau),
            ("sac_init_alpha", self.sac_init_alpha),
            ("sac_reward_scale", self.sac_reward_scale),
            ("sac_buffer_capacity", self.sac_buffer_capacity as f32),
            ("kfac_eig_every", self.kfac_eig_every as f32),
            ("kfac_stats_every", self.kfac_stats_every as f32),
            ("kfac_stat_rows_fraction", self.kfac_stat_rows_fraction),
            ("reward_shaping_scale_m", self.reward_shaping_scale_m),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} must be positive, got {v}"));
            }
        }
        for (name, v) in [
            ("gamma", self.gamma),
            ("gae_lambda", self.gae_lambda),
            ("kfac_momentum", self.kfac_momentum),
            ("kfac_stat_decay", self.kfac_stat_decay),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(format!("{name} must be in [0, 1], got {v}"));
            }
        }
        if self.learner == Learner::Ppo {
            if !self.actor_sees_state {
                return Err("learner = \"ppo\" is for a state policy (actor_sees_state = true): its minibatches are forwarded again from the states, and a pixel rollout keeps no frames for that".into());
            }
            if self.ppo_minibatches > self.num_steps * self.workers.len() {
                return Err(format!(
                    "ppo_minibatches {} exceeds the batch of num_steps × workers = {} samples",
                    self.ppo_minibatches,
                    self.num_steps * self.workers.len()
                ));
            }
            if self.action_noise_correlation > 0.0 {
                return Err(
                    "learner = \"ppo\" scores i.i.d. actions: set action_noise_correlation = 0"
                        .into(),
                );
            }
            if self.dagger_imitation_coef > 0.0 {
                return Err(
                    "dagger_imitation_coef: learner = \"ppo\" has no imitation loss; set it to 0"
                        .into(),
                );
            }
        }
        let noise = self.actor_state_noise_m;
        if !(noise.is_finite() && noise >= 0.0) {
            return Err(format!(
                "actor_state_noise_m must be a distance in metres (finite, ≥ 0; 0 = off), got {noise}"
            ));
        }
        if noise > 0.0 && self.learner != Learner::Sac {
            return Err("actor_state_noise_m is SAC's (learner = \"sac\"): its replay buffer keeps each transition's error beside the true state".into());
        }
        if self.actor_perceived_by.is_some() {
            if self.learner != Learner::Sac {
                return Err("actor_perceived_by is SAC's (learner = \"sac\"): its replay buffer keeps the actor's perceived states beside the true ones".into());
            }
            if noise > 0.0 {
                return Err("actor_perceived_by and actor_state_noise_m are two perceptions of the scene: choose one".into());
            }
        }
        if self.learner == Learner::Sac {
            if !self.actor_sees_state {
                return Err("learner = \"sac\" is for a state policy (actor_sees_state = true): its replay buffer holds states, not frames".into());
            }
            if self.sac_tau.is_nan() || self.sac_tau > 1.0 {
                return Err(format!("sac_tau must be in (0, 1], got {}", self.sac_tau));
            }
            if !self.sac_target_entropy.is_finite() {
                return Err(format!(
                    "sac_target_entropy must be a number, got {}",
                    self.sac_target_entropy
                ));
            }
            let off_policy = [
                (
                    "action_noise_correlation",
                    self.action_noise_correlation > 0.0,
                ),
                (
                    "normalize_rewards (use sac_reward_scale)",
                    self.normalize_rewards,
                ),
                ("dagger_imitation_coef", self.dagger_imitation_coef > 0.0),
                ("dagger_replay_capacity", self.dagger_replay_capacity > 0),
            ];
            for (name, on) in off_policy {
                if on {
                    return Err(format!(
                        "{name}: not with learner = \"sac\" (its critics score i.i.d. actions of the env's own rewards)"
                    ));
                }
            }
            if !(self.sac_bc_coef >= 0.0 && self.sac_bc_coef.is_finite()) {
                return Err(format!(
                    "sac_bc_coef must be a number ≥ 0 (0 = off), got {}",
                    self.sac_bc_coef
                ));
            }
            if self.sac_bc_coef > 0.0 && self.sac_demo_episodes == 0 {
                return Err("sac_bc_coef: the behaviour-cloning term is on the demonstrations; set sac_demo_episodes > 0".into());
            }
            if self.sac_demo_episodes > 0 && self.sac_demo_batch == 0 {
                return Err("sac_demo_batch must be at least 1 with sac_demo_episodes".into());
            }
            let g = self.sac_demo_gain_scale;
            if !(g > 0.0 && g.is_finite()) {
                return Err(format!(
                    "sac_demo_gain_scale must be a number > 0 (1 = the expert's gains), got {g}"
                ));
            }
            let sd = self.sac_demo_action_noise;
            if !(sd >= 0.0 && sd.is_finite()) {
                return Err(format!(
                    "sac_demo_action_noise must be a number ≥ 0 (0 = off), got {sd}"
                ));
            }
            let p = self.sac_demo_gripper_flip;
            if !(0.0..=1.0).contains(&p) {
                return Err(format!(
                    "sac_demo_gripper_flip must be a probability in [0, 1] (0 = off), got {p}"
                ));
            }
            let (w, r) = (self.sac_bc_relabel_coef, self.sac_bc_relabel_max_distance_m);
            if !(w >= 0.0 && w.is_finite()) {
                return Err(format!(
                    "sac_bc_relabel_coef must be a number ≥ 0 (0 = off), got {w}"
                ));
            }
            if !(r > 0.0 && r.is_finite()) {
                return Err(format!(
                    "sac_bc_relabel_max_distance_m must be a distance > 0 (m), got {r}"
                ));
            }
            if self.sac_bc_relabel_approach && w == 0.0 {
                return Err("sac_bc_relabel_approach labels the approach for the relabelled cloning: set sac_bc_relabel_coef > 0".into());
            }
            if w > 0.0 && self.env_claw_length_m.is_some() {
                return Err("sac_bc_relabel_coef with env_claw_length_m: the insertion's labels read v0's claw length; leave env_claw_length_m unset".into());
            }
            if w > 0.0 && self.action_repeat != 1 {
                return Err("sac_bc_relabel_coef: the insertion's labels are per env step; set action_repeat = 1".into());
            }
            if self.sac_demo_stateless_insert && self.sac_demo_episodes == 0 {
                return Err("sac_demo_stateless_insert: the stateless insertion is the demonstrations' expert's; set sac_demo_episodes > 0".into());
            }
            if (sd > 0.0 || p > 0.0) && self.sac_demo_episodes == 0 {
                return Err("sac_demo_action_noise / sac_demo_gripper_flip: the noise is on the demonstrations; set sac_demo_episodes > 0".into());
            }
        } else if self.sac_demo_episodes > 0
            || self.sac_bc_coef != 0.0
            || self.sac_bc_relabel_coef != 0.0
            || self.sac_demo_stateless_insert
        {
            return Err(
                "sac_demo_episodes / sac_bc_coef / sac_bc_relabel_coef / sac_demo_stateless_insert: demonstrations and their cloning are SAC's (set learner = \"sac\")"
                    .into(),
            );
        }
        self.expert_starts()
            .validate()
            .map_err(|e| format!("expert_start_probability: {e}"))?;
        if self.curriculum {
            if self.expert_start_probability > 0.0 {
                return Err(
                    "curriculum: the reverse curriculum replaces expert_start_probability (set it to 0)"
                        .into(),
                );
            }
            self.curriculum_config().validate()?;
        } else if self.curriculum_grasp_share != 0.0 {
            return Err(format!(
                "curriculum_grasp_share = {}: a share of the reverse curriculum's starts (set curriculum = true, or use expert_start_probability)",
                self.curriculum_grasp_share
            ));
        }
        if let Some(b) = self.start_arm_upright_blend {
            if !(0.0..=1.0).contains(&b) {
                return Err(format!("start_arm_upright_blend must be in [0, 1] (0 = the pose start_arm_behind_handle_m names, 1 = upright), got {b}"));
            }
            if self.start_arm_behind_handle_m.is_none() {
                return Err("start_arm_upright_blend blends the pose start_arm_behind_handle_m names with the upright one: set start_arm_behind_handle_m too".into());
            }
        }
        self.start_settings()
            .validate()
            .map_err(|e| format!("start settings: {e}"))?;
        if self.start_curriculum {
            if self.expert_start_probability > 0.0 {
                return Err(format!("start_curriculum judges a rung by the policy's own grasps: expert_start_probability must be 0 with it, got {}", self.expert_start_probability));
            }
            if self.start_arm_behind_handle_m.is_none() {
                return Err("start_curriculum walks the start pose from the near-handle one to upright: set start_arm_behind_handle_m".into());
            }
            if self.curriculum || self.dagger() {
                return Err("start_curriculum does not combine with the reverse curriculum (curriculum) or DAgger".into());
            }
            self.start_curriculum_config().validate()?;
        }
        if self.env_arena_metres_per_pixel.is_some() && self.reward_shaping_scale_m == task::K_W_M {
            let width = self.start_settings().arena().width_m();
            return Err(format!(
                "env_arena_metres_per_pixel: set reward_shaping_scale_m too (the paper's k_w is the arena's width, {width:.4} m in this arena; the default {} m is v0's)",
                task::K_W_M
            ));
        }
        let (coef, beta) = (self.dagger_imitation_coef, self.dagger_expert_action_prob);
        if !(coef.is_finite() && coef >= 0.0) {
            return Err(format!(
                "dagger_imitation_coef must be a number ≥ 0 (0 = off), got {coef}"
            ));
        }
        let alpha = self.dagger_label_smoothing;
        if !(alpha > 0.0 && alpha <= 1.0) {
            return Err(format!(
                "dagger_label_smoothing must be in (0, 1] (1 = the expert's own actions), got {alpha}"
            ));
        }
        if !(0.0..=1.0).contains(&beta) {
            return Err(format!(
                "dagger_expert_action_prob must be in [0, 1], got {beta}"
            ));
        }
        if let Some(path) = &self.dagger_teacher_checkpoint {
            if !self.dagger() {
                return Err(format!(
                    "dagger_teacher_checkpoint {path:?}: the teacher is DAgger's; set dagger_imitation_coef > 0"
                ));
            }
            let scripted = [
                ("dagger_label_smoothing", self.dagger_label_smoothing != 1.0),
                (
                    "dagger_teacher_follows_arm_rad",
                    self.dagger_teacher_follows_arm_rad != 0.0,
                ),
                (
                    "dagger_teacher_gain_scale",
                    self.dagger_teacher_gain_scale != 1.0,
                ),
            ];
            if let Some((name, _)) = scripted.iter().find(|(_, set)| *set) {
                return Err(format!(
                    "{name}: a setting of the scripted expert; it does not apply to a dagger_teacher_checkpoint"
                ));
            }
        }
        if !(1..=corvid_env::vec_env::MAX_ACTION_REPEAT).contains(&self.action_repeat) {
            return Err(format!(
                "action_repeat must be 1 (off) to {} env steps, got {}",
                corvid_env::vec_env::MAX_ACTION_REPEAT,
                self.action_repeat
            ));
        }
        let c = self.reward_insertion_potential_per_m;
        if !(c.is_finite() && c >= 0.0) {
            return Err(format!(
                "reward_insertion_potential_per_m must be a number ≥ 0 (0 = off), got {c}"
            ));
        }
        if self.reward_insertion_shaping && self.action_repeat != 1 {
            return Err("reward_insertion_shaping needs action_repeat = 1: the shaped reach term is read from each env step's own state".into());
        }
        if self.action_repeat > 1 && self.joint_offset_actions {
            return Err("action_repeat > 1 with joint_offset_actions: the PD torques would be computed once and held, which the PD law does not survive; use torque actions".into());
        }
        if self.action_repeat > 1 && self.dagger() {
            return Err("action_repeat > 1 with DAgger: the teacher labels every env step; use action_repeat = 1".into());
        }
        if self.joint_offset_actions
            && self.dagger()
            && (self.dagger_teacher_checkpoint.is_some() || self.dagger_teacher_gain_scale != 1.0)
        {
            return Err("joint_offset_actions with DAgger: the scripted expert labels in set-point offsets at its own gains; a dagger_teacher_checkpoint or dagger_teacher_gain_scale does not apply".into());
        }
        if self.joint_offset_actions && self.sac_demo_action_noise > 0.0 {
            return Err("sac_demo_action_noise with joint_offset_actions: DART's noise is in torque units; the demonstrations here are set-point offsets".into());
        }
        if self.joint_offset_actions
            && self.sac_demo_episodes > 0
            && self.sac_demo_gain_scale != 1.0
        {
            return Err("sac_demo_gain_scale with joint_offset_actions: the demonstrations are the expert's set-point offsets through the PD law at its own gains; set sac_demo_gain_scale = 1".into());
        }
        if self.joint_target_actions {
            if self.joint_offset_actions {
                return Err(
                    "joint_target_actions and joint_offset_actions: choose one action mode".into(),
                );
            }
            if !self.actor_sees_state {
                return Err("joint_target_actions: the joint-target action mode is a state policy's (set actor_sees_state = true)".into());
            }
            if self.action_repeat > 1 {
                return Err("action_repeat > 1 with joint_target_actions: the PD torques would be computed once and held; use torque actions".into());
            }
            if self.dagger() {
                return Err("joint_target_actions with DAgger: the scripted expert labels only torques or offsets; train such a policy with RL".into());
            }
            if self.sac_demo_action_noise > 0.0 {
                return Err("sac_demo_action_noise with joint_target_actions: DART's noise is in torque units; the demonstrations here are joint targets".into());
            }
            if self.sac_demo_episodes > 0 && self.sac_demo_gain_scale != 1.0 {
                return Err("sac_demo_gain_scale with joint_target_actions: the demonstrations are the expert's joint targets through the PD law at its own gains; set sac_demo_gain_scale = 1".into());
            }
        }
        if self.state_insertion_features && !self.critic_sees_state {
            return Err("state_insertion_features: the features are the state heads' input (set critic_sees_state = true)".into());
        }
        if self.joint_offset_actions && !self.actor_sees_state {
            return Err("joint_offset_actions: the PD action mode is a state policy's (set actor_sees_state = true)".into());
        }
        if self.actor_sees_state {
            if !self.critic_sees_state {
                return Err("actor_sees_state: a state policy needs critic_sees_state = true (both heads read the state)".into());
            }
            if self.aux_state_coef > 0.0 {
                return Err("actor_sees_state: a state policy reads no pixels; it has no trunk for the auxiliary head (aux_state_coef)".into());
            }
        }
        if self.dagger_expert_action_hold_updates > 0
            && self.dagger_expert_action_decay_updates == 0
        {
            return Err(format!(
                "dagger_expert_action_hold_updates = {}: β holds before it falls; set dagger_expert_action_decay_updates > 0 (with 0 it never falls)",
                self.dagger_expert_action_hold_updates
            ));
        }
        if self.sac_bc_relabel_true_state {
            if self.learner != Learner::Sac || self.sac_bc_relabel_coef <= 0.0 {
                return Err("sac_bc_relabel_true_state: it is the relabelled cloning's (set learner = \"sac\" and sac_bc_relabel_coef > 0)".into());
            }
            if self.actor_perceived_by.is_none() && self.actor_state_noise_m == 0.0 {
                return Err("sac_bc_relabel_true_state: the actor reads the true state already (set actor_perceived_by or actor_state_noise_m)".into());
            }
        }
        if self.freeze_trunk {
            if self.learner != Learner::A2c {
                return Err(format!(
                    "freeze_trunk: the frozen trunk is for learner = \"a2c\" (RMSprop), got {:?}",
                    self.learner
                ));
            }
            if self.actor_sees_state {
                return Err("freeze_trunk: a state policy has no pixel trunk to freeze (actor_sees_state = true)".into());
            }
        }
        if self.dagger() && (self.curriculum || self.expert_start_probability > 0.0) {
            return Err(
                "dagger_imitation_coef: DAgger's expert follows episodes from the reset; it does not combine with expert starts or the curriculum"
                    .into(),
            );
        }
        let tol = self.dagger_teacher_follows_arm_rad;
        if !(tol.is_finite() && tol >= 0.0) {
            return Err(format!(
                "dagger_teacher_follows_arm_rad must be a number ≥ 0 (0 = off), got {tol}"
            ));
        }
        let g = self.dagger_teacher_gain_scale;
        if !(g.is_finite() && g > 0.0) {
            return Err(format!(
                "dagger_teacher_gain_scale must be a number > 0 (1 = the expert's gains), got {g}"
            ));
        }
        let noise = self.dagger_teacher_action_noise;
        if !(noise.is_finite() && noise >= 0.0) {
            return Err(format!(
                "dagger_teacher_action_noise must be a number ≥ 0 (0 = off), got {noise}"
            ));
        }
        if noise > 0.0 && !self.dagger() {
            return Err("dagger_teacher_action_noise: the noise is on DAgger's expert actions; set dagger_imitation_coef > 0".into());
        }
        let rho = self.action_noise_correlation;
        if !(rho.is_finite() && (0.0..1.0).contains(&rho)) {
            return Err(format!(
                "action_noise_correlation must be a number in [0, 1) (0 = i.i.d., the paper's), got {rho}"
            ));
        }
        if self.kfac_sequence_fisher && (rho == 0.0 || self.learner != Learner::Acktr) {
            return Err("kfac_sequence_fisher is K-FAC's Fisher under correlated noise: it needs learner = \"acktr\" and action_noise_correlation > 0".into());
        }
        let aux = self.aux_state_coef;
        if !(aux.is_finite() && aux >= 0.0) {
            return Err(format!(
                "aux_state_coef must be a number ≥ 0 (0 = off), got {aux}"
            ));
        }
        if aux == 0.0 && self.aux_state_targets != AuxTargetSet::Scene {
            return Err(
                "aux_state_targets chooses the auxiliary head's targets; set aux_state_coef > 0"
                    .into(),
            );
        }
        if self.perception_pretrain_steps > 0 {
            if aux == 0.0 {
                return Err("perception_pretrain_steps fits the auxiliary head: set aux_state_coef > 0 (and aux_state_targets)".into());
            }
            if self.init_checkpoint.is_some() && !self.perception_pretrain_from_init {
                return Err("perception_pretrain_steps trains the network from its random weights; with init_checkpoint it would refit the loaded trunk and replace its normaliser (choose one, or set perception_pretrain_from_init = true to go on fitting the loaded network)".into());
            }
            if self.perception_pretrain_episodes == 0 {
                return Err("perception_pretrain_steps needs perception_pretrain_episodes > 0 (the expert episodes whose frames it fits)".into());
            }
            let lr = self.perception_pretrain_lr;
            if !(lr.is_finite() && lr > 0.0) {
                return Err(format!(
                    "perception_pretrain_lr must be a number > 0, got {lr}"
                ));
            }
            if self.perception_pretrain_batch == 0 {
                return Err("perception_pretrain_batch must be ≥ 1".into());
            }
            let dense = self.perception_pretrain_dense_within_m;
            if !(dense.is_finite() && dense >= 0.0) {
                return Err(format!(
                    "perception_pretrain_dense_within_m must be a distance in metres (finite, ≥ 0; 0 = off), got {dense}"
                ));
            }
            let w = self.perception_pretrain_gap_weight;
            if !(w.is_finite() && w > 0.0) {
                return Err(format!(
                    "perception_pretrain_gap_weight must be a number > 0 (1 = off), got {w}"
                ));
            }
            if w != 1.0 && self.aux_state_targets != crate::aux_state::AuxTargetSet::SceneAndPinch {
                return Err("perception_pretrain_gap_weight weights the handle-minus-pinch targets: set aux_state_targets = \"scene_and_pinch\"".into());
            }
        } else if self.perception_pretrain_episodes > 0
            || self.perception_pretrain_new_episode_every > 0
            || self.perception_pretrain_dense_within_m != 0.0
            || self.perception_pretrain_gap_weight != 1.0
            || self.perception_pretrain_from_init
        {
            return Err("perception_pretrain_episodes / _new_episode_every / _dense_within_m / _gap_weight / _from_init are the pretraining's settings; set perception_pretrain_steps > 0".into());
        }
        if self.perception_pretrain_from_init && self.init_checkpoint.is_none() {
            return Err("perception_pretrain_from_init goes on fitting the network init_checkpoint loads: name one".into());
        }
        if self.sac_init_critics && (self.learner != Learner::Sac || self.init_checkpoint.is_none())
        {
            return Err("sac_init_critics loads a SAC run's critics from init_checkpoint: set learner = \"sac\" and init_checkpoint".into());
        }
        if aux > 0.0 && self.learner != Learner::A2c {
            return Err("aux_state_coef: the auxiliary head is trained by RMSprop (K-FAC has no block for it); set learner = \"a2c\"".into());
        }
        if self.dagger_replay_capacity == 0
            && (self.dagger_replay_keep_every != 1 || self.dagger_replay_keep_first != 0)
        {
            return Err("dagger_replay_keep_every / dagger_replay_keep_first thin DAgger's dataset; set dagger_replay_capacity > 0".into());
        }
        if self.dagger_replay_capacity > 0 {
            if !self.dagger() {
                return Err("dagger_replay_capacity: the dataset is DAgger's; set dagger_imitation_coef > 0".into());
            }
            if self.learner != Learner::A2c {
                return Err("dagger_replay_capacity: the steps on the dataset are RMSprop's; set learner = \"a2c\"".into());
            }
            if self.dagger_replay_keep_every == 0 {
                return Err("dagger_replay_keep_every must be at least 1 (1 = every step)".into());
            }
            if self.dagger_replay_steps == 0 || self.dagger_replay_batch == 0 {
                return Err(format!(
                    "dagger_replay_steps and dagger_replay_batch must be at least 1 with a dataset, got {} and {}",
                    self.dagger_replay_steps, self.dagger_replay_batch
                ));
            }
        }
        let l0 = self.log_std_init;
        if !l0.is_finite() {
            return Err(format!("log_std_init must be a number, got {l0}"));
        }
        if l0 != 0.0 && !self.state_independent_std {
            return Err("log_std_init: applies only to a state-independent log-std (set state_independent_std = true)".into());
        }
        if self.log_std_bounded
            && !(crate::network::STD_MIN.ln()..=crate::network::STD_MAX.ln()).contains(&l0)
        {
            return Err(format!(
                "log_std_init must lie in [ln 0.05, ln 1] = [-3.0, 0] with log_std_bounded, got {l0}"
            ));
        }
        if self.init_std_from_head
            && (self.init_checkpoint.is_none() || !self.state_independent_std)
        {
            return Err("init_std_from_head turns the σ head of the policy init_checkpoint loads into a state-independent log-std: it needs init_checkpoint and state_independent_std = true".into());
        }
        if !self.state_independent_std {
            for (name, on) in [
                ("kfac_precondition_log_std", self.kfac_precondition_log_std),
                ("log_std_bounded", self.log_std_bounded),
            ] {
                if on {
                    return Err(format!(
                        "{name}: applies only to a state-independent log-std (set state_independent_std = true)"
                    ));
                }
            }
        }
        Ok(())
    }

    /// Whether DAgger from the scripted expert is on.
    pub fn dagger(&self) -> bool {
        self.dagger_imitation_coef > 0.0
    }

    /// A fresh DAgger teacher for an episode.
    pub fn dagger_teacher(&self) -> Expert {
        let expert = match self.dagger_teacher_follows_arm_rad {
            t if t > 0.0 => Expert::following_the_arm(t),
            _ => Expert::new(),
        };
        if self.dagger_teacher_gain_scale == 1.0 {
            expert
        } else {
            expert.with_gain_scale(self.dagger_teacher_gain_scale)
        }
    }

    /// Which steps of an episode DAgger's dataset keeps as samples.
    pub fn dagger_replay_keep(&self) -> KeepSteps {
        KeepSteps {
            first: self.dagger_replay_keep_first as usize,
            every: self.dagger_replay_keep_every as usize,
        }
    }

    /// DAgger's β after `updates_done` updates: the probability that a step executes the
    /// expert's action.
    pub fn dagger_beta(&self, updates_done: u64) -> f32 {
        let b = self.dagger_expert_action_prob;
        let falling = updates_done.saturating_sub(self.dagger_expert_action_hold_updates);
        match self.dagger_expert_action_decay_updates {
            0 => b,
            d => b * (1.0 - falling as f32 / d as f32).max(0.0),
        }
    }

    /// The auxiliary head's target map (None without `aux_state_coef`).
    pub fn aux_targets(&self) -> Option<AuxTargets> {
        (self.aux_state_coef > 0.0).then(|| AuxTargets::new(self.aux_state_targets))
    }

    /// What the envs' observations carry: the state alone for a state policy (unless a
    /// perceiver reads its frames: `actor_perceived_by`), else pixels.
    pub fn obs_mode(&self) -> ObsMode {
        if self.actor_sees_state && self.actor_perceived_by.is_none() {
            ObsMode::State
        } else {
            ObsMode::Pixels
        }
    }

    /// The network's settings.
    pub fn net_config(&self) -> NetConfig {
        NetConfig {
            state_independent_std: self.state_independent_std,
            value_output_leaky: self.value_output_leaky,
            init: self.init,
            critic_sees_state: self.critic_sees_state,
            actor_sees_state: self.actor_sees_state,
            joint_offset_actions: self.joint_offset_actions,
            joint_target_actions: self.joint_target_actions,
            action_repeat: self.action_repeat,
            state_features: self.state_insertion_features,
            aux_outputs: if self.aux_state_coef > 0.0 {
                self.aux_state_targets.outputs()
            } else {
                0
            },
        }
    }

    /// How the tool lies at reset, and the gripper's geometry.
    pub fn start_settings(&self) -> StartSettings {
        StartSettings {
            tool_angle_spread_rad: self.start_tool_angle_spread_rad,
            handle_radius_m: self.start_handle_radius_m,
            arm_behind_handle_m: self.start_arm_behind_handle_m,
            claw_length_m: self.env_claw_length_m,
            claw_max_opening_m: self.env_claw_max_opening_m,
            handle_width_m: self.env_handle_width_m,
            arena_metres_per_pixel: self.env_arena_metres_per_pixel,
            arm_upright_blend: self.start_arm_upright_blend,
        }
    }

    /// The environments' expert-start setting without a curriculum.
    pub fn expert_starts(&self) -> ExpertStarts {
        ExpertStarts {
            probability: self.expert_start_probability,
            max_rewind_steps: self.expert_start_max_rewind_steps,
            ..ExpertStarts::default()
        }
    }

    /// SAC's settings, from the `sac_*` fields and `gamma`.
    pub fn sac_config(&self) -> crate::sac::SacConfig {
        crate::sac::SacConfig {
            gamma: self.gamma,
            tau: self.sac_tau,
            lr: self.sac_lr,
            batch: self.sac_batch,
            hidden: self.sac_hidden,
            target_entropy: self.sac_target_entropy,
            init_alpha: self.sac_init_alpha,
            reward_scale: self.sac_reward_scale,
            capacity: self.sac_buffer_capacity,
            backup_entropy: self.sac_backup_entropy,
            demo_batch: self.sac_demo_batch,
            bc_coef: self.sac_bc_coef,
            bc_q_filter: self.sac_bc_q_filter,
            relabel_coef: self.sac_bc_relabel_coef,
            relabel_reads_truth: self.sac_bc_relabel_true_state,
        }
    }

    /// The start-pose curriculum's settings.
    pub fn start_curriculum_config(&self) -> crate::start_curriculum::StartCurriculumConfig {
        crate::start_curriculum::StartCurriculumConfig {
            first_blend: self.start_arm_upright_blend.unwrap_or(0.0),
            blend_step: self.start_curriculum_blend_step,
            window_episodes: self.start_curriculum_window_episodes,
            advance_threshold: self.start_curriculum_advance_threshold,
            retreat_threshold: self.start_curriculum_retreat_threshold,
            reset_share: self.start_curriculum_reset_share,
            measure: self.start_curriculum_measure,
        }
    }

    /// The start the start-pose curriculum graduates to: these settings with v0's upright arm.
    pub fn upright_start_settings(&self) -> StartSettings {
        StartSettings {
            arm_behind_handle_m: None,
            arm_upright_blend: None,
            ..self.start_settings()
        }
    }

    /// The reverse curriculum's settings.
    pub fn curriculum_config(&self) -> crate::curriculum::CurriculumConfig {
        crate::curriculum::CurriculumConfig {
            start_k: self.curriculum_start_k,
            step_k: self.curriculum_step_k,
            width: self.curriculum_width,
            window_episodes: self.curriculum_window_episodes,
            advance_threshold: self.curriculum_advance_threshold,
            retreat_threshold: self.curriculum_retreat_threshold,
            reset_share: self.curriculum_reset_share,
            max_k: self.curriculum_max_k,
            grasp_share: self.curriculum_grasp_share,
            grasp_max_rewind: self.curriculum_grasp_max_rewind_steps,
            graduation_reset_success: self.curriculum_graduation_reset_success,
        }
    }
}

/// One row of `metrics.csv`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Metrics {
    /// Updates done.
    pub update: u64,
    /// Environment steps done (all workers).
    pub global_step: u64,
    /// Mean return of the episodes finished during this update (NaN if none).
    pub mean_episode_reward: f32,
    /// Their mean length.
    pub mean_episode_length: f32,
    /// Share of them that reached req2 (grasp) at some step.
    pub grasp_rate: f32,
    /// Share of them that reached req1 (the gripper at the handle) at some step.
    pub reach_rate: f32,
    /// Their mean return under the paper's reward (k_w = arena width); equal to
    /// `mean_episode_reward` unless `reward_shaping_scale_m` is set.
    pub mean_episode_reward_paper: f32,
    /// Share that succeeded.
    pub success_rate: f32,
    /// Success rate of T episodes.
    pub success_rate_t: f32,
    /// Of L (either tip) episodes.
    pub success_rate_l: f32,
    /// Of I episodes.
    pub success_rate_i: f32,
    /// Episodes finished during this update.
    pub episodes: u32,
    /// −mean(adv·log π).
    pub policy_loss: f32,
    /// mean((R − v)²).
    pub value_loss: f32,
    /// Mean entropy of the policy.
    pub entropy: f32,
    /// K-FAC's ν (1 for A2C).
    pub kl_scale: f32,
    /// Updates skipped by a guard so far.
    pub skipped_steps: u64,
    /// The step's real KL(π_old ‖ π_new), mean over the batch (NaN when not measured).
    pub kl: f32,
    /// The KL that K-FAC's running factors predict for the step (policy and value head; NaN
    /// for A2C). Compare with `kl + kl_value`.
    pub kl_predicted: f32,
    /// The value head's measured share of the Fisher's KL model, 2·mean(Δv²).
    pub kl_value: f32,
    /// Environment steps per second of this update (rollout and learning).
    pub env_steps_per_s: f32,
    /// Share of the finished episodes that began with the expert's approach (0 unless
    /// `expert_start_probability` is set).
    pub expert_start_rate: f32,
    /// Grasp rate of those episodes (NaN if none).
    pub grasp_rate_expert_start: f32,
    /// Their success rate (NaN if none).
    pub success_rate_expert_start: f32,
    /// Grasp rate of the episodes the learner played from the reset (NaN if none).
    pub grasp_rate_from_reset: f32,
    /// Their success rate (NaN if none).
    pub success_rate_from_reset: f32,
    /// The reverse curriculum's frontier after this update (steps before the expert's success;
    /// 0 in its last phase, the reset alone; NaN without a curriculum).
    pub curriculum_k: f32,
    /// DAgger: mean squared difference of the policy's mean action from the expert's over the
    /// update's batch, before the step (NaN without DAgger).
    pub imitation_mse: f32,
    /// DAgger's β for this update's rollout (NaN without DAgger).
    pub expert_action_prob: f32,
    /// DAgger's steps on the aggregated dataset: their mean error before each step; SAC with
    /// `sac_bc_relabel_coef`: the mean ‖μ − a_T‖²/4 over the replay states the teacher
    /// labelled (NaN without either).
    pub imitation_replay_mse: f32,
    /// The auxiliary head's mean squared error on the update's batch before its step (NaN
    /// without `aux_state_coef`).
    pub aux_mse: f32,
    /// SAC's α after the update's last gradient step (NaN for the other learners, and before
    /// SAC's first step).
    pub sac_alpha: f32,
    /// SAC: the mean over the update's gradient steps of min(Q₁, Q₂) at the batch's states
    /// and fresh actions (NaN as `sac_alpha`).
    pub sac_q_mean: f32,
    /// SAC with demonstrations: the share of the demonstrations drawn that passed the
    /// Q-filter (the critics rate the expert's action above the policy's mean), over the
    /// update's gradient steps (NaN without demonstrations). Their ‖μ − a_E‖²/4 is
    /// `imitation_mse`.
    pub sac_demo_filter_share: f32,
    /// SAC with `sac_bc_relabel_coef`: the share of the replay batches' states inside the
    /// stateless insertion's domain, over the update's gradient steps (NaN without it). Their
    /// ‖μ − a_T‖²/4 is `imitation_replay_mse`.
    pub sac_relabel_share: f32,
    /// The start curriculum's rung after this update (the blend towards upright; 1 + its step
    /// once only the upright start remains; NaN without it).
    pub start_blend: f32,
    /// The share of this update's finished episodes that started at a rung (NaN without the
    /// start curriculum; `grasp_rate_from_reset` and `success_rate_from_reset` then count the
    /// upright starts only).
    pub start_variant_rate: f32,
    /// The grasp rate of those rung episodes (NaN without any) ...
    pub grasp_rate_start_variant: f32,
    /// ... and their success rate.
    pub success_rate_start_variant: f32,
    /// Where this update's time went (ms).
    #[serde(skip)]
    pub phases_ms: Phases,
}

/// Time of an update's phases (ms).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Phases {
    /// Acting in the environments (forward passes of batch 12, env steps).
    pub rollout: f32,
    /// The update's forward pass and the loss's backward pass.
    pub forward_backward: f32,
    /// The Fisher loss's backward pass.
    pub fisher: f32,
    /// K-FAC's factor statistics.
    pub factors: f32,
    /// Eigendecompositions.
    pub eig: f32,
    /// Preconditioning and applying the step.
    pub precondition: f32,
    /// The second forward pass that measures the step's KL.
    pub kl: f32,
}

/// Mixed into the run's seed for the perception pretraining's batch draws.
const PRETRAIN_BATCH_SALT: u64 = 0x9E2C_BA7C_0000_0000;
const PRETRAIN_FROM_INIT_BATCH_SALT: u64 = 0x9E2C_BA7C_F0F0_0000;

/// A progress report of [`Trainer::pretrain_perception`].
#[derive(Debug, Clone)]
pub struct PretrainReport {
    /// Adam steps done.
    pub step: u64,
    /// Adam steps in all.
    pub steps: u64,
    /// Frames fitted.
    pub train_frames: usize,
    /// Frames held out (other episodes) for the report.
    pub held_out_frames: usize,
    /// The auxiliary head's errors on the held-out frames: its mean squared error per target,
    /// and its median errors by the pinch's distance from the handle.
    pub held_out: crate::perception::PerceptionErrors,
    /// Seconds since the phase began (collection included).
    pub seconds: f64,
}

/// A training run in memory.
pub struct Trainer {
    /// Settings.
    pub config: TrainConfig,
    /// The network.
    pub net: Network,
    pub(crate) opt: Optimizer,
    pub(crate) norm: RunningNorm,
    pub(crate) venv: VecEnv,
    pub(crate) rng: Rng,
    pub(crate) pixels: Vec<Vec<u8>>,
    pub(crate) proprio: Vec<Vec<f32>>,
    /// Each worker's current state vector (read only by an asymmetric critic).
    pub(crate) state: Vec<[f32; STATE_DIM]>,
    /// The asymmetric critic's state normaliser (updated only with `critic_sees_state`).
    pub(crate) critic_norm: StateNorm,
    pub(crate) episode_return: Vec<f32>,
    pub(crate) episode_grasped: Vec<bool>,
    pub(crate) episode_reached: Vec<bool>,
    /// Whether each worker's current episode began with the expert's approach.
    pub(crate) episode_expert_start: Vec<bool>,
    /// Whether each env's current episode is a grasp-anchored expert start.
    pub(crate) episode_grasp_anchored: Vec<bool>,
    /// Whether each worker's current episode was drawn to start from the reset
    /// (`EpisodeLog::drawn_from_reset`).
    pub(crate) episode_drawn_from_reset: Vec<bool>,
    /// With the start curriculum: each worker's current episode's rung (`None`: it started
    /// from the upright arm).
    pub(crate) episode_start_blend: Vec<Option<f32>>,
    /// ... and the schedule's move count then (`StartCurriculum::is_current`).
    pub(crate) episode_start_moves: Vec<u64>,
    /// Each worker's unfinished return under the paper's reward.
    pub(crate) episode_return_paper: Vec<f32>,
    pub(crate) tools: Vec<Option<ToolKind>>,
    /// Updates done.
    pub updates_done: u64,
    pub(crate) skipped: u64,
    /// Each worker's running discounted return (for `normalize_rewards`).
    pub(crate) discounted_return: Vec<f64>,
    /// Statistics of the discounted returns (for `normalize_rewards`).
    pub(crate) return_norm: RunningNorm,
    /// conv1's patches of the last rollout, reused as the next one's buffer.
    patch_buffer: Vec<f32>,
    /// The reverse curriculum's state (with `config.curriculum`).
    pub curriculum: Option<Curriculum>,
    /// The start-pose curriculum's state (with `config.start_curriculum`).
    pub start_curriculum: Option<crate::start_curriculum::StartCurriculum>,
    /// DAgger: each worker's teacher, following the worker's current episode (fresh at each
    /// reset; unused without DAgger).
    pub(crate) teachers: Vec<Teacher>,
    /// DAgger's teacher when it is a trained state policy (`dagger_teacher_checkpoint`).
    pub(crate) state_teacher: Option<StatePolicyTeacher>,
    /// DAgger's aggregated dataset (with `dagger_replay_capacity`).
    pub dagger_dataset: Option<DaggerDataset>,
    /// Correlated exploration: each worker's standardised noise of its last step, `[n, 4]`
    /// (empty without `action_noise_correlation`).
    pub(crate) action_noise: Vec<f32>,
    /// SAC's critics, optimisers and replay buffer (`learner = "sac"`).
    pub sac: Option<Box<crate::sac::Sac>>,
    /// The relabelling teacher's memoised labels (`sac_bc_relabel_approach`).
    pub(crate) label_memo: LabelMemo,
    /// The frozen perception the SAC actor reads the scene through (`actor_perceived_by`).
    pub(crate) perceiver: Option<crate::perception::ScenePerceiver>,
    /// The workers' current states as the perceiver saw them at the end of the last step (a
    /// batch-n pass over the same frames the next step would read; `None` after a restore,
    /// when the next step computes it, with the same batch, afresh).
    pub(crate) perceived_carry: Option<Vec<[f32; STATE_DIM]>>,
}

/// What a rollout gathered, step-major (`[t][env]`) like its forward passes.
pub(crate) struct Rollout {
    proprio: Vec<f32>,
    /// The asymmetric critic's normalised states, step-major (empty without it).
    critic_state: Vec<f32>,
    forward: Forward,
    pub(crate) actions: Vec<f32>,
    /// DAgger's labels, step-major like `actions` (empty without DAgger).
    pub(crate) expert_actions: Vec<f32>,
    /// The auxiliary head's targets, step-major (empty without `aux_state_coef`).
    aux_targets: Vec<f32>,
    /// Each action's previous standardised noise, step-major (empty with i.i.d. noise).
    noise_prev: Vec<f32>,
    /// Which sample's action made each one's previous noise (`Batch::noise_links`).
    noise_links: Vec<u32>,
    /// Per env, its `num_steps` transitions.
    transitions: Vec<Vec<Transition>>,
    finished: Vec<Finished>,
}

struct Finished {
    ret: f32,
    ret_paper: f32,
    len: u32,
    grasped: bool,
    reached: bool,
    success: bool,
    expert_start: bool,
    grasp_anchored: bool,
    /// Drawn to start from the reset (not an expert start whose expert failed).
    drawn_from_reset: bool,
    /// The start curriculum's rung it started at (`None`: not a rung's episode).
    start_blend: Option<f32>,
    /// The start curriculum's move count when it started.
    start_moves: u64,
    tool: Option<ToolKind>,
}

/// An episode's start-curriculum rung, from its log (`None` unless the mix drew the rung).
pub(crate) fn start_blend_of(log: &corvid_env::vec_env::EpisodeLog) -> Option<f32> {
    match (log.start_variant, log.start) {
        (true, Some(s)) => Some(s.arm_upright_blend.unwrap_or(0.0)),
        _ => None,
    }
}

impl Trainer {
    /// Changes k_w of the reward's shaping terms from the next step on (the config records
    /// it, so checkpoints carry it). Not finite or not positive is an error.
    pub fn set_reward_shaping_scale(&mut self, metres: f32) -> Result<(), EnvError> {
        self.venv.set_shaping_scale(metres)?;
        self.config.reward_shaping_scale_m = metres;
        Ok(())
    }

    /// Changes K-FAC's learning rate from the next update on (the config records it, so
    /// checkpoints carry it). An error for A2C, or for a rate that is not a positive number.
    pub fn set_kfac_lr(&mut self, lr: f32) -> Result<(), String> {
        if !lr.is_finite() || lr <= 0.0 {
            return Err(format!("must be a positive number, got {lr}"));
        }
        match &mut self.opt {
            Optimizer::Kfac(k) => k.config.lr = lr,
            Optimizer::Rmsprop(_) => return Err("the run's learner is a2c, not acktr".into()),
        }
        self.config.kfac_lr = lr;
        Ok(())
    }

    /// A new run: network, optimizer, environments reset from the seed.
    pub fn new(config: TrainConfig) -> Result<Trainer, EnvError> {
        let mut net = Network::new(config.net_config(), config.seed);
        net.log_std.fill(config.log_std_init);
        let mut norm = RunningNorm::new(PROPRIO_IN);
        let mut critic_norm = StateNorm::new(config.state_insertion_features);
        if let Some(path) = &config.init_checkpoint {
            let (init, proprio, state) = crate::checkpoint::load_init(
                std::path::Path::new(path),
                config.net_config(),
                config.init_std_from_head,
            )
            .map_err(EnvError::BadSetting)?;
            net = init;
            if config.init_std_from_head {
                // The head's σ half is no longer read; σ starts where log_std_init says.
                net.log_std.fill(config.log_std_init);
            }
            norm = proprio;
            if let Some(state) = state {
                critic_norm = state;
            }
        }
        let state_teacher = config
            .dagger_teacher_checkpoint
            .as_ref()
            .map(|p| StatePolicyTeacher::load(std::path::Path::new(p)))
            .transpose()
            .map_err(EnvError::BadSetting)?;
        let mut config = config;
        let perceiver = match &config.actor_perceived_by {
            Some(p) => {
                // A run folder names its latest checkpoint *now*: the run keeps that folder,
                // so that a resume (or the perceiver run going on) never swaps the perception.
                let dir = crate::checkpoint::resolve(std::path::Path::new(p))
                    .map_err(|e| EnvError::BadSetting(format!("actor_perceived_by {p}: {e}")))?;
                let perceiver = crate::perception::ScenePerceiver::load(&dir)
                    .map_err(|e| EnvError::BadSetting(format!("actor_perceived_by: {e}")))?;
                config.actor_perceived_by = Some(dir.display().to_string());
                Some(perceiver)
            }
            None => None,
        };
        if state_teacher
            .as_ref()
            .is_some_and(|t| t.perceiver.is_some())
            && config.obs_mode() == ObsMode::State
        {
            return Err(EnvError::BadSetting(
                "dagger_teacher_checkpoint: that teacher reads the scene through a perceiver (its run's actor_perceived_by), which needs the student's frames; a state-policy student renders none".into(),
            ));
        }
        let opt = Optimizer::new(&config, &net);
        let tools = config
            .workers
            .iter()
            .map(|w| ToolChoice::parse(w))
            .collect::<Result<Vec<_>, _>>()?;
        let mut venv = VecEnv::new(tools, PAPER_STACK);
        venv.set_shaping_scale(config.reward_shaping_scale_m)?;
        venv.set_start_settings(config.start_settings())?;
        venv.set_obs_mode(config.obs_mode());
        venv.set_action_repeat(config.action_repeat)?;
        let curriculum = config
            .curriculum
            .then(|| Curriculum::new(config.curriculum_config()));
        venv.set_expert_starts(match &curriculum {
            Some(c) => c.expert_starts(),
            None => config.expert_starts(),
        })?;
        let start_curriculum = config.start_curriculum.then(|| {
            crate::start_curriculum::StartCurriculum::new(config.start_curriculum_config())
        });
        if let Some(c) = &start_curriculum {
            venv.set_start_mix(Some(
                c.mix(config.upright_start_settings(), config.start_settings()),
            ))?;
        }
        let first = venv.reset(config.seed.wrapping_mul(1000))?;
        let episode_start_blend = venv.logs().iter().map(start_blend_of).collect();
        let episode_expert_start = venv.logs().iter().map(|l| l.expert_steps > 0).collect();
        let episode_grasp_anchored = venv.logs().iter().map(|l| l.grasp_anchored).collect();
        let episode_drawn_from_reset = venv.logs().iter().map(|l| l.drawn_from_reset).collect();
        let n = first.len();
        let config_seed = config.seed;
        let config_replay = config.dagger_replay_capacity;
        let config_keep = config.dagger_replay_keep();
        let config_teacher = config.dagger_teacher();
        let config_rho = config.action_noise_correlation;
        let rngs_at_reset = venv.logs().iter().map(|l| l.rng_at_reset.clone()).collect();
        let mut sac = (config.learner == Learner::Sac)
            .then(|| Box::new(crate::sac::Sac::new(config.sac_config(), &net, config.seed)));
        if let Some(sac) = &mut sac {
            if config.sac_init_critics {
                let path = config
                    .init_checkpoint
                    .as_ref()
                    .expect("validated: sac_init_critics needs init_checkpoint");
                crate::checkpoint::load_init_critics(std::path::Path::new(path), sac)
                    .map_err(EnvError::BadSetting)?;
            }
            if config.sac_demo_episodes > 0 {
                (sac.demos, sac.demo_targets) = crate::demos::expert_demonstrations(&config)?;
            }
        }
        Ok(Trainer {
            sac,
            pixels: first.iter().map(|(s, _)| s.pixels.clone()).collect(),
            proprio: first.iter().map(|(s, _)| s.proprio.clone()).collect(),
            state: first.iter().map(|(s, _)| s.state).collect(),
            critic_norm,
            tools: first.iter().map(|(_, i)| i.tool).collect(),
            episode_return: vec![0.0; n],
            episode_grasped: vec![false; n],
            episode_reached: vec![false; n],
            episode_expert_start,
            episode_grasp_anchored,
            episode_drawn_from_reset,
            episode_start_blend,
            episode_start_moves: vec![0; n],
            episode_return_paper: vec![0.0; n],
            config,
            net,
            opt,
            norm,
            venv,
            rng: Rng::new(config_seed ^ 0xC0FFEE),
            updates_done: 0,
            skipped: 0,
            discounted_return: vec![0.0; n],
            return_norm: RunningNorm::new(1),
            patch_buffer: Vec::new(),
            label_memo: LabelMemo::default(),
            perceiver,
            perceived_carry: None,
            curriculum,
            start_curriculum,
            teachers: vec![Teacher::new(config_teacher); n],
            state_teacher,
            dagger_dataset: (config_replay > 0)
                .then(|| DaggerDataset::new(config_replay, config_keep, rngs_at_reset)),
            action_noise: if config_rho > 0.0 {
                // Its own generator, so the run's main stream is drawn as without it.
                let mut rng = Rng::new(config_seed ^ 0xA4_0153);
                (0..n * ACTION_DIM)
                    .map(|_| policy::standard_normal(&mut rng))
                    .collect()
            } else {
                Vec::new()
            },
        })
    }

    /// Perception pretraining (`perception_pretrain_steps`; [`crate::perception`]): fits the
    /// network's trunk and auxiliary head to the auxiliary targets on the scripted expert's
    /// frames, and sets the proprioception normaliser to their statistics. `report` hears the
    /// held-out errors before the first step, every twentieth of the steps and after the last.
    /// Deterministic (the frames and the batches are functions of the seed); a no-op when the
    /// config has none. Run it once, on a fresh trainer, before the first update.
    pub fn pretrain_perception(
        &mut self,
        mut report: impl FnMut(&PretrainReport),
    ) -> Result<(), EnvError> {
        let steps = self.config.perception_pretrain_steps;
        if steps == 0 {
            return Ok(());
        }
        let t0 = std::time::Instant::now();
        let episodes = self.config.perception_pretrain_episodes;
        let held = crate::perception::held_out_episodes(episodes);
        let mut pool = crate::perception::FramePool::expert(&self.config, episodes)?;
        let train_frames = pool.len();
        let test = crate::perception::expert_frames(
            &self.config,
            episodes,
            held,
            // The held-out frames are thinned alike whatever the pool's thinning, so that
            // pretrainings compare.
            crate::perception::Thinning::every(2 * crate::perception::KEEP_EVERY),
        )?;
        self.norm = crate::perception::proprio_norm(pool.frames());
        let set = self.config.aux_state_targets;
        let norm = self.norm.clone();
        let every = (steps / 20).max(1);
        let mut tell = |step: u64, net: &Network| {
            report(&PretrainReport {
                step,
                steps,
                train_frames,
                held_out_frames: test.len(),
                held_out: crate::perception::perception_errors(net, &norm, &test, set),
                seconds: t0.elapsed().as_secs_f64(),
            })
        };
        tell(0, &self.net);
        // A fit that goes on from a loaded perceiver draws other batches than the fit that
        // made it (same seed, same pool), so that the warm restart does not replay its order.
        let salt = if self.config.perception_pretrain_from_init {
            PRETRAIN_FROM_INIT_BATCH_SALT
        } else {
            PRETRAIN_BATCH_SALT
        };
        let mut rng = Rng::new(self.config.seed ^ salt);
        let settings = crate::perception::FitSettings {
            steps,
            lr: self.config.perception_pretrain_lr,
            cosine: true,
            batch: self.config.perception_pretrain_batch,
            new_episode_every: self.config.perception_pretrain_new_episode_every,
            gap_weight: self.config.perception_pretrain_gap_weight,
        };
        crate::perception::fit(
            &mut self.net,
            &norm,
            &mut pool,
            &self.config,
            settings,
            &mut rng,
            |step, net| {
                if step % every == 0 || step == steps {
                    tell(step, net);
                }
            },
        )
    }

    fn batch_inputs(&self, pixels: &[Vec<u8>], proprio: &[Vec<f32>]) -> (Vec<u8>, Vec<f32>) {
        // Whole-slice copies: flattening byte by byte cost ~3 % of an update (perf). A state
        // policy reads no pixels (the envs render some only for a perceiver).
        let px: Vec<u8> = if self.net.config.uses_trunk() {
            pixels.concat()
        } else {
            Vec::new()
        };
        let pr: Vec<f32> = proprio.concat();
        (px, self.norm.normalize(&pr))
    }

    /// One update: a rollout of `num_steps` on every worker, the returns, one learner step
    /// ([`learn::learn`]), and the update's metrics.
    pub fn update(&mut self) -> Result<Metrics, EnvError> {
        let t0 = std::time::Instant::now();
        // ── rollout ──
        let rollout = self.rollout()?;
        let rollout_ms = t0.elapsed().as_secs_f32() * 1e3;
        if self.sac.is_some() {
            return self.update_sac(rollout, rollout_ms, t0);
        }
        // ── returns ──
        let (advantages, returns) = self.returns(&rollout.transitions);
        // ── update ──
        let batch = Batch {
            proprio: rollout.proprio,
            critic_state: rollout.critic_state,
            forward: rollout.forward,
            actions: rollout.actions,
            advantages,
            returns,
            expert_actions: rollout.expert_actions,
            aux_targets: rollout.aux_targets,
            noise_prev: rollout.noise_prev,
            noise_links: rollout.noise_links,
            frame_stride: Some(self.venv.len()),
        };
        let report = learn::learn(
            &mut self.net,
            &mut self.opt,
            &mut self.rng,
            &self.config,
            self.updates_done,
            batch,
            &mut self.patch_buffer,
        );
        let replay_mse = self.imitate_on_dataset();
        self.updates_done += 1;
        self.skipped += report.skipped as u64;
        // ── the curriculum: its frontier from the finished expert-start episodes ──
        self.advance_curriculum(&rollout.finished)?;
        // ── metrics ──
        let mut m = self.metrics(&rollout.finished, &report, rollout_ms, t0);
        m.imitation_replay_mse = replay_mse;
        Ok(m)
    }

    /// SAC's update: the rollout's transitions are in the replay buffer already;
    /// `sac_gradient_steps` gradient steps once it holds `sac_learning_starts`.
    fn update_sac(
        &mut self,
        rollout: Rollout,
        rollout_ms: f32,
        t0: std::time::Instant,
    ) -> Result<Metrics, EnvError> {
        let t1 = std::time::Instant::now();
        let sac = self.sac.as_mut().expect("update_sac runs SAC"); // checked by the caller
        let mut reports = Vec::new();
        let teacher = (self.config.sac_bc_relabel_coef > 0.0)
            .then(|| insertion_teacher(&self.config, self.net.config, &self.label_memo));
        if sac.replay.len() >= self.config.sac_learning_starts {
            for _ in 0..self.config.sac_gradient_steps {
                reports.extend(sac.step_with_teacher(
                    &mut self.net,
                    &self.critic_norm,
                    &mut self.rng,
                    teacher.as_deref(),
                ));
            }
        }
        drop(teacher);
        let avg = |f: fn(&crate::sac::SacReport) -> f32| mean(reports.iter().map(f));
        let report = LearnReport {
            policy_loss: avg(|r| r.actor_loss),
            value_loss: avg(|r| r.critic_loss),
            entropy: if reports.is_empty() {
                mean(policy::entropy(&rollout.forward.std, ACTION_DIM).into_iter())
            } else {
                avg(|r| r.entropy)
            },
            kl_scale: f32::NAN,
            kl: f32::NAN,
            kl_predicted: f32::NAN,
            kl_value: f32::NAN,
            imitation_mse: avg(|r| r.demo_mse),
            aux_mse: f32::NAN,
            phases_ms: [t1.elapsed().as_secs_f32() * 1e3, 0.0, 0.0, 0.0, 0.0, 0.0],
            ..Default::default()
        };
        let alpha = reports.last().map_or(f32::NAN, |r| r.alpha);
        let q_mean = avg(|r| r.q_mean);
        let filter_share = avg(|r| r.demo_filter_share);
        // NaN-free means: a step whose batch held no state in the teacher's domain has none.
        let finite_mean = |f: fn(&crate::sac::SacReport) -> f32| {
            mean(reports.iter().map(f).filter(|v| v.is_finite()))
        };
        let (relabel_mse, relabel_share) =
            (finite_mean(|r| r.relabel_mse), avg(|r| r.relabel_share));
        self.updates_done += 1;
        self.advance_curriculum(&rollout.finished)?;
        let mut m = self.metrics(&rollout.finished, &report, rollout_ms, t0);
        (m.sac_alpha, m.sac_q_mean) = (alpha, q_mean);
        m.sac_demo_filter_share = filter_share;
        if self.config.sac_bc_relabel_coef > 0.0 {
            (m.imitation_replay_mse, m.sac_relabel_share) = (relabel_mse, relabel_share);
        }
        Ok(m)
    }

    /// The reverse curriculum's frontier, from the finished success-anchored expert starts.
    fn advance_curriculum(&mut self, finished: &[Finished]) -> Result<(), EnvError> {
        if let Some(c) = &mut self.curriculum {
            let mut moved = false;
            for e in finished {
                if e.drawn_from_reset {
                    c.record_reset(e.success);
                } else if e.expert_start && !e.grasp_anchored {
                    moved |= c.record(e.success);
                }
            }
            if moved {
                self.venv.set_expert_starts(c.expert_starts())?;
            }
        }
        if let Some(c) = &mut self.start_curriculum {
            let mut moved = false;
            for e in finished {
                // A rung's own episodes only: not the upright starts, nor one begun before
                // the rung's latest move.
                if e.start_blend.is_some() && c.is_current(e.start_moves) {
                    moved |= c.record(e.grasped, e.success);
                }
            }
            if moved {
                let mix = c.mix(
                    self.config.upright_start_settings(),
                    self.config.start_settings(),
                );
                self.venv.set_start_mix(Some(mix))?;
            }
        }
        Ok(())
    }

    /// DAgger's steps on the aggregated dataset (`dagger_replay_steps` minibatches, each
    /// [`learn::imitate`]); the mean of their errors before each step, NaN without a dataset.
    fn imitate_on_dataset(&mut self) -> f32 {
        let (Some(d), Optimizer::Rmsprop(opt)) = (&self.dagger_dataset, &mut self.opt) else {
            return f32::NAN;
        };
        let batch = self.config.dagger_replay_batch;
        let mut errors = Vec::new();
        for _ in 0..self.config.dagger_replay_steps {
            let b = d.sample(&mut self.rng, batch);
            if b.labels.is_empty() {
                break;
            }
            let pr = self.norm.normalize(&b.proprio);
            // A state policy reads the state, normalised as the rollout's is now.
            let st = if self.config.actor_sees_state {
                self.critic_norm.normalize(&b.states)
            } else {
                Vec::new()
            };
            errors.push(learn::imitate(
                &mut self.net,
                opt,
                &self.config,
                &b.pixels,
                &pr,
                &st,
                &b.labels,
                &b.aux,
                self.config.dagger_imitation_coef,
                batch,
            ));
        }
        mean(errors.into_iter())
    }

    /// Acts `num_steps` times in every env with the current policy, keeping what the learner
    /// needs (inputs, forward passes, actions, transitions) and the episodes that finished.
    pub(crate) fn rollout(&mut self) -> Result<Rollout, EnvError> {
        let n = self.venv.len();
        let steps = self.config.num_steps;
        let mut actions_all: Vec<f32> = Vec::with_capacity(n * steps * ACTION_DIM);
        let mut proprio_all: Vec<f32> = Vec::with_capacity(n * steps * PROPRIO_IN);
        // The rollout's forward passes, joined for the update (see `Forward::concat`).
        let mut passes: Vec<Forward> = Vec::with_capacity(steps);
        // conv1's patches of the whole rollout (≈ 146 MB for the paper's batch), written in
        // place by each step's forward pass rather than copied together afterwards.
        // The buffer is kept between updates: a fresh 146 MB each time costs ~36k page faults.
        let step_patches = self.net.conv1_patches_len(n);
        let mut conv1_patches = std::mem::take(&mut self.patch_buffer);
        conv1_patches.resize(step_patches * steps, 0.0);
        let mut trans: Vec<Vec<Transition>> = vec![Vec::with_capacity(steps); n];
        let mut finished: Vec<Finished> = Vec::new();
        let mut critic_state_all: Vec<f32> = Vec::new();
        let dagger = self.config.dagger();
        let beta = self.config.dagger_beta(self.updates_done);
        let mut expert_all: Vec<f32> = Vec::new();
        let mut aux_all: Vec<f32> = Vec::new();
        let rho = self.config.action_noise_correlation;
        let mut noise_prev_all: Vec<f32> = Vec::new();
        // For each sample, 1 + the index of the sample whose action made its previous noise.
        let mut noise_links: Vec<u32> = Vec::new();
        // Each worker's last sample in this rollout whose action the policy drew, while its
        // episode and noise go on.
        let mut noise_from: Vec<Option<usize>> = vec![None; n];
        // Looked up once per rollout, not per state.
        let aux_map = self.config.aux_targets();
        for t in 0..steps {
            // The auxiliary head's targets: this step's states, before they move on.
            let aux_now: Vec<Vec<f32>> = match &aux_map {
                Some(m) => self.state.iter().map(|st| m.targets(st)).collect(),
                None => vec![Vec::new(); n],
            };
            aux_all.extend(aux_now.iter().flatten());
            let raw: Vec<f32> = self.proprio.iter().flatten().copied().collect();
            self.norm.update(&raw);
            let (px, pr) = self.batch_inputs(&self.pixels, &self.proprio);
            let mut f = self.net.forward_into(
                &px,
                &pr,
                n,
                &mut conv1_patches[t * step_patches..(t + 1) * step_patches],
            );
            // Each worker's episode's scene error, as its actor sees the scene
            // (`actor_state_noise_m`; `None`: the true state).
            let scene_errors = self.actor_scene_errors();
            // The states as the actor reads them through its perceiver (`actor_perceived_by`).
            let perceived = match self.perceived_carry.take() {
                Some(carried) => Some(carried),
                None => {
                    let px: Vec<&[u8]> = self.pixels.iter().map(|v| v.as_slice()).collect();
                    let pr: Vec<&[f32]> = self.proprio.iter().map(|v| v.as_slice()).collect();
                    self.perceived(&px, &pr, &self.state)
                }
            };
            if self.config.critic_sees_state {
                let raw: Vec<f32> = self.state.iter().flatten().copied().collect();
                self.critic_norm.update(&raw);
                let cs = self.critic_norm.normalize(&raw);
                match &scene_errors {
                    _ if perceived.is_some() => {
                        let seen: Vec<f32> =
                            perceived.iter().flatten().flatten().copied().collect();
                        let seen = self.critic_norm.normalize(&seen);
                        self.net.critic_from_state(&mut f, &seen);
                    }
                    // Only SAC's actor reads it (validated): its critics are its own MLPs.
                    Some(errors) => {
                        let mut seen = raw.clone();
                        for (e, row) in errors.iter().zip(seen.chunks_exact_mut(STATE_DIM)) {
                            e.apply(row);
                        }
                        let seen = self.critic_norm.normalize(&seen);
                        self.net.critic_from_state(&mut f, &seen);
                    }
                    None => self.net.critic_from_state(&mut f, &cs),
                }
                critic_state_all.extend_from_slice(&cs);
            }
            let mut actions = if rho > 0.0 {
                let (a, noise) =
                    policy::sample_ar1(&f.mean, &f.std, &self.action_noise, rho, &mut self.rng);
                noise_prev_all.extend_from_slice(&std::mem::replace(&mut self.action_noise, noise));
                for (i, from) in noise_from.iter_mut().enumerate() {
                    noise_links.push(from.map_or(0, |j| j as u32 + 1));
                    *from = Some(t * n + i);
                }
                a
            } else {
                policy::sample(&f.mean, &f.std, &mut self.rng)
            };
            if dagger {
                // Each worker's expert labels the state the worker is in (and keeps track of
                // its episode); with probability β the expert's action is the one executed.
                // A state-policy teacher labels all workers' states in one pass.
                let policy_labels = self
                    .state_teacher
                    .as_ref()
                    .map(|t| t.labels_seen(&self.pixels, &self.proprio, &self.state));
                for i in 0..n {
                    let label: [f32; 4] = match &policy_labels {
                        Some(l) => [l[4 * i], l[4 * i + 1], l[4 * i + 2], l[4 * i + 3]],
                        None => {
                            let env = &self.venv.envs()[i];
                            let (Some(info), Some(shape)) = (env.info(), env.tool_shape()) else {
                                unreachable!("workers are always mid-episode") // reset before the first rollout
                            };
                            self.teachers[i].label(
                                info,
                                shape,
                                self.config.dagger_label_smoothing,
                                self.config.joint_offset_actions,
                            )
                        }
                    };
                    expert_all.extend_from_slice(&label);
                    if beta > 0.0 && self.rng.unit() < beta {
                        // The executed action is not the policy's: the next step's noise is
                        // not a function of this step's μ and σ.
                        noise_from[i] = None;
                        let a = &mut actions[i * ACTION_DIM..(i + 1) * ACTION_DIM];
                        a.copy_from_slice(&label);
                        let sd = self.config.dagger_teacher_action_noise;
                        if sd > 0.0 {
                            for v in &mut a[..3] {
                                *v = (*v + sd * policy::standard_normal(&mut self.rng))
                                    .clamp(-1.0, 1.0);
                            }
                        }
                    }
                    if let Some(d) = &mut self.dagger_dataset {
                        let a = &actions[i * ACTION_DIM..(i + 1) * ACTION_DIM];
                        d.push(
                            i,
                            &self.pixels[i],
                            &self.proprio[i],
                            &self.state[i],
                            &aux_now[i],
                            label,
                            [a[0], a[1], a[2], a[3]],
                        );
                    }
                }
            }
            let acts: Vec<[f32; 4]> = actions
                .chunks_exact(ACTION_DIM)
                .zip(&self.state)
                .map(|(a, st)| policy::env_command(&self.net.config, a, st))
                .collect();
            let states_before = self.sac.is_some().then(|| self.state.clone());
            let out = self.venv.step(&acts)?;
            // Values of the final observations of truncated episodes, for the bootstrap.
            let trunc: Vec<usize> = (0..n).filter(|&i| out[i].truncated).collect();
            let mut final_values = vec![0.0; n];
            if !trunc.is_empty() {
                let final_obs = |i: usize| out[i].final_obs.as_ref();
                let fp: Vec<Vec<u8>> = trunc
                    .iter()
                    .map(|&i| final_obs(i).map(|o| o.pixels.clone()).unwrap_or_default())
                    .collect();
                let fr: Vec<Vec<f32>> = trunc
                    .iter()
                    .map(|&i| final_obs(i).map(|o| o.proprio.clone()).unwrap_or_default())
                    .collect();
                let (fpx, fpr) = self.batch_inputs(&fp, &fr);
                let mut ff = self.net.forward(&fpx, &fpr, trunc.len());
                if self.config.critic_sees_state {
                    let raw: Vec<f32> = trunc
                        .iter()
                        .flat_map(|&i| final_obs(i).map(|o| o.state).unwrap_or([0.0; STATE_DIM]))
                        .collect();
                    self.net
                        .critic_from_state(&mut ff, &self.critic_norm.normalize(&raw));
                }
                for (k, &i) in trunc.iter().enumerate() {
                    final_values[i] = ff.value[k];
                }
            }
            let learn_reward = self.learner_rewards(&out);
            // The next states as the actor reads them (a finished episode's final frames).
            // One pass over every worker's new observation (what the next step's actor reads,
            // carried to it), and one over the final frames of the episodes that ended.
            let perceived_next = match &perceived {
                Some(_) => {
                    let px: Vec<&[u8]> = out.iter().map(|o| o.obs.pixels.as_slice()).collect();
                    let pr: Vec<&[f32]> = out.iter().map(|o| o.obs.proprio.as_slice()).collect();
                    let st: Vec<[f32; STATE_DIM]> = out.iter().map(|o| o.obs.state).collect();
                    let carried = self.perceived(&px, &pr, &st).expect("a perceiver"); // perceived is Some
                    let ended: Vec<(usize, &corvid_env::frame_stack::Stacked)> = out
                        .iter()
                        .enumerate()
                        .filter_map(|(i, o)| o.final_obs.as_ref().map(|f| (i, f)))
                        .collect();
                    let mut next = carried.clone();
                    if !ended.is_empty() {
                        let px: Vec<&[u8]> =
                            ended.iter().map(|(_, f)| f.pixels.as_slice()).collect();
                        let pr: Vec<&[f32]> =
                            ended.iter().map(|(_, f)| f.proprio.as_slice()).collect();
                        let st: Vec<[f32; STATE_DIM]> =
                            ended.iter().map(|(_, f)| f.state).collect();
                        let finals = self.perceived(&px, &pr, &st).expect("a perceiver");
                        for ((i, _), row) in ended.iter().zip(finals) {
                            next[*i] = row;
                        }
                    }
                    self.perceived_carry = Some(carried);
                    Some(next)
                }
                None => None,
            };
            if let (Some(sac), Some(before)) = (&mut self.sac, &states_before) {
                // The sampled action (before the env's clip), and the state after it: the
                // finished episode's final state where it ended (a truncation bootstraps
                // from it, a success does not).
                for (i, o) in out.iter().enumerate() {
                    let next = match &o.final_obs {
                        Some(f) => &f.state,
                        None => &o.obs.state,
                    };
                    let a = &actions[i * ACTION_DIM..(i + 1) * ACTION_DIM];
                    if let (Some(seen), Some(seen2)) = (&perceived, &perceived_next) {
                        sac.replay.push_perceived(
                            &before[i],
                            a,
                            learn_reward[i],
                            next,
                            o.terminated,
                            &seen[i],
                            &seen2[i],
                        );
                        continue;
                    }
                    match &scene_errors {
                        Some(errors) => sac.replay.push_seen(
                            &before[i],
                            a,
                            learn_reward[i],
                            next,
                            o.terminated,
                            &errors[i],
                        ),
                        None => sac
                            .replay
                            .push(&before[i], a, learn_reward[i], next, o.terminated),
                    }
                }
            }
            for (i, o) in out.into_iter().enumerate() {
                trans[i].push(Transition {
                    reward: learn_reward[i],
                    value: f.value[i],
                    terminated: o.terminated,
                    truncated: o.truncated,
                    final_value: final_values[i],
                });
                self.episode_return[i] += o.reward;
                self.episode_return_paper[i] += o.paper_reward;
                self.episode_grasped[i] |= o.grasped_tool;
                self.episode_reached[i] |= o.reached_tool;
                if o.terminated || o.truncated {
                    finished.push(Finished {
                        ret: self.episode_return[i],
                        ret_paper: self.episode_return_paper[i],
                        len: o.info.step,
                        grasped: self.episode_grasped[i],
                        reached: self.episode_reached[i],
                        success: o.terminated,
                        expert_start: self.episode_expert_start[i],
                        grasp_anchored: self.episode_grasp_anchored[i],
                        drawn_from_reset: self.episode_drawn_from_reset[i],
                        start_blend: self.episode_start_blend[i],
                        start_moves: self.episode_start_moves[i],
                        tool: self.tools[i],
                    });
                    self.episode_expert_start[i] = self.venv.logs()[i].expert_steps > 0;
                    self.episode_grasp_anchored[i] = self.venv.logs()[i].grasp_anchored;
                    self.episode_drawn_from_reset[i] = self.venv.logs()[i].drawn_from_reset;
                    self.episode_start_blend[i] = start_blend_of(&self.venv.logs()[i]);
                    self.episode_start_moves[i] =
                        self.start_curriculum.as_ref().map_or(0, |c| c.moves);
                    self.episode_return[i] = 0.0;
                    self.episode_return_paper[i] = 0.0;
                    self.episode_grasped[i] = false;
                    self.episode_reached[i] = false;
                    self.tools[i] = self.venv.envs()[i].info().and_then(|inf| inf.tool);
                    if rho > 0.0 {
                        noise_from[i] = None;
                        // A new episode starts its noise from the stationary N(0, 1).
                        for e in &mut self.action_noise[i * ACTION_DIM..(i + 1) * ACTION_DIM] {
                            *e = policy::standard_normal(&mut self.rng);
                        }
                    }
                    if dagger {
                        self.teachers[i] = Teacher::new(self.config.dagger_teacher());
                    }
                    if let Some(d) = &mut self.dagger_dataset {
                        d.end_episode(i, self.venv.logs()[i].rng_at_reset.clone());
                    }
                }
                self.pixels[i] = o.obs.pixels;
                self.proprio[i] = o.obs.proprio;
                self.state[i] = o.obs.state;
            }
            actions_all.extend_from_slice(&actions);
            proprio_all.extend_from_slice(&pr);
            passes.push(f);
        }
        let mut forward = Forward::concat(passes);
        forward.patches[0] = conv1_patches;
        Ok(Rollout {
            proprio: proprio_all,
            critic_state: critic_state_all,
            forward,
            actions: actions_all,
            expert_actions: expert_all,
            aux_targets: aux_all,
            noise_prev: noise_prev_all,
            noise_links,
            transitions: trans,
            finished,
        })
    }

    /// The states `states` as the actor reads them through its perceiver, from the workers'
    /// frames and proprioception (`actor_perceived_by`; `None` when off).
    fn perceived(
        &self,
        pixels: &[&[u8]],
        proprio: &[&[f32]],
        states: &[[f32; STATE_DIM]],
    ) -> Option<Vec<[f32; STATE_DIM]>> {
        self.perceiver
            .as_ref()
            .map(|p| p.perceive(pixels, proprio, states))
    }

    /// Each worker's scene error for its actor (`actor_state_noise_m`; `None` when off): a
    /// function of the worker's episode (its reset's generator), so a restored run sees the
    /// same errors without storing them.
    fn actor_scene_errors(&self) -> Option<Vec<corvid_env::scene_noise::SceneError>> {
        let sigma = self.config.actor_state_noise_m;
        (sigma > 0.0).then(|| {
            let noise = corvid_env::scene_noise::StateNoise {
                sigma_m: sigma,
                per_step: false,
            };
            self.venv
                .logs()
                .iter()
                .map(|log| noise.for_episode(&log.rng_at_reset))
                .collect()
        })
    }

    /// The rewards the learner sees: the env's, or scaled by the running standard deviation of
    /// the discounted return (`normalize_rewards`).
    fn learner_rewards(&mut self, out: &[corvid_env::vec_env::VecStep]) -> Vec<f32> {
        // `self.state` still holds the states the actions were taken in.
        let env_rewards: Vec<f32> = out
            .iter()
            .zip(&self.state)
            .map(|(o, before)| {
                let after = o.final_obs.as_ref().map_or(&o.obs.state, |f| &f.state);
                self.config.learner_reward(o.reward, &o.info)
                    + self
                        .config
                        .insertion_potential_term(before, after, o.terminated)
            })
            .collect();
        if !self.config.normalize_rewards {
            return env_rewards;
        }
        let gamma = self.config.gamma as f64;
        for (g, r) in self.discounted_return.iter_mut().zip(&env_rewards) {
            *g = *g * gamma + *r as f64;
        }
        let rets: Vec<f32> = self.discounted_return.iter().map(|g| *g as f32).collect();
        self.return_norm.update(&rets);
        let sd = (self.return_norm.var[0] + 1e-8).sqrt();
        for (g, o) in self.discounted_return.iter_mut().zip(out) {
            if o.terminated || o.truncated {
                *g = 0.0;
            }
        }
        env_rewards
            .iter()
            .map(|r| ((*r as f64 / sd) as f32).clamp(-10.0, 10.0))
            .collect()
    }

    /// GAE advantages and returns of the rollout, step-major (`[t][env]`, the forward passes'
    /// order); the bootstrap is the value of each env's current observation.
    fn returns(&self, transitions: &[Vec<Transition>]) -> (Vec<f32>, Vec<f32>) {
        let n = transitions.len();
        let steps = self.config.num_steps;
        let (px, pr) = self.batch_inputs(&self.pixels, &self.proprio);
        let mut last = self.net.forward(&px, &pr, n);
        if self.config.critic_sees_state {
            let raw: Vec<f32> = self.state.iter().flatten().copied().collect();
            self.net
                .critic_from_state(&mut last, &self.critic_norm.normalize(&raw));
        }
        let mut adv = vec![0.0; n * steps];
        let mut ret = vec![0.0; n * steps];
        for (i, tr) in transitions.iter().enumerate() {
            let (a, r) = gae(tr, last.value[i], self.config.gamma, self.config.gae_lambda);
            for t in 0..steps {
                adv[t * n + i] = a[t];
                ret[t * n + i] = r[t];
            }
        }
        (adv, ret)
    }

    /// The update's row of `metrics.csv`.
    fn metrics(
        &self,
        finished: &[Finished],
        report: &LearnReport,
        rollout_ms: f32,
        t0: std::time::Instant,
    ) -> Metrics {
        // Env steps: decisions × the action repeat (an upper bound: an episode's last action
        // may have been held for fewer steps).
        let total =
            (self.venv.len() * self.config.num_steps) as u64 * self.config.action_repeat as u64;
        // Share of the episodes that `select` picks for which `value` holds (NaN if none).
        let share = |select: &dyn Fn(&Finished) -> bool, value: &dyn Fn(&Finished) -> bool| {
            mean(
                finished
                    .iter()
                    .filter(|e| select(e))
                    .map(|e| value(e) as u8 as f32),
            )
        };
        let all = |_: &Finished| true;
        // From the reset: not handed over by the expert, nor at a start curriculum's rung.
        let from_reset = |e: &Finished| !e.expert_start && e.start_blend.is_none();
        let rate = |pred: &dyn Fn(&Finished) -> bool| share(pred, &|e| e.success);
        let p = report.phases_ms;
        Metrics {
            update: self.updates_done,
            global_step: self.updates_done * total,
            mean_episode_reward: mean(finished.iter().map(|e| e.ret)),
            mean_episode_length: mean(finished.iter().map(|e| e.len as f32)),
            grasp_rate: share(&all, &|e| e.grasped),
            reach_rate: share(&all, &|e| e.reached),
            mean_episode_reward_paper: mean(finished.iter().map(|e| e.ret_paper)),
            success_rate: share(&all, &|e| e.success),
            success_rate_t: rate(&|e| e.tool == Some(ToolKind::T)),
            success_rate_l: rate(&|e| matches!(e.tool, Some(ToolKind::LLeft | ToolKind::LRight))),
            success_rate_i: rate(&|e| e.tool == Some(ToolKind::I)),
            episodes: finished.len() as u32,
            policy_loss: report.policy_loss,
            value_loss: report.value_loss,
            entropy: report.entropy,
            kl_scale: report.kl_scale,
            skipped_steps: self.skipped,
            kl: report.kl,
            kl_predicted: report.kl_predicted,
            kl_value: report.kl_value,
            env_steps_per_s: total as f32 / t0.elapsed().as_secs_f32(),
            expert_start_rate: share(&all, &|e| e.expert_start),
            grasp_rate_expert_start: share(&|e| e.expert_start && !e.grasp_anchored, &|e| {
                e.grasped
            }),
            success_rate_expert_start: share(&|e| e.expert_start && !e.grasp_anchored, &|e| {
                e.success
            }),
            grasp_rate_from_reset: share(&from_reset, &|e| e.grasped),
            success_rate_from_reset: share(&from_reset, &|e| e.success),
            start_blend: self
                .start_curriculum
                .as_ref()
                .map_or(f32::NAN, |c| c.position()),
            start_variant_rate: if self.start_curriculum.is_some() {
                share(&all, &|e| e.start_blend.is_some())
            } else {
                f32::NAN
            },
            grasp_rate_start_variant: share(&|e| e.start_blend.is_some(), &|e| e.grasped),
            success_rate_start_variant: share(&|e| e.start_blend.is_some(), &|e| e.success),
            curriculum_k: match &self.curriculum {
                Some(c) if c.reset_only => 0.0,
                Some(c) => c.k as f32,
                None => f32::NAN,
            },
            imitation_mse: report.imitation_mse,
            expert_action_prob: if self.config.dagger() {
                // The rollout of this update ran before the counter moved on.
                self.config.dagger_beta(self.updates_done - 1)
            } else {
                f32::NAN
            },
            imitation_replay_mse: f32::NAN,
            aux_mse: report.aux_mse,
            sac_alpha: f32::NAN,
            sac_q_mean: f32::NAN,
            sac_demo_filter_share: f32::NAN,
            sac_relabel_share: f32::NAN,
            phases_ms: Phases {
                rollout: rollout_ms,
                forward_backward: p[0],
                fisher: p[1],
                factors: p[2],
                eig: p[3],
                precondition: p[4],
                kl: p[5],
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dagger_beta_holds_then_falls_linearly_to_zero() {
        let config = TrainConfig {
            dagger_imitation_coef: 1.0,
            dagger_expert_action_prob: 0.5,
            dagger_expert_action_hold_updates: 100,
            dagger_expert_action_decay_updates: 50,
            ..TrainConfig::default()
        };
        config.validate().unwrap();
        let at = |u| config.dagger_beta(u);
        assert_eq!((at(0), at(100)), (0.5, 0.5));
        assert_eq!((at(125), at(150), at(400)), (0.25, 0.0, 0.0));
        let unheld = TrainConfig {
            dagger_expert_action_hold_updates: 0,
            ..config.clone()
        };
        assert_eq!(unheld.dagger_beta(25), 0.25);
        let err = TrainConfig {
            dagger_expert_action_decay_updates: 0,
            ..config
        }
        .validate()
        .unwrap_err();
        assert!(err.contains("dagger_expert_action_hold_updates"), "{err}");
    }

    #[test]
    fn ppo_is_a_state_policys_learner_and_its_settings_are_checked() {
        let state = TrainConfig {
            learner: Learner::Ppo,
            critic_sees_state: true,
            actor_sees_state: true,
            ..Default::default()
        };
        state.validate().unwrap();
        let refused = |c: TrainConfig, what: &str| {
            let e = c.validate().expect_err(what);
            assert!(e.contains(what), "{e}");
        };
        refused(
            TrainConfig {
                actor_sees_state: false,
                ..state.clone()
            },
            "actor_sees_state",
        );
        refused(
            TrainConfig {
                ppo_clip: 0.0,
                ..state.clone()
            },
            "ppo_clip",
        );
        refused(
            TrainConfig {
                ppo_minibatches: 10_000,
                ..state.clone()
            },
            "ppo_minibatches",
        );
        refused(
            TrainConfig {
                dagger_imitation_coef: 1.0,
                ..state.clone()
            },
            "dagger_imitation_coef",
        );
        // An older config, written before the PPO keys, still parses with PPO's defaults.
        let text = toml::to_string(&TrainConfig::default()).unwrap();
        let without: Vec<&str> = text.lines().filter(|l| !l.starts_with("ppo_")).collect();
        assert!(without.len() < text.lines().count());
        let old: TrainConfig = toml::from_str(&without.join("\n")).unwrap();
        assert_eq!((old.ppo_epochs, old.ppo_minibatches), (4, 4));
    }

    #[test]
    fn the_insertion_shaped_reward_is_the_learners_only_when_asked_and_needs_no_action_repeat() {
        let mut env = corvid_env::Env::new(ToolChoice::Fixed(ToolKind::T));
        env.set_shaping_scale(0.1).unwrap();
        env.reset(Some(3), None).unwrap();
        let step = env.step(&[0.2, -0.1, 0.0, -1.0]).unwrap();
        assert_eq!(
            step.info.terms.stage, 0,
            "the reset's gripper is far from the handle"
        );
        let off = TrainConfig {
            reward_shaping_scale_m: 0.1,
            ..Default::default()
        };
        assert_eq!(off.learner_reward(step.reward, &step.info), step.reward);
        let on = TrainConfig {
            reward_insertion_shaping: true,
            ..off.clone()
        };
        on.validate().unwrap();
        let q = step.info.state.joints;
        let want = 0.125
            * task::insertion_closeness(
                &step.info.points,
                q[0] + q[1] + q[2],
                step.info.state.tool_pose[2],
                0.1,
            );
        let got = on.learner_reward(step.reward, &step.info);
        assert!(
            (got - want).abs() < 1e-7 && got != step.reward,
            "{got} {want}"
        );
        let e = TrainConfig {
            action_repeat: 2,
            ..on
        }
        .validate()
        .unwrap_err();
        assert!(e.contains("reward_insertion_shaping"), "{e}");
    }

    #[test]
    fn the_insertion_potential_pays_for_progress_onto_the_handle_and_nothing_when_off() {
        let mut env = corvid_env::Env::new(ToolChoice::Fixed(ToolKind::LRight));
        env.set_obs_mode(ObsMode::State);
        let (obs, _) = env.reset(Some(5), None).unwrap();
        let step = env.step(&[0.5, 0.3, -0.2, -1.0]).unwrap();
        let (before, after) = (obs.state, step.obs.state);
        let d = corvid_env::state_obs::insertion_distance_of_state;
        let off = TrainConfig::default();
        assert_eq!(off.insertion_potential_term(&before, &after, false), 0.0);
        let on = TrainConfig {
            reward_insertion_potential_per_m: 10.0,
            gamma: 0.99,
            ..Default::default()
        };
        on.validate().unwrap();
        let want = 10.0 * (d(&before) - 0.99 * d(&after));
        let got = on.insertion_potential_term(&before, &after, false);
        assert!((got - want).abs() < 1e-6 && got != 0.0, "{got} {want}");
        // A success ends the potential: the whole of Φ(before) is paid back.
        let end = on.insertion_potential_term(&before, &after, true);
        assert!((end - 10.0 * d(&before)).abs() < 1e-6);
        // Standing still far from the handle costs c·(1 − γ)·D per step.
        let still = on.insertion_potential_term(&before, &before, false);
        assert!((still - 10.0 * 0.01 * d(&before)).abs() < 1e-5);
        for bad in [-1.0, f32::NAN, f32::INFINITY] {
            let e = TrainConfig {
                reward_insertion_potential_per_m: bad,
                ..Default::default()
            }
            .validate()
            .unwrap_err();
            assert!(e.contains("reward_insertion_potential_per_m"), "{e}");
        }
    }

    #[test]
    fn sac_is_a_state_policys_learner_and_its_settings_are_checked() {
        let state = TrainConfig {
            learner: Learner::Sac,
            critic_sees_state: true,
            actor_sees_state: true,
            normalize_rewards: false,
            ..Default::default()
        };
        state.validate().unwrap();
        let refused = |c: TrainConfig, what: &str| {
            let e = c.validate().expect_err(what);
            assert!(e.contains(what), "{e}");
        };
        for (c, what) in [
            (
                TrainConfig {
                    actor_sees_state: false,
                    ..state.clone()
                },
                "actor_sees_state",
            ),
            (
                TrainConfig {
                    normalize_rewards: true,
                    ..state.clone()
                },
                "normalize_rewards",
            ),
            (
                TrainConfig {
                    action_noise_correlation: 0.9,
                    ..state.clone()
                },
                "action_noise_correlation",
            ),
            (
                TrainConfig {
                    dagger_replay_capacity: 10,
                    ..state.clone()
                },
                "dagger_replay_capacity",
            ),
            (
                TrainConfig {
                    sac_tau: 1.5,
                    ..state.clone()
                },
                "sac_tau",
            ),
            (
                TrainConfig {
                    actor_state_noise_m: -0.01,
                    ..state.clone()
                },
                "actor_state_noise_m",
            ),
            (
                TrainConfig {
                    sac_tau: f32::NAN,
                    ..state.clone()
                },
                "sac_tau",
            ),
            (
                TrainConfig {
                    sac_batch: 0,
                    ..state.clone()
                },
                "sac_batch",
            ),
            (
                TrainConfig {
                    sac_buffer_capacity: 0,
                    ..state.clone()
                },
                "sac_buffer_capacity",
            ),
            (
                TrainConfig {
                    sac_target_entropy: f32::INFINITY,
                    ..state.clone()
                },
                "sac_target_entropy",
            ),
        ] {
            refused(c, what);
        }
        // An older config, written before the SAC keys, still parses with SAC's defaults.
        let text = toml::to_string(&TrainConfig::default()).unwrap();
        let without: Vec<&str> = text.lines().filter(|l| !l.starts_with("sac_")).collect();
        assert!(without.len() < text.lines().count());
        let old: TrainConfig = toml::from_str(&without.join("\n")).unwrap();
        assert_eq!(old.sac_config(), TrainConfig::default().sac_config());
        // And a SAC run updates: the replay buffer fills, the gradient steps begin.
        let mut t = Trainer::new(TrainConfig {
            num_steps: 10,
            workers: vec!["T".into(), "I".into()],
            sac_hidden: 16,
            sac_batch: 8,
            sac_learning_starts: 30,
            sac_gradient_steps: 2,
            ..state
        })
        .unwrap();
        let m: Vec<Metrics> = (0..2).map(|_| t.update().unwrap()).collect();
        assert!(m[0].sac_alpha.is_nan() && m[1].sac_alpha.is_finite());
        let sac = t.sac.as_ref().unwrap();
        assert_eq!((sac.replay.len(), sac.steps), (40, 2));
    }

    #[test]
    fn the_actor_reads_each_episodes_scene_through_its_error_and_the_replay_keeps_the_truth() {
        let run = |sigma: f32| {
            let mut t = Trainer::new(TrainConfig {
                learner: Learner::Sac,
                critic_sees_state: true,
                actor_sees_state: true,
                normalize_rewards: false,
                num_steps: 10,
                workers: vec!["T".into(), "I".into()],
                sac_hidden: 16,
                sac_batch: 8,
                sac_learning_starts: 30,
                sac_gradient_steps: 1,
                actor_state_noise_m: sigma,
                ..Default::default()
            })
            .unwrap();
            for _ in 0..3 {
                t.update().unwrap();
            }
            t.sac.take().unwrap().replay
        };
        let (seen, exact) = (run(0.03), run(0.0));
        const W: usize = corvid_env::scene_noise::SCENE_ERROR_DIM;
        assert!(exact.scene_errors.is_empty());
        assert_eq!(seen.scene_errors.len(), seen.len() * W);
        // Rows alternate between the two workers; 30 steps are inside one episode each, so
        // each worker's error is one draw, its own.
        let row = |k: usize| &seen.scene_errors[k * W..(k + 1) * W];
        for k in 2..seen.len() {
            assert_eq!(row(k), row(k % 2));
        }
        assert_ne!(row(0), row(1));
        assert!(row(0).iter().all(|e| *e != 0.0 && e.abs() < 0.5));
        // The replay holds the true states (the same resets), and the actor acted on what it
        // saw: the same draws give other actions.
        assert_eq!(seen.states[..STATE_DIM], exact.states[..STATE_DIM]);
        assert_ne!(seen.actions[..ACTION_DIM], exact.actions[..ACTION_DIM]);
        // Only SAC keeps the errors.
        let e = TrainConfig {
            actor_state_noise_m: 0.01,
            ..Default::default()
        }
        .validate()
        .unwrap_err();
        assert!(e.contains("actor_state_noise_m"), "{e}");
    }

    /// A small SAC run with two demonstrations in the action mode `cfg` asks for, and the
    /// demonstrations' episode ends (each must be a success).
    fn two_sac_demonstrations(cfg: &TrainConfig) -> (Trainer, Vec<usize>) {
        let cfg = TrainConfig {
            learner: Learner::Sac,
            critic_sees_state: true,
            actor_sees_state: true,
            num_steps: 10,
            sac_hidden: 16,
            sac_batch: 8,
            sac_learning_starts: 30,
            sac_demo_episodes: 2,
            sac_demo_batch: 4,
            sac_bc_coef: 1.0,
            ..cfg.clone()
        };
        let t = Trainer::new(cfg).unwrap();
        let demos = &t.sac.as_ref().unwrap().demos;
        let ends: Vec<usize> = (0..demos.len())
            .filter(|&i| demos.terminated[i] == 1.0)
            .collect();
        assert_eq!(ends.len(), 2, "both episodes succeed through the PD law");
        assert!(ends.iter().all(|&i| demos.rewards[i] >= 300.0));
        // The stored actions are what, through the action mode's PD law, made the stored
        // transitions: replaying the first episode from its seed with them gives its states.
        let mut env = corvid_env::Env::new(ToolChoice::parse(&t.config.workers[0]).unwrap());
        env.set_obs_mode(ObsMode::State);
        let (obs, _) = env
            .reset(Some(t.config.seed ^ crate::demos::DEMO_SEED_SALT), None)
            .unwrap();
        let d = STATE_DIM;
        assert_eq!(obs.state[..], demos.states[..d]);
        let net = t.config.net_config();
        for i in 0..60 {
            let st: [f32; STATE_DIM] = demos.states[i * d..(i + 1) * d].try_into().unwrap();
            let a = &demos.actions[i * ACTION_DIM..(i + 1) * ACTION_DIM];
            let step = env.step(&policy::env_command(&net, a, &st)).unwrap();
            assert_eq!(
                step.obs.state[..],
                demos.next_states[i * d..(i + 1) * d],
                "step {i}"
            );
        }
        (t, ends)
    }

    #[test]
    fn sac_demonstrations_with_the_stateless_insertion_succeed_and_differ_only_from_the_insert_on()
    {
        let base = TrainConfig {
            workers: vec!["T".into(), "I".into()],
            sac_demo_gain_scale: 0.3,
            ..Default::default()
        };
        let (plain, _) = two_sac_demonstrations(&base);
        let (stateless, _) = two_sac_demonstrations(&TrainConfig {
            sac_demo_stateless_insert: true,
            ..base.clone()
        });
        let (p, s) = (
            &plain.sac.as_ref().unwrap().demos,
            &stateless.sac.as_ref().unwrap().demos,
        );
        // The same expert until its insertion (in this episode it begins after step 30; the
        // first 20 steps are the reach), another law from there on, so the episodes part.
        let a = ACTION_DIM;
        assert_eq!(p.actions[..20 * a], s.actions[..20 * a]);
        let n = p.len().min(s.len());
        let parted =
            (0..n).find(|&i| p.actions[i * a..(i + 1) * a] != s.actions[i * a..(i + 1) * a]);
        assert!(
            parted.is_some(),
            "the stateless insertion changes the demonstrations"
        );
        // Without demonstrations the option names nothing.
        let e = TrainConfig {
            sac_demo_stateless_insert: true,
            sac_demo_episodes: 0,
            sac_bc_coef: 0.0,
            ..stateless.config.clone()
        }
        .validate()
        .unwrap_err();
        assert!(e.contains("sac_demo_stateless_insert"), "{e}");
    }

    #[test]
    fn the_relabelling_teacher_gives_the_stateless_insertions_action_in_each_action_mode() {
        // On the stateless demonstrations' own states, the teacher (reading only the state
        // vector) gives the demonstrated action wherever it labels one, in the torque mode
        // (at the demonstrations' gain scale) and in the joint-target mode.
        for (jt, jo, gain) in [(false, false, 0.3), (true, false, 1.0), (false, true, 1.0)] {
            let cfg = TrainConfig {
                workers: vec!["I".into(), "T".into()],
                joint_target_actions: jt,
                joint_offset_actions: jo,
                sac_demo_gain_scale: gain,
                sac_demo_stateless_insert: true,
                sac_bc_relabel_coef: 1.0,
                ..Default::default()
            };
            let (t, _) = two_sac_demonstrations(&cfg);
            let teacher = insertion_teacher(&t.config, t.net.config, &t.label_memo);
            let demos = &t.sac.as_ref().unwrap().demos;
            let (d, a) = (STATE_DIM, ACTION_DIM);
            let (mut labelled, mut same) = (0, 0);
            for i in 0..demos.len() {
                let st: [f32; STATE_DIM] = demos.states[i * d..(i + 1) * d].try_into().unwrap();
                if let Some(label) = teacher(&st) {
                    labelled += 1;
                    let shown = &demos.actions[i * a..(i + 1) * a];
                    same += (0..a).all(|j| (label[j] - shown[j]).abs() < 1e-5) as usize;
                }
            }
            assert!(
                labelled >= 20,
                "jt {jt} jo {jo}: {labelled} states labelled"
            );
            // Where they differ: the last steps of the expert's approach, inside the
            // label's domain (D ≤ 15 cm) before the expert's own switch 3 cm from the
            // pre-grasp point; and the closing, which the
            // label begins a step sooner and does holding the arm's pose, not the set-point.
            assert!(
                same * 10 >= labelled * 7,
                "jt {jt} jo {jo}: {same} of {labelled} the same"
            );
        }
        for (bad, what) in [
            (
                TrainConfig {
                    sac_bc_relabel_coef: -1.0,
                    ..Default::default()
                },
                "sac_bc_relabel_coef must be",
            ),
            (
                TrainConfig {
                    sac_bc_relabel_max_distance_m: 0.0,
                    ..Default::default()
                },
                "sac_bc_relabel_max_distance_m must be",
            ),
            (
                TrainConfig {
                    sac_bc_relabel_coef: 1.0,
                    action_repeat: 2,
                    ..Default::default()
                },
                "sac_bc_relabel_coef: the insertion's labels are per env step",
            ),
        ] {
            let bad = TrainConfig {
                learner: Learner::Sac,
                critic_sees_state: true,
                actor_sees_state: true,
                ..bad
            };
            let e = bad.validate().unwrap_err();
            assert!(e.contains(what), "{e}");
        }
    }

    #[test]
    fn bad_start_curriculum_settings_are_refused_by_name() {
        let near = |cfg: TrainConfig| TrainConfig {
            start_arm_behind_handle_m: Some(0.06),
            ..cfg
        };
        let on = |cfg: TrainConfig| TrainConfig {
            start_curriculum: true,
            ..near(cfg)
        };
        for (bad, what) in [
            (
                TrainConfig {
                    start_arm_upright_blend: Some(0.5),
                    ..Default::default()
                },
                "start_arm_upright_blend blends the pose start_arm_behind_handle_m",
            ),
            (
                near(TrainConfig {
                    start_arm_upright_blend: Some(f32::NAN),
                    ..Default::default()
                }),
                "start_arm_upright_blend must be in [0, 1]",
            ),
            (
                TrainConfig {
                    start_curriculum: true,
                    ..Default::default()
                },
                "set start_arm_behind_handle_m",
            ),
            (
                on(TrainConfig {
                    expert_start_probability: 0.5,
                    ..Default::default()
                }),
                "expert_start_probability must be 0",
            ),
            (
                on(TrainConfig {
                    start_curriculum_blend_step: 0.0,
                    ..Default::default()
                }),
                "start_curriculum_blend_step",
            ),
            (
                on(TrainConfig {
                    start_curriculum_reset_share: 1.0,
                    ..Default::default()
                }),
                "start_curriculum_reset_share",
            ),
            (
                on(TrainConfig {
                    start_curriculum_window_episodes: 0,
                    ..Default::default()
                }),
                "start_curriculum_window_episodes",
            ),
            (
                on(TrainConfig {
                    start_curriculum_retreat_threshold: 0.5,
                    start_curriculum_advance_threshold: 0.2,
                    ..Default::default()
                }),
                "retreat (0.5) < advance (0.2)",
            ),
            (
                TrainConfig {
                    init_std_from_head: true,
                    ..Default::default()
                },
                "init_std_from_head",
            ),
        ] {
            let e = bad.validate().unwrap_err();
            assert!(e.contains(what), "{e}");
        }
        assert!(on(TrainConfig::default()).validate().is_ok());
    }

    #[test]
    fn sac_demonstrations_in_the_joint_target_mode_are_the_experts_targets_and_still_succeed() {
        let cfg = TrainConfig {
            joint_target_actions: true,
            workers: vec!["T".into(), "I".into()],
            ..Default::default()
        };
        let (t, _) = two_sac_demonstrations(&cfg);
        let cfg = t.config.clone();
        assert!(t.net.config.joint_target_actions);
        let demos = &t.sac.as_ref().unwrap().demos;
        // The actions are joint targets: near the arm's own pose, not torques.
        let d = STATE_DIM;
        for i in (0..demos.len()).step_by(17) {
            let a = &demos.actions[i * ACTION_DIM..(i + 1) * ACTION_DIM];
            let q = policy::joint_target_of_action(a);
            let st = &demos.states[i * d..(i + 1) * d];
            assert!(
                (0..3).all(|j| (q[j] - st[j]).abs() < 0.6),
                "{q:?} {:?}",
                &st[..3]
            );
        }
        for (bad, what) in [
            (
                TrainConfig {
                    joint_offset_actions: true,
                    ..cfg.clone()
                },
                "choose one",
            ),
            (
                TrainConfig {
                    sac_demo_gain_scale: 0.3,
                    ..cfg.clone()
                },
                "sac_demo_gain_scale",
            ),
            (
                TrainConfig {
                    action_repeat: 2,
                    ..cfg.clone()
                },
                "action_repeat",
            ),
            (
                TrainConfig {
                    sac_demo_action_noise: 0.1,
                    ..cfg.clone()
                },
                "sac_demo_action_noise",
            ),
            (
                TrainConfig {
                    joint_target_actions: false,
                    joint_offset_actions: true,
                    sac_demo_action_noise: 0.1,
                    ..cfg.clone()
                },
                "sac_demo_action_noise",
            ),
        ] {
            let e = bad.validate().unwrap_err();
            assert!(e.contains(what), "{e}");
        }
    }

    #[test]
    fn sac_demonstrations_in_the_pd_action_mode_are_the_experts_offsets_and_still_succeed() {
        let cfg = TrainConfig {
            joint_offset_actions: true,
            workers: vec!["T".into(), "L_left".into()],
            ..Default::default()
        };
        let (t, _) = two_sac_demonstrations(&cfg);
        let cfg = t.config.clone();
        let e = TrainConfig {
            sac_demo_gain_scale: 0.3,
            ..cfg
        }
        .validate()
        .unwrap_err();
        assert!(e.contains("sac_demo_gain_scale"), "{e}");
    }

    #[test]
    fn sac_demonstrations_are_the_experts_successes_and_their_settings_are_checked() {
        let cfg = TrainConfig {
            learner: Learner::Sac,
            critic_sees_state: true,
            actor_sees_state: true,
            normalize_rewards: false,
            num_steps: 10,
            workers: vec!["T".into(), "I".into()],
            sac_hidden: 16,
            sac_batch: 8,
            sac_learning_starts: 30,
            sac_gradient_steps: 2,
            sac_demo_episodes: 3,
            sac_demo_batch: 4,
            sac_bc_coef: 1.0,
            sac_demo_gain_scale: 0.3,
            ..Default::default()
        };
        let mut t = Trainer::new(cfg.clone()).unwrap();
        let demos = t.sac.as_ref().unwrap().demos.clone();
        // Three whole successful episodes: each ends with the one terminating transition,
        // and each transition's next state is the following one's state within an episode.
        let ends: Vec<usize> = (0..demos.len())
            .filter(|&i| demos.terminated[i] == 1.0)
            .collect();
        assert_eq!(ends.len(), 3, "{} transitions", demos.len());
        assert_eq!(*ends.last().unwrap(), demos.len() - 1);
        let d = STATE_DIM;
        for i in 0..demos.len() - 1 {
            if demos.terminated[i] == 0.0 {
                assert_eq!(
                    demos.next_states[i * d..(i + 1) * d],
                    demos.states[(i + 1) * d..(i + 2) * d]
                );
            }
        }
        assert!(demos.actions.iter().all(|a| a.abs() <= 1.0));
        // The success reward ends each episode (300 + 3 per step left).
        assert!(ends.iter().all(|&i| demos.rewards[i] >= 300.0));
        // A function of the config: a second trainer has the same demonstrations.
        assert_eq!(Trainer::new(cfg.clone()).unwrap().sac.unwrap().demos, demos);
        assert!(t.sac.as_ref().unwrap().demo_targets.is_empty());
        // DART's noise: the executed actions are perturbed (the gripper's reversed in
        // spells), the targets are the expert's own (the gripper's ±1).
        let noisy = Trainer::new(TrainConfig {
            sac_demo_action_noise: 0.2,
            sac_demo_gripper_flip: 0.02,
            ..cfg.clone()
        })
        .unwrap();
        let ns = noisy.sac.as_ref().unwrap();
        assert_eq!(ns.demo_targets.len(), ns.demos.actions.len());
        let pairs: Vec<(&[f32], &[f32])> = ns
            .demos
            .actions
            .chunks_exact(4)
            .zip(ns.demo_targets.chunks_exact(4))
            .collect();
        let moved = pairs.iter().filter(|(a, l)| a[..3] != l[..3]).count();
        let reversed = pairs.iter().filter(|(a, l)| a[3] == -l[3]).count();
        assert!(moved * 10 > pairs.len() * 9, "{moved} of {}", pairs.len());
        assert!(
            reversed > 0 && reversed < pairs.len() / 2,
            "{reversed} of {}",
            pairs.len()
        );
        assert!(pairs.iter().all(|(a, l)| a[3] == l[3] || a[3] == -l[3]));
        // The updates draw them: their error and the Q-filter's share are reported.
        let m: Vec<Metrics> = (0..2).map(|_| t.update().unwrap()).collect();
        assert!(m[0].imitation_mse.is_nan() && m[0].sac_demo_filter_share.is_nan());
        assert!(m[1].imitation_mse.is_finite(), "{}", m[1].imitation_mse);
        assert!((0.0..=1.0).contains(&m[1].sac_demo_filter_share));
        // Without demonstrations both stay NaN.
        let plain = TrainConfig {
            sac_demo_episodes: 0,
            sac_bc_coef: 0.0,
            ..cfg.clone()
        };
        let mut p = Trainer::new(plain.clone()).unwrap();
        assert!(p.sac.as_ref().unwrap().demos.is_empty());
        let m: Vec<Metrics> = (0..2).map(|_| p.update().unwrap()).collect();
        assert!(m[1].imitation_mse.is_nan() && m[1].sac_demo_filter_share.is_nan());
        assert!(m[1].sac_relabel_share.is_nan() && m[1].imitation_replay_mse.is_nan());
        // The relabelled cloning runs in the trainer's updates: with its domain widened to
        // the whole arena, nearly every replay state is labelled and the error is reported.
        let mut r = Trainer::new(TrainConfig {
            sac_bc_relabel_coef: 1.0,
            sac_bc_relabel_max_distance_m: 10.0,
            ..cfg.clone()
        })
        .unwrap();
        let m: Vec<Metrics> = (0..2).map(|_| r.update().unwrap()).collect();
        assert!(m[0].sac_relabel_share.is_nan(), "no gradient step yet");
        assert!(m[1].sac_relabel_share > 0.9, "{}", m[1].sac_relabel_share);
        assert!(m[1].imitation_replay_mse.is_finite());
        // In its own domain (15 cm) the insertion labels few of the untrained policy's states;
        // with the approach labelled, nearly every one has a label, and the same states give
        // the same run twice over (the memo changes no result).
        let near = |approach: bool| TrainConfig {
            sac_bc_relabel_coef: 1.0,
            sac_bc_relabel_approach: approach,
            ..cfg.clone()
        };
        let shares = |c: TrainConfig| {
            let mut t = Trainer::new(c).unwrap();
            let m: Vec<Metrics> = (0..2).map(|_| t.update().unwrap()).collect();
            (
                m[1].sac_relabel_share,
                m[1].imitation_replay_mse,
                m[1].policy_loss,
            )
        };
        let (insertion_only, _, _) = shares(near(false));
        let with_approach = shares(near(true));
        assert!(insertion_only < 0.5, "{insertion_only}");
        assert!(with_approach.0 > 0.9, "{with_approach:?}");
        assert!(with_approach.1.is_finite());
        assert_eq!(with_approach, shares(near(true)));
        let refused = |c: TrainConfig, what: &str| {
            let e = c.validate().expect_err(what);
            assert!(e.contains(what), "{e}");
        };
        refused(
            TrainConfig {
                sac_bc_coef: 1.0,
                ..plain.clone()
            },
            "set sac_demo_episodes",
        );
        refused(
            TrainConfig {
                sac_bc_coef: -1.0,
                ..cfg.clone()
            },
            "sac_bc_coef must be",
        );
        refused(
            TrainConfig {
                sac_bc_coef: f32::NAN,
                ..cfg.clone()
            },
            "sac_bc_coef must be",
        );
        refused(
            TrainConfig {
                sac_demo_batch: 0,
                ..cfg.clone()
            },
            "sac_demo_batch",
        );
        refused(
            TrainConfig {
                sac_bc_relabel_approach: true,
                ..cfg.clone()
            },
            "sac_bc_relabel_approach",
        );
        refused(
            TrainConfig {
                sac_demo_gain_scale: 0.0,
                ..cfg.clone()
            },
            "sac_demo_gain_scale",
        );
        refused(
            TrainConfig {
                sac_demo_action_noise: -0.1,
                ..cfg.clone()
            },
            "sac_demo_action_noise must be",
        );
        refused(
            TrainConfig {
                sac_demo_gripper_flip: 1.5,
                ..cfg.clone()
            },
            "sac_demo_gripper_flip must be",
        );
        refused(
            TrainConfig {
                sac_demo_gripper_flip: 0.1,
                ..plain.clone()
            },
            "the noise is on the demonstrations",
        );
        refused(
            TrainConfig {
                learner: Learner::Ppo,
                sac_bc_coef: 0.0,
                ..cfg.clone()
            },
            "their cloning are SAC's",
        );
        refused(
            TrainConfig {
                learner: Learner::Ppo,
                sac_demo_episodes: 0,
                sac_bc_coef: 0.0,
                sac_bc_relabel_coef: 1.0,
                ..cfg.clone()
            },
            "their cloning are SAC's",
        );
        refused(
            TrainConfig {
                sac_bc_relabel_coef: 1.0,
                env_claw_length_m: Some(0.09),
                ..cfg.clone()
            },
            "sac_bc_relabel_coef with env_claw_length_m",
        );
    }

    #[test]
    fn an_arena_variant_needs_its_k_w_set_and_reaches_every_worker() {
        let cfg = TrainConfig {
            env_arena_metres_per_pixel: Some(0.02),
            num_steps: 2,
            workers: vec!["T".into(), "I".into()],
            ..TrainConfig::default()
        };
        let err = cfg.validate().unwrap_err();
        assert!(err.contains("reward_shaping_scale_m"), "{err}");
        let bad = TrainConfig {
            env_arena_metres_per_pixel: Some(0.01),
            reward_shaping_scale_m: 0.46,
            ..cfg.clone()
        };
        let err = bad.validate().unwrap_err();
        assert!(err.contains("arena_metres_per_pixel"), "{err}");
        let cfg = TrainConfig {
            reward_shaping_scale_m: 0.92,
            ..cfg
        };
        let t = Trainer::new(cfg).unwrap();
        for e in t.venv.envs() {
            assert_eq!(e.start_settings().arena().metres_per_pixel, 0.02);
            assert_eq!(e.shaping_scale(), 0.92);
        }
    }

    #[test]
    fn the_insertion_features_widen_the_state_heads_and_are_read_from_the_live_state() {
        let cfg = TrainConfig {
            learner: Learner::Sac,
            critic_sees_state: true,
            actor_sees_state: true,
            state_insertion_features: true,
            num_steps: 10,
            workers: vec!["T".into(), "I".into()],
            sac_hidden: 16,
            sac_batch: 8,
            sac_learning_starts: 30,
            sac_gradient_steps: 2,
            ..Default::default()
        };
        let wide = crate::state_input::input_dim(true);
        assert_eq!(wide, STATE_DIM + crate::state_input::INSERTION_FEATURES);
        let mut t = Trainer::new(cfg.clone()).unwrap();
        assert_eq!(t.net.pi[0].in_dim, wide);
        assert_eq!(t.net.v[0].in_dim, wide);
        let sac = t.sac.as_ref().unwrap();
        assert_eq!(sac.critics[0].layers[0].in_dim, wide + ACTION_DIM);
        assert_eq!(t.critic_norm.dim(), wide);
        let m: Vec<Metrics> = (0..4).map(|_| t.update().unwrap()).collect();
        assert!(m[3].value_loss.is_finite(), "{}", m[3].value_loss);
        // The normaliser has seen the features of the states the workers visited: the
        // insertion's distance (the last entry) has a mean of centimetres to decimetres.
        let mean = &t.critic_norm.norm.mean;
        assert!(mean[wide - 1] > 0.01 && mean[wide - 1] < 1.0, "{mean:?}");
        // Each normalised input row is the state vector's followed by its features'.
        let raw: Vec<f32> = t.state.iter().flatten().copied().collect();
        let rows = t.critic_norm.normalize(&raw);
        let first: &[f32; STATE_DIM] = raw[..STATE_DIM].try_into().unwrap();
        let f = crate::state_input::insertion_features(first);
        let n = &t.critic_norm.norm;
        for (k, v) in f.iter().enumerate() {
            let j = STATE_DIM + k;
            let want = ((*v as f64 - n.mean[j]) / (n.var[j] + 1e-8).sqrt()) as f32;
            assert!(
                (rows[j] - want).abs() < 1e-4,
                "entry {j}: {} against {want}",
                rows[j]
            );
        }
        // Off, the heads are the state vector's width; the option needs the state heads.
        let plain = Trainer::new(TrainConfig {
            state_insertion_features: false,
            ..cfg.clone()
        })
        .unwrap();
        assert_eq!(plain.net.pi[0].in_dim, STATE_DIM);
        let e = TrainConfig {
            state_insertion_features: true,
            ..Default::default()
        }
        .validate()
        .unwrap_err();
        assert!(e.contains("state_insertion_features"), "{e}");
    }

    #[test]
    fn the_auxiliary_head_has_one_output_per_target_and_is_opt_in() {
        let on = TrainConfig {
            aux_state_coef: 0.1,
            learner: Learner::A2c,
            ..Default::default()
        };
        assert_eq!(on.net_config().aux_outputs, AUX_STATE_ENTRIES.len());
        let pinch = TrainConfig {
            aux_state_targets: AuxTargetSet::SceneAndPinch,
            ..on.clone()
        };
        assert!(pinch.validate().is_ok());
        assert_eq!(pinch.net_config().aux_outputs, 14);
        assert_eq!(pinch.aux_targets().unwrap().len(), 14);
        assert_eq!(TrainConfig::default().net_config().aux_outputs, 0);
        assert!(TrainConfig::default().aux_targets().is_none());
        let stray = TrainConfig {
            aux_state_targets: AuxTargetSet::SceneAndPinch,
            learner: Learner::A2c,
            ..Default::default()
        };
        assert!(stray.validate().unwrap_err().contains("aux_state_coef"));
    }

    #[test]
    fn a_perception_pretraining_needs_its_head_its_data_and_a_rate() {
        let on = TrainConfig {
            aux_state_coef: 1.0,
            learner: Learner::A2c,
            perception_pretrain_steps: 10,
            perception_pretrain_episodes: 2,
            ..Default::default()
        };
        on.validate().unwrap();
        for (bad, what) in [
            (
                TrainConfig {
                    aux_state_coef: 0.0,
                    learner: Learner::Acktr,
                    ..on.clone()
                },
                "aux_state_coef",
            ),
            (
                TrainConfig {
                    perception_pretrain_episodes: 0,
                    ..on.clone()
                },
                "perception_pretrain_episodes",
            ),
            (
                TrainConfig {
                    perception_pretrain_lr: f32::NAN,
                    ..on.clone()
                },
                "perception_pretrain_lr",
            ),
            (
                TrainConfig {
                    perception_pretrain_batch: 0,
                    ..on.clone()
                },
                "perception_pretrain_batch",
            ),
            (
                TrainConfig {
                    init_checkpoint: Some("elsewhere".into()),
                    ..on.clone()
                },
                "init_checkpoint",
            ),
            (
                TrainConfig {
                    perception_pretrain_steps: 0,
                    ..on.clone()
                },
                "perception_pretrain_steps",
            ),
            (
                TrainConfig {
                    perception_pretrain_steps: 0,
                    perception_pretrain_episodes: 0,
                    perception_pretrain_new_episode_every: 2,
                    ..on.clone()
                },
                "perception_pretrain_steps",
            ),
            (
                TrainConfig {
                    perception_pretrain_steps: 0,
                    perception_pretrain_episodes: 0,
                    perception_pretrain_gap_weight: 10.0,
                    ..on.clone()
                },
                "perception_pretrain_steps",
            ),
            (
                TrainConfig {
                    perception_pretrain_dense_within_m: -0.1,
                    ..on.clone()
                },
                "perception_pretrain_dense_within_m",
            ),
            (
                TrainConfig {
                    perception_pretrain_gap_weight: 0.0,
                    aux_state_targets: AuxTargetSet::SceneAndPinch,
                    ..on.clone()
                },
                "perception_pretrain_gap_weight",
            ),
            (
                // The scene set has no gap to weight.
                TrainConfig {
                    perception_pretrain_gap_weight: 10.0,
                    ..on.clone()
                },
                "scene_and_pinch",
            ),
        ] {
            let e = bad.validate().unwrap_err();
            assert!(e.contains(what), "{what}: {e}");
        }
    }

    #[test]
    fn correlated_noise_links_each_step_to_the_policys_step_before_it() {
        let cfg = TrainConfig {
            num_steps: 5,
            workers: vec!["T".into(), "I".into()],
            action_noise_correlation: 0.9,
            ..Default::default()
        };
        let mut t = Trainer::new(cfg.clone()).unwrap();
        let noise_before = t.action_noise.clone();
        let r = t.rollout().unwrap();
        let n = 2;
        assert_eq!(r.noise_prev.len(), 5 * n * ACTION_DIM);
        // The first step conditions on the noise the trainer held; each later one on the
        // step before's, and links to it (no episode ends within 5 steps).
        assert_eq!(&r.noise_prev[..n * ACTION_DIM], &noise_before[..]);
        let want: Vec<u32> = (0..5 * n)
            .map(|k| if k < n { 0 } else { (k - n) as u32 + 1 })
            .collect();
        assert_eq!(r.noise_links, want);
        // Each step's noise is the AR(1) continuation: a = μ + σ·ε, ε the next step's previous.
        let (a, m, sd) = (&r.actions, &r.forward.mean, &r.forward.std);
        for k in 0..4 * n * ACTION_DIM {
            let eps = (a[k] - m[k]) / sd[k];
            assert!((eps - r.noise_prev[k + n * ACTION_DIM]).abs() < 1e-4);
        }
        // Where the expert acts (DAgger, β = 1) there is nothing to link to.
        let dagger = TrainConfig {
            dagger_imitation_coef: 1.0,
            learner: Learner::A2c,
            ..cfg
        };
        let mut t = Trainer::new(dagger).unwrap();
        let r = t.rollout().unwrap();
        assert!(r.noise_links.iter().all(|&l| l == 0));
    }

    #[test]
    fn a_few_updates_run_and_are_deterministic() {
        for learner in [Learner::Acktr, Learner::A2c] {
            let cfg = TrainConfig {
                num_steps: 5,
                workers: vec!["T".into(), "I".into()],
                learner,
                ..Default::default()
            };
            let run = || {
                let mut t = Trainer::new(cfg.clone()).unwrap();
                (0..3)
                    .map(|_| t.update().unwrap())
                    .map(|m| (m.policy_loss, m.value_loss, m.kl_scale))
                    .collect::<Vec<_>>()
            };
            let a = run();
            assert_eq!(a, run(), "{learner:?}: same seed, same run");
            assert!(a.iter().all(|(p, v, _)| p.is_finite() && v.is_finite()));
        }
        assert!(TrainConfig {
            workers: vec!["hammer".into()],
            ..Default::default()
        }
        .validate()
        .is_err());
        assert!(TrainConfig {
            gamma: 1.5,
            ..Default::default()
        }
        .validate()
        .is_err());
        let log_std_option = TrainConfig {
            log_std_bounded: true,
            ..Default::default()
        }
        .validate()
        .unwrap_err();
        assert!(
            log_std_option.contains("log_std_bounded"),
            "{log_std_option}"
        );
        for (noise, coef, wanted) in [
            (-0.1, 1.0, "dagger_teacher_action_noise must be"),
            (f32::NAN, 1.0, "dagger_teacher_action_noise must be"),
            (0.5, 0.0, "set dagger_imitation_coef"),
        ] {
            let err = TrainConfig {
                learner: Learner::A2c,
                dagger_imitation_coef: coef,
                dagger_teacher_action_noise: noise,
                ..Default::default()
            }
            .validate()
            .unwrap_err();
            assert!(err.contains(wanted), "{noise} {coef}: {err}");
        }
        // The log-std's start: only for a state-independent log-std, inside the bounds.
        for (init, sis, bounded, ok) in [
            (-1.2, true, true, true),
            (-1.2, false, false, false),
            (0.5, true, true, false),
            (f32::NAN, true, false, false),
        ] {
            let c = TrainConfig {
                log_std_init: init,
                state_independent_std: sis,
                log_std_bounded: bounded,
                ..Default::default()
            };
            assert_eq!(c.validate().is_ok(), ok, "{init} {sis} {bounded}");
            if ok {
                let t = Trainer::new(c).unwrap();
                assert!(t.net.log_std.iter().all(|l| *l == init));
            }
        }
        // A state policy needs the state critic, and no pixel-only aids.
        let lone = TrainConfig {
            actor_sees_state: true,
            ..Default::default()
        };
        assert!(lone.validate().unwrap_err().contains("critic_sees_state"));
        let state = TrainConfig {
            critic_sees_state: true,
            ..lone
        };
        assert!(state.validate().is_ok());
        assert_eq!(state.obs_mode(), ObsMode::State);
        // DAgger may teach a state policy (its dataset keeps states, no pixels), but not
        // through the auxiliary head, which sits on the trunk, nor in the PD action mode.
        let with_dagger = TrainConfig {
            learner: Learner::A2c,
            dagger_imitation_coef: 1.0,
            dagger_replay_capacity: 1000,
            ..state.clone()
        };
        assert!(with_dagger.validate().is_ok());
        let with_aux = TrainConfig {
            aux_state_coef: 1.0,
            ..with_dagger.clone()
        };
        assert!(with_aux.validate().unwrap_err().contains("aux_state_coef"));
        let with_pd = TrainConfig {
            joint_offset_actions: true,
            ..with_dagger.clone()
        };
        assert!(with_pd.validate().is_ok());
        let with_pd_gains = TrainConfig {
            dagger_teacher_gain_scale: 0.3,
            ..with_pd.clone()
        };
        assert!(with_pd_gains
            .validate()
            .unwrap_err()
            .contains("joint_offset_actions with DAgger"));
        // The PD action mode is a state policy's.
        let pd_pixels = TrainConfig {
            joint_offset_actions: true,
            ..Default::default()
        };
        assert!(pd_pixels
            .validate()
            .unwrap_err()
            .contains("joint_offset_actions"));
        // An action repeat of 1 to 8 env steps, not with PD torques held or DAgger's labels.
        for (repeat, ok) in [(0, false), (1, true), (4, true), (9, false)] {
            let c = TrainConfig {
                action_repeat: repeat,
                ..state.clone()
            };
            assert_eq!(c.validate().is_ok(), ok, "action_repeat {repeat}");
        }
        let held_pd = TrainConfig {
            action_repeat: 2,
            joint_offset_actions: true,
            ..state.clone()
        };
        assert!(held_pd.validate().unwrap_err().contains("action_repeat"));
        let held_dagger = TrainConfig {
            action_repeat: 2,
            learner: Learner::A2c,
            dagger_imitation_coef: 1.0,
            ..Default::default()
        };
        assert!(held_dagger
            .validate()
            .unwrap_err()
            .contains("action_repeat"));
        // A grasp share is the curriculum's.
        let stray = TrainConfig {
            curriculum_grasp_share: 0.3,
            ..Default::default()
        };
        assert!(stray
            .validate()
            .unwrap_err()
            .contains("curriculum_grasp_share"));
        // A state-policy teacher is DAgger's, and the scripted expert's settings do not apply.
        let teacher = TrainConfig {
            dagger_teacher_checkpoint: Some("results/x".into()),
            ..Default::default()
        };
        assert!(teacher
            .validate()
            .unwrap_err()
            .contains("dagger_imitation_coef"));
        let smoothed = TrainConfig {
            learner: Learner::A2c,
            dagger_imitation_coef: 1.0,
            dagger_label_smoothing: 0.3,
            ..teacher
        };
        assert!(smoothed
            .validate()
            .unwrap_err()
            .contains("dagger_label_smoothing"));
    }

    #[test]
    fn the_label_memo_answers_a_state_once_and_empties_when_full() {
        let memo = LabelMemo::default();
        let calls = std::cell::Cell::new(0);
        let label = |v: &[f32; STATE_DIM]| {
            calls.set(calls.get() + 1);
            (v[0] > 0.0).then_some([v[0]; ACTION_DIM])
        };
        let mut v = [0.0f32; STATE_DIM];
        v[0] = 0.5;
        assert_eq!(memo.get_or(&v, || label(&v)), Some([0.5; ACTION_DIM]));
        assert_eq!(memo.get_or(&v, || label(&v)), Some([0.5; ACTION_DIM]));
        assert_eq!(calls.get(), 1);
        // No label is remembered too; −0.0 and 0.0 are different states to it (bits).
        v[0] = -0.0;
        assert_eq!(memo.get_or(&v, || label(&v)), None);
        assert_eq!(memo.get_or(&v, || label(&v)), None);
        v[0] = 0.0;
        assert_eq!(memo.get_or(&v, || label(&v)), None);
        assert_eq!(calls.get(), 3);
        let memo = LabelMemo::default();
        for k in 0..LABEL_MEMO_MAX {
            v[1] = k as f32;
            memo.get_or(&v, || None);
        }
        assert_eq!(memo.0.lock().unwrap().len(), LABEL_MEMO_MAX);
        v[1] = -1.0;
        memo.get_or(&v, || None);
        assert_eq!(memo.0.lock().unwrap().len(), 1, "emptied when full");
    }
}
