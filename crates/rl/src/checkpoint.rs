//! Checkpoints: everything a run needs to continue exactly as if it had never stopped.
//!
//! A checkpoint is a folder `checkpoints/update-NNNNNNN/` in the run folder with
//! - `model.safetensors`: the network's parameters by path (`trunk.conv1.weight`, F32);
//! - `state.safetensors`: the optimizer (K-FAC's running factors, eigenbases and momentum, or
//!   RMSprop's averages), the proprioception normaliser (F64), the unfinished episodes' returns
//!   and every env's actions since its current episode began;
//! - `state.json`: format version, the resolved config, counters, RNG states, each env's
//!   generator at its episode's reset, and an FNV-1a 64 digest of both tensor files.
//!
//! The envs are not serialised: each is rebuilt by replaying its episode from the logged
//! generator and actions ([`corvid_env::vec_env::EpisodeLog`]), which the determinism contract
//! makes exact. Writing is atomic: the folder is written as `…tmp`, synced, renamed, and then
//! the file `checkpoints/latest` is replaced (write and rename) to name it. A killed run leaves
//! either the previous checkpoint or the new one, never half of one.

use std::collections::HashMap;
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::{Deserialize, Serialize};

use corvid_env::frame_stack::PAPER_STACK;
use corvid_env::rng::Rng;
use corvid_env::vec_env::{EpisodeLog, VecEnv};
use corvid_env::{ToolChoice, ToolKind};

use crate::dagger::{DaggerDataset, DatasetEpisode, KeepSteps, ReplayEnvs, Teacher};
use crate::trainer::{Optimizer, TrainConfig, Trainer};

/// Version of the checkpoint layout; bumped on any change.
pub const CHECKPOINT_FORMAT: u32 = 1;

/// Why a checkpoint could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The checkpoint is damaged, incomplete or does not fit this version.
    #[error("corrupted checkpoint {path}: {why}")]
    Corrupt {
        /// The checkpoint folder or file.
        path: PathBuf,
        /// What is wrong.
        why: String,
    },
    /// There is no checkpoint to resume from.
    #[error("no checkpoint in {0} (the file checkpoints/latest is missing): nothing to resume")]
    Missing(PathBuf),
    /// The path names neither a checkpoint folder nor a run folder.
    #[error("{0}: neither a checkpoint folder (state.json) nor a run folder (checkpoints/)")]
    NotACheckpoint(PathBuf),
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn corrupt(path: &Path, why: impl Into<String>) -> CheckpointError {
    CheckpointError::Corrupt {
        path: path.to_path_buf(),
        why: why.into(),
    }
}

/// FNV-1a 64 of a byte string (detects truncated or altered tensor files).
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= *b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

#[derive(Serialize, Deserialize)]
struct EnvState {
    rng_at_reset: Rng,
    steps: usize,
    grasped: bool,
    /// req1 reached in the unfinished episode (absent in older checkpoints: false).
    #[serde(default)]
    reached: bool,
    /// The unfinished episode's return under the paper's reward (absent in older
    /// checkpoints: the trained-on return, which is the same under the paper's config).
    #[serde(default)]
    return_paper: Option<f32>,
    /// How many of the logged actions were the expert's (absent in older checkpoints: 0).
    #[serde(default)]
    expert_steps: u32,
    /// The unfinished episode is a grasp-anchored expert start (absent in older checkpoints:
    /// false).
    #[serde(default)]
    grasp_anchored: bool,
    /// The unfinished episode was drawn to start from the reset (absent in older
    /// checkpoints: false, so it does not count towards a curriculum's graduation).
    #[serde(default)]
    drawn_from_reset: bool,
    /// The unfinished episode's start settings when a start curriculum drew them (absent
    /// otherwise, and in older checkpoints: the run's own).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    start: Option<corvid_env::start::StartSettings>,
    /// ... and whether they were the curriculum's rung, not the run's own start (written
    /// only when true, so a run without the curriculum writes what it wrote before).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    start_variant: bool,
    /// With the start curriculum: its move count when the unfinished episode started (absent
    /// in checkpoints of session 32: the current count, so the episode counts for the rung).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    start_moves: Option<u64>,
    tool: Option<ToolKind>,
}

#[derive(Serialize, Deserialize)]
struct StateJson {
    format: u32,
    config: TrainConfig,
    updates_done: u64,
    skipped: u64,
    policy_rng: Rng,
    kfac_steps: u64,
    kfac_stats_seen: bool,
    /// Batches of K-FAC statistics folded in (checkpoints before it existed: 0).
    #[serde(default)]
    kfac_stat_batches: u64,
    /// The reverse curriculum's state (runs without one, and checkpoints before it: none).
    #[serde(default)]
    curriculum: Option<crate::curriculum::Curriculum>,
    /// The start-pose curriculum's state (runs without one, and checkpoints before it: none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    start_curriculum: Option<crate::start_curriculum::StartCurriculum>,
    /// DAgger's experts, one per worker, mid-episode (runs without DAgger: none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    experts: Option<Vec<corvid_env::expert::Expert>>,
    /// DAgger's filtered labels, one per worker (absent without DAgger: zeros).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    teacher_labels: Option<Vec<[f32; 4]>>,
    /// DAgger's aggregated dataset, as episode logs (their actions and labels are the tensors
    /// `dagger.actions` and `dagger.labels`, finished episodes first, in this order).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    dagger_dataset: Option<DatasetJson>,
    envs: Vec<EnvState>,
    model_fnv1a64: String,
    state_fnv1a64: String,
    /// SAC's replay buffer's digest (`replay.safetensors`; runs without SAC, and SAC
    /// checkpoints that kept the buffer in `state.safetensors`: none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    replay_fnv1a64: Option<String>,
}

/// One episode of DAgger's dataset in `state.json`.
#[derive(Serialize, Deserialize)]
struct DatasetEpisodeJson {
    worker: usize,
    rng_at_reset: Rng,
    /// The episode's steps (each with its action and label). The name is from before the
    /// dataset could be thinned, when every step was a sample; with `dagger_replay_keep_*`
    /// the samples are fewer and follow from the config.
    samples: usize,
}

/// DAgger's dataset in `state.json`: its finished episodes, oldest first, and each worker's
/// current one.
#[derive(Serialize, Deserialize)]
struct DatasetJson {
    finished: Vec<DatasetEpisodeJson>,
    current: Vec<DatasetEpisodeJson>,
}

fn dataset_json(d: &DaggerDataset) -> DatasetJson {
    let meta = |e: &DatasetEpisode| DatasetEpisodeJson {
        worker: e.worker,
        rng_at_reset: e.rng_at_reset.clone(),
        samples: e.steps(),
    };
    DatasetJson {
        finished: d.finished.iter().map(meta).collect(),
        current: d.current.iter().map(meta).collect(),
    }
}

/// Named tensors being gathered for one safetensors file.
#[derive(Default)]
struct TensorWriter {
    tensors: Vec<(String, Dtype, Vec<usize>, Vec<u8>)>,
}

impl TensorWriter {
    fn f32(&mut self, name: &str, shape: Vec<usize>, v: &[f32]) {
        let bytes = v.iter().flat_map(|x| x.to_le_bytes()).collect();
        self.tensors.push((name.into(), Dtype::F32, shape, bytes));
    }
    fn f64(&mut self, name: &str, v: &[f64]) {
        let bytes = v.iter().flat_map(|x| x.to_le_bytes()).collect();
        self.tensors
            .push((name.into(), Dtype::F64, vec![v.len()], bytes));
    }
    fn bytes(self) -> Result<Vec<u8>, String> {
        let views = self
            .tensors
            .iter()
            .map(|(n, d, s, b)| Ok((n.clone(), TensorView::new(*d, s.clone(), b)?)))
            .collect::<Result<Vec<_>, safetensors::SafeTensorError>>()
            .map_err(|e| e.to_string())?;
        safetensors::serialize(views, None).map_err(|e| e.to_string())
    }
}

/// A parsed safetensors file with checked, typed reads.
struct TensorReader<'a> {
    path: &'a Path,
    map: HashMap<String, TensorView<'a>>,
}

impl<'a> TensorReader<'a> {
    fn new(path: &'a Path, bytes: &'a [u8]) -> Result<Self, CheckpointError> {
        let st = SafeTensors::deserialize(bytes).map_err(|e| corrupt(path, e.to_string()))?;
        Ok(TensorReader {
            path,
            map: st.tensors().into_iter().collect(),
        })
    }
    fn get(&self, name: &str, dtype: Dtype, len: usize) -> Result<&[u8], CheckpointError> {
        let t = self
            .map
            .get(name)
            .ok_or_else(|| corrupt(self.path, format!("tensor {name} is missing")))?;
        let n: usize = t.shape().iter().product();
        if t.dtype() != dtype || n != len {
            return Err(corrupt(
                self.path,
                format!(
                    "tensor {name}: expected {dtype:?} with {len} values, found {:?} {:?}",
                    t.dtype(),
                    t.shape()
                ),
            ));
        }
        Ok(t.data())
    }
    fn f32_into(&self, name: &str, out: &mut [f32]) -> Result<(), CheckpointError> {
        let data = self.get(name, Dtype::F32, out.len())?;
        for (o, c) in out.iter_mut().zip(data.chunks_exact(4)) {
            *o = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
        }
        Ok(())
    }
    fn f32_any(&self, name: &str) -> Result<Vec<f32>, CheckpointError> {
        let t = self
            .map
            .get(name)
            .ok_or_else(|| corrupt(self.path, format!("tensor {name} is missing")))?;
        if t.dtype() != Dtype::F32 {
            return Err(corrupt(self.path, format!("tensor {name} is not F32")));
        }
        Ok(t.data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect())
    }
    fn f64_into(&self, name: &str, out: &mut [f64]) -> Result<(), CheckpointError> {
        let data = self.get(name, Dtype::F64, out.len())?;
        for (o, c) in out.iter_mut().zip(data.chunks_exact(8)) {
            *o = f64::from_le_bytes(c.try_into().expect("chunks of 8"));
        }
        Ok(())
    }
}

/// The shape a parameter is saved with: weights as [out, in], everything else flat.
fn param_shape(name: &str, len: usize, params: &[(String, &Vec<f32>)]) -> Vec<usize> {
    if let Some(layer) = name.strip_suffix(".weight") {
        let bias = format!("{layer}.bias");
        if let Some((_, b)) = params.iter().find(|(n, _)| *n == bias) {
            if !b.is_empty() && len % b.len() == 0 {
                return vec![b.len(), len / b.len()];
            }
        }
    }
    vec![len]
}

/// The network's parameters as safetensors bytes (what `model.safetensors` holds).
pub fn model_bytes(trainer: &Trainer) -> Result<Vec<u8>, String> {
    let params = trainer.net.params();
    let mut w = TensorWriter::default();
    for (name, p) in &params {
        w.f32(name, param_shape(name, p.len(), &params), p);
    }
    w.bytes()
}

fn state_bytes(trainer: &Trainer) -> Result<Vec<u8>, String> {
    let mut w = TensorWriter::default();
    match &trainer.opt {
        Optimizer::Kfac(k) => {
            for b in &k.blocks {
                for (which, f) in [("a", &b.a), ("g", &b.g)] {
                    let p = format!("kfac.{}.{which}", b.param);
                    w.f32(&format!("{p}.running"), vec![f.dim, f.dim], &f.running);
                    w.f32(&format!("{p}.eigenvectors"), vec![f.dim, f.dim], &f.q);
                    w.f32(&format!("{p}.eigenvalues"), vec![f.dim], &f.d);
                }
            }
            for (name, m) in &k.momentum {
                w.f32(&format!("kfac.momentum.{name}"), vec![m.len()], m);
            }
        }
        Optimizer::Rmsprop(r) => {
            for (name, s) in &r.square_avg {
                w.f32(&format!("rmsprop.square_avg.{name}"), vec![s.len()], s);
            }
        }
    }
    w.f64("normalizer.mean", &trainer.norm.mean);
    w.f64("normalizer.var", &trainer.norm.var);
    w.f64("normalizer.count", &[trainer.norm.count]);
    if trainer.config.critic_sees_state {
        w.f64("critic_norm.mean", &trainer.critic_norm.norm.mean);
        w.f64("critic_norm.var", &trainer.critic_norm.norm.var);
        w.f64("critic_norm.count", &[trainer.critic_norm.norm.count]);
    }
    let n = trainer.episode_return.len();
    w.f32("episodes.return", vec![n], &trainer.episode_return);
    w.f64("reward_norm.discounted_return", &trainer.discounted_return);
    w.f64("reward_norm.mean", &trainer.return_norm.mean);
    w.f64("reward_norm.var", &trainer.return_norm.var);
    w.f64("reward_norm.count", &[trainer.return_norm.count]);
    if !trainer.action_noise.is_empty() {
        w.f32(
            "exploration.noise",
            vec![n, crate::network::ACTION_DIM],
            &trainer.action_noise,
        );
    }
    if let Some(d) = &trainer.dagger_dataset {
        let all: Vec<&DatasetEpisode> = d.finished.iter().chain(&d.current).collect();
        let actions: Vec<f32> = all
            .iter()
            .flat_map(|e| e.actions.iter().flatten())
            .copied()
            .collect();
        let labels: Vec<f32> = all
            .iter()
            .flat_map(|e| e.labels.iter().flatten())
            .copied()
            .collect();
        w.f32("dagger.actions", vec![actions.len() / 4, 4], &actions);
        w.f32("dagger.labels", vec![labels.len() / 4, 4], &labels);
    }
    if let Some(sac) = &trainer.sac {
        write_sac(&mut w, sac);
    }
    for (i, log) in trainer.venv.logs().iter().enumerate() {
        let flat: Vec<f32> = log.actions.iter().flatten().copied().collect();
        w.f32(
            &format!("env.{i}.actions"),
            vec![log.actions.len(), 4],
            &flat,
        );
    }
    w.bytes()
}

/// SAC's state: the critics and their targets, the Adam moments, α, and the replay buffer
/// raw (240 bytes per transition), so that a resumed run draws the same minibatches.
fn write_sac(w: &mut TensorWriter, sac: &crate::sac::Sac) {
    let nets = [
        ("critic0", &sac.critics[0]),
        ("critic1", &sac.critics[1]),
        ("target0", &sac.targets[0]),
        ("target1", &sac.targets[1]),
    ];
    for (who, c) in nets {
        for (name, p) in c.params() {
            w.f32(&format!("sac.{who}.{name}"), vec![p.len()], p);
        }
    }
    let adams = [
        ("critic0", &sac.critic_adam[0]),
        ("critic1", &sac.critic_adam[1]),
        ("actor", &sac.actor_adam),
        ("alpha", &sac.alpha_adam),
    ];
    for (who, a) in adams {
        for ((name, m), (_, v)) in a.m.iter().zip(&a.v) {
            w.f32(&format!("sac.adam.{who}.m.{name}"), vec![m.len()], m);
            w.f32(&format!("sac.adam.{who}.v.{name}"), vec![v.len()], v);
        }
    }
    let r = &sac.replay;
    w.f64(
        "sac.scalars",
        &[
            sac.critic_adam[0].t as f64,
            sac.critic_adam[1].t as f64,
            sac.actor_adam.t as f64,
            sac.alpha_adam.t as f64,
            sac.steps as f64,
            r.head as f64,
            sac.log_alpha as f64,
            r.len() as f64,
        ],
    );
}

/// SAC's replay buffer raw (what `replay.safetensors` holds: 240 bytes a transition). It is a
/// file of its own so that evaluation, warm starts and DAgger's teacher, which read
/// `state.safetensors` for the normalisers, need not read or keep it: only `--resume` does.
fn replay_bytes(sac: &crate::sac::Sac) -> Result<Vec<u8>, String> {
    let mut w = TensorWriter::default();
    let r = &sac.replay;
    let n = r.len();
    let sd = corvid_env::STATE_DIM;
    w.f32("sac.replay.states", vec![n, sd], &r.states);
    w.f32("sac.replay.actions", vec![n, 4], &r.actions);
    w.f32("sac.replay.rewards", vec![n], &r.rewards);
    w.f32("sac.replay.next_states", vec![n, sd], &r.next_states);
    w.f32("sac.replay.terminated", vec![n], &r.terminated);
    if !r.scene_errors.is_empty() {
        let e = corvid_env::scene_noise::SCENE_ERROR_DIM;
        w.f32("sac.replay.scene_errors", vec![n, e], &r.scene_errors);
    }
    if !r.actor_states.is_empty() {
        w.f32("sac.replay.actor_states", vec![n, sd], &r.actor_states);
        w.f32(
            "sac.replay.actor_next_states",
            vec![n, sd],
            &r.actor_next_states,
        );
    }
    w.bytes()
}

/// [`write_sac`]'s tensors back into `sac` (made fresh from the same config).
fn read_sac(
    r: &TensorReader,
    replay_reader: &TensorReader,
    sac: &mut crate::sac::Sac,
    scene_errors: bool,
    perceived: bool,
    path: &Path,
) -> Result<(), CheckpointError> {
    for (who, k) in [("critic", 0), ("target", 0), ("critic", 1), ("target", 1)] {
        let c = if who == "critic" {
            &mut sac.critics[k]
        } else {
            &mut sac.targets[k]
        };
        let names: Vec<String> = c.params().into_iter().map(|(n, _)| n).collect();
        for name in names {
            let p = c.param_mut(&name).expect("a name from params()");
            r.f32_into(&format!("sac.{who}{k}.{name}"), p)?;
        }
    }
    let [c0, c1] = &mut sac.critic_adam;
    for (who, a) in [
        ("critic0", c0),
        ("critic1", c1),
        ("actor", &mut sac.actor_adam),
        ("alpha", &mut sac.alpha_adam),
    ] {
        for ((name, m), (_, v)) in a.m.iter_mut().zip(a.v.iter_mut()) {
            r.f32_into(&format!("sac.adam.{who}.m.{name}"), m)?;
            r.f32_into(&format!("sac.adam.{who}.v.{name}"), v)?;
        }
    }
    let mut s = [0.0f64; 8];
    r.f64_into("sac.scalars", &mut s)?;
    sac.critic_adam[0].t = s[0] as u64;
    sac.critic_adam[1].t = s[1] as u64;
    sac.actor_adam.t = s[2] as u64;
    sac.alpha_adam.t = s[3] as u64;
    sac.steps = s[4] as u64;
    sac.log_alpha = s[6] as f32;
    let (n, head) = (s[7] as usize, s[5] as usize);
    let sd = corvid_env::STATE_DIM;
    let replay = &mut sac.replay;
    if n > replay.capacity || (head > 0 && head >= n) {
        return Err(corrupt(
            path,
            format!(
                "SAC's replay buffer: {n} transitions, head {head}, for a capacity of {}",
                replay.capacity
            ),
        ));
    }
    replay.head = head;
    for (name, v, w) in [
        ("states", &mut replay.states, sd),
        ("actions", &mut replay.actions, 4),
        ("rewards", &mut replay.rewards, 1),
        ("next_states", &mut replay.next_states, sd),
        ("terminated", &mut replay.terminated, 1),
    ] {
        v.resize(n * w, 0.0);
        replay_reader.f32_into(&format!("sac.replay.{name}"), v)?;
    }
    // A run whose actor reads the scene through an error keeps each transition's.
    if scene_errors {
        let e = corvid_env::scene_noise::SCENE_ERROR_DIM;
        replay.scene_errors.resize(n * e, 0.0);
        replay_reader.f32_into("sac.replay.scene_errors", &mut replay.scene_errors)?;
    }
    // A run whose actor reads a perceiver's scene keeps the rows it read.
    if perceived {
        for (name, v) in [
            ("actor_states", &mut replay.actor_states),
            ("actor_next_states", &mut replay.actor_next_states),
        ] {
            v.resize(n * sd, 0.0);
            replay_reader.f32_into(&format!("sac.replay.{name}"), v)?;
        }
    }
    Ok(())
}

/// SAC's replay buffer's file in a checkpoint folder.
pub const REPLAY_FILE: &str = "replay.safetensors";

fn write_synced(path: &Path, bytes: &[u8]) -> Result<(), CheckpointError> {
    let mut f = fs::File::create(path).map_err(io(path))?;
    f.write_all(bytes).map_err(io(path))?;
    f.sync_all().map_err(io(path))
}

/// The folder of the checkpoint after `update` updates.
pub fn checkpoint_dir(run_dir: &Path, update: u64) -> PathBuf {
    run_dir
        .join("checkpoints")
        .join(format!("update-{update:07}"))
}

/// Writes a checkpoint of `trainer` into `run_dir` atomically and points `latest` at it.
/// Returns its folder.
pub fn save(trainer: &Trainer, run_dir: &Path) -> Result<PathBuf, CheckpointError> {
    let root = run_dir.join("checkpoints");
    fs::create_dir_all(&root).map_err(io(&root))?;
    let dir = checkpoint_dir(run_dir, trainer.updates_done);
    let tmp = dir.with_extension("tmp");
    if tmp.exists() {
        fs::remove_dir_all(&tmp).map_err(io(&tmp))?;
    }
    fs::create_dir_all(&tmp).map_err(io(&tmp))?;
    let model = model_bytes(trainer).map_err(|e| corrupt(&tmp, e))?;
    let state = state_bytes(trainer).map_err(|e| corrupt(&tmp, e))?;
    let replay = trainer
        .sac
        .as_ref()
        .map(|sac| replay_bytes(sac).map_err(|e| corrupt(&tmp, e)))
        .transpose()?;
    let (kfac_steps, kfac_stats_seen, kfac_stat_batches) = match &trainer.opt {
        Optimizer::Kfac(k) => (k.steps, k.stats_seen, k.stat_batches),
        Optimizer::Rmsprop(_) => (0, false, 0),
    };
    let json = StateJson {
        format: CHECKPOINT_FORMAT,
        config: trainer.config.clone(),
        updates_done: trainer.updates_done,
        skipped: trainer.skipped,
        policy_rng: trainer.rng.clone(),
        kfac_steps,
        kfac_stats_seen,
        kfac_stat_batches,
        curriculum: trainer.curriculum.clone(),
        start_curriculum: trainer.start_curriculum.clone(),
        experts: trainer
            .config
            .dagger()
            .then(|| trainer.teachers.iter().map(|t| t.expert.clone()).collect()),
        teacher_labels: trainer
            .config
            .dagger()
            .then(|| trainer.teachers.iter().map(|t| t.label).collect()),
        dagger_dataset: trainer.dagger_dataset.as_ref().map(dataset_json),
        envs: trainer
            .venv
            .logs()
            .iter()
            .enumerate()
            .map(|(i, log)| EnvState {
                rng_at_reset: log.rng_at_reset.clone(),
                steps: log.actions.len(),
                grasped: trainer.episode_grasped[i],
                reached: trainer.episode_reached[i],
                return_paper: Some(trainer.episode_return_paper[i]),
                expert_steps: log.expert_steps,
                grasp_anchored: log.grasp_anchored,
                drawn_from_reset: log.drawn_from_reset,
                start: log.start,
                start_variant: log.start_variant,
                start_moves: trainer
                    .start_curriculum
                    .as_ref()
                    .map(|_| trainer.episode_start_moves[i]),
                tool: trainer.tools[i],
            })
            .collect(),
        model_fnv1a64: format!("{:016x}", fnv1a64(&model)),
        state_fnv1a64: format!("{:016x}", fnv1a64(&state)),
        replay_fnv1a64: replay.as_ref().map(|b| format!("{:016x}", fnv1a64(b))),
    };
    if let Some(bytes) = &replay {
        write_synced(&tmp.join(REPLAY_FILE), bytes)?;
    }
    write_synced(&tmp.join("model.safetensors"), &model)?;
    write_synced(&tmp.join("state.safetensors"), &state)?;
    let text = serde_json::to_string_pretty(&json).map_err(|e| corrupt(&tmp, e.to_string()))?;
    write_synced(&tmp.join("state.json"), text.as_bytes())?;
    if dir.exists() {
        fs::remove_dir_all(&dir).map_err(io(&dir))?;
    }
    fs::rename(&tmp, &dir).map_err(io(&dir))?;
    let latest_tmp = root.join("latest.tmp");
    let name = dir
        .file_name()
        .and_then(|n| n.to_str())
        .expect("the folder name is ASCII"); // built by checkpoint_dir
    write_synced(&latest_tmp, name.as_bytes())?;
    let latest = root.join("latest");
    fs::rename(&latest_tmp, &latest).map_err(io(&latest))?;
    Ok(dir)
}

/// Deletes all but the newest `keep` checkpoint folders of `run_dir` (never the one `latest`
/// names). Returns how many were deleted.
pub fn prune(run_dir: &Path, keep: usize) -> Result<usize, CheckpointError> {
    let root = run_dir.join("checkpoints");
    let current = latest(run_dir)?;
    let mut dirs: Vec<PathBuf> = fs::read_dir(&root)
        .map_err(io(&root))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.is_dir()
                && p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with("update-") && !n.ends_with(".tmp"))
        })
        .collect();
    dirs.sort();
    let mut deleted = 0;
    let excess = dirs.len().saturating_sub(keep.max(1));
    for d in dirs.into_iter().take(excess) {
        if d != current {
            fs::remove_dir_all(&d).map_err(io(&d))?;
            deleted += 1;
        }
    }
    Ok(deleted)
}

/// A checkpoint folder from what a user names: the folder itself (it holds `state.json`), or a
/// run folder (it holds `checkpoints/`), whose latest checkpoint it is. Anything else is an
/// error naming the path.
pub fn resolve(path: &Path) -> Result<PathBuf, CheckpointError> {
    if path.join("state.json").is_file() {
        return Ok(path.to_path_buf());
    }
    if path.join("checkpoints").is_dir() {
        return latest(path);
    }
    Err(CheckpointError::NotACheckpoint(path.to_path_buf()))
}

/// The folder `checkpoints/latest` names in `run_dir`.
pub fn latest(run_dir: &Path) -> Result<PathBuf, CheckpointError> {
    let root = run_dir.join("checkpoints");
    let latest = root.join("latest");
    let name = match fs::read_to_string(&latest) {
        Ok(n) => n,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(CheckpointError::Missing(run_dir.to_path_buf()))
        }
        Err(e) => return Err(io(&latest)(e)),
    };
    let name = name.trim();
    if name.is_empty() || name.contains(['/', '\\']) || name.starts_with('.') {
        return Err(corrupt(
            &latest,
            format!("names no checkpoint folder: {name:?}"),
        ));
    }
    Ok(root.join(name))
}

fn read(path: &Path) -> Result<Vec<u8>, CheckpointError> {
    fs::read(path).map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            corrupt(path, "the file is missing")
        } else {
            io(path)(e)
        }
    })
}

/// The resolved config a checkpoint was written with.
pub fn load_config(dir: &Path) -> Result<TrainConfig, CheckpointError> {
    Ok(read_state_json(dir)?.config)
}

fn read_state_json(dir: &Path) -> Result<StateJson, CheckpointError> {
    let path = dir.join("state.json");
    let text = read(&path)?;
    let json: StateJson =
        serde_json::from_slice(&text).map_err(|e| corrupt(&path, e.to_string()))?;
    if json.format != CHECKPOINT_FORMAT {
        return Err(corrupt(
            &path,
            format!(
                "format {} (this version reads {CHECKPOINT_FORMAT})",
                json.format
            ),
        ));
    }
    Ok(json)
}

/// Loads only the network's parameters from a checkpoint folder (for evaluation).
pub fn load_network(dir: &Path) -> Result<(TrainConfig, crate::network::Network), CheckpointError> {
    let json = read_state_json(dir)?;
    let path = dir.join("model.safetensors");
    let bytes = read(&path)?;
    if format!("{:016x}", fnv1a64(&bytes)) != json.model_fnv1a64 {
        return Err(corrupt(&path, "its digest does not match state.json"));
    }
    let cfg = json.config;
    let mut net = crate::network::Network::new(cfg.net_config(), cfg.seed);
    fill_network(&mut net, &path, &bytes)?;
    Ok((cfg, net))
}

/// Loads what acting needs from a checkpoint folder: the config, the network and the
/// proprioception normaliser (for evaluation).
pub fn load_policy(
    dir: &Path,
) -> Result<
    (
        TrainConfig,
        crate::network::Network,
        crate::normalizer::RunningNorm,
    ),
    CheckpointError,
> {
    let (cfg, net) = load_network(dir)?;
    let json = read_state_json(dir)?;
    let norm = read_norm(dir, &json, "normalizer", crate::network::PROPRIO_IN)?;
    Ok((cfg, net, norm))
}

/// A checkpoint folder's `state.safetensors`, its path and bytes, after checking its digest
/// against `state.json`.
fn read_state_checked(dir: &Path, json: &StateJson) -> Result<(PathBuf, Vec<u8>), CheckpointError> {
    let path = dir.join("state.safetensors");
    let bytes = read(&path)?;
    if format!("{:016x}", fnv1a64(&bytes)) != json.state_fnv1a64 {
        return Err(corrupt(&path, "its digest does not match state.json"));
    }
    Ok((path, bytes))
}

/// Reads the running normaliser saved under `prefix` (`{prefix}.mean`, `.var`, `.count`), of
/// width `dim`, from a checkpoint folder's `state.safetensors`, after checking its digest.
fn read_norm(
    dir: &Path,
    json: &StateJson,
    prefix: &str,
    dim: usize,
) -> Result<crate::normalizer::RunningNorm, CheckpointError> {
    let (path, bytes) = read_state_checked(dir, json)?;
    let r = TensorReader::new(&path, &bytes)?;
    let mut norm = crate::normalizer::RunningNorm::new(dim);
    r.f64_into(&format!("{prefix}.mean"), &mut norm.mean)?;
    r.f64_into(&format!("{prefix}.var"), &mut norm.var)?;
    let mut count = [0.0];
    r.f64_into(&format!("{prefix}.count"), &mut count)?;
    norm.count = count[0];
    Ok(norm)
}

/// What a run with `init_checkpoint` starts from: the network, the proprioception normaliser
/// and a state policy's state normaliser of the checkpoint `path` names (a checkpoint folder or
/// a run folder's latest). Its network settings must be `net_config`; the message names the
/// path. With `std_from_head` the checkpoint's σ may come from the paper's head where this run
/// has a state-independent log-std (`TrainConfig::init_std_from_head`), nothing else differing.
#[allow(clippy::type_complexity)]
pub fn load_init(
    path: &Path,
    net_config: crate::network::NetConfig,
    std_from_head: bool,
) -> Result<
    (
        crate::network::Network,
        crate::normalizer::RunningNorm,
        Option<crate::state_input::StateNorm>,
    ),
    String,
> {
    let bad = |e: CheckpointError| format!("init_checkpoint {}: {e}", path.display());
    let dir = resolve(path).map_err(bad)?;
    let (cfg, mut net, norm) = load_policy(&dir).map_err(bad)?;
    // The action repeat is how the policy is run, not its network: a warm start may change it.
    let saved = cfg.net_config();
    if std_from_head && (saved.state_independent_std || !net_config.state_independent_std) {
        return Err(format!(
            "init_checkpoint {}: init_std_from_head needs a checkpoint with the σ head (state_independent_std = false) and a run with a log-std; the checkpoint has state_independent_std = {}",
            dir.display(),
            saved.state_independent_std
        ));
    }
    let same_network = crate::network::NetConfig {
        action_repeat: net_config.action_repeat,
        state_independent_std: net_config.state_independent_std,
        ..saved
    } == net_config
        && (std_from_head || saved.state_independent_std == net_config.state_independent_std);
    if !same_network {
        return Err(format!(
            "init_checkpoint {}: its network settings are not this run's ({:?}, this run {:?})",
            dir.display(),
            saved,
            net_config
        ));
    }
    net.config.action_repeat = net_config.action_repeat;
    net.config.state_independent_std = net_config.state_independent_std;
    let state = load_state_norm(&dir).map_err(bad)?;
    Ok((net, norm, state))
}

/// `sac_init_critics`: the critics, their targets and the temperature of the SAC checkpoint
/// `path` names (a checkpoint folder or a run folder's latest) into `sac`, made fresh from
/// this run's config; the message names the path, and a checkpoint without SAC critics of
/// these shapes is refused. The optimizers and the replay stay fresh.
pub fn load_init_critics(path: &Path, sac: &mut crate::sac::Sac) -> Result<(), String> {
    let bad =
        |e: CheckpointError| format!("init_checkpoint {} (sac_init_critics): {e}", path.display());
    let dir = resolve(path).map_err(bad)?;
    let json = read_state_json(&dir).map_err(bad)?;
    let (state_path, bytes) = read_state_checked(&dir, &json).map_err(bad)?;
    let r = TensorReader::new(&state_path, &bytes).map_err(bad)?;
    for (who, k) in [("critic", 0), ("target", 0), ("critic", 1), ("target", 1)] {
        let c = if who == "critic" {
            &mut sac.critics[k]
        } else {
            &mut sac.targets[k]
        };
        let names: Vec<String> = c.params().into_iter().map(|(n, _)| n).collect();
        for name in names {
            let p = c.param_mut(&name).expect("a name from params()");
            r.f32_into(&format!("sac.{who}{k}.{name}"), p)
                .map_err(bad)?;
        }
    }
    let mut s = [0.0f64; 8];
    r.f64_into("sac.scalars", &mut s).map_err(bad)?;
    sac.log_alpha = s[6] as f32;
    Ok(())
}

/// Loads a state policy's state normaliser (`actor_sees_state`: it acts on the normalised
/// state input, [`crate::state_input`]) from a checkpoint folder; `None` for a policy that
/// reads pixels.
pub fn load_state_norm(
    dir: &Path,
) -> Result<Option<crate::state_input::StateNorm>, CheckpointError> {
    let json = read_state_json(dir)?;
    if !json.config.actor_sees_state {
        return Ok(None);
    }
    let features = json.config.state_insertion_features;
    let dim = crate::state_input::input_dim(features);
    let norm = read_norm(dir, &json, "critic_norm", dim)?;
    Ok(Some(crate::state_input::StateNorm { features, norm }))
}

fn fill_network(
    net: &mut crate::network::Network,
    path: &Path,
    bytes: &[u8],
) -> Result<(), CheckpointError> {
    let r = TensorReader::new(path, bytes)?;
    let names: Vec<String> = net.params().into_iter().map(|(n, _)| n).collect();
    for name in names {
        let p = net.param_mut(&name).expect("a name from params()");
        r.f32_into(&name, p)?;
    }
    Ok(())
}

/// Rebuilds the trainer saved in checkpoint folder `dir`: it continues exactly where the saved
/// run was.
pub fn load(dir: &Path) -> Result<Trainer, CheckpointError> {
    let json = read_state_json(dir)?;
    let model_path = dir.join("model.safetensors");
    let state_path = dir.join("state.safetensors");
    let model = read(&model_path)?;
    let state = read(&state_path)?;
    for (path, bytes, want) in [
        (&model_path, &model, &json.model_fnv1a64),
        (&state_path, &state, &json.state_fnv1a64),
    ] {
        if &format!("{:016x}", fnv1a64(bytes)) != want {
            return Err(corrupt(path, "its digest does not match state.json"));
        }
    }
    let cfg = json.config.clone();
    cfg.validate()
        .map_err(|e| corrupt(&dir.join("state.json"), e))?;
    let mut t = Trainer::new(cfg.clone()).map_err(|e| corrupt(dir, e.to_string()))?;
    if json.envs.len() != t.venv.len() {
        return Err(corrupt(
            dir,
            format!(
                "{} envs saved, the config has {}",
                json.envs.len(),
                t.venv.len()
            ),
        ));
    }
    fill_network(&mut t.net, &model_path, &model)?;
    let r = TensorReader::new(&state_path, &state)?;
    match &mut t.opt {
        Optimizer::Kfac(k) => {
            for b in &mut k.blocks {
                for (which, f) in [("a", &mut b.a), ("g", &mut b.g)] {
                    let p = format!("kfac.{}.{which}", b.param);
                    r.f32_into(&format!("{p}.running"), &mut f.running)?;
                    r.f32_into(&format!("{p}.eigenvectors"), &mut f.q)?;
                    r.f32_into(&format!("{p}.eigenvalues"), &mut f.d)?;
                }
            }
            for (name, m) in &mut k.momentum {
                r.f32_into(&format!("kfac.momentum.{name}"), m)?;
            }
            k.steps = json.kfac_steps;
            k.stats_seen = json.kfac_stats_seen;
            k.stat_batches = json.kfac_stat_batches;
        }
        Optimizer::Rmsprop(o) => {
            for (name, s) in &mut o.square_avg {
                r.f32_into(&format!("rmsprop.square_avg.{name}"), s)?;
            }
        }
    }
    r.f64_into("normalizer.mean", &mut t.norm.mean)?;
    r.f64_into("normalizer.var", &mut t.norm.var)?;
    let mut count = [0.0];
    r.f64_into("normalizer.count", &mut count)?;
    t.norm.count = count[0];
    if t.config.critic_sees_state {
        r.f64_into("critic_norm.mean", &mut t.critic_norm.norm.mean)?;
        r.f64_into("critic_norm.var", &mut t.critic_norm.norm.var)?;
        let mut count = [0.0];
        r.f64_into("critic_norm.count", &mut count)?;
        t.critic_norm.norm.count = count[0];
    }
    r.f32_into("episodes.return", &mut t.episode_return)?;
    r.f64_into("reward_norm.discounted_return", &mut t.discounted_return)?;
    r.f64_into("reward_norm.mean", &mut t.return_norm.mean)?;
    r.f64_into("reward_norm.var", &mut t.return_norm.var)?;
    r.f64_into("reward_norm.count", &mut count)?;
    t.return_norm.count = count[0];
    if !t.action_noise.is_empty() {
        r.f32_into("exploration.noise", &mut t.action_noise)?;
    }
    let scene_errors = t.config.actor_state_noise_m > 0.0;
    let perceived = t.config.actor_perceived_by.is_some();
    if let Some(sac) = &mut t.sac {
        // The buffer's own file; checkpoints written before it kept the buffer in
        // state.safetensors (their state.json names no replay digest).
        let replay_path = dir.join(REPLAY_FILE);
        match &json.replay_fnv1a64 {
            Some(want) => {
                let bytes = read(&replay_path)?;
                if &format!("{:016x}", fnv1a64(&bytes)) != want {
                    return Err(corrupt(
                        &replay_path,
                        "its digest does not match state.json",
                    ));
                }
                let rr = TensorReader::new(&replay_path, &bytes)?;
                read_sac(&r, &rr, sac, scene_errors, perceived, &state_path)?;
            }
            None => read_sac(&r, &r, sac, scene_errors, perceived, &state_path)?,
        }
    }
    let mut logs = Vec::with_capacity(json.envs.len());
    for (i, e) in json.envs.iter().enumerate() {
        let flat = r.f32_any(&format!("env.{i}.actions"))?;
        if flat.len() != e.steps * 4 {
            return Err(corrupt(
                &state_path,
                format!(
                    "env {i}: {} action values for {} steps",
                    flat.len(),
                    e.steps
                ),
            ));
        }
        logs.push(EpisodeLog {
            rng_at_reset: e.rng_at_reset.clone(),
            actions: flat
                .chunks_exact(4)
                .map(|a| [a[0], a[1], a[2], a[3]])
                .collect(),
            expert_steps: e.expert_steps,
            grasp_anchored: e.grasp_anchored,
            drawn_from_reset: e.drawn_from_reset,
            start: e.start,
            start_variant: e.start_variant,
        });
    }
    let tools = cfg
        .workers
        .iter()
        .map(|w| ToolChoice::parse(w))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| corrupt(dir, e.to_string()))?;
    let (venv, current) = VecEnv::restore(
        tools,
        PAPER_STACK,
        logs,
        cfg.reward_shaping_scale_m,
        cfg.start_settings(),
        cfg.obs_mode(),
    )
    .map_err(|e| corrupt(&state_path, format!("replaying the envs: {e}")))?;
    t.venv = venv;
    t.venv
        .set_action_repeat(cfg.action_repeat)
        .map_err(|e| corrupt(dir, e.to_string()))?;
    if cfg.curriculum {
        t.curriculum = Some(
            json.curriculum
                .clone()
                .unwrap_or_else(|| crate::curriculum::Curriculum::new(cfg.curriculum_config())),
        );
    }
    if cfg.start_curriculum {
        let mut c = json.start_curriculum.clone().ok_or_else(|| {
            corrupt(
                &dir.join("state.json"),
                "a start curriculum's checkpoint without its state".to_string(),
            )
        })?;
        c.recover_rung();
        t.venv
            .set_start_mix(Some(
                c.mix(cfg.upright_start_settings(), cfg.start_settings()),
            ))
            .map_err(|e| corrupt(dir, e.to_string()))?;
        t.start_curriculum = Some(c);
    }
    let starts = match &t.curriculum {
        Some(c) => c.expert_starts(),
        None => cfg.expert_starts(),
    };
    t.venv
        .set_expert_starts(starts)
        .map_err(|e| corrupt(dir, e.to_string()))?;
    for (i, (stacked, _)) in current.into_iter().enumerate() {
        t.pixels[i] = stacked.pixels;
        t.proprio[i] = stacked.proprio;
        t.state[i] = stacked.state;
        t.episode_grasped[i] = json.envs[i].grasped;
        t.episode_reached[i] = json.envs[i].reached;
        t.episode_return_paper[i] = json.envs[i].return_paper.unwrap_or(t.episode_return[i]);
        t.tools[i] = json.envs[i].tool;
        t.episode_expert_start[i] = json.envs[i].expert_steps > 0;
        t.episode_grasp_anchored[i] = json.envs[i].grasp_anchored;
        t.episode_drawn_from_reset[i] = json.envs[i].drawn_from_reset;
        t.episode_start_blend[i] = crate::trainer::start_blend_of(&t.venv.logs()[i]);
        if let Some(c) = &t.start_curriculum {
            t.episode_start_moves[i] = json.envs[i].start_moves.unwrap_or(c.moves);
        }
    }
    if cfg.dagger() {
        let json_path = dir.join("state.json");
        let experts = json.experts.clone().ok_or_else(|| {
            corrupt(
                &json_path,
                "a DAgger run's checkpoint without its experts".to_string(),
            )
        })?;
        let workers = t.teachers.len();
        if experts.len() != workers {
            return Err(corrupt(
                &json_path,
                format!("{} experts for {workers} workers", experts.len()),
            ));
        }
        // Checkpoints from before the label filter have no labels: zeros, as at a reset.
        let labels = json
            .teacher_labels
            .clone()
            .unwrap_or_else(|| vec![[0.0; 4]; workers]);
        if labels.len() != workers {
            return Err(corrupt(
                &json_path,
                format!("{} teacher labels for {workers} workers", labels.len()),
            ));
        }
        t.teachers = experts
            .into_iter()
            .zip(labels)
            .map(|(expert, label)| Teacher { expert, label })
            .collect();
    }
    if let Some(d) = &mut t.dagger_dataset {
        let saved = json.dagger_dataset.as_ref().ok_or_else(|| {
            corrupt(
                &dir.join("state.json"),
                "a DAgger run with a dataset (dagger_replay_capacity) whose checkpoint has none",
            )
        })?;
        if saved.current.len() != t.venv.len() {
            return Err(corrupt(
                &dir.join("state.json"),
                format!(
                    "DAgger's dataset has {} current episodes for {} workers",
                    saved.current.len(),
                    t.venv.len()
                ),
            ));
        }
        *d = read_dataset(saved, &r, d.capacity, d.keep, &state_path)?;
        let envs = ReplayEnvs {
            tools: cfg
                .workers
                .iter()
                .map(|w| ToolChoice::parse(w))
                .collect::<Result<Vec<_>, _>>()
                .map_err(|e| corrupt(dir, e.to_string()))?,
            stack: PAPER_STACK,
            shaping_scale_m: cfg.reward_shaping_scale_m,
            start: cfg.start_settings(),
            aux: cfg.aux_targets(),
            obs_mode: cfg.obs_mode(),
        };
        d.resimulate(&envs)
            .map_err(|e| corrupt(&state_path, format!("re-simulating DAgger's dataset: {e}")))?;
    }
    t.rng = json.policy_rng;
    t.updates_done = json.updates_done;
    t.skipped = json.skipped;
    Ok(t)
}

/// DAgger's dataset from `state.json`'s episode list and the tensors of `state.safetensors`
/// (frames not yet re-simulated).
fn read_dataset(
    saved: &DatasetJson,
    r: &TensorReader,
    capacity: usize,
    keep: KeepSteps,
    state_path: &Path,
) -> Result<DaggerDataset, CheckpointError> {
    let actions = r.f32_any("dagger.actions")?;
    let labels = r.f32_any("dagger.labels")?;
    let total: usize = saved
        .finished
        .iter()
        .chain(&saved.current)
        .map(|e| e.samples)
        .sum();
    if actions.len() != total * 4 || labels.len() != total * 4 {
        return Err(corrupt(
            state_path,
            format!(
                "DAgger's dataset: {} samples listed, {} action and {} label values",
                total,
                actions.len(),
                labels.len()
            ),
        ));
    }
    let quads = |v: &[f32]| -> Vec<[f32; 4]> {
        v.chunks_exact(4)
            .map(|a| [a[0], a[1], a[2], a[3]])
            .collect()
    };
    let mut at = 0;
    let mut episode = |e: &DatasetEpisodeJson| {
        let mut ep = DatasetEpisode::new(e.worker, e.rng_at_reset.clone());
        ep.actions = quads(&actions[at * 4..(at + e.samples) * 4]);
        ep.labels = quads(&labels[at * 4..(at + e.samples) * 4]);
        at += e.samples;
        ep
    };
    let finished = saved.finished.iter().map(&mut episode).collect();
    let current = saved.current.iter().map(&mut episode).collect();
    Ok(DaggerDataset {
        capacity,
        keep,
        finished,
        current,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small(learner: crate::trainer::Learner) -> TrainConfig {
        TrainConfig {
            num_steps: 120,
            workers: vec!["T".into(), "random".into()],
            learner,
            kfac_eig_every: 2,
            normalize_rewards: learner == crate::trainer::Learner::A2c,
            // A shaping scale of its own for ACKTR: the restored envs must get it too.
            reward_shaping_scale_m: if learner == crate::trainer::Learner::Acktr {
                0.2
            } else {
                corvid_env::task::K_W_M
            },
            // ACKTR's run also hands its episodes over from the expert: the checkpoint falls
            // mid-episode after an expert start, and an autoreset starts another.
            expert_start_probability: if learner == crate::trainer::Learner::Acktr {
                1.0
            } else {
                0.0
            },
            expert_start_max_rewind_steps: 20,
            ..Default::default()
        }
    }

    fn key(m: &crate::trainer::Metrics) -> Vec<u32> {
        // Every column but the wall-clock one.
        [
            m.mean_episode_reward,
            m.mean_episode_length,
            m.grasp_rate,
            m.reach_rate,
            m.mean_episode_reward_paper,
            m.expert_start_rate,
            m.grasp_rate_expert_start,
            m.success_rate_expert_start,
            m.grasp_rate_from_reset,
            m.success_rate_from_reset,
            m.curriculum_k,
            m.imitation_mse,
            m.expert_action_prob,
            m.imitation_replay_mse,
            m.aux_mse,
            m.sac_alpha,
            m.sac_q_mean,
            m.sac_demo_filter_share,
            m.sac_relabel_share,
            m.start_blend,
            m.start_variant_rate,
            m.grasp_rate_start_variant,
            m.success_rate_start_variant,
            m.policy_loss,
            m.value_loss,
            m.entropy,
            m.kl_scale,
            m.kl,
            m.kl_predicted,
            m.kl_value,
        ]
        .iter()
        .map(|v| v.to_bits())
        .chain([m.update as u32, m.skipped_steps as u32, m.episodes])
        .collect()
    }

    #[test]
    fn a_resumed_run_continues_exactly() {
        use crate::trainer::Learner;
        // The third: ACKTR with a state-independent log-std preconditioned as its own block,
        // whose factors must travel with the checkpoint too.
        let log_std_block = TrainConfig {
            state_independent_std: true,
            kfac_precondition_log_std: true,
            ..small(Learner::Acktr)
        };
        for (name, cfg) in [
            ("acktr", small(Learner::Acktr)),
            ("a2c", small(Learner::A2c)),
            ("acktr-log-std-block", log_std_block),
            (
                "acktr-asymmetric-critic",
                TrainConfig {
                    critic_sees_state: true,
                    ..small(Learner::Acktr)
                },
            ),
            (
                // A state policy: no trunk among the parameters or blocks, the envs render
                // nothing, also after the replay.
                "acktr-state-policy",
                TrainConfig {
                    critic_sees_state: true,
                    actor_sees_state: true,
                    ..small(Learner::Acktr)
                },
            ),
            (
                // The PD action mode: the env's torques come from the policy's offsets.
                "acktr-state-policy-pd",
                TrainConfig {
                    critic_sees_state: true,
                    actor_sees_state: true,
                    joint_offset_actions: true,
                    ..small(Learner::Acktr)
                },
            ),
            (
                // PPO: its minibatches are shuffled by the learner's generator, which must
                // travel with RMSprop's averages.
                "ppo-state-policy",
                TrainConfig {
                    critic_sees_state: true,
                    actor_sees_state: true,
                    ..small(Learner::Ppo)
                },
            ),
            (
                // SAC: its critics, targets, Adam moments, α and the replay buffer must travel,
                // and the buffer has wrapped round (its head inside it) by the checkpoint.
                "sac-state-policy",
                TrainConfig {
                    critic_sees_state: true,
                    actor_sees_state: true,
                    sac_hidden: 16,
                    sac_batch: 32,
                    sac_buffer_capacity: 300,
                    sac_learning_starts: 100,
                    sac_gradient_steps: 3,
                    ..small(Learner::Sac)
                },
            ),
            (
                // SAC with demonstrations: rebuilt from the config on load, they must be the
                // same transitions, drawn in the same order.
                "sac-demonstrations",
                TrainConfig {
                    critic_sees_state: true,
                    actor_sees_state: true,
                    sac_hidden: 16,
                    sac_batch: 32,
                    sac_buffer_capacity: 300,
                    sac_learning_starts: 100,
                    sac_gradient_steps: 3,
                    sac_demo_episodes: 2,
                    sac_demo_batch: 8,
                    sac_bc_coef: 1.0,
                    // With DART's noise: the targets are rebuilt too.
                    sac_demo_action_noise: 0.2,
                    sac_demo_gripper_flip: 0.02,
                    ..small(Learner::Sac)
                },
            ),
            (
                // SAC's relabelled cloning towards the stateless insertion, with its
                // demonstrations: the teacher is rebuilt from the config on load (its domain
                // widened so that the short run's states are labelled).
                "sac-relabelled",
                TrainConfig {
                    critic_sees_state: true,
                    actor_sees_state: true,
                    sac_hidden: 16,
                    sac_batch: 32,
                    sac_buffer_capacity: 300,
                    sac_learning_starts: 100,
                    sac_gradient_steps: 3,
                    sac_demo_episodes: 2,
                    sac_demo_batch: 8,
                    sac_bc_coef: 1.0,
                    sac_demo_gain_scale: 0.3,
                    sac_demo_stateless_insert: true,
                    sac_bc_relabel_coef: 1.0,
                    sac_bc_relabel_max_distance_m: 10.0,
                    ..small(Learner::Sac)
                },
            ),
            (
                // The relabelling with the approach labelled: its memo of labels is not in the
                // checkpoint, and the resumed run is the same (the labels are the state's).
                "sac-relabelled-approach",
                TrainConfig {
                    critic_sees_state: true,
                    actor_sees_state: true,
                    state_insertion_features: true,
                    sac_hidden: 16,
                    sac_batch: 32,
                    sac_buffer_capacity: 300,
                    sac_learning_starts: 100,
                    sac_gradient_steps: 3,
                    sac_demo_episodes: 2,
                    sac_demo_batch: 8,
                    sac_bc_coef: 1.0,
                    sac_demo_gain_scale: 0.3,
                    sac_demo_stateless_insert: true,
                    sac_bc_relabel_coef: 1.0,
                    sac_bc_relabel_approach: true,
                    ..small(Learner::Sac)
                },
            ),
            (
                // The actor reads the scene through each episode's error: the replay keeps
                // the errors (the ring wraps: capacity 300), the workers' errors come back
                // from their episodes' logs.
                "sac-seen-scene",
                TrainConfig {
                    critic_sees_state: true,
                    actor_sees_state: true,
                    state_insertion_features: true,
                    sac_hidden: 16,
                    sac_batch: 32,
                    sac_buffer_capacity: 300,
                    sac_learning_starts: 100,
                    sac_gradient_steps: 2,
                    actor_state_noise_m: 0.02,
                    ..small(Learner::Sac)
                },
            ),
            (
                // The insertion's features in the state input: the normaliser's statistics are
                // wider than the state vector, the replay holds plain state vectors.
                "sac-insertion-features",
                TrainConfig {
                    critic_sees_state: true,
                    actor_sees_state: true,
                    state_insertion_features: true,
                    sac_hidden: 16,
                    sac_batch: 32,
                    sac_buffer_capacity: 300,
                    sac_learning_starts: 100,
                    sac_gradient_steps: 2,
                    ..small(Learner::Sac)
                },
            ),
            (
                // An action repeat: the envs' logs hold every env step, and the resumed envs
                // must hold their actions as long.
                "acktr-state-policy-action-repeat",
                TrainConfig {
                    critic_sees_state: true,
                    actor_sees_state: true,
                    action_repeat: 3,
                    ..small(Learner::Acktr)
                },
            ),
            (
                // Each worker's exploration noise must travel (a fresh draw would change the
                // actions).
                "acktr-correlated-noise",
                TrainConfig {
                    action_noise_correlation: 0.9,
                    ..small(Learner::Acktr)
                },
            ),
        ] {
            let dir =
                std::env::temp_dir().join(format!("corvid-ckpt-{name}-{}", std::process::id()));
            let _ = fs::remove_dir_all(&dir);
            let mut straight = Trainer::new(cfg.clone()).unwrap();
            let want: Vec<_> = (0..5).map(|_| key(&straight.update().unwrap())).collect();
            let mut first = Trainer::new(cfg).unwrap();
            for _ in 0..2 {
                first.update().unwrap();
            }
            let saved = save(&first, &dir).unwrap();
            drop(first);
            assert_eq!(latest(&dir).unwrap(), saved);
            assert_eq!(prune(&dir, 1).unwrap(), 0);
            let mut resumed = load(&saved).unwrap();
            assert_eq!(resumed.updates_done, 2);
            if let Some(sac) = &resumed.sac {
                assert_eq!((sac.replay.len(), sac.replay.head), (300, 180), "{name}");
                assert!(
                    sac.steps > 0,
                    "{name}: no gradient step before the checkpoint"
                );
            }
            let got: Vec<_> = (0..3).map(|_| key(&resumed.update().unwrap())).collect();
            assert_eq!(&want[2..], &got[..], "{name}");
            assert_eq!(
                model_bytes(&straight).unwrap(),
                model_bytes(&resumed).unwrap()
            );
            let _ = fs::remove_dir_all(&dir);
        }
    }

    #[test]
    fn a_sac_actor_reading_a_perceivers_scene_keeps_the_truth_and_resumes_exactly() {
        use crate::aux_state::{AuxTargetSet, AUX_STATE_ENTRIES};
        use crate::trainer::Learner;
        let root = std::env::temp_dir().join(format!("corvid-perceived-{}", std::process::id()));
        let _ = fs::remove_dir_all(&root);
        // The perceiver: an untrained pixel network with the scene_and_pinch head (its
        // predictions are wrong, which is all the test needs).
        let eyes = Trainer::new(TrainConfig {
            workers: vec!["T".into()],
            learner: Learner::A2c,
            aux_state_coef: 1.0,
            aux_state_targets: AuxTargetSet::SceneAndPinch,
            ..Default::default()
        })
        .unwrap();
        let eyes_dir = save(&eyes, &root.join("eyes")).unwrap();
        let cfg = TrainConfig {
            critic_sees_state: true,
            actor_sees_state: true,
            sac_hidden: 16,
            sac_batch: 32,
            sac_buffer_capacity: 300,
            sac_learning_starts: 100,
            sac_gradient_steps: 2,
            actor_perceived_by: Some(eyes_dir.display().to_string()),
            ..small(Learner::Sac)
        };
        cfg.validate().unwrap();
        assert_eq!(
            cfg.obs_mode(),
            corvid_env::ObsMode::Pixels,
            "the perceiver reads frames"
        );
        let mut straight = Trainer::new(cfg.clone()).unwrap();
        let want: Vec<_> = (0..5).map(|_| key(&straight.update().unwrap())).collect();
        // The replay keeps the truth, and beside it the rows the actor read: the arm, the
        // speeds and the tool's kind true, the scene entries the perceiver's.
        let replay = &straight.sac.as_ref().unwrap().replay;
        let d = corvid_env::STATE_DIM;
        assert_eq!(replay.actor_states.len(), replay.len() * d);
        assert_eq!(replay.actor_next_states.len(), replay.len() * d);
        let scene: Vec<usize> = AUX_STATE_ENTRIES
            .iter()
            .map(|n| corvid_env::STATE_NAMES.iter().position(|m| m == n).unwrap())
            .collect();
        for (truth, seen) in [
            (&replay.states, &replay.actor_states),
            (&replay.next_states, &replay.actor_next_states),
        ] {
            let mut moved = 0;
            for (t, s) in truth.chunks_exact(d).zip(seen.chunks_exact(d)) {
                for i in 0..d {
                    if scene.contains(&i) {
                        moved += usize::from((t[i] - s[i]).abs() > 1e-4);
                    } else {
                        assert_eq!(t[i], s[i], "{} is the truth", corvid_env::STATE_NAMES[i]);
                    }
                }
            }
            assert!(
                moved > replay.len(),
                "the scene entries are the perceiver's"
            );
        }
        // Resumed, the run goes on exactly (the ring wrapped: capacity 300).
        let dir = root.join("run");
        let mut first = Trainer::new(cfg.clone()).unwrap();
        for _ in 0..2 {
            first.update().unwrap();
        }
        let saved = save(&first, &dir).unwrap();
        drop(first);
        let mut resumed = load(&saved).unwrap();
        let sac = resumed.sac.as_ref().unwrap();
        assert_eq!((sac.replay.len(), sac.replay.head), (300, 180));
        assert_eq!(sac.replay.actor_states.len(), 300 * d);
        let got: Vec<_> = (0..3).map(|_| key(&resumed.update().unwrap())).collect();
        assert_eq!(&want[2..], &got[..]);
        assert_eq!(
            model_bytes(&straight).unwrap(),
            model_bytes(&resumed).unwrap()
        );
        // As DAgger's teacher it labels the scene its perceiver sees in the student's frames.
        let teacher_dir = save(&straight, &root.join("teacher")).unwrap();
        let teacher = crate::dagger::StatePolicyTeacher::load(&teacher_dir).unwrap();
        let p = teacher
            .perceiver
            .as_ref()
            .expect("the teacher's perceiver is loaded");
        let (px, pr) = (&straight.pixels, &straight.proprio);
        let seen = p.perceive(
            &px.iter().map(|v| v.as_slice()).collect::<Vec<_>>(),
            &pr.iter().map(|v| v.as_slice()).collect::<Vec<_>>(),
            &straight.state,
        );
        let labels = teacher.labels_seen(px, pr, &straight.state);
        assert_eq!(labels, teacher.labels(&seen));
        assert_ne!(labels, teacher.labels(&straight.state));
        // Refused: not SAC, with a state noise too, and a perceiver without a head.
        for (bad, what) in [
            (
                TrainConfig {
                    learner: Learner::Acktr,
                    ..cfg.clone()
                },
                "SAC's",
            ),
            (
                TrainConfig {
                    actor_state_noise_m: 0.01,
                    ..cfg.clone()
                },
                "choose one",
            ),
        ] {
            let e = bad.validate().unwrap_err();
            assert!(e.contains(what), "{what}: {e}");
        }
        let headless = save(
            &Trainer::new(TrainConfig {
                workers: vec!["T".into()],
                ..Default::default()
            })
            .unwrap(),
            &root.join("headless"),
        )
        .unwrap();
        let e = Trainer::new(TrainConfig {
            actor_perceived_by: Some(headless.display().to_string()),
            ..cfg.clone()
        })
        .map(|_| ())
        .unwrap_err()
        .to_string();
        assert!(e.contains("auxiliary head"), "{e}");
        let _ = fs::remove_dir_all(&root);
    }

    #[test]
    fn a_resumed_curriculum_continues_exactly() {
        // Every episode an expert start a few steps before the expert's success, a window of
        // 2 episodes: the frontier moves within the run, and its state (frontier, outcomes)
        // must travel with the checkpoint.
        let cfg = TrainConfig {
            num_steps: 60,
            workers: vec!["T".into(), "I".into()],
            learner: crate::trainer::Learner::A2c,
            curriculum: true,
            curriculum_start_k: 3,
            curriculum_step_k: 2,
            curriculum_width: 2,
            curriculum_window_episodes: 2,
            curriculum_advance_threshold: 0.5,
            curriculum_retreat_threshold: 0.0,
            curriculum_reset_share: 0.0,
            ..Default::default()
        };
        let dir = std::env::temp_dir().join(format!("corvid-ckpt-cur-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        let mut straight = Trainer::new(cfg.clone()).unwrap();
        let rows: Vec<_> = (0..6).map(|_| straight.update().unwrap()).collect();
        let ks: Vec<f32> = rows.iter().map(|m| m.curriculum_k).collect();
        assert!(ks.iter().all(|k| k.is_finite()), "{ks:?}");
        assert!(
            ks[0] > 3.0,
            "the frontier moved back from its start (3): {ks:?}"
        );
        assert!(rows
            .iter()
            .any(|m| m.episodes > 0 && m.expert_start_rate == 1.0));
        let want: Vec<_> = rows.iter().map(key).collect();
        let mut first = Trainer::new(cfg).unwrap();
        for _ in 0..3 {
            first.update().unwrap();
        }
        let saved = save(&first, &dir).unwrap();
        drop(first);
        let mut resumed = load(&saved).unwrap();
        assert!(resumed.curriculum.is_some());
        let got: Vec<_> = (0..3).map(|_| key(&resumed.update().unwrap())).collect();
        assert_eq!(&want[3..], &got[..]);
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_resumed_start_curriculum_continues_exactly() {
        // Every episode starts at the rung (reset share 0); the window is preloaded with three
        // grasps so the first rung's episodes move it (3 of 6 ≥ 0.5) whatever the policy does.
        // Episodes last 500 steps (nothing succeeds): the first ones end in update 5 and move
        // the rung to 0.5, the second ones (begun at rung 0 before the move) end in update 10
        // without counting, and the third ones start at 0.5. The run is saved after update 11,
        // with every unfinished episode at 0.5: the rung, its move count, the envs' start mix
        // and each unfinished episode's start must travel with the checkpoint, and the replay
        // must use the episode's own start.
        let cfg = TrainConfig {
            num_steps: 100,
            workers: ["T", "I", "L_left", "L_right"].map(String::from).to_vec(),
            learner: crate::trainer::Learner::A2c,
            start_arm_behind_handle_m: Some(0.06),
            start_curriculum: true,
            start_curriculum_blend_step: 0.5,
            start_curriculum_window_episodes: 6,
            start_curriculum_advance_threshold: 0.5,
            start_curriculum_retreat_threshold: 0.0,
            start_curriculum_reset_share: 0.0,
            ..Default::default()
        };
        let preload = |t: &mut Trainer| {
            t.start_curriculum.as_mut().unwrap().outcomes = [true, true, true].into();
        };
        let dir = std::env::temp_dir().join(format!("corvid-ckpt-start-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        let mut straight = Trainer::new(cfg.clone()).unwrap();
        preload(&mut straight);
        let rows: Vec<_> = (0..16).map(|_| straight.update().unwrap()).collect();
        let blends: Vec<f32> = rows.iter().map(|m| m.start_blend).collect();
        assert_eq!(blends[0], 0.0, "{blends:?}");
        assert!(
            blends.iter().any(|b| *b >= 0.5),
            "the rung moved towards upright: {blends:?}"
        );
        let moved_at = blends.iter().position(|b| *b >= 0.5).unwrap();
        assert!(moved_at < 7, "the move comes before the save: {blends:?}");
        for m in rows.iter().filter(|m| m.episodes > 0) {
            // Every finished episode started at a rung: none counts as from the reset.
            assert_eq!(m.start_variant_rate, 1.0, "{m:?}");
            assert!(m.grasp_rate_start_variant.is_finite());
            assert!(m.grasp_rate_from_reset.is_nan());
        }
        assert!(rows.iter().any(|m| m.episodes > 0));
        let want: Vec<_> = rows.iter().map(key).collect();
        let mut first = Trainer::new(cfg).unwrap();
        preload(&mut first);
        for _ in 0..11 {
            first.update().unwrap();
        }
        assert!(
            first
                .venv
                .logs()
                .iter()
                .all(|l| l.start_variant && l.start.unwrap().arm_upright_blend == Some(0.5)),
            "every unfinished episode started at the moved rung"
        );
        let saved = save(&first, &dir).unwrap();
        drop(first);
        let mut resumed = load(&saved).unwrap();
        assert_eq!(resumed.start_curriculum.as_ref().unwrap().blend, 0.5);
        assert_eq!(
            resumed.venv.start_mix().unwrap().variant.arm_upright_blend,
            Some(0.5)
        );
        assert_eq!(resumed.start_curriculum.as_ref().unwrap().moves, 1);
        let got: Vec<_> = (0..5).map(|_| key(&resumed.update().unwrap())).collect();
        assert_eq!(&want[11..], &got[..]);
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_curriculum_with_a_grasp_share_draws_both_starts_and_resumes_exactly() {
        // Half the expert starts hand over before the expert's grasp; whether the unfinished
        // episodes are such starts must travel with the checkpoint (the frontier ignores them).
        let cfg = TrainConfig {
            num_steps: 60,
            workers: ["T", "I", "L_left", "L_right", "T", "I"]
                .map(String::from)
                .to_vec(),
            learner: crate::trainer::Learner::A2c,
            curriculum: true,
            // Rewinds of 1 to 200 steps: success-anchored episodes last long enough to be
            // seen unfinished at an update's end.
            curriculum_start_k: 200,
            curriculum_window_episodes: 2,
            curriculum_reset_share: 0.0,
            curriculum_grasp_share: 0.5,
            curriculum_grasp_max_rewind_steps: 5,
            ..Default::default()
        };
        let dir = std::env::temp_dir().join(format!("corvid-ckpt-grasp-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        let mut straight = Trainer::new(cfg.clone()).unwrap();
        let (mut grasp_starts, mut success_starts) = (0, 0);
        let mut want = Vec::new();
        for _ in 0..8 {
            want.push(key(&straight.update().unwrap()));
            for l in straight.venv.logs() {
                grasp_starts += usize::from(l.grasp_anchored);
                success_starts += usize::from(!l.grasp_anchored && l.expert_steps > 0);
            }
        }
        assert!(
            grasp_starts > 0 && success_starts > 0,
            "{grasp_starts} / {success_starts}"
        );
        let mut first = Trainer::new(cfg).unwrap();
        for _ in 0..4 {
            first.update().unwrap();
        }
        let saved = save(&first, &dir).unwrap();
        drop(first);
        let mut resumed = load(&saved).unwrap();
        let got: Vec<_> = (0..4).map(|_| key(&resumed.update().unwrap())).collect();
        assert_eq!(&want[4..], &got[..]);
        let _ = fs::remove_dir_all(&dir);
    }

    /// DAgger from a trained state policy: the labels are the teacher's mean actions at the
    /// workers' states, the executed teacher steps (β = 1) are those labels, and a resumed run
    /// reloads the teacher and continues exactly. A checkpoint of a pixel policy is refused.
    #[test]
    fn dagger_from_a_state_policy_teacher_labels_its_means_and_resumes_exactly() {
        let root =
            std::env::temp_dir().join(format!("corvid-state-teacher-{}", std::process::id()));
        let _ = fs::remove_dir_all(&root);
        let teacher_cfg = TrainConfig {
            num_steps: 20,
            workers: vec!["T".into(), "I".into()],
            critic_sees_state: true,
            actor_sees_state: true,
            ..Default::default()
        };
        let mut teacher = Trainer::new(teacher_cfg.clone()).unwrap();
        teacher.update().unwrap();
        let teacher_dir = save(&teacher, &root.join("teacher")).unwrap();
        let cfg = TrainConfig {
            num_steps: 30,
            workers: vec!["T".into(), "L_left".into()],
            learner: crate::trainer::Learner::A2c,
            dagger_imitation_coef: 1.0,
            dagger_expert_action_prob: 1.0,
            dagger_teacher_checkpoint: Some(teacher_dir.display().to_string()),
            ..Default::default()
        };
        let mut student = Trainer::new(cfg.clone()).unwrap();
        let loaded = student
            .state_teacher
            .clone()
            .expect("the teacher is loaded");
        assert_eq!(loaded.net, teacher.net);
        // The run folder names the same teacher (its latest checkpoint); a folder that is
        // neither is refused by name.
        let from_run = crate::dagger::StatePolicyTeacher::load(&root.join("teacher")).unwrap();
        assert_eq!(from_run.net, teacher.net);
        let err = crate::dagger::StatePolicyTeacher::load(&root.join("nothing"))
            .map(|_| ())
            .expect_err("refused");
        assert!(err.contains("neither a checkpoint folder"), "{err}");
        // Its labels are the teacher network's own means at the states.
        let raw: Vec<f32> = student.state.iter().flatten().copied().collect();
        let mut f = teacher
            .net
            .forward(&[], &vec![0.0; 2 * crate::network::PROPRIO_IN], 2);
        teacher
            .net
            .critic_from_state(&mut f, &teacher.critic_norm.normalize(&raw));
        let want: Vec<f32> = f.mean.iter().map(|v| v.clamp(-1.0, 1.0)).collect();
        assert_eq!(loaded.labels(&student.state), want);
        // β = 1: every executed action is the label.
        let r = student.rollout().unwrap();
        assert_eq!(r.actions, r.expert_actions);
        // Resume: the teacher comes back from its path.
        let dir = root.join("student");
        let mut straight = Trainer::new(cfg.clone()).unwrap();
        let want: Vec<_> = (0..4).map(|_| key(&straight.update().unwrap())).collect();
        let mut first = Trainer::new(cfg).unwrap();
        for _ in 0..2 {
            first.update().unwrap();
        }
        let saved = save(&first, &dir).unwrap();
        let mut resumed = load(&saved).unwrap();
        let got: Vec<_> = (0..2).map(|_| key(&resumed.update().unwrap())).collect();
        assert_eq!(&want[2..], &got[..]);
        // A pixel policy is no state teacher.
        let pixel_dir = save(&straight, &root.join("pixel")).unwrap();
        let err = Trainer::new(TrainConfig {
            dagger_teacher_checkpoint: Some(pixel_dir.display().to_string()),
            ..resumed.config.clone()
        })
        .err()
        .expect("refused")
        .to_string();
        assert!(err.contains("not a state policy"), "{err}");
        // Nor is a state policy trained to hold its actions (DAgger runs it every env step).
        let held = Trainer::new(TrainConfig {
            action_repeat: 2,
            ..teacher_cfg.clone()
        })
        .unwrap();
        let held_dir = save(&held, &root.join("held")).unwrap();
        let err = Trainer::new(TrainConfig {
            dagger_teacher_checkpoint: Some(held_dir.display().to_string()),
            ..resumed.config.clone()
        })
        .err()
        .expect("refused")
        .to_string();
        assert!(err.contains("action_repeat"), "{err}");
        let _ = fs::remove_dir_all(&root);
    }

    /// A warm start: the network and both normalisers are the checkpoint's, the optimizer
    /// starts fresh, a resumed warm-started run continues exactly, and a checkpoint of another
    /// network is refused by name.
    #[test]
    fn a_warm_start_begins_from_the_checkpoints_network_and_normalisers() {
        let root = std::env::temp_dir().join(format!("corvid-warm-start-{}", std::process::id()));
        let _ = fs::remove_dir_all(&root);
        let cfg = TrainConfig {
            num_steps: 20,
            workers: vec!["T".into(), "I".into()],
            critic_sees_state: true,
            actor_sees_state: true,
            ..Default::default()
        };
        let mut source = Trainer::new(cfg.clone()).unwrap();
        for _ in 0..2 {
            source.update().unwrap();
        }
        save(&source, &root.join("source")).unwrap();
        let warm_cfg = TrainConfig {
            init_checkpoint: Some(root.join("source").display().to_string()),
            curriculum: true,
            ..cfg.clone()
        };
        let warm = Trainer::new(warm_cfg.clone()).unwrap();
        assert_eq!(warm.net, source.net);
        assert_eq!(warm.norm, source.norm);
        assert_eq!(warm.critic_norm, source.critic_norm);
        assert_ne!(warm.net, Trainer::new(cfg.clone()).unwrap().net);
        // The action repeat is how the policy is run, not its network: a warm start may
        // change it, and the run's network then holds its actions as the run does.
        let held = Trainer::new(TrainConfig {
            action_repeat: 4,
            ..warm_cfg.clone()
        })
        .unwrap();
        assert_eq!(held.net.params(), source.net.params());
        assert_eq!(held.net.config.action_repeat, 4);
        // Resume: the run's own checkpoint replaces the warm start, exactly.
        let mut straight = Trainer::new(warm_cfg.clone()).unwrap();
        let want: Vec<_> = (0..4).map(|_| key(&straight.update().unwrap())).collect();
        let mut first = Trainer::new(warm_cfg.clone()).unwrap();
        for _ in 0..2 {
            first.update().unwrap();
        }
        let saved = save(&first, &root.join("warm")).unwrap();
        let mut resumed = load(&saved).unwrap();
        let got: Vec<_> = (0..2).map(|_| key(&resumed.update().unwrap())).collect();
        assert_eq!(&want[2..], &got[..]);
        // A pixel policy's checkpoint does not fit a state policy.
        let err = Trainer::new(TrainConfig {
            actor_sees_state: false,
            ..warm_cfg
        })
        .err()
        .expect("refused")
        .to_string();
        assert!(err.contains("not this run's"), "{err}");
        let _ = fs::remove_dir_all(&root);
    }

    /// `init_std_from_head`: a policy with the paper's σ head warm-starts a run with a
    /// state-independent log-std: every weight is the checkpoint's, σ starts at
    /// `log_std_init`, the run trains and resumes exactly; without the option, or from a
    /// checkpoint that already has a log-std, it is refused by name.
    #[test]
    fn a_sigma_head_checkpoint_warm_starts_a_log_std_run() {
        let root =
            std::env::temp_dir().join(format!("corvid-std-from-head-{}", std::process::id()));
        let _ = fs::remove_dir_all(&root);
        let cfg = TrainConfig {
            num_steps: 20,
            workers: vec!["T".into(), "I".into()],
            critic_sees_state: true,
            actor_sees_state: true,
            ..Default::default()
        };
        assert!(!cfg.state_independent_std);
        let mut source = Trainer::new(cfg.clone()).unwrap();
        source.update().unwrap();
        save(&source, &root.join("head")).unwrap();
        let switched = TrainConfig {
            init_checkpoint: Some(root.join("head").display().to_string()),
            init_std_from_head: true,
            state_independent_std: true,
            kfac_precondition_log_std: true,
            log_std_bounded: true,
            log_std_init: -0.5,
            ..cfg.clone()
        };
        let warm = Trainer::new(switched.clone()).unwrap();
        for ((name, got), (_, want)) in warm.net.params().into_iter().zip(source.net.params()) {
            if name == "policy.log_std" {
                assert!(got.iter().all(|&l| l == -0.5), "{got:?}");
            } else {
                assert_eq!(got, want, "{name}");
            }
        }
        assert!(warm.net.config.state_independent_std);
        // It trains, and a resume of it continues exactly.
        let mut straight = Trainer::new(switched.clone()).unwrap();
        let want: Vec<_> = (0..3).map(|_| key(&straight.update().unwrap())).collect();
        let mut first = Trainer::new(switched.clone()).unwrap();
        first.update().unwrap();
        let saved = save(&first, &root.join("switched")).unwrap();
        let mut resumed = load(&saved).unwrap();
        let got: Vec<_> = (0..2).map(|_| key(&resumed.update().unwrap())).collect();
        assert_eq!(&want[1..], &got[..]);
        // Without the option the σ head does not fit a log-std run.
        let err = Trainer::new(TrainConfig {
            init_std_from_head: false,
            ..switched.clone()
        })
        .err()
        .expect("refused")
        .to_string();
        assert!(err.contains("not this run's"), "{err}");
        // The option needs a checkpoint with the head: a log-std checkpoint is refused.
        let err = Trainer::new(TrainConfig {
            init_checkpoint: Some(saved.display().to_string()),
            ..switched.clone()
        })
        .err()
        .expect("refused")
        .to_string();
        assert!(err.contains("init_std_from_head"), "{err}");
        // And it needs a run with a log-std.
        let err = Trainer::new(TrainConfig {
            state_independent_std: false,
            kfac_precondition_log_std: false,
            log_std_bounded: false,
            log_std_init: 0.0,
            ..switched
        })
        .err()
        .expect("refused")
        .to_string();
        assert!(err.contains("init_std_from_head"), "{err}");
        let _ = fs::remove_dir_all(&root);
    }

    #[test]
    fn a_resumed_state_policy_dagger_run_continues_exactly() {
        // DAgger teaching a state policy (the privileged teacher cloned from the scripted
        // expert): the dataset keeps raw states and no pixels, the loaded run re-simulates
        // them in the state observation mode, and the steps on it read the states.
        let cfg = TrainConfig {
            num_steps: 100,
            workers: vec!["T".into(), "I".into()],
            learner: crate::trainer::Learner::A2c,
            critic_sees_state: true,
            actor_sees_state: true,
            dagger_imitation_coef: 1.0,
            dagger_replay_capacity: 900,
            dagger_teacher_follows_arm_rad: 0.25,
            dagger_teacher_gain_scale: 0.3,
            dagger_expert_action_prob: 0.5,
            dagger_replay_steps: 2,
            dagger_replay_batch: 16,
            ..Default::default()
        };
        let dir =
            std::env::temp_dir().join(format!("corvid-ckpt-state-dataset-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        let mut straight = Trainer::new(cfg.clone()).unwrap();
        let rows: Vec<_> = (0..8).map(|_| straight.update().unwrap()).collect();
        assert!(rows
            .iter()
            .all(|m| m.imitation_replay_mse.is_finite() && m.imitation_mse.is_finite()));
        let d = straight.dagger_dataset.as_ref().unwrap();
        let b = d.sample(&mut corvid_env::rng::Rng::new(1), 4);
        assert!(
            b.pixels.is_empty(),
            "a state policy's dataset renders no pixels"
        );
        assert_eq!(b.states.len(), 4 * corvid_env::STATE_DIM);
        let want: Vec<_> = rows.iter().map(key).collect();
        let mut first = Trainer::new(cfg).unwrap();
        for _ in 0..5 {
            first.update().unwrap();
        }
        let saved = save(&first, &dir).unwrap();
        let before = first.dagger_dataset.clone();
        drop(first);
        let mut resumed = load(&saved).unwrap();
        assert_eq!(
            resumed.dagger_dataset, before,
            "the re-simulated states are the states"
        );
        let got: Vec<_> = (0..3).map(|_| key(&resumed.update().unwrap())).collect();
        assert_eq!(&want[5..], &got[..]);
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_resumed_dagger_run_with_a_dataset_continues_exactly() {
        // The expert steers every step, so episodes end within the run and the dataset both
        // grows and drops its oldest episodes; the checkpoint keeps it as episode logs, and
        // the loaded run re-simulates the very frames it trains on.
        let cfg = TrainConfig {
            num_steps: 100,
            workers: vec!["T".into(), "I".into()],
            learner: crate::trainer::Learner::A2c,
            dagger_imitation_coef: 1.0,
            dagger_replay_capacity: 900,
            dagger_teacher_follows_arm_rad: 0.25,
            dagger_teacher_gain_scale: 0.3,
            dagger_teacher_action_noise: 0.5,
            dagger_replay_steps: 2,
            dagger_replay_batch: 16,
            // Thinned: the first 10 steps, then every 3rd, so the re-simulation must pick the
            // same steps it kept.
            dagger_replay_keep_first: 10,
            dagger_replay_keep_every: 3,
            // The auxiliary head: its parameters and optimiser state travel, and the
            // dataset's re-simulated targets are the targets (the pinch set: its relative
            // entries are computed from the replayed state too).
            aux_state_coef: 0.5,
            aux_state_targets: crate::trainer::AuxTargetSet::SceneAndPinch,
            ..Default::default()
        };
        let dir = std::env::temp_dir().join(format!("corvid-ckpt-dataset-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        let mut straight = Trainer::new(cfg.clone()).unwrap();
        let rows: Vec<_> = (0..8).map(|_| straight.update().unwrap()).collect();
        assert!(rows
            .iter()
            .all(|m| m.imitation_replay_mse.is_finite() && m.aux_mse.is_finite()));
        let d = straight.dagger_dataset.as_ref().unwrap();
        assert!(!d.finished.is_empty(), "episodes ended within the run");
        assert!(d.len() <= 900 + 2 * 500, "{}", d.len());
        let e = &d.finished[0];
        // The first 10 steps, then every 3rd counted from the reset (12, 15, …).
        let want = (0..e.steps()).filter(|&t| t < 10 || t % 3 == 0).count();
        assert_eq!(e.len(), want, "{} steps", e.steps());
        assert!(e.steps() > 12 && e.len() < e.steps(), "{} steps", e.steps());
        // β = 1 and DART's noise: the executed torques are the labels perturbed (clamped), the
        // gripper's command is the label's.
        let e = d
            .finished
            .iter()
            .chain(&d.current)
            .find(|e| !e.labels.is_empty())
            .unwrap();
        let pairs = || e.actions.iter().zip(&e.labels);
        assert!(pairs().all(|(a, l)| a[3] == l[3] && a.iter().all(|v| v.abs() <= 1.0)));
        let moved = pairs().filter(|(a, l)| a[..3] != l[..3]).count();
        assert!(
            moved * 10 > e.labels.len() * 9,
            "{moved} of {}",
            e.labels.len()
        );
        let want: Vec<_> = rows.iter().map(key).collect();
        let mut first = Trainer::new(cfg.clone()).unwrap();
        for _ in 0..5 {
            first.update().unwrap();
        }
        assert!(!first.dagger_dataset.as_ref().unwrap().finished.is_empty());
        let saved = save(&first, &dir).unwrap();
        let before = first.dagger_dataset.clone();
        drop(first);
        let mut resumed = load(&saved).unwrap();
        assert_eq!(
            resumed.dagger_dataset, before,
            "the re-simulated frames are the frames"
        );
        let got: Vec<_> = (0..3).map(|_| key(&resumed.update().unwrap())).collect();
        assert_eq!(&want[5..], &got[..]);
        // Its checkpoint without the dataset is an error that says so.
        let json = saved.join("state.json");
        let text = fs::read_to_string(&json).unwrap();
        let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
        v.as_object_mut().unwrap().remove("dagger_dataset");
        fs::write(&json, v.to_string()).unwrap();
        let err = load(&saved).err().expect("missing dataset").to_string();
        assert!(err.contains("dataset"), "{err}");
        let _ = fs::remove_dir_all(&dir);
        // The dataset is DAgger's, and its steps are RMSprop's.
        for bad in [
            TrainConfig {
                dagger_imitation_coef: 0.0,
                dagger_teacher_action_noise: 0.0,
                ..cfg.clone()
            },
            TrainConfig {
                learner: crate::trainer::Learner::Acktr,
                aux_state_coef: 0.0,
                aux_state_targets: crate::trainer::AuxTargetSet::Scene,
                ..cfg.clone()
            },
            TrainConfig {
                dagger_replay_steps: 0,
                ..cfg.clone()
            },
            TrainConfig {
                dagger_replay_keep_every: 0,
                ..cfg.clone()
            },
            TrainConfig {
                dagger_replay_capacity: 0,
                ..cfg.clone()
            },
        ] {
            assert!(bad.validate().unwrap_err().contains("dagger_replay"));
        }
        for (bad, why) in [
            (f32::NAN, "aux_state_coef must be a number"),
            (-1.0, "aux_state_coef must be a number"),
        ] {
            let c = TrainConfig {
                aux_state_coef: bad,
                ..cfg.clone()
            };
            assert!(c.validate().unwrap_err().contains(why));
        }
        let acktr = TrainConfig {
            learner: crate::trainer::Learner::Acktr,
            dagger_replay_capacity: 0,
            dagger_replay_keep_every: 1,
            dagger_replay_keep_first: 0,
            ..cfg
        };
        assert!(acktr.validate().unwrap_err().contains("aux_state_coef"));
    }

    #[test]
    fn a_resumed_dagger_run_continues_exactly() {
        // β falls from 0.6 to 0 within the run, and the experts are mid-episode at the save:
        // their memories (phase, plan, set-point) must travel with the checkpoint.
        let cfg = TrainConfig {
            num_steps: 40,
            workers: vec!["T".into(), "L_left".into()],
            learner: crate::trainer::Learner::A2c,
            dagger_imitation_coef: 1.0,
            dagger_expert_action_prob: 0.6,
            dagger_expert_action_decay_updates: 4,
            dagger_label_smoothing: 0.3,
            ..Default::default()
        };
        let dir = std::env::temp_dir().join(format!("corvid-ckpt-dagger-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        let mut straight = Trainer::new(cfg.clone()).unwrap();
        let rows: Vec<_> = (0..6).map(|_| straight.update().unwrap()).collect();
        assert!(rows.iter().all(|m| m.imitation_mse.is_finite()));
        let betas: Vec<f32> = rows.iter().map(|m| m.expert_action_prob).collect();
        for (b, want) in betas.iter().zip([0.6, 0.45, 0.3, 0.15, 0.0, 0.0]) {
            assert!((b - want).abs() < 1e-6, "{betas:?}");
        }
        let want: Vec<_> = rows.iter().map(key).collect();
        let mut first = Trainer::new(cfg.clone()).unwrap();
        for _ in 0..3 {
            first.update().unwrap();
        }
        let saved = save(&first, &dir).unwrap();
        assert_ne!(
            first.teachers[0].expert,
            corvid_env::expert::Expert::new(),
            "mid-episode"
        );
        drop(first);
        let mut resumed = load(&saved).unwrap();
        let got: Vec<_> = (0..3).map(|_| key(&resumed.update().unwrap())).collect();
        assert_eq!(&want[3..], &got[..]);
        // A DAgger checkpoint without its experts is an error that says so.
        let json = saved.join("state.json");
        let text = fs::read_to_string(&json).unwrap();
        let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
        v.as_object_mut().unwrap().remove("experts");
        fs::write(&json, v.to_string()).unwrap();
        let err = load(&saved).err().expect("missing experts").to_string();
        assert!(err.contains("experts"), "{err}");
        let _ = fs::remove_dir_all(&dir);
        // DAgger does not combine with expert starts or the curriculum.
        let bad = TrainConfig {
            curriculum: true,
            ..cfg.clone()
        };
        assert!(bad.validate().unwrap_err().contains("dagger"));
        let bad = TrainConfig {
            dagger_expert_action_prob: 1.5,
            ..cfg
        };
        assert!(bad
            .validate()
            .unwrap_err()
            .contains("dagger_expert_action_prob"));
        let bad = TrainConfig {
            dagger_label_smoothing: 0.0,
            ..TrainConfig::default()
        };
        assert!(bad
            .validate()
            .unwrap_err()
            .contains("dagger_label_smoothing"));
    }

    #[test]
    fn a_changed_shaping_scale_travels_with_the_checkpoint() {
        let dir = std::env::temp_dir().join(format!("corvid-ckpt-kw-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        let mut t = Trainer::new(TrainConfig {
            num_steps: 3,
            workers: vec!["T".into()],
            ..Default::default()
        })
        .unwrap();
        t.update().unwrap();
        assert!(t.set_reward_shaping_scale(-1.0).is_err());
        t.set_reward_shaping_scale(0.1).unwrap();
        let saved = save(&t, &dir).unwrap();
        let mut back = load(&saved).unwrap();
        assert_eq!(back.config.reward_shaping_scale_m, 0.1);
        assert!(back.venv.envs().iter().all(|e| e.shaping_scale() == 0.1));
        // The resumed run goes on exactly as the one that changed the scale.
        let (a, b) = (t.update().unwrap(), back.update().unwrap());
        assert_eq!(a.policy_loss.to_bits(), b.policy_loss.to_bits());
        assert_eq!(a.value_loss.to_bits(), b.value_loss.to_bits());
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_sac_checkpoint_keeps_its_replay_buffer_in_a_file_that_only_resume_reads() {
        let dir = std::env::temp_dir().join(format!("corvid-ckpt-sac-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        let mut t = Trainer::new(TrainConfig {
            num_steps: 10,
            workers: vec!["T".into(), "I".into()],
            learner: crate::trainer::Learner::Sac,
            critic_sees_state: true,
            actor_sees_state: true,
            normalize_rewards: false,
            sac_hidden: 16,
            sac_batch: 8,
            sac_learning_starts: 20,
            ..Default::default()
        })
        .unwrap();
        for _ in 0..2 {
            t.update().unwrap();
        }
        let saved = save(&t, &dir).unwrap();
        let replay = saved.join(REPLAY_FILE);
        let state_len = fs::metadata(saved.join("state.safetensors")).unwrap().len();
        assert!(fs::metadata(&replay).unwrap().len() > 40 * 240);
        assert!(
            state_len < 200_000,
            "the buffer stayed in state.safetensors"
        );
        assert_eq!(
            load(&saved).unwrap().sac.unwrap().replay,
            t.sac.as_ref().unwrap().replay
        );
        // A flipped byte in the buffer is refused by its digest.
        let mut bytes = fs::read(&replay).unwrap();
        let k = bytes.len() - 5;
        bytes[k] ^= 0x40;
        fs::write(&replay, &bytes).unwrap();
        let e = load(&saved).err().unwrap().to_string();
        assert!(e.contains(REPLAY_FILE) && e.contains("digest"), "{e}");
        // Without the buffer the policy still loads (evaluation, a teacher); resume refuses.
        fs::remove_file(&replay).unwrap();
        load_policy(&saved).unwrap();
        assert!(load_state_norm(&saved).unwrap().is_some());
        let e = load(&saved).err().unwrap().to_string();
        assert!(e.contains(REPLAY_FILE) && e.contains("missing"), "{e}");
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn sac_init_critics_starts_the_critics_and_the_temperature_as_the_checkpoints() {
        let dir = std::env::temp_dir().join(format!("corvid-ckpt-critics-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        let base = TrainConfig {
            num_steps: 10,
            workers: vec!["T".into(), "I".into()],
            learner: crate::trainer::Learner::Sac,
            critic_sees_state: true,
            actor_sees_state: true,
            normalize_rewards: false,
            sac_hidden: 16,
            sac_batch: 8,
            sac_learning_starts: 20,
            ..Default::default()
        };
        let mut t = Trainer::new(base.clone()).unwrap();
        for _ in 0..4 {
            t.update().unwrap();
        }
        let saved = save(&t, &dir).unwrap();
        let trained = t.sac.as_ref().unwrap();
        let critic_weights = |s: &crate::sac::Sac| -> Vec<Vec<f32>> {
            s.critics
                .iter()
                .chain(&s.targets)
                .flat_map(|c| c.params().into_iter().map(|(_, p)| p.to_vec()))
                .collect()
        };
        // Another seed, so that fresh critics differ from the saved ones.
        let init = TrainConfig {
            seed: 99,
            init_checkpoint: Some(saved.display().to_string()),
            ..base.clone()
        };
        let fresh = Trainer::new(init.clone()).unwrap();
        assert_ne!(
            critic_weights(fresh.sac.as_ref().unwrap()),
            critic_weights(trained)
        );
        let warm = Trainer::new(TrainConfig {
            sac_init_critics: true,
            ..init.clone()
        })
        .unwrap();
        let w = warm.sac.as_ref().unwrap();
        assert_eq!(critic_weights(w), critic_weights(trained));
        assert_eq!(w.log_alpha.to_bits(), trained.log_alpha.to_bits());
        assert_ne!(
            trained.log_alpha,
            fresh.sac.as_ref().unwrap().log_alpha,
            "the temperature moved in training"
        );
        assert_eq!(w.replay.len(), 0, "the replay starts fresh");
        // Refused: without SAC, without init_checkpoint, and critics of another shape.
        let e = TrainConfig {
            sac_init_critics: true,
            ..base.clone()
        }
        .validate()
        .unwrap_err();
        assert!(
            e.contains("sac_init_critics") && e.contains("init_checkpoint"),
            "{e}"
        );
        let e = Trainer::new(TrainConfig {
            sac_init_critics: true,
            sac_hidden: 24,
            ..init.clone()
        })
        .err()
        .unwrap()
        .to_string();
        assert!(
            e.contains("sac_init_critics") && e.contains(&saved.display().to_string()),
            "{e}"
        );
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn missing_and_corrupted_checkpoints_are_clear_errors() {
        let dir = std::env::temp_dir().join(format!("corvid-ckpt-bad-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        assert!(matches!(latest(&dir), Err(CheckpointError::Missing(_))));
        let mut t = Trainer::new(TrainConfig {
            num_steps: 3,
            workers: vec!["I".into()],
            ..Default::default()
        })
        .unwrap();
        t.update().unwrap();
        let saved = save(&t, &dir).unwrap();
        // One flipped byte in the weights.
        let model = saved.join("model.safetensors");
        let mut bytes = fs::read(&model).unwrap();
        let k = bytes.len() - 3;
        bytes[k] ^= 0x40;
        fs::write(&model, &bytes).unwrap();
        let e = load(&saved).err().unwrap().to_string();
        assert!(
            e.contains("model.safetensors") && e.contains("digest"),
            "{e}"
        );
        // A truncated state file.
        save(&t, &dir).unwrap();
        let state = saved.join("state.safetensors");
        let bytes = fs::read(&state).unwrap();
        fs::write(&state, &bytes[..bytes.len() / 2]).unwrap();
        let e = load(&saved).err().unwrap().to_string();
        assert!(e.contains("corrupted checkpoint"), "{e}");
        // A missing file.
        save(&t, &dir).unwrap();
        fs::remove_file(saved.join("state.json")).unwrap();
        let e = load(&saved).err().unwrap().to_string();
        assert!(e.contains("state.json") && e.contains("missing"), "{e}");
        let _ = fs::remove_dir_all(&dir);
    }
}
