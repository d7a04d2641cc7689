//! Perception pretraining (`perception_pretrain_steps`; a declared training aid of issue 12,
//! not the paper's): before the first update, the pixel network's trunk and auxiliary head
//! are fitted to the auxiliary targets alone (Adam, the learning rate falling to 0 along a
//! half cosine) on frames of the scripted expert's episodes, half of them with its torques
//! perturbed so that the states spread off its path.
//!
//! Why: every DAgger student collapsed once the teacher stopped steering, and session 25
//! measured why. The state teacher needs the handle-to-pinch gap to ≈ 5 mm; a DAgger
//! student's trunk, which learns perception only through the imitation and a weak auxiliary
//! loss, sees it to 4–6 cm, while the same trunk trained for perception alone reached ≈ 1.5 cm
//! with 107,167 frames (LEARNER_NOTES, session 25; `results/pixel_perception`). This phase
//! gives a DAgger (or any pixel) run that trunk to start from.
//!
//! The frames are a function of the run's seed and settings alone, so the phase is
//! deterministic; it runs once, when the run is created (`run::Run::create`), and the run's
//! first checkpoint (update 0) holds its result, so a resumed run never repeats it.

use rayon::prelude::*;

use corvid_env::expert::Expert;
use corvid_env::frame_stack::{FrameStack, PAPER_STACK};
use corvid_env::rng::Rng;
use corvid_env::state_obs::state_vector;
use corvid_env::{Env, EnvError, ToolChoice, STATE_DIM, STATE_NAMES};

use crate::aux_state::{AuxTargetSet, AuxTargets, GAP_TARGETS};
use crate::network::{Network, ACTION_DIM, PROPRIO_IN};
use crate::normalizer::RunningNorm;
use crate::sac::Adam;
use crate::trainer::TrainConfig;

/// Mixed into the run's seed for the pretraining episodes' env seeds (apart from the
/// workers' episodes, seeded from `seed · 1000`, and the SAC demonstrations').
const PERCEPTION_SEED_SALT: u64 = 0x9E2C_E970_0000_0000;

/// One frame in `KEEP_EVERY` steps of an episode is kept: consecutive stacks share three of
/// their four frames, so denser frames add little.
pub const KEEP_EVERY: u32 = 4;

/// Which steps of an episode give frames: one in `every`, and (`dense_within_m` > 0) every
/// step while the pinch is within `dense_within_m` of the handle, unheld. Why the second: the
/// handle-to-pinch gap near the grasp is what a teacher steered by the trunk needs most
/// precisely (`corvid eval --perceived-parts`, session 27), and an episode spends few of its
/// steps there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Thinning {
    /// One step in this many.
    pub every: u32,
    /// Every step while the pinch is this near the handle (m; 0 = off).
    pub dense_within_m: f32,
}

impl Thinning {
    /// One step in `every`, nothing dense.
    pub const fn every(every: u32) -> Thinning {
        Thinning {
            every,
            dense_within_m: 0.0,
        }
    }

    /// The pretraining pool's thinning for `config`.
    pub fn pool(config: &TrainConfig) -> Thinning {
        Thinning {
            every: KEEP_EVERY,
            dense_within_m: config.perception_pretrain_dense_within_m,
        }
    }

    fn keeps(&self, step: u32, gap_m: f32) -> bool {
        step % self.every == 0 || (gap_m >= 0.0 && gap_m < self.dense_within_m)
    }
}

/// The torque noise (standard deviation, on actions in [−1, 1]) of the perturbed half of the
/// episodes. Session 25's fits used it: it spreads the arm's states off the expert's path
/// without stopping most episodes from grasping.
pub const PERTURBED_TORQUE_SD: f32 = 0.5;

/// One pretraining frame: the stacked observation, the auxiliary targets, and the pinch's
/// distance from the handle (m; −1 while the claws hold the tool) for the held-out report.
#[derive(Debug, Clone)]
pub struct Frame {
    /// The stacked RGB frames, as the policy reads them.
    pub pixels: Vec<u8>,
    /// The stacked proprioception, raw.
    pub proprio: Vec<f32>,
    /// The auxiliary head's targets of the frame's state.
    pub targets: Vec<f32>,
    /// The pinch's distance from the handle (m), or −1 with the tool held.
    pub gap_m: f32,
}

/// The index of `name` in `STATE_NAMES` (the names are constants, so a miss is a bug).
pub(crate) fn state_index(name: &str) -> usize {
    STATE_NAMES
        .iter()
        .position(|n| *n == name)
        .unwrap_or_else(|| panic!("{name} is not in STATE_NAMES")) // constant names, tested
}

/// The frames of one scripted-expert episode from the reset of env seed `seed`, with the
/// torques perturbed by N(0, `torque_sd`²). Every episode counts, failed ones too: perception
/// is wanted wherever the arm goes.
pub fn expert_episode_frames(
    config: &TrainConfig,
    tool: ToolChoice,
    seed: u64,
    torque_sd: f32,
    keep: Thinning,
    targets: &AuxTargets,
) -> Result<Vec<Frame>, EnvError> {
    let mut env = Env::new(tool);
    env.set_start_settings(config.start_settings())?;
    let (obs, mut info) = env.reset(Some(seed), None)?;
    let mut stack = FrameStack::new(PAPER_STACK);
    let mut stacked = stack.reset(&obs);
    let mut expert = Expert::new();
    let mut noise = Rng::new(seed ^ PERCEPTION_SEED_SALT);
    let (pinch, handle) = (
        [state_index("pinch_x_m"), state_index("pinch_y_m")],
        [state_index("handle_x_m"), state_index("handle_y_m")],
    );
    let mut out = Vec::new();
    loop {
        let v: [f32; STATE_DIM] = state_vector(&info);
        let gap_m = if info.grasping {
            -1.0
        } else {
            (v[handle[0]] - v[pinch[0]]).hypot(v[handle[1]] - v[pinch[1]])
        };
        if keep.keeps(info.step, gap_m) {
            out.push(Frame {
                pixels: stacked.pixels.clone(),
                proprio: stacked.proprio.clone(),
                targets: targets.targets(&v),
                gap_m,
            });
        }
        let shape = env
            .tool_shape()
            .cloned()
            .expect("an env mid-episode has its tool"); // reset above
        let mut a = expert.act(&info, &shape);
        if torque_sd > 0.0 {
            for x in &mut a[..3] {
                *x = (*x + torque_sd * crate::policy::standard_normal(&mut noise)).clamp(-1.0, 1.0);
            }
        }
        let step = env.step(&a)?;
        stacked = stack.push(&step.obs);
        info = step.info;
        if step.terminated || step.truncated {
            return Ok(out);
        }
    }
}

/// The frames of `episodes` expert episodes, one list each: episode i is env seed
/// `(seed ^ salt) + i` for i in `first..first + episodes`, its tool the workers' choices
/// taken in turn, the episodes of every odd round of the workers perturbed. In i's order.
pub fn expert_episodes(
    config: &TrainConfig,
    first: u64,
    episodes: u64,
    keep: Thinning,
) -> Result<Vec<Vec<Frame>>, EnvError> {
    let tools = config
        .workers
        .iter()
        .map(|w| ToolChoice::parse(w))
        .collect::<Result<Vec<_>, _>>()?;
    let targets = AuxTargets::new(config.aux_state_targets);
    (first..first + episodes)
        .into_par_iter()
        .map(|i| {
            // Every other round of the tools is perturbed, so each tool gets both kinds
            // whatever the number of workers.
            let round = i / tools.len() as u64;
            let sd = if round % 2 == 1 {
                PERTURBED_TORQUE_SD
            } else {
                0.0
            };
            expert_episode_frames(
                config,
                tools[(i as usize) % tools.len()].clone(),
                (config.seed ^ PERCEPTION_SEED_SALT).wrapping_add(i),
                sd,
                keep,
                &targets,
            )
        })
        .collect()
}

/// [`expert_episodes`], the episodes' frames in one list.
pub fn expert_frames(
    config: &TrainConfig,
    first: u64,
    episodes: u64,
    keep: Thinning,
) -> Result<Vec<Frame>, EnvError> {
    Ok(expert_episodes(config, first, episodes, keep)?
        .into_iter()
        .flatten()
        .collect())
}

/// Median held-out errors of the auxiliary head, by the pinch's true distance from the handle:
/// the handle's position (cm) and, with the `scene_and_pinch` targets, the handle minus the
/// pinch (cm; NaN with `scene`), each with its number of frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PerceptionErrors {
    /// Bins: pinch < 3 cm from the handle, 3–10 cm, > 10 cm, tool held.
    pub gap_cm: [f32; 4],
    /// The handle's position error, same bins.
    pub handle_cm: [f32; 4],
    /// Frames in each bin.
    pub frames: [usize; 4],
    /// The mean squared error per target over all the frames.
    pub mse: f32,
}

/// The bins of [`PerceptionErrors`], as (low, high) on `Frame::gap_m`, and their names.
pub const ERROR_BINS: [(f32, f32, &str); 4] = [
    (0.0, 0.03, "< 3 cm"),
    (0.03, 0.10, "3-10 cm"),
    (0.10, f32::INFINITY, "> 10 cm"),
    (-2.0, -0.5, "held"),
];

/// The bin of [`ERROR_BINS`] that a pinch-to-handle distance `gap_m` falls in (`None` between
/// the held marker and 0).
pub(crate) fn error_bin(gap_m: f32) -> Option<usize> {
    ERROR_BINS
        .iter()
        .position(|(lo, hi, _)| gap_m >= *lo && gap_m < *hi)
}

/// The upper median of `v` (sorted in place; NaN when empty).
pub(crate) fn median(v: &mut [f32]) -> f32 {
    v.sort_by(|a, b| a.total_cmp(b));
    v.get(v.len() / 2).copied().unwrap_or(f32::NAN)
}

/// The network's forward pass over `frames` as one batch (their proprioception normalised).
fn forward_frames(net: &Network, norm: &RunningNorm, frames: &[&Frame]) -> crate::network::Forward {
    let px: Vec<u8> = frames
        .iter()
        .flat_map(|f| f.pixels.iter().copied())
        .collect();
    let pr: Vec<f32> = frames
        .iter()
        .flat_map(|f| norm.normalize(&f.proprio))
        .collect();
    net.forward(&px, &pr, frames.len())
}

/// The head's errors on `frames` (`set` names the head's targets).
pub fn perception_errors(
    net: &Network,
    norm: &RunningNorm,
    frames: &[Frame],
    set: AuxTargetSet,
) -> PerceptionErrors {
    let mut gap: [Vec<f32>; 4] = Default::default();
    let mut handle: [Vec<f32>; 4] = Default::default();
    let k = net.config.aux_outputs;
    let mut sum = 0.0f64;
    for chunk in frames.chunks(64) {
        let f = forward_frames(net, norm, &chunk.iter().collect::<Vec<_>>());
        for (i, frame) in chunk.iter().enumerate() {
            for j in 0..k {
                sum += ((f.aux[i * k + j] - frame.targets[j]) as f64).powi(2);
            }
            let Some(bin) = error_bin(frame.gap_m) else {
                continue;
            };
            let (p, t) = (&f.aux[i * k..(i + 1) * k], &frame.targets);
            handle[bin].push(100.0 * (p[4] - t[4]).hypot(p[5] - t[5]));
            if set == AuxTargetSet::SceneAndPinch {
                // The gap's targets are in dm.
                let [x, y] = GAP_TARGETS;
                gap[bin].push(10.0 * (p[x] - t[x]).hypot(p[y] - t[y]));
            }
        }
    }
    let mut out = PerceptionErrors {
        gap_cm: [f32::NAN; 4],
        handle_cm: [f32::NAN; 4],
        frames: [0; 4],
        mse: (sum / (frames.len() * k).max(1) as f64) as f32,
    };
    for b in 0..4 {
        out.frames[b] = handle[b].len();
        out.handle_cm[b] = median(&mut handle[b]);
        out.gap_cm[b] = median(&mut gap[b]);
    }
    out
}

/// The mean squared error of the head on `frames`, per target (the auxiliary loss's scale):
/// [`perception_errors`]' `mse` (the target set decides only its gap columns).
pub fn aux_mse(net: &Network, norm: &RunningNorm, frames: &[Frame]) -> f32 {
    perception_errors(net, norm, frames, AuxTargetSet::Scene).mse
}

/// The proprioception normaliser's statistics of `frames`. The trunk and the auxiliary head
/// read no proprioception (it joins the policy and value heads' input only), so the fit does
/// not depend on it; the run's normaliser starts from these statistics so that its heads'
/// first inputs are on the scale of the expert's states, and the rollouts go on updating it.
pub fn proprio_norm<'a>(frames: impl IntoIterator<Item = &'a Frame>) -> RunningNorm {
    let mut norm = RunningNorm::new(PROPRIO_IN);
    for f in frames {
        norm.update(&f.proprio);
    }
    norm
}

/// The frames a fit draws from: whole episodes, in slots. With streaming
/// ([`FitSettings::new_episode_every`]) the oldest slot is replaced by a fresh expert episode
/// now and then, so a long fit sees many more distinct frames than memory holds (session
/// 25's fits overfitted: their training-set errors were ⅔ of the held-out ones).
#[derive(Debug, Clone)]
pub struct FramePool {
    slots: Vec<Vec<Frame>>,
    /// Each slot's first frame's index in the pool's frame order (for uniform draws).
    starts: Vec<usize>,
    total: usize,
    /// The next episode index a refresh plays (see [`expert_frames`]).
    next_episode: u64,
    /// The slot the next refresh replaces.
    oldest: usize,
}

impl FramePool {
    /// A pool of one slot holding `frames` (it cannot be refreshed).
    pub fn from_frames(frames: Vec<Frame>) -> FramePool {
        FramePool::from_slots(vec![frames], u64::MAX)
    }

    /// The frames of expert episodes `0..episodes` ([`expert_frames`]), one slot each;
    /// refreshes play episodes from [`STREAM_FIRST_EPISODE`] on.
    pub fn expert(config: &TrainConfig, episodes: u64) -> Result<FramePool, EnvError> {
        let slots = expert_episodes(config, 0, episodes, Thinning::pool(config))?;
        Ok(FramePool::from_slots(slots, STREAM_FIRST_EPISODE))
    }

    fn from_slots(slots: Vec<Vec<Frame>>, next_episode: u64) -> FramePool {
        let mut pool = FramePool {
            slots,
            starts: Vec::new(),
            total: 0,
            next_episode,
            oldest: 0,
        };
        pool.index();
        pool
    }

    fn index(&mut self) {
        self.starts.clear();
        self.total = 0;
        for s in &self.slots {
            self.starts.push(self.total);
            self.total += s.len();
        }
    }

    /// The frames held now.
    pub fn len(&self) -> usize {
        self.total
    }

    /// Whether the pool holds no frame.
    pub fn is_empty(&self) -> bool {
        self.total == 0
    }

    /// Every frame held, slot by slot.
    pub fn frames(&self) -> impl Iterator<Item = &Frame> {
        self.slots.iter().flatten()
    }

    /// A frame drawn uniformly by `rng` (one `below` draw: a one-slot pool draws as an index
    /// into its frames).
    pub fn draw(&self, rng: &mut Rng) -> &Frame {
        let r = rng.below(self.total as u64) as usize;
        let slot = self.starts.partition_point(|&s| s <= r) - 1;
        &self.slots[slot][r - self.starts[slot]]
    }

    /// Replaces the oldest slot by the frames of the next expert episode.
    pub fn refresh(&mut self, config: &TrainConfig) -> Result<(), EnvError> {
        assert!(
            self.next_episode != u64::MAX,
            "a pool of given frames cannot refresh"
        ); // callers' contract
        let mut fresh = expert_episodes(config, self.next_episode, 1, Thinning::pool(config))?;
        self.slots[self.oldest] = fresh.pop().expect("one episode asked");
        self.next_episode += 1;
        self.oldest = (self.oldest + 1) % self.slots.len();
        self.index();
        Ok(())
    }

    /// The fresh episodes played by refreshes so far.
    pub fn refreshes(&self) -> u64 {
        if self.next_episode == u64::MAX {
            0 // given frames
        } else {
            self.next_episode - STREAM_FIRST_EPISODE
        }
    }
}

/// The first episode index a streaming pool's refreshes play: far from the initial
/// episodes and the held-out ones (which follow the initial episodes), so a refresh never
/// replays either.
pub const STREAM_FIRST_EPISODE: u64 = 1 << 32;

/// How a fit runs (see [`fit`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitSettings {
    /// Adam steps.
    pub steps: u64,
    /// The learning rate at the first step.
    pub lr: f32,
    /// The rate falls to 0 along a half cosine (else constant).
    pub cosine: bool,
    /// Frames per step.
    pub batch: usize,
    /// Streaming: a fresh expert episode replaces the pool's oldest every this many steps (0 =
    /// the pool stays as it is).
    pub new_episode_every: u64,
    /// The weight of the handle-minus-pinch targets' squared errors in the loss (1 = the
    /// others'; only with the `scene_and_pinch` targets).
    pub gap_weight: f32,
}

/// Fits `net`'s trunk and auxiliary head to the targets of `pool`'s frames: Adam steps on
/// batches drawn uniformly with replacement by `rng`, as `settings` say (with streaming,
/// `config` plays the fresh episodes). The policy and value heads get no gradient.
/// `each(step, net)` is called after every step (for progress and held-out reports).
pub fn fit(
    net: &mut Network,
    norm: &RunningNorm,
    pool: &mut FramePool,
    config: &TrainConfig,
    settings: FitSettings,
    rng: &mut Rng,
    mut each: impl FnMut(u64, &Network),
) -> Result<(), EnvError> {
    assert!(
        !pool.is_empty() && net.config.aux_outputs > 0,
        "fit needs frames and an auxiliary head" // validated by the config
    );
    let shapes: Vec<(String, usize)> = net
        .params()
        .into_iter()
        .map(|(n, p)| (n, p.len()))
        .collect();
    let FitSettings {
        steps,
        lr,
        cosine,
        batch,
        new_episode_every,
        gap_weight,
    } = settings;
    let mut weights = vec![1.0f32; net.config.aux_outputs];
    if gap_weight != 1.0 {
        assert_eq!(
            net.config.aux_outputs,
            AuxTargetSet::SceneAndPinch.outputs(),
            "a gap weight needs the scene_and_pinch head" // validated by the config
        );
        for j in GAP_TARGETS {
            weights[j] = gap_weight;
        }
    }
    let mut adam = Adam::new(lr, &shapes);
    let zeros_a = vec![0.0; batch * ACTION_DIM];
    let zeros_v = vec![0.0; batch];
    for step in 1..=steps {
        if cosine {
            let done = (step - 1) as f32 / steps as f32;
            adam.lr = lr * 0.5 * (1.0 + (std::f32::consts::PI * done).cos());
        }
        let drawn: Vec<&Frame> = (0..batch).map(|_| pool.draw(rng)).collect();
        let f = forward_frames(net, norm, &drawn);
        let d_aux = aux_loss_gradient(&f.aux, &drawn, &weights);
        let grads = net.backward_with_aux(&f, &zeros_a, &zeros_a, &zeros_v, &d_aux);
        adam.step(&grads.named, |name, delta| {
            if let Some(p) = net.param_mut(name) {
                for (p, d) in p.iter_mut().zip(delta) {
                    *p += d;
                }
            }
        });
        if new_episode_every > 0 && step % new_episode_every == 0 {
            pool.refresh(config)?;
        }
        each(step, net);
    }
    Ok(())
}

/// The gradient of the fit's loss, the batch mean of Σⱼ wⱼ (predictionⱼ − targetⱼ)², in the
/// predictions `aux` (`[frames, k]`).
fn aux_loss_gradient(aux: &[f32], frames: &[&Frame], weights: &[f32]) -> Vec<f32> {
    let k = weights.len();
    let n = frames.len() as f32;
    let mut d = vec![0.0; frames.len() * k];
    for (r, frame) in frames.iter().enumerate() {
        for j in 0..k {
            d[r * k + j] = 2.0 * weights[j] * (aux[r * k + j] - frame.targets[j]) / n;
        }
    }
    d
}

/// A pixel network's auxiliary head standing in for a state policy's perception of the scene
/// (`actor_perceived_by`): what a pixel student with that trunk could know of the tool, its
/// handle and the object, written into the state vector
/// ([`crate::aux_state::apply_predicted_scene`]; the arm's entries and every speed stay true).
#[derive(Debug, Clone)]
pub struct ScenePerceiver {
    /// The pixel network (its auxiliary head gives the scene).
    pub net: Network,
    /// Its proprioception normaliser, as saved with it.
    pub norm: RunningNorm,
    /// Its head's targets.
    pub targets: AuxTargetSet,
}

impl ScenePerceiver {
    /// Loads the perceiver from a checkpoint folder or a run folder (its latest checkpoint):
    /// a pixel network with an auxiliary head.
    pub fn load(path: &std::path::Path) -> Result<ScenePerceiver, String> {
        let what = |e: &dyn std::fmt::Display| format!("perceiver {}: {e}", path.display());
        let dir = crate::checkpoint::resolve(path).map_err(|e| what(&e))?;
        let (cfg, net, norm) = crate::checkpoint::load_policy(&dir).map_err(|e| what(&e))?;
        if cfg.actor_sees_state || cfg.aux_state_coef == 0.0 {
            return Err(what(
                &"not a pixel network with an auxiliary head (its run has actor_sees_state, or aux_state_coef = 0)",
            ));
        }
        if net.config.aux_outputs != cfg.aux_state_targets.outputs() {
            return Err(what(&format!(
                "its auxiliary head has {} outputs, its targets {:?} want {}",
                net.config.aux_outputs,
                cfg.aux_state_targets,
                cfg.aux_state_targets.outputs()
            )));
        }
        Ok(ScenePerceiver {
            net,
            norm,
            targets: cfg.aux_state_targets,
        })
    }

    /// The states `[n]` with their scene entries as the head sees them in the stacked frames
    /// `pixels[i]` (with proprioception `proprio[i]`, raw): one forward pass of batch n.
    pub fn perceive(
        &self,
        pixels: &[&[u8]],
        proprio: &[&[f32]],
        states: &[[f32; STATE_DIM]],
    ) -> Vec<[f32; STATE_DIM]> {
        let n = states.len();
        assert!(
            pixels.len() == n && proprio.len() == n,
            "one frame stack and one proprioception per state"
        ); // caller bug
        let px: Vec<u8> = pixels.concat();
        let pr: Vec<f32> = proprio
            .iter()
            .flat_map(|p| self.norm.normalize(p))
            .collect();
        let f = self.net.forward(&px, &pr, n);
        let k = self.net.config.aux_outputs;
        states
            .iter()
            .enumerate()
            .map(|(i, st)| {
                let mut seen = *st;
                crate::aux_state::apply_predicted_scene(
                    self.targets,
                    &f.aux[i * k..(i + 1) * k],
                    &mut seen,
                );
                seen
            })
            .collect()
    }
}

/// The episodes held out of the pretraining's fit for its report: one in 64, at least 2.
pub fn held_out_episodes(episodes: u64) -> u64 {
    (episodes / 64).max(2)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tagged(i: usize) -> Frame {
        Frame {
            pixels: vec![],
            proprio: vec![i as f32],
            targets: vec![],
            gap_m: 1.0,
        }
    }

    #[test]
    fn the_gap_weight_scales_only_the_gaps_share_of_the_gradient() {
        let k = AuxTargetSet::SceneAndPinch.outputs();
        let frame = Frame {
            pixels: vec![],
            proprio: vec![],
            targets: vec![0.5; k],
            gap_m: 0.1,
        };
        let frames = [&frame, &frame];
        let aux = vec![0.7; 2 * k]; // every prediction 0.2 too high
        let plain = aux_loss_gradient(&aux, &frames, &vec![1.0; k]);
        let mut w = vec![1.0; k];
        for j in GAP_TARGETS {
            w[j] = 10.0;
        }
        let weighted = aux_loss_gradient(&aux, &frames, &w);
        for r in 0..2 {
            for j in 0..k {
                let (p, q) = (plain[r * k + j], weighted[r * k + j]);
                assert!((p - 0.2).abs() < 1e-6, "2 · 0.2 / 2 frames"); // d/dp of the mean
                let want = if GAP_TARGETS.contains(&j) {
                    10.0 * p
                } else {
                    p
                };
                assert!((q - want).abs() < 1e-5, "target {j}: {q} against {want}");
            }
        }
    }

    #[test]
    fn dense_thinning_adds_every_step_near_the_handle_and_nothing_else() {
        let every = Thinning::every(4);
        assert!(every.keeps(8, 0.01) && !every.keeps(9, 0.01));
        let dense = Thinning {
            every: 4,
            dense_within_m: 0.1,
        };
        assert!(dense.keeps(9, 0.05) && dense.keeps(8, 0.5));
        assert!(
            !dense.keeps(9, 0.1) && !dense.keeps(9, -1.0),
            "the bound and a held tool"
        );
        let config = TrainConfig {
            aux_state_coef: 1.0,
            learner: crate::trainer::Learner::A2c,
            aux_state_targets: AuxTargetSet::SceneAndPinch,
            ..TrainConfig::default()
        };
        let targets = AuxTargets::new(config.aux_state_targets);
        let episode = |keep| {
            expert_episode_frames(
                &config,
                ToolChoice::Fixed(corvid_env::ToolKind::T),
                7,
                0.0,
                keep,
                &targets,
            )
            .unwrap()
        };
        let (sparse, thick) = (episode(every), episode(dense));
        assert!(
            thick.len() > sparse.len() + 10,
            "{} vs {}",
            thick.len(),
            sparse.len()
        );
        // The every-4th frames are a subsequence of the dense ones; the others are near the handle.
        let mut i = 0;
        for f in &thick {
            if i < sparse.len() && f.pixels == sparse[i].pixels && f.targets == sparse[i].targets {
                i += 1;
            } else {
                assert!(
                    f.gap_m >= 0.0 && f.gap_m < 0.1,
                    "an extra frame at {} m",
                    f.gap_m
                );
            }
        }
        assert_eq!(i, sparse.len());
    }

    #[test]
    fn a_pool_of_episodes_draws_as_its_frames_in_one_list_do() {
        let sizes = [3, 1, 5, 2];
        let mut slots = Vec::new();
        let mut n = 0;
        for s in sizes {
            slots.push((n..n + s).map(tagged).collect::<Vec<_>>());
            n += s;
        }
        let pool = FramePool::from_slots(slots, STREAM_FIRST_EPISODE);
        let flat = FramePool::from_frames((0..n).map(tagged).collect());
        assert_eq!(pool.len(), n);
        let (mut a, mut b) = (Rng::new(3), Rng::new(3));
        for _ in 0..200 {
            assert_eq!(pool.draw(&mut a).proprio, flat.draw(&mut b).proprio);
        }
    }

    #[test]
    fn a_refresh_replaces_the_oldest_episode_by_a_fresh_one_and_repeats() {
        let config = TrainConfig {
            aux_state_coef: 1.0,
            learner: crate::trainer::Learner::A2c,
            ..TrainConfig::default()
        };
        let mut pool = FramePool::expert(&config, 2).unwrap();
        let first: Vec<Vec<u8>> = pool.slots.iter().map(|s| s[3].pixels.clone()).collect();
        pool.refresh(&config).unwrap();
        assert_eq!(pool.refreshes(), 1);
        assert_ne!(pool.slots[0][3].pixels, first[0], "slot 0 is a new episode");
        assert_eq!(pool.slots[1][3].pixels, first[1], "slot 1 is kept");
        assert_eq!(pool.len(), pool.slots[0].len() + pool.slots[1].len());
        let played =
            expert_episodes(&config, STREAM_FIRST_EPISODE, 1, Thinning::pool(&config)).unwrap();
        assert_eq!(pool.slots[0][3].pixels, played[0][3].pixels);
        pool.refresh(&config).unwrap();
        assert_ne!(pool.slots[1][3].pixels, first[1], "then slot 1");
        let mut again = FramePool::expert(&config, 2).unwrap();
        again.refresh(&config).unwrap();
        again.refresh(&config).unwrap();
        assert_eq!(again.slots[1][5].pixels, pool.slots[1][5].pixels);
    }
}
