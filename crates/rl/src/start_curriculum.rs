//! The start-pose curriculum: a training aid, off unless the config turns it on, not the
//! paper's. It gives start states, never actions.
//!
//! The near-handle start (`StartSettings::arm_behind_handle_m`: the open gripper aligned with
//! the handle, a few centimetres behind it) is one the paper's exploration finds the grasp from
//! (`corvid probe grasp --arm-behind-handle 0.06`: 2.5 % of i.i.d. N(0, 1) episodes); v0's
//! upright start is not (0 %). `StartSettings::arm_upright_blend` is a path of start poses
//! between them, joint by joint. This schedule walks it: a share `1 − reset_share` of the
//! episodes starts at the current rung, blend `b` of the way to upright, the rest from the
//! run's own start (v0's upright arm). When the rung's episodes reach `advance_threshold` (of
//! grasps or of successes, `measure`) over a window of `window_episodes`, the rung moves
//! `blend_step` towards upright; below `retreat_threshold` it moves back (never before its
//! first rung). Past the last rung (blend 1, the upright pose with the near-handle start's
//! placements) only the run's own start remains. Only episodes that started at the current
//! rung count: one begun at the previous rung and finished after a move is not this rung's.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use corvid_env::start::StartSettings;
use corvid_env::vec_env::StartMix;

/// What a rung's episodes are judged on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StartMeasure {
    /// The tool grasped (req2) at some step of the episode.
    #[default]
    Grasp,
    /// The episode succeeded (the object in the strip).
    Success,
}

/// The schedule's settings (from the training config's `start_curriculum_*` fields).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StartCurriculumConfig {
    /// The first rung's blend towards upright (the config's `start_arm_upright_blend`, 0 if
    /// absent).
    pub first_blend: f32,
    /// How far a move goes, in (0, 1].
    pub blend_step: f32,
    /// Episodes of the current rung the rate is measured over.
    pub window_episodes: u32,
    /// Rate over the window that moves the rung towards upright.
    pub advance_threshold: f32,
    /// Rate over the window below which the rung moves back.
    pub retreat_threshold: f32,
    /// Share of episodes that always start from the run's own start.
    pub reset_share: f32,
    /// What the rate counts.
    pub measure: StartMeasure,
}

impl StartCurriculumConfig {
    /// Checks the values; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.blend_step > 0.0 && self.blend_step <= 1.0) {
            return Err(format!(
                "start_curriculum_blend_step must be in (0, 1], got {}",
                self.blend_step
            ));
        }
        if !(0.0..=1.0).contains(&self.first_blend) {
            return Err(format!(
                "start_arm_upright_blend (the first rung) must be in [0, 1], got {}",
                self.first_blend
            ));
        }
        if self.window_episodes == 0 {
            return Err("start_curriculum_window_episodes must be at least 1".into());
        }
        if !(0.0..1.0).contains(&self.reset_share) {
            return Err(format!(
                "start_curriculum_reset_share must be in [0, 1) (the rungs need episodes), got {}",
                self.reset_share
            ));
        }
        if !(0.0..=1.0).contains(&self.advance_threshold)
            || !(0.0..=1.0).contains(&self.retreat_threshold)
            || self.retreat_threshold >= self.advance_threshold
        {
            return Err(format!(
                "start curriculum thresholds must satisfy 0 ≤ retreat ({}) < advance ({}) ≤ 1",
                self.retreat_threshold, self.advance_threshold
            ));
        }
        Ok(())
    }
}

/// Where the schedule stands (checkpointed with the trainer).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StartCurriculum {
    /// Its settings.
    pub config: StartCurriculumConfig,
    /// The current rung's index: 0 is `first_blend`, each one `blend_step` further, the last
    /// one upright (absent in checkpoints of session 32: recovered from `blend` on load).
    #[serde(default = "unknown_rung")]
    pub rung: u32,
    /// The current rung: the start pose this fraction of the way to upright
    /// (`blend_at(rung)`, computed from the index so that steps do not accumulate rounding).
    pub blend: f32,
    /// Outcomes (by `measure`) of the current rung's latest episodes, oldest first.
    pub outcomes: VecDeque<bool>,
    /// The last phase: every episode from the run's own start.
    pub reset_only: bool,
    /// How many times the rung has moved: an episode counts for the rung only if it started
    /// after the latest move (a rung left and come back to is judged afresh). Absent in
    /// checkpoints of session 32: 0.
    #[serde(default)]
    pub moves: u64,
}

fn unknown_rung() -> u32 {
    u32::MAX
}

impl StartCurriculum {
    /// A schedule at its first rung.
    pub fn new(config: StartCurriculumConfig) -> StartCurriculum {
        StartCurriculum {
            config,
            rung: 0,
            blend: config.first_blend,
            outcomes: VecDeque::new(),
            reset_only: false,
            moves: 0,
        }
    }

    /// The index of the last rung, the upright pose (blend 1).
    pub fn last_rung(&self) -> u32 {
        let c = self.config;
        // The tolerance keeps e.g. (1 − 0) / 0.02 = 50 from rounding up to 51.
        ((1.0 - f64::from(c.first_blend)) / f64::from(c.blend_step) - 1e-4)
            .ceil()
            .max(0.0) as u32
    }

    /// The blend of rung `r`.
    pub fn blend_at(&self, r: u32) -> f32 {
        if r >= self.last_rung() {
            1.0
        } else {
            let b = f64::from(self.config.first_blend)
                + f64::from(r) * f64::from(self.config.blend_step);
            // To a millionth: the config's decimal steps (0.02) give their decimal rungs (0.1),
            // not the f32 neighbour that 5 × 0.02f32 ties between.
            ((b * 1e6).round() / 1e6) as f32
        }
    }

    /// After loading a checkpoint written before `rung` existed: the index nearest its blend,
    /// and the blend recomputed from it.
    pub fn recover_rung(&mut self) {
        if self.rung == u32::MAX {
            let c = self.config;
            let r = ((f64::from(self.blend) - f64::from(c.first_blend)) / f64::from(c.blend_step))
                .round()
                .max(0.0) as u32;
            self.rung = r.min(self.last_rung());
            self.blend = self.blend_at(self.rung);
        }
    }

    /// The envs' start mix for the current rung: `variant` (the run's near-handle settings)
    /// blended to the rung, beside `base` (the run's own start).
    pub fn mix(&self, base: StartSettings, variant: StartSettings) -> StartMix {
        StartMix {
            base,
            variant: StartSettings {
                arm_upright_blend: Some(self.blend),
                ..variant
            },
            variant_share: if self.reset_only {
                0.0
            } else {
                1.0 - self.config.reset_share
            },
        }
    }

    /// The rung's rate over its window (NaN until the window is full).
    pub fn window_rate(&self) -> f32 {
        if self.outcomes.len() < self.config.window_episodes as usize {
            return f32::NAN;
        }
        self.outcomes.iter().filter(|s| **s).count() as f32 / self.outcomes.len() as f32
    }

    /// Whether an episode that started when the rung had moved `moves` times belongs to the
    /// current rung.
    pub fn is_current(&self, moves: u64) -> bool {
        !self.reset_only && moves == self.moves
    }

    /// Folds in a finished episode of the current rung (`grasped`, `success`); returns whether
    /// the rung moved.
    pub fn record(&mut self, grasped: bool, success: bool) -> bool {
        if self.reset_only {
            return false;
        }
        self.outcomes.push_back(match self.config.measure {
            StartMeasure::Grasp => grasped,
            StartMeasure::Success => success,
        });
        while self.outcomes.len() > self.config.window_episodes as usize {
            self.outcomes.pop_front();
        }
        let rate = self.window_rate();
        if rate.is_nan() {
            return false;
        }
        let c = self.config;
        if rate >= c.advance_threshold {
            if self.rung >= self.last_rung() {
                self.reset_only = true;
            } else {
                self.rung += 1;
            }
        } else if rate < c.retreat_threshold && self.rung > 0 {
            self.rung -= 1;
        } else {
            return false;
        }
        self.blend = self.blend_at(self.rung);
        self.moves += 1;
        // A new rung is judged on its own episodes.
        self.outcomes.clear();
        true
    }

    /// The position for `metrics.csv`'s `start_blend`: the rung, or 1 + `blend_step` once only
    /// the run's own start remains.
    pub fn position(&self) -> f32 {
        if self.reset_only {
            1.0 + self.config.blend_step
        } else {
            self.blend
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config() -> StartCurriculumConfig {
        StartCurriculumConfig {
            first_blend: 0.0,
            blend_step: 0.5,
            window_episodes: 4,
            advance_threshold: 0.5,
            retreat_threshold: 0.25,
            reset_share: 0.25,
            measure: StartMeasure::Grasp,
        }
    }

    fn feed(c: &mut StartCurriculum, grasps: &[bool]) -> bool {
        let mut moved = false;
        for &g in grasps {
            moved |= c.record(g, false);
        }
        moved
    }

    #[test]
    fn it_advances_to_upright_and_then_to_the_reset_alone() {
        let mut c = StartCurriculum::new(config());
        assert!(config().validate().is_ok());
        // Not before the window is full.
        assert!(!feed(&mut c, &[true, true, true]));
        assert_eq!(c.blend, 0.0);
        assert!(feed(&mut c, &[true]));
        assert_eq!(c.blend, 0.5);
        assert!(
            c.outcomes.is_empty(),
            "a new rung is judged on its own episodes"
        );
        feed(&mut c, &[true, false, true, false]);
        assert_eq!(c.blend, 1.0);
        assert_eq!(
            c.mix(StartSettings::V0, StartSettings::V0).variant_share,
            0.75
        );
        feed(&mut c, &[true, true, false, false]);
        assert!(c.reset_only);
        assert_eq!(c.position(), 1.5);
        let mix = c.mix(StartSettings::V0, StartSettings::V0);
        assert_eq!(mix.variant_share, 0.0, "the last phase is the reset alone");
        assert!(!c.record(true, true) && !c.is_current(c.moves));
    }

    #[test]
    fn it_retreats_when_the_rate_collapses_but_never_before_its_first_rung() {
        let mut c = StartCurriculum::new(StartCurriculumConfig {
            first_blend: 0.25,
            ..config()
        });
        // At the first rung a collapse holds it there.
        assert!(!feed(&mut c, &[false; 8]));
        assert_eq!(c.blend, 0.25);
        // Two grasps fill the window to 2 of 4: the rung moves on the second.
        assert!(feed(&mut c, &[true; 2]));
        assert_eq!(c.blend, 0.75);
        // Between the thresholds it holds; below the lower one it moves back.
        assert!(!feed(&mut c, &[true, false, false, false]));
        assert_eq!(c.blend, 0.75);
        assert!(feed(&mut c, &[false; 4]));
        assert_eq!(c.blend, 0.25);
    }

    #[test]
    fn success_is_measured_when_asked_and_the_rung_is_in_the_mix() {
        let mut c = StartCurriculum::new(StartCurriculumConfig {
            measure: StartMeasure::Success,
            ..config()
        });
        // Grasps without success do not move it.
        for _ in 0..4 {
            c.record(true, false);
        }
        assert_eq!(c.blend, 0.0);
        for _ in 0..4 {
            c.record(true, true);
        }
        assert_eq!(c.blend, 0.5);
        let near = StartSettings {
            arm_behind_handle_m: Some(0.06),
            ..StartSettings::V0
        };
        let mix = c.mix(StartSettings::V0, near);
        assert_eq!(mix.variant.arm_upright_blend, Some(0.5));
        assert_eq!(mix.variant.arm_behind_handle_m, Some(0.06));
        assert!(mix.validate().is_ok());
    }

    #[test]
    fn bad_settings_are_refused_by_name() {
        for (bad, name) in [
            (
                StartCurriculumConfig {
                    blend_step: 0.0,
                    ..config()
                },
                "start_curriculum_blend_step",
            ),
            (
                StartCurriculumConfig {
                    reset_share: 1.0,
                    ..config()
                },
                "start_curriculum_reset_share",
            ),
            (
                StartCurriculumConfig {
                    retreat_threshold: 0.6,
                    ..config()
                },
                "thresholds",
            ),
            (
                StartCurriculumConfig {
                    window_episodes: 0,
                    ..config()
                },
                "start_curriculum_window_episodes",
            ),
        ] {
            let err = bad.validate().unwrap_err();
            assert!(err.contains(name), "{err}");
        }
    }

    #[test]
    fn rungs_of_a_fiftieth_reach_upright_exactly_and_old_episodes_do_not_count() {
        let mut c = StartCurriculum::new(StartCurriculumConfig {
            blend_step: 0.02,
            window_episodes: 1,
            advance_threshold: 0.5,
            retreat_threshold: 0.0,
            ..config()
        });
        assert_eq!(c.last_rung(), 50);
        let started_at_first = c.moves;
        assert!(c.is_current(started_at_first));
        for k in 1..=50u32 {
            assert!(c.record(true, false));
            assert_eq!(c.rung, k);
        }
        // Fifty steps of 0.02 added in f32 would end at 0.99999958, one rung short.
        assert_eq!(c.blend, 1.0);
        assert_eq!(c.blend_at(5), 0.1);
        assert!(
            !c.is_current(started_at_first),
            "an episode of an earlier rung"
        );
        assert!(c.record(true, false) && c.reset_only);
        // A checkpoint from before the index: the rung is recovered from the blend.
        let mut old = StartCurriculum::new(StartCurriculumConfig {
            blend_step: 0.02,
            ..config()
        });
        old.rung = u32::MAX;
        old.blend = 0.099999994;
        old.recover_rung();
        assert_eq!((old.rung, old.blend), (5, 0.1));
    }
}
