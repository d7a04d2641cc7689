//! DAgger's parts (Ross et al. 2011) beside the trainer: each worker's [`Teacher`] (the
//! scripted expert following the worker's episode, and its filtered label), and the aggregated
//! dataset: every state the workers visited, with the teacher's label, kept across updates so
//! that the student is trained on all of its own states so far rather than on the last batch
//! alone.
//!
//! The samples live in memory as the stacked observations themselves (≈ 31.7 KB each), grouped
//! by episode. A checkpoint does not store the frames: each episode is kept as its generator at
//! the reset and its actions (a few KB), and its observations are re-simulated on load, exactly
//! as the envs themselves are ([`corvid_env::vec_env::EpisodeLog`]). So a resumed run trains on
//! the same samples bit for bit.

use std::collections::VecDeque;

use rayon::prelude::*;

use corvid_env::expert::Expert;
use corvid_env::rng::Rng;
use corvid_env::start::StartSettings;
use corvid_env::vec_env::{replay_observations, EpisodeLog};
use corvid_env::{EnvError, Info, ObsMode, ToolChoice, ToolShape};

/// One worker's DAgger teacher: the scripted expert, following the worker's current episode
/// (fresh at each reset), and its label filtered over the episode.
#[derive(Debug, Clone, PartialEq)]
pub struct Teacher {
    /// The expert, mid-episode.
    pub expert: Expert,
    /// The last label (0 at the reset).
    pub label: [f32; 4],
}

impl Teacher {
    /// A teacher at an episode's start.
    pub fn new(expert: Expert) -> Teacher {
        Teacher {
            expert,
            label: [0.0; 4],
        }
    }

    /// The label of the state `info` (true state, tool `shape`): the expert's action clamped to
    /// [−1, 1], its three torques low-pass filtered, label = (1 − α)·label + α·a* (α = 1: the
    /// expert itself); the gripper's command as it is. With `joint_offsets` the expert's
    /// action is in the PD action mode's units instead ([`Expert::act_as_joint_offsets`]).
    pub fn label(
        &mut self,
        info: &Info,
        shape: &ToolShape,
        alpha: f32,
        joint_offsets: bool,
    ) -> [f32; 4] {
        let a = if joint_offsets {
            self.expert
                .act_as_joint_offsets(info, shape, crate::policy::PD_OFFSET_MAX_RAD)
        } else {
            self.expert.act(info, shape).map(|v| v.clamp(-1.0, 1.0))
        };
        for (l, a) in self.label.iter_mut().zip(&a).take(3) {
            *l = (1.0 - alpha) * *l + alpha * a;
        }
        self.label[3] = a[3];
        self.label
    }
}

/// DAgger's teacher as a trained state policy (issue 12, item 2 b): a network of
/// `actor_sees_state` from a checkpoint, frozen, with its state normaliser frozen as saved. It
/// labels each state with its mean action clamped to [−1, 1]. Unlike the scripted expert it has
/// no hidden set-point: its label is a function of the state the student is in.
#[derive(Debug, Clone)]
pub struct StatePolicyTeacher {
    /// The teacher's network (`actor_sees_state`).
    pub net: crate::network::Network,
    /// Its state normaliser, as saved with it.
    pub norm: crate::state_input::StateNorm,
    /// The perceiver its actor was trained through (its run's `actor_perceived_by`): it then
    /// labels the scene as that perceiver sees it in the student's frames, as it acted.
    pub perceiver: Option<crate::perception::ScenePerceiver>,
}

impl StatePolicyTeacher {
    /// Loads the teacher from a checkpoint folder or a run folder (its latest checkpoint).
    pub fn load(path: &std::path::Path) -> Result<StatePolicyTeacher, String> {
        let dir = crate::checkpoint::resolve(path)
            .map_err(|e| format!("dagger_teacher_checkpoint {}: {e}", path.display()))?;
        let bad = |e: crate::checkpoint::CheckpointError| {
            format!("dagger_teacher_checkpoint {}: {e}", dir.display())
        };
        let (cfg, net) = crate::checkpoint::load_network(&dir).map_err(bad)?;
        if !cfg.actor_sees_state {
            return Err(format!(
                "dagger_teacher_checkpoint {}: not a state policy (its run has actor_sees_state = false)",
                dir.display()
            ));
        }
        if cfg.action_repeat > 1 {
            // Its labels are asked for, and executed, at every env step: a policy trained to
            // decide every N steps would be run as another controller.
            return Err(format!(
                "dagger_teacher_checkpoint {}: trained with action_repeat = {}; DAgger labels every env step (a teacher needs action_repeat = 1)",
                dir.display(),
                cfg.action_repeat
            ));
        }
        let norm = crate::checkpoint::load_state_norm(&dir)
            .map_err(bad)?
            .expect("a state policy's checkpoint has its state normaliser"); // actor_sees_state
        let perceiver = cfg
            .actor_perceived_by
            .as_ref()
            .map(|p| crate::perception::ScenePerceiver::load(std::path::Path::new(p)))
            .transpose()
            .map_err(|e| format!("dagger_teacher_checkpoint {}: {e}", dir.display()))?;
        Ok(StatePolicyTeacher {
            net,
            norm,
            perceiver,
        })
    }

    /// [`StatePolicyTeacher::labels`] of the workers' states as the teacher reads them: through
    /// its perceiver, from the workers' frames and proprioception, when it has one.
    pub fn labels_seen(
        &self,
        pixels: &[Vec<u8>],
        proprio: &[Vec<f32>],
        states: &[[f32; corvid_env::STATE_DIM]],
    ) -> Vec<f32> {
        match &self.perceiver {
            Some(p) => {
                let px: Vec<&[u8]> = pixels.iter().map(|v| v.as_slice()).collect();
                let pr: Vec<&[f32]> = proprio.iter().map(|v| v.as_slice()).collect();
                self.labels(&p.perceive(&px, &pr, states))
            }
            None => self.labels(states),
        }
    }

    /// The labels of the workers' states `[n]` (raw, as the env gives them): `[n, 4]` torque
    /// commands (a PD-mode teacher's through [`crate::policy::pd_torques`]).
    pub fn labels(&self, states: &[[f32; corvid_env::STATE_DIM]]) -> Vec<f32> {
        let raw: Vec<f32> = states.iter().flatten().copied().collect();
        let n = states.len();
        let mut f = self
            .net
            .forward(&[], &vec![0.0; n * crate::network::PROPRIO_IN], n);
        self.net
            .critic_from_state(&mut f, &self.norm.normalize(&raw));
        if self.net.config.joint_offset_actions || self.net.config.joint_target_actions {
            // The torques the teacher commands: what the student's torque outputs must copy.
            return f
                .mean
                .chunks_exact(4)
                .zip(states)
                .flat_map(|(a, st)| crate::policy::env_command(&self.net.config, a, st))
                .collect();
        }
        f.mean.iter().map(|v| v.clamp(-1.0, 1.0)).collect()
    }
}

/// Which of an episode's steps keep their observation as a sample ([`DaggerDataset`]'s
/// `keep`): the first `first` steps, then every `every`-th step counted from the reset. The
/// states of one episode are alike (a student that hardly moves visits one small cluster of
/// them), and what the network generalises from is the number of distinct episodes (tool
/// poses), not of samples (LEARNER_NOTES session 11): thinning the steps holds many more
/// episodes in the same memory, and keeping the first steps whole keeps the reset pose's
/// decision, which every episode shares, as often as before.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct KeepSteps {
    /// The steps since the reset always kept.
    pub first: usize,
    /// After them, one step in this many (1 = every step).
    pub every: usize,
}

impl KeepSteps {
    /// Every step.
    pub const ALL: KeepSteps = KeepSteps { first: 0, every: 1 };

    /// Whether step `t` (the observation after `t` actions since the reset) is kept.
    pub fn keeps(&self, t: usize) -> bool {
        t < self.first || t % self.every.max(1) == 0
    }
}

/// One episode's steps: step t is the observation after t actions since the reset, with the
/// teacher's label for it and the action the worker then took. Every step keeps its label and
/// action (the actions re-simulate the episode); only the steps [`KeepSteps`] picks keep their
/// observation and are samples.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetEpisode {
    /// The worker that played it (its tool choice re-simulates it).
    pub worker: usize,
    /// The env's generator just before the episode's reset.
    pub rng_at_reset: Rng,
    /// The action taken after each sample (its last one may have ended the episode).
    pub actions: Vec<[f32; 4]>,
    /// The teacher's label of each step.
    pub labels: Vec<[f32; 4]>,
    /// The steps that are samples (their observations below), in order.
    kept: Vec<usize>,
    /// Each sample's stacked pixels, concatenated (not checkpointed: re-simulated).
    pixels: Vec<u8>,
    /// Each sample's stacked raw proprioception, concatenated (not checkpointed).
    proprio: Vec<f32>,
    /// Each sample's raw privileged state ([`corvid_env::STATE_DIM`] each; what a state
    /// policy reads, normalised when drawn), concatenated (not checkpointed).
    states: Vec<f32>,
    /// Each sample's auxiliary targets, concatenated (empty without them; not checkpointed).
    aux: Vec<f32>,
}

impl DatasetEpisode {
    /// An episode with no samples yet.
    pub fn new(worker: usize, rng_at_reset: Rng) -> DatasetEpisode {
        DatasetEpisode {
            worker,
            rng_at_reset,
            actions: Vec::new(),
            labels: Vec::new(),
            kept: Vec::new(),
            pixels: Vec::new(),
            proprio: Vec::new(),
            states: Vec::new(),
            aux: Vec::new(),
        }
    }

    /// Its number of samples (steps with their observation kept).
    pub fn len(&self) -> usize {
        self.kept.len()
    }

    /// Whether it has no samples.
    pub fn is_empty(&self) -> bool {
        self.kept.is_empty()
    }

    /// Its number of steps (labels and actions), samples or not.
    pub fn steps(&self) -> usize {
        self.labels.len()
    }
}

/// How to rebuild a worker's env for re-simulation: its tool choice, the frame stack, k_w,
/// the start settings of the run and what its observations carry.
#[derive(Debug, Clone)]
pub struct ReplayEnvs {
    /// Each worker's tool choice.
    pub tools: Vec<ToolChoice>,
    /// Frames per observation.
    pub stack: usize,
    /// The reward shaping's k_w (does not change observations, but the env checks it).
    pub shaping_scale_m: f32,
    /// The env's start settings.
    pub start: StartSettings,
    /// The samples' auxiliary targets (None: none).
    pub aux: Option<crate::aux_state::AuxTargets>,
    /// The run's observations: a state policy's dataset keeps no pixels
    /// ([`ObsMode::State`] renders none).
    pub obs_mode: ObsMode,
}

/// Samples drawn from the dataset, each field concatenated over them.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DatasetBatch {
    /// Stacked pixels.
    pub pixels: Vec<u8>,
    /// Stacked raw proprioception.
    pub proprio: Vec<f32>,
    /// Raw privileged states, [`corvid_env::STATE_DIM`] each.
    pub states: Vec<f32>,
    /// The teacher's labels, 4 each.
    pub labels: Vec<f32>,
    /// The auxiliary targets (empty without them).
    pub aux: Vec<f32>,
}

/// The aggregated dataset: finished episodes, oldest first, and each worker's current one.
#[derive(Debug, Clone, PartialEq)]
pub struct DaggerDataset {
    /// Samples kept at most; when over, the oldest finished episodes are dropped whole (the
    /// workers' current episodes are always kept, so a very small capacity can be exceeded
    /// by them).
    pub capacity: usize,
    /// Finished episodes, oldest first.
    pub finished: VecDeque<DatasetEpisode>,
    /// Each worker's current episode.
    pub current: Vec<DatasetEpisode>,
    /// Which steps of an episode are samples.
    pub keep: KeepSteps,
}

impl DaggerDataset {
    /// An empty dataset whose workers' current episodes began with these generators.
    pub fn new(capacity: usize, keep: KeepSteps, rngs_at_reset: Vec<Rng>) -> DaggerDataset {
        DaggerDataset {
            capacity,
            keep,
            finished: VecDeque::new(),
            current: rngs_at_reset
                .into_iter()
                .enumerate()
                .map(|(w, r)| DatasetEpisode::new(w, r))
                .collect(),
        }
    }

    /// Samples held.
    pub fn len(&self) -> usize {
        self.finished
            .iter()
            .chain(&self.current)
            .map(|e| e.len())
            .sum()
    }

    /// Whether there are no samples.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Adds worker `worker`'s next step: its observation (stacked pixels — empty for a state
    /// policy —, raw proprioception and raw privileged state) and auxiliary targets (empty
    /// without them), kept only if [`KeepSteps`] keeps the step, its label and the action the
    /// worker takes from it.
    #[allow(clippy::too_many_arguments)] // one step's parts, each a different kind
    pub fn push(
        &mut self,
        worker: usize,
        pixels: &[u8],
        proprio: &[f32],
        state: &[f32],
        aux: &[f32],
        label: [f32; 4],
        action: [f32; 4],
    ) {
        let e = &mut self.current[worker];
        let t = e.steps();
        if self.keep.keeps(t) {
            e.kept.push(t);
            e.pixels.extend_from_slice(pixels);
            e.proprio.extend_from_slice(proprio);
            e.states.extend_from_slice(state);
            e.aux.extend_from_slice(aux);
        }
        e.labels.push(label);
        e.actions.push(action);
    }

    /// Worker `worker`'s episode ended; its next one began with `next_rng_at_reset`. The
    /// finished episode joins the dataset and the oldest are dropped while over capacity.
    pub fn end_episode(&mut self, worker: usize, next_rng_at_reset: Rng) {
        let done = std::mem::replace(
            &mut self.current[worker],
            DatasetEpisode::new(worker, next_rng_at_reset),
        );
        if !done.is_empty() {
            self.finished.push_back(done);
        }
        while self.len() > self.capacity && !self.finished.is_empty() {
            self.finished.pop_front();
        }
    }

    /// `count` samples drawn uniformly with replacement. Empty if the dataset is.
    pub fn sample(&self, rng: &mut Rng, count: usize) -> DatasetBatch {
        let episodes: Vec<&DatasetEpisode> = self
            .finished
            .iter()
            .chain(&self.current)
            .filter(|e| !e.is_empty())
            .collect();
        let mut ends = Vec::with_capacity(episodes.len());
        let mut total = 0usize;
        for e in &episodes {
            total += e.len();
            ends.push(total);
        }
        let mut out = DatasetBatch::default();
        if total == 0 {
            return out;
        }
        for _ in 0..count {
            let k = rng.below(total as u64) as usize;
            let e = ends.partition_point(|&end| end <= k);
            let ep = episodes[e];
            let t = k - (ends[e] - ep.len());
            let n = ep.len();
            let (pl, rl, al) = (ep.pixels.len() / n, ep.proprio.len() / n, ep.aux.len() / n);
            let sl = ep.states.len() / n;
            out.pixels
                .extend_from_slice(&ep.pixels[t * pl..(t + 1) * pl]);
            out.proprio
                .extend_from_slice(&ep.proprio[t * rl..(t + 1) * rl]);
            out.states
                .extend_from_slice(&ep.states[t * sl..(t + 1) * sl]);
            out.labels.extend_from_slice(&ep.labels[ep.kept[t]]);
            out.aux.extend_from_slice(&ep.aux[t * al..(t + 1) * al]);
        }
        out
    }

    /// Rebuilds every episode's samples by re-simulating it (after a checkpoint's load, which
    /// keeps only generators, actions and labels). Fails if an episode does not replay.
    pub fn resimulate(&mut self, envs: &ReplayEnvs) -> Result<(), EnvError> {
        let keep = self.keep;
        let rebuild = |e: &mut DatasetEpisode| -> Result<(), EnvError> {
            let tool = envs.tools.get(e.worker).cloned().ok_or_else(|| {
                EnvError::BadAction(format!(
                    "dataset episode of worker {} of {}",
                    e.worker,
                    envs.tools.len()
                ))
            })?;
            if e.actions.len() != e.labels.len() {
                return Err(EnvError::BadAction(format!(
                    "dataset episode: {} actions for {} labels",
                    e.actions.len(),
                    e.labels.len()
                )));
            }
            let log = EpisodeLog {
                rng_at_reset: e.rng_at_reset.clone(),
                actions: e.actions[..e.steps().saturating_sub(1)].to_vec(),
                expert_steps: 0,
                grasp_anchored: false,
                drawn_from_reset: true,
                // DAgger does not combine with a start curriculum: the run's own settings.
                start: None,
                start_variant: false,
            };
            let obs = replay_observations(
                tool,
                envs.stack,
                &log,
                envs.shaping_scale_m,
                envs.start,
                envs.obs_mode,
            )?;
            e.kept = (0..obs.len()).filter(|&t| keep.keeps(t)).collect();
            e.pixels = e
                .kept
                .iter()
                .flat_map(|&t| obs[t].pixels.iter().copied())
                .collect();
            e.proprio = e
                .kept
                .iter()
                .flat_map(|&t| obs[t].proprio.iter().copied())
                .collect();
            e.states = e
                .kept
                .iter()
                .flat_map(|&t| obs[t].state.iter().copied())
                .collect();
            e.aux = e
                .kept
                .iter()
                .flat_map(|&t| match &envs.aux {
                    Some(m) => m.targets(&obs[t].state),
                    None => Vec::new(),
                })
                .collect();
            Ok(())
        };
        let mut all: Vec<&mut DatasetEpisode> = self
            .finished
            .iter_mut()
            .chain(self.current.iter_mut())
            .collect();
        all.par_iter_mut()
            .filter(|e| e.steps() > 0)
            .try_for_each(|e| rebuild(e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn filled(capacity: usize) -> DaggerDataset {
        let mut d = DaggerDataset::new(capacity, KeepSteps::ALL, vec![Rng::new(1), Rng::new(2)]);
        for t in 0..5u8 {
            for w in 0..2 {
                let v = (w as u8) * 100 + t;
                d.push(
                    w,
                    &[v, v],
                    &[v as f32],
                    &[-(v as f32)],
                    &[],
                    [v as f32; 4],
                    [0.0; 4],
                );
            }
        }
        d
    }

    /// The expert's labels in the PD action mode, executed through the mode's PD law, give
    /// the expert's own torques where nothing clamps, and solve the task as the expert does.
    #[test]
    fn the_experts_joint_offset_labels_drive_the_pd_action_mode_as_the_expert() {
        use corvid_env::{Env, ObsMode};
        let (mut solved, mut matched, mut compared) = (0, 0, 0);
        let (mut total_steps, mut label_clamped, mut torque_clamped) = (0, 0, 0);
        let episodes = 8;
        for seed in 0..episodes {
            let tool = ["T", "L_left", "L_right", "I"][seed % 4];
            let mut env = Env::new(ToolChoice::parse(tool).unwrap());
            env.set_obs_mode(ObsMode::State);
            let (mut obs, mut info) = env.reset(Some(seed as u64), None).unwrap();
            let mut teacher = Teacher::new(Expert::new());
            let mut twin = Expert::new();
            loop {
                let shape = env.tool_shape().cloned().unwrap();
                let label = teacher.label(&info, &shape, 1.0, true);
                let torques = twin.act(&info, &shape);
                let pd = crate::policy::pd_torques(&label, &obs.state);
                total_steps += 1;
                label_clamped += label[..3].iter().any(|v| v.abs() >= 0.999) as usize;
                torque_clamped += torques[..3].iter().any(|v| v.abs() >= 0.999) as usize;
                if label[..3].iter().all(|v| v.abs() < 0.999)
                    && torques[..3].iter().all(|v| v.abs() < 0.999)
                {
                    compared += 1;
                    if (0..3).all(|i| (pd[i] - torques[i]).abs() < 1e-3) {
                        matched += 1;
                    }
                }
                let step = env.step(&pd).unwrap();
                if step.terminated {
                    solved += 1;
                }
                if step.terminated || step.truncated {
                    break;
                }
                (obs, info) = (step.obs, step.info);
            }
        }
        eprintln!("compared {compared} matched {matched} solved {solved} steps {total_steps} label-clamped {label_clamped} torque-clamped {torque_clamped}");
        assert!(compared > 100, "{compared} unclamped steps");
        assert_eq!(
            matched, compared,
            "the PD law of the labels is the expert's torque"
        );
        assert!(solved >= 6, "{solved} of {episodes} solved");
    }

    #[test]
    fn finished_episodes_join_and_the_oldest_leave_when_over_capacity() {
        let mut d = filled(12);
        assert_eq!(d.len(), 10);
        d.end_episode(0, Rng::new(3));
        assert_eq!((d.finished.len(), d.len()), (1, 10));
        assert_eq!(d.current[0].rng_at_reset, Rng::new(3));
        for t in 0..4u8 {
            d.push(0, &[t, t], &[0.0], &[], &[], [0.0; 4], [0.0; 4]);
        }
        // 14 > 12: the finished episode (worker 0's first) goes; the current ones stay.
        d.end_episode(1, Rng::new(4));
        assert_eq!(d.finished.len(), 1);
        assert_eq!(d.finished[0].worker, 1);
        assert_eq!(d.len(), 9);
    }

    #[test]
    fn samples_are_whole_observations_with_their_labels() {
        let d = filled(100);
        let mut rng = Rng::new(9);
        let DatasetBatch {
            pixels: px,
            proprio: pr,
            states: st,
            labels: lb,
            aux,
        } = d.sample(&mut rng, 50);
        assert_eq!(
            (px.len(), pr.len(), st.len(), lb.len(), aux.len()),
            (100, 50, 50, 200, 0)
        );
        let mut seen = std::collections::HashSet::new();
        for k in 0..50 {
            let v = px[2 * k];
            assert_eq!(px[2 * k + 1], v);
            assert_eq!(pr[k], v as f32);
            assert_eq!(st[k], -(v as f32));
            assert_eq!(lb[4 * k], v as f32);
            seen.insert(v);
        }
        assert!(seen.len() >= 8, "uniform over the 10 samples: {seen:?}");
        assert!(DaggerDataset::new(5, KeepSteps::ALL, vec![Rng::new(0)])
            .sample(&mut rng, 3)
            .pixels
            .is_empty());
    }

    #[test]
    fn thinned_episodes_keep_their_first_steps_and_every_kth_as_samples() {
        let keep = KeepSteps { first: 3, every: 4 };
        let kept: Vec<usize> = (0..14).filter(|&t| keep.keeps(t)).collect();
        assert_eq!(kept, [0, 1, 2, 4, 8, 12]);
        let mut d = DaggerDataset::new(100, keep, vec![Rng::new(1)]);
        for t in 0..14u8 {
            d.push(
                0,
                &[t, t],
                &[t as f32],
                &[],
                &[-(t as f32)],
                [t as f32; 4],
                [t as f32; 4],
            );
        }
        // Every step keeps its label and action (the episode must replay); six are samples.
        assert_eq!((d.current[0].steps(), d.len()), (14, 6));
        let mut rng = Rng::new(5);
        let b = d.sample(&mut rng, 200);
        let (px, pr, lb) = (&b.pixels, &b.proprio, &b.labels);
        let mut seen = std::collections::BTreeSet::new();
        for k in 0..200 {
            // Each sample's observation goes with its own step's label and targets.
            let v = px[2 * k] as f32;
            assert_eq!((pr[k], lb[4 * k], b.aux[k]), (v, v, -v));
            seen.insert(px[2 * k] as usize);
        }
        assert_eq!(seen.into_iter().collect::<Vec<_>>(), kept);
        // Capacity counts samples: two thinned episodes of 6 fit in 12.
        d.end_episode(0, Rng::new(2));
        let mut d2 = d.clone();
        d2.capacity = 12;
        for t in 0..14u8 {
            d2.push(0, &[t, t], &[0.0], &[], &[], [0.0; 4], [0.0; 4]);
        }
        d2.end_episode(0, Rng::new(3));
        assert_eq!((d2.finished.len(), d2.len()), (2, 12));
    }
}
