//! A training run's folder: one implementation for every front end (the `corvid train` command,
//! Python's `corvid.train`, a Ray Tune trial).
//!
//! ```text
//! RUN/config.toml          the resolved config (every field)
//! RUN/metrics.csv          one row per update (METRIC_COLUMNS)
//! RUN/tb/                  TensorBoard events of the same rows
//! RUN/checkpoints/         update-NNNNNNN/ folders and `latest` (see `checkpoint`)
//! RUN/config_changes.txt   settings changed on resume (a curriculum), one line each
//! ```
//!
//! [`Run::create`] starts a fresh folder, [`Run::resume`] continues one from its latest
//! checkpoint: the rows of `metrics.csv` written after that checkpoint are cut (they are redone,
//! and the redone rows equal them but for the wall-clock column), and TensorBoard's events are
//! rewritten from the rows kept. [`Run::step`] runs one update and writes its row, and a
//! checkpoint every `checkpoint_every` updates and at the last one.

use std::fs::File;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use crate::checkpoint::{self, CheckpointError};
use crate::tensorboard::EventWriter;
use crate::trainer::{Metrics, TrainConfig, Trainer};

/// Checkpoints kept in a run folder (older ones are deleted; each is ≈ 21 MB with ACKTR).
pub const KEEP_CHECKPOINTS: usize = 3;

/// The columns of `metrics.csv` (and the TensorBoard tags), in order.
pub const METRIC_COLUMNS: [&str; 39] = [
    "update",
    "global_step",
    "mean_episode_reward",
    "mean_episode_length",
    "grasp_rate",
    "success_rate",
    "success_rate_T",
    "success_rate_L",
    "success_rate_I",
    "episodes",
    "policy_loss",
    "value_loss",
    "entropy",
    "kl_scale",
    "skipped_steps",
    "env_steps_per_s",
    "reach_rate",
    "mean_episode_reward_paper",
    "expert_start_rate",
    "grasp_rate_expert_start",
    "success_rate_expert_start",
    "grasp_rate_from_reset",
    "kl",
    "kl_predicted",
    "kl_value",
    "success_rate_from_reset",
    "curriculum_k",
    "imitation_mse",
    "expert_action_prob",
    "imitation_replay_mse",
    "aux_mse",
    "sac_alpha",
    "sac_q_mean",
    "sac_demo_filter_share",
    "sac_relabel_share",
    "start_blend",
    "start_variant_rate",
    "grasp_rate_start_variant",
    "success_rate_start_variant",
];

/// The only column that differs between a run and its resumed twin (wall clock).
pub const WALL_CLOCK_COLUMN: &str = "env_steps_per_s";

/// Why a run could not start or go on.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// A config that does not parse or is out of range (the message names the field).
    #[error("{path}: {why}")]
    Config {
        /// The config file (or `<dict>` for one given in memory).
        path: String,
        /// What is wrong.
        why: String,
    },
    /// A file of the run folder could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The run folder does not hold what it should (a foreign `metrics.csv`, a run already
    /// there when starting a fresh one, a bad setting on resume).
    #[error("{0}")]
    Folder(String),
    /// A checkpoint could not be written or read.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// The environment refused a setting or a step.
    #[error(transparent)]
    Env(#[from] corvid_env::EnvError),
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> RunError + '_ {
    move |source| RunError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Parses a training config from TOML text and checks it; `origin` names it in errors.
pub fn parse_config(text: &str, origin: &str) -> Result<TrainConfig, RunError> {
    let cfg: TrainConfig = toml::from_str(text).map_err(|e| RunError::Config {
        path: origin.to_string(),
        why: e.to_string(),
    })?;
    cfg.validate().map_err(|why| RunError::Config {
        path: origin.to_string(),
        why,
    })?;
    Ok(cfg)
}

/// Reads and checks a training config file.
pub fn load_config(path: &Path) -> Result<TrainConfig, RunError> {
    let text = std::fs::read_to_string(path).map_err(io(path))?;
    parse_config(&text, &path.display().to_string())
}

/// Settings that override a fresh run's config, or change a resumed one.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Overrides {
    /// The total number of updates (a resumed run may be extended).
    pub updates: Option<u64>,
    /// The seed (fresh runs only: a resumed run's seed is in its checkpoint).
    pub seed: Option<u64>,
    /// k_w of the reward's shaping terms (m); on resume, a change logged in
    /// `config_changes.txt` (a curriculum).
    pub reward_shaping_scale_m: Option<f32>,
    /// K-FAC's learning rate; on resume, a change logged in `config_changes.txt` (the
    /// optimizer's statistics and momentum carry over).
    pub kfac_lr: Option<f32>,
}

/// A run folder with its trainer, writing one row per update.
pub struct Run {
    /// The trainer (its `config` is the run's resolved config).
    pub trainer: Trainer,
    dir: PathBuf,
    csv: File,
    tb: EventWriter,
    checkpoint_every: u64,
}

impl Run {
    /// Starts a fresh run of `config` (overrides applied) in `dir`, which must not hold a run.
    pub fn create(
        dir: &Path,
        config: TrainConfig,
        overrides: Overrides,
        checkpoint_every: u64,
    ) -> Result<Run, RunError> {
        Run::create_with_progress(dir, config, overrides, checkpoint_every, |_| {})
    }

    /// [`Run::create`], telling `progress` how a perception pretraining
    /// (`perception_pretrain_steps`) goes. With one, the run folder gets
    /// `perception_pretrain.csv` (its held-out errors) and a checkpoint at update 0, so a
    /// resumed run starts from the pretrained network and never repeats the phase.
    pub fn create_with_progress(
        dir: &Path,
        mut config: TrainConfig,
        overrides: Overrides,
        checkpoint_every: u64,
        mut progress: impl FnMut(&crate::trainer::PretrainReport),
    ) -> Result<Run, RunError> {
        check_every(checkpoint_every)?;
        if let Some(u) = overrides.updates {
            config.updates = u;
        }
        if let Some(s) = overrides.seed {
            config.seed = s;
        }
        if let Some(k) = overrides.reward_shaping_scale_m {
            config.reward_shaping_scale_m = k;
        }
        if let Some(lr) = overrides.kfac_lr {
            config.kfac_lr = lr;
        }
        config.validate().map_err(|why| RunError::Config {
            path: dir.join("config.toml").display().to_string(),
            why,
        })?;
        if dir.join("checkpoints").exists() {
            return Err(RunError::Folder(format!(
                "{} already holds a run: resume it (`corvid train --resume`; Python: `resume=True`), or choose another run folder",
                dir.display()
            )));
        }
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let metrics = dir.join("metrics.csv");
        std::fs::write(&metrics, METRIC_COLUMNS.join(",") + "\n").map_err(io(&metrics))?;
        let mut trainer = Trainer::new(config)?;
        let pretrain = trainer.config.perception_pretrain_steps > 0;
        if pretrain {
            let path = dir.join(PRETRAIN_CSV);
            let mut rows = String::from(PRETRAIN_COLUMNS);
            rows.push('\n');
            trainer.pretrain_perception(|r| {
                rows += &pretrain_row(r);
                progress(r);
            })?;
            std::fs::write(&path, rows).map_err(io(&path))?;
        }
        let mut run = Run::open(dir, trainer, &[], checkpoint_every)?;
        if pretrain {
            run.checkpoint()?;
        }
        Ok(run)
    }

    /// Continues the run in `dir` from its latest checkpoint, with the config saved in it
    /// (`overrides.updates` may extend it; `overrides.reward_shaping_scale_m` changes the
    /// shaping from here on and is logged in `config_changes.txt`).
    pub fn resume(
        dir: &Path,
        overrides: Overrides,
        checkpoint_every: u64,
    ) -> Result<Run, RunError> {
        check_every(checkpoint_every)?;
        if overrides.seed.is_some() {
            return Err(RunError::Folder(
                "the seed cannot change a resumed run (its seed is in the checkpoint)".into(),
            ));
        }
        let latest = checkpoint::latest(dir)?;
        let mut trainer = checkpoint::load(&latest)?;
        if let Some(u) = overrides.updates {
            trainer.config.updates = u;
        }
        let mut changes = String::new();
        if let Some(k) = overrides.reward_shaping_scale_m {
            let was = trainer.config.reward_shaping_scale_m;
            trainer
                .set_reward_shaping_scale(k)
                .map_err(|e| RunError::Folder(format!("reward shaping scale: {e}")))?;
            changes += &format!(
                "update {}: reward_shaping_scale_m {was} -> {k}\n",
                trainer.updates_done
            );
        }
        if let Some(lr) = overrides.kfac_lr {
            let was = trainer.config.kfac_lr;
            trainer
                .set_kfac_lr(lr)
                .map_err(|e| RunError::Folder(format!("kfac_lr: {e}")))?;
            changes += &format!("update {}: kfac_lr {was} -> {lr}\n", trainer.updates_done);
        }
        if !changes.is_empty() {
            let path = dir.join("config_changes.txt");
            std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(&path)
                .and_then(|mut f| f.write_all(changes.as_bytes()))
                .map_err(io(&path))?;
        }
        let rows = trim_metrics(dir, trainer.updates_done)?;
        Run::open(dir, trainer, &rows, checkpoint_every)
    }

    fn open(
        dir: &Path,
        trainer: Trainer,
        kept_rows: &[Vec<f64>],
        checkpoint_every: u64,
    ) -> Result<Run, RunError> {
        let config_path = dir.join("config.toml");
        let text = toml::to_string(&trainer.config).map_err(|e| RunError::Config {
            path: config_path.display().to_string(),
            why: e.to_string(),
        })?;
        std::fs::write(&config_path, text).map_err(io(&config_path))?;
        let tb_dir = dir.join("tb");
        if tb_dir.exists() {
            std::fs::remove_dir_all(&tb_dir).map_err(io(&tb_dir))?;
        }
        let mut tb = EventWriter::create(&tb_dir).map_err(io(&tb_dir))?;
        for row in kept_rows {
            tb_row(&mut tb, row).map_err(io(&tb_dir))?;
        }
        tb.flush().map_err(io(&tb_dir))?;
        let metrics = dir.join("metrics.csv");
        let csv = std::fs::OpenOptions::new()
            .append(true)
            .open(&metrics)
            .map_err(io(&metrics))?;
        Ok(Run {
            trainer,
            dir: dir.to_path_buf(),
            csv,
            tb,
            checkpoint_every,
        })
    }

    /// The run folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Updates done so far.
    pub fn updates_done(&self) -> u64 {
        self.trainer.updates_done
    }

    /// Whether the config's number of updates is done.
    pub fn is_done(&self) -> bool {
        self.trainer.updates_done >= self.trainer.config.updates
    }

    /// One update: its row in `metrics.csv` and TensorBoard, and a checkpoint when one is due
    /// (every `checkpoint_every` updates and at the last).
    pub fn step(&mut self) -> Result<Metrics, RunError> {
        let m = self.trainer.update()?;
        let metrics = self.dir.join("metrics.csv");
        writeln!(self.csv, "{}", metric_row(&m)).map_err(io(&metrics))?;
        let tb_dir = self.dir.join("tb");
        tb_row(&mut self.tb, &metric_values(&m)).map_err(io(&tb_dir))?;
        if m.update % self.checkpoint_every == 0 || m.update == self.trainer.config.updates {
            self.checkpoint()?;
        }
        Ok(m)
    }

    /// Flushes the rows and writes a checkpoint of the current update (keeping the last
    /// [`KEEP_CHECKPOINTS`]).
    pub fn checkpoint(&mut self) -> Result<PathBuf, RunError> {
        self.flush()?;
        let dir = checkpoint::save(&self.trainer, &self.dir)?;
        checkpoint::prune(&self.dir, KEEP_CHECKPOINTS)?;
        Ok(dir)
    }

    /// Flushes `metrics.csv` and TensorBoard.
    pub fn flush(&mut self) -> Result<(), RunError> {
        let metrics = self.dir.join("metrics.csv");
        self.csv.flush().map_err(io(&metrics))?;
        let tb_dir = self.dir.join("tb");
        self.tb.flush().map_err(io(&tb_dir))
    }
}

/// The perception pretraining's log in the run folder.
pub const PRETRAIN_CSV: &str = "perception_pretrain.csv";

/// Its columns: the Adam step, the frames, seconds, the held-out mean squared error per
/// target, and the median held-out errors (cm) of the handle minus the pinch and of the handle,
/// by the pinch's distance from the handle (`crate::perception::ERROR_BINS`).
pub const PRETRAIN_COLUMNS: &str = "step,train_frames,held_out_frames,seconds,held_out_mse,gap_cm_below_3cm,gap_cm_3_to_10cm,gap_cm_above_10cm,gap_cm_held,handle_cm_below_3cm,handle_cm_3_to_10cm,handle_cm_above_10cm,handle_cm_held";

fn pretrain_row(r: &crate::trainer::PretrainReport) -> String {
    let e = &r.held_out;
    let cells: Vec<String> = e
        .gap_cm
        .iter()
        .chain(&e.handle_cm)
        .map(|v| format!("{v:.3}"))
        .collect();
    format!(
        "{},{},{},{:.1},{:.6},{}\n",
        r.step,
        r.train_frames,
        r.held_out_frames,
        r.seconds,
        r.held_out.mse,
        cells.join(",")
    )
}

fn check_every(checkpoint_every: u64) -> Result<(), RunError> {
    if checkpoint_every == 0 {
        return Err(RunError::Folder(
            "checkpoint_every must be at least 1".into(),
        ));
    }
    Ok(())
}

/// A row's values in [`METRIC_COLUMNS`] order.
pub fn metric_values(m: &Metrics) -> [f64; 39] {
    [
        m.update as f64,
        m.global_step as f64,
        m.mean_episode_reward as f64,
        m.mean_episode_length as f64,
        m.grasp_rate as f64,
        m.success_rate as f64,
        m.success_rate_t as f64,
        m.success_rate_l as f64,
        m.success_rate_i as f64,
        m.episodes as f64,
        m.policy_loss as f64,
        m.value_loss as f64,
        m.entropy as f64,
        m.kl_scale as f64,
        m.skipped_steps as f64,
        m.env_steps_per_s as f64,
        m.reach_rate as f64,
        m.mean_episode_reward_paper as f64,
        m.expert_start_rate as f64,
        m.grasp_rate_expert_start as f64,
        m.success_rate_expert_start as f64,
        m.grasp_rate_from_reset as f64,
        m.kl as f64,
        m.kl_predicted as f64,
        m.kl_value as f64,
        m.success_rate_from_reset as f64,
        m.curriculum_k as f64,
        m.imitation_mse as f64,
        m.expert_action_prob as f64,
        m.imitation_replay_mse as f64,
        m.aux_mse as f64,
        m.sac_alpha as f64,
        m.sac_q_mean as f64,
        m.sac_demo_filter_share as f64,
        m.sac_relabel_share as f64,
        m.start_blend as f64,
        m.start_variant_rate as f64,
        m.grasp_rate_start_variant as f64,
        m.success_rate_start_variant as f64,
    ]
}

/// One CSV row: integers as integers, the rest in f32's shortest round-trip form.
pub fn metric_row(m: &Metrics) -> String {
    let f = |v: f32| format!("{v}");
    [
        m.update.to_string(),
        m.global_step.to_string(),
        f(m.mean_episode_reward),
        f(m.mean_episode_length),
        f(m.grasp_rate),
        f(m.success_rate),
        f(m.success_rate_t),
        f(m.success_rate_l),
        f(m.success_rate_i),
        m.episodes.to_string(),
        f(m.policy_loss),
        f(m.value_loss),
        f(m.entropy),
        f(m.kl_scale),
        m.skipped_steps.to_string(),
        f(m.env_steps_per_s),
        f(m.reach_rate),
        f(m.mean_episode_reward_paper),
        f(m.expert_start_rate),
        f(m.grasp_rate_expert_start),
        f(m.success_rate_expert_start),
        f(m.grasp_rate_from_reset),
        f(m.kl),
        f(m.kl_predicted),
        f(m.kl_value),
        f(m.success_rate_from_reset),
        f(m.curriculum_k),
        f(m.imitation_mse),
        f(m.expert_action_prob),
        f(m.imitation_replay_mse),
        f(m.aux_mse),
        f(m.sac_alpha),
        f(m.sac_q_mean),
        f(m.sac_demo_filter_share),
        f(m.sac_relabel_share),
        f(m.start_blend),
        f(m.start_variant_rate),
        f(m.grasp_rate_start_variant),
        f(m.success_rate_start_variant),
    ]
    .join(",")
}

/// Writes one row's scalars to TensorBoard (the update number is the step).
fn tb_row(tb: &mut EventWriter, values: &[f64]) -> std::io::Result<()> {
    let scalars: Vec<(&str, f32)> = METRIC_COLUMNS
        .iter()
        .zip(values)
        .skip(1)
        .map(|(c, v)| (*c, *v as f32))
        .collect();
    tb.scalars(values[0] as i64, &scalars)
}

/// On resume: keeps the rows of `metrics.csv` up to the checkpoint's update (rows written after
/// it are redone), replaced atomically, and returns them.
fn trim_metrics(run_dir: &Path, upto: u64) -> Result<Vec<Vec<f64>>, RunError> {
    let path = run_dir.join("metrics.csv");
    let text = std::fs::read_to_string(&path).map_err(io(&path))?;
    let mut lines = text.lines();
    let header = lines.next().unwrap_or_default();
    let columns: Vec<&str> = header.split(',').collect();
    // A run from before the newest columns has a prefix of them: its rows get NaN there (the
    // quantity was not measured), and the header is brought up to date.
    if columns.len() > METRIC_COLUMNS.len()
        || columns[..] != METRIC_COLUMNS[..columns.len()]
        || columns.len() < 2
    {
        return Err(RunError::Folder(format!(
            "{}: unexpected header {header:?}",
            path.display()
        )));
    }
    let missing = METRIC_COLUMNS.len() - columns.len();
    let mut kept = vec![METRIC_COLUMNS.join(",")];
    let mut rows = Vec::new();
    for (k, line) in lines.enumerate() {
        let mut values: Vec<f64> = line
            .split(',')
            .map(|v| v.parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|e| RunError::Folder(format!("{} line {}: {e}", path.display(), k + 2)))?;
        if values.len() != columns.len() {
            return Err(RunError::Folder(format!(
                "{} line {}: {} columns",
                path.display(),
                k + 2,
                values.len()
            )));
        }
        values.extend(std::iter::repeat_n(f64::NAN, missing));
        let line = if missing == 0 {
            line.to_string()
        } else {
            format!("{line}{}", ",NaN".repeat(missing))
        };
        if values[0] as u64 <= upto {
            kept.push(line);
            rows.push(values);
        }
    }
    let tmp = path.with_extension("csv.tmp");
    std::fs::write(&tmp, kept.join("\n") + "\n").map_err(io(&tmp))?;
    std::fs::rename(&tmp, &path).map_err(io(&path))?;
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_older_metrics_file_is_brought_up_to_date_on_resume() {
        let dir = std::env::temp_dir().join(format!("corvid-run-old-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let old = &METRIC_COLUMNS[..25];
        let row = |u: u32| {
            let mut v = vec![u.to_string()];
            v.extend((1..25).map(|i| format!("{i}.5")));
            v.join(",")
        };
        let text = format!("{}\n{}\n{}\n", old.join(","), row(1), row(2));
        std::fs::write(dir.join("metrics.csv"), text).unwrap();
        let rows = trim_metrics(&dir, 1).unwrap();
        assert_eq!(rows.len(), 1);
        assert_eq!(rows[0].len(), METRIC_COLUMNS.len());
        assert!(rows[0][25].is_nan() && rows[0][26].is_nan() && rows[0][24] == 24.5);
        let back = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
        let mut lines = back.lines();
        assert_eq!(lines.next().unwrap(), METRIC_COLUMNS.join(","));
        assert!(lines.next().unwrap().ends_with(",NaN,NaN"));
        assert!(lines.next().is_none());
        std::fs::write(dir.join("metrics.csv"), "update,something_else\n").unwrap();
        assert!(trim_metrics(&dir, 1).is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_resumed_run_writes_the_rows_an_unbroken_one_does() {
        let root = std::env::temp_dir().join(format!("corvid-run-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let cfg = TrainConfig {
            updates: 4,
            num_steps: 2,
            workers: vec!["T".into(), "I".into()],
            ..TrainConfig::default()
        };
        let (a, b) = (root.join("a"), root.join("b"));
        let mut unbroken = Run::create(&a, cfg.clone(), Overrides::default(), 2).unwrap();
        while !unbroken.is_done() {
            unbroken.step().unwrap();
        }
        let mut first = Run::create(&b, cfg.clone(), Overrides::default(), 2).unwrap();
        for _ in 0..3 {
            first.step().unwrap(); // update 3's row is written after the checkpoint of 2
        }
        drop(first);
        assert!(matches!(
            Run::create(&b, cfg.clone(), Overrides::default(), 2),
            Err(RunError::Folder(_))
        ));
        let mut resumed = Run::resume(&b, Overrides::default(), 2).unwrap();
        assert_eq!(resumed.updates_done(), 2);
        while !resumed.is_done() {
            resumed.step().unwrap();
        }
        let rows = |d: &Path| -> Vec<Vec<String>> {
            let wall = METRIC_COLUMNS
                .iter()
                .position(|c| *c == WALL_CLOCK_COLUMN)
                .unwrap();
            std::fs::read_to_string(d.join("metrics.csv"))
                .unwrap()
                .lines()
                .map(|l| {
                    let mut v: Vec<String> = l.split(',').map(str::to_string).collect();
                    v.remove(wall);
                    v
                })
                .collect()
        };
        assert_eq!(rows(&a).len(), 5);
        assert_eq!(rows(&a), rows(&b));
        let bad = parse_config("kfac_lr = -1.0", "<test>")
            .unwrap_err()
            .to_string();
        assert!(bad.contains("<test>") && bad.contains("kfac_lr"), "{bad}");
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn a_perception_pretraining_runs_once_and_its_checkpoint_holds_it() {
        let root = std::env::temp_dir().join(format!("corvid-run-pre-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let cfg = TrainConfig {
            updates: 2,
            num_steps: 2,
            workers: vec!["T".into(), "I".into()],
            learner: crate::trainer::Learner::A2c,
            aux_state_coef: 1.0,
            // DAgger with its dataset, as the shipped configs: the checkpoint at update 0
            // holds an empty dataset.
            dagger_imitation_coef: 1.0,
            dagger_replay_capacity: 100,
            perception_pretrain_steps: 6,
            perception_pretrain_episodes: 2,
            perception_pretrain_batch: 4,
            ..TrainConfig::default()
        };
        let fresh = Trainer::new(cfg.clone()).unwrap().net;
        let (a, b) = (root.join("a"), root.join("b"));
        let mut reports = Vec::new();
        let run = Run::create_with_progress(&a, cfg.clone(), Overrides::default(), 2, |r| {
            reports.push(r.step)
        })
        .unwrap();
        assert_eq!(reports, vec![0, 1, 2, 3, 4, 5, 6]);
        // The phase changed the trunk, and it is deterministic.
        assert_ne!(run.trainer.net.conv1.weight, fresh.conv1.weight);
        let again = Run::create(&b, cfg.clone(), Overrides::default(), 2).unwrap();
        assert_eq!(run.trainer.net.conv1.weight, again.trainer.net.conv1.weight);
        assert_eq!(run.trainer.norm, again.trainer.norm);
        // Its log, and the checkpoint at update 0 that a resumed run starts from.
        let csv = std::fs::read_to_string(a.join(PRETRAIN_CSV)).unwrap();
        assert_eq!(csv.lines().next().unwrap(), PRETRAIN_COLUMNS);
        assert_eq!(csv.lines().count(), 8);
        let resumed = Run::resume(&a, Overrides::default(), 2).unwrap();
        assert_eq!(resumed.updates_done(), 0);
        assert_eq!(
            resumed.trainer.net.conv1.weight,
            run.trainer.net.conv1.weight
        );
        assert_eq!(resumed.trainer.norm, run.trainer.norm);
        // ... and it goes on as the unbroken run does.
        let (mut unbroken, mut resumed) = (again, resumed);
        while !unbroken.is_done() {
            unbroken.step().unwrap();
            resumed.step().unwrap();
        }
        assert_eq!(
            unbroken.trainer.net.conv1.weight,
            resumed.trainer.net.conv1.weight
        );
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn a_perception_pretraining_goes_on_from_a_loaded_perceiver_only_when_asked() {
        let root = std::env::temp_dir().join(format!("corvid-run-prefrom-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let first = TrainConfig {
            updates: 1,
            num_steps: 2,
            workers: vec!["T".into()],
            learner: crate::trainer::Learner::A2c,
            aux_state_coef: 1.0,
            perception_pretrain_steps: 6,
            perception_pretrain_episodes: 2,
            perception_pretrain_batch: 4,
            ..TrainConfig::default()
        };
        let a = Run::create(&root.join("a"), first.clone(), Overrides::default(), 1).unwrap();
        let saved = root.join("a").display().to_string();
        let from_init = TrainConfig {
            init_checkpoint: Some(saved.clone()),
            perception_pretrain_from_init: true,
            ..first.clone()
        };
        // The phase starts from the loaded perceiver: its first held-out error is the one the
        // first fit ended with, and it fits on from there.
        let loaded = Trainer::new(from_init.clone()).unwrap();
        assert_eq!(loaded.net.conv1.weight, a.trainer.net.conv1.weight);
        let b = Run::create(&root.join("b"), from_init.clone(), Overrides::default(), 1).unwrap();
        let mse_column = PRETRAIN_COLUMNS
            .split(',')
            .position(|c| c == "held_out_mse")
            .unwrap();
        let mse = |dir: &str| -> Vec<String> {
            std::fs::read_to_string(root.join(dir).join(PRETRAIN_CSV))
                .unwrap()
                .lines()
                .skip(1)
                .map(|l| l.split(',').nth(mse_column).unwrap().to_string())
                .collect()
        };
        assert_eq!(mse("b").first(), mse("a").last());
        assert_ne!(b.trainer.net.conv1.weight, a.trainer.net.conv1.weight);
        // Refused: a loaded network without the option (it would be refitted silently), and
        // the option without a network to load or without the phase.
        let e = TrainConfig {
            perception_pretrain_from_init: false,
            ..from_init.clone()
        }
        .validate()
        .unwrap_err();
        assert!(e.contains("perception_pretrain_from_init"), "{e}");
        let e = TrainConfig {
            init_checkpoint: None,
            ..from_init.clone()
        }
        .validate()
        .unwrap_err();
        assert!(
            e.contains("perception_pretrain_from_init") && e.contains("init_checkpoint"),
            "{e}"
        );
        let e = TrainConfig {
            perception_pretrain_steps: 0,
            ..from_init.clone()
        }
        .validate()
        .unwrap_err();
        assert!(
            e.contains("_from_init") && e.contains("perception_pretrain_steps"),
            "{e}"
        );
        let _ = std::fs::remove_dir_all(&root);
    }
}
