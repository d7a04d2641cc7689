//! The reverse curriculum over the expert's whole successful episode (Florensa et al. 2017,
//! "reverse curriculum generation"; Salimans & Chen 2018): a training aid, off unless the config
//! turns it on, not the paper's.
//!
//! An expert-start episode begins at the expert's state k steps before the expert's own success
//! (`vec_env::StartAnchor::Success`), with k drawn from a window `[k − width, k]` around the
//! frontier `k`. The frontier starts near the end (the drag) and moves back along the episode
//! (the sweep, the turn, the grasp, the approach, the reset) each time the success rate of the
//! last `window_episodes` expert-start episodes reaches `advance_threshold`, and forward again
//! when it falls below `retreat_threshold` (never below its start). A share `reset_share` of the
//! episodes always starts from the reset; once the frontier passes `max_k` (the expert's
//! episodes are shorter than that), the last phase is the reset alone. With
//! `graduation_reset_success` above 0 it graduates only when the episodes started from the
//! reset also succeed that often (over their own window): the frontier's success is averaged
//! over every rewind in `[k − width, k]`, and the easy ones near the end can carry it past
//! `max_k` while the reset itself is still unsolved (`results/state_teacher_sac_demos_kw01_seed1`).

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use corvid_env::vec_env::{ExpertStarts, StartAnchor};

/// The schedule's settings (from the training config's `curriculum_*` fields).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CurriculumConfig {
    /// The first frontier: steps before the expert's success.
    pub start_k: u32,
    /// Steps the frontier moves on an advance (and back on a retreat).
    pub step_k: u32,
    /// Width of the window of rewinds below the frontier.
    pub width: u32,
    /// Expert-start episodes the success rate is measured over.
    pub window_episodes: u32,
    /// Success rate over the window that moves the frontier back.
    pub advance_threshold: f32,
    /// Success rate over the window below which the frontier moves forward again.
    pub retreat_threshold: f32,
    /// Share of episodes that always start from the reset.
    pub reset_share: f32,
    /// Frontier past which only the reset remains (longer than any expert episode).
    pub max_k: u32,
    /// Share of the expert starts that are pre-grasp hand-overs instead (0 = none; absent in
    /// older checkpoints); they do not count towards the frontier.
    #[serde(default)]
    pub grasp_share: f32,
    /// Their largest rewind before the expert's closing step.
    #[serde(default)]
    pub grasp_max_rewind: u32,
    /// Success rate over the last `window_episodes` reset-start episodes needed to enter the
    /// reset-only phase (0 = none, as before; absent in older checkpoints): until then the
    /// frontier holds where one more step would pass `max_k`.
    #[serde(default)]
    pub graduation_reset_success: f32,
}

impl CurriculumConfig {
    /// Checks the values; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        if self.step_k == 0 || self.window_episodes == 0 || self.start_k == 0 {
            return Err(
                "curriculum_start_k, curriculum_step_k and curriculum_window_episodes must be at least 1"
                    .into(),
            );
        }
        if !(0.0..=1.0).contains(&self.reset_share) {
            return Err(format!(
                "curriculum_reset_share must be in [0, 1], got {}",
                self.reset_share
            ));
        }
        if !(0.0..=1.0).contains(&self.advance_threshold)
            || !(0.0..=1.0).contains(&self.retreat_threshold)
            || self.retreat_threshold >= self.advance_threshold
        {
            return Err(format!(
                "curriculum thresholds must satisfy 0 ≤ retreat ({}) < advance ({}) ≤ 1",
                self.retreat_threshold, self.advance_threshold
            ));
        }
        if !(0.0..1.0).contains(&self.grasp_share) {
            return Err(format!(
                "curriculum_grasp_share must be in [0, 1) (the frontier needs success-anchored starts), got {}",
                self.grasp_share
            ));
        }
        if !(0.0..=1.0).contains(&self.graduation_reset_success) {
            return Err(format!(
                "curriculum_graduation_reset_success must be in [0, 1] (0 = off), got {}",
                self.graduation_reset_success
            ));
        }
        if self.graduation_reset_success > 0.0 && self.reset_share == 0.0 {
            return Err("curriculum_graduation_reset_success reads the episodes started from the reset: set curriculum_reset_share > 0".into());
        }
        if self.max_k < self.start_k {
            return Err(format!(
                "curriculum_max_k {} is below curriculum_start_k {}",
                self.max_k, self.start_k
            ));
        }
        Ok(())
    }
}

/// Where the schedule stands (checkpointed with the trainer).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Curriculum {
    /// Its settings.
    pub config: CurriculumConfig,
    /// The frontier: expert-start episodes begin up to this many steps before the success.
    pub k: u32,
    /// Outcomes (success) of the latest expert-start episodes, oldest first.
    pub outcomes: VecDeque<bool>,
    /// The last phase: every episode from the reset.
    pub reset_only: bool,
    /// Outcomes (success) of the latest reset-start episodes, oldest first (for
    /// `graduation_reset_success`; absent in older checkpoints).
    #[serde(default)]
    pub reset_outcomes: VecDeque<bool>,
}

impl Curriculum {
    /// A schedule at its first frontier.
    pub fn new(config: CurriculumConfig) -> Curriculum {
        Curriculum {
            config,
            k: config.start_k,
            outcomes: VecDeque::new(),
            reset_only: false,
            reset_outcomes: VecDeque::new(),
        }
    }

    /// The envs' expert-start setting for the current frontier.
    pub fn expert_starts(&self) -> ExpertStarts {
        ExpertStarts {
            probability: if self.reset_only {
                0.0
            } else {
                1.0 - self.config.reset_share
            },
            max_rewind_steps: self.k,
            min_rewind_steps: self.k.saturating_sub(self.config.width).max(1),
            anchor: StartAnchor::Success,
            grasp_share: self.config.grasp_share,
            grasp_max_rewind_steps: self.config.grasp_max_rewind,
        }
    }

    /// The success rate over the window (NaN until it is full).
    pub fn window_success_rate(&self) -> f32 {
        if self.outcomes.len() < self.config.window_episodes as usize {
            return f32::NAN;
        }
        self.outcomes.iter().filter(|s| **s).count() as f32 / self.outcomes.len() as f32
    }

    /// The success rate over the last `window_episodes` reset-start episodes (NaN until the
    /// window is full).
    pub fn reset_success_rate(&self) -> f32 {
        if self.reset_outcomes.len() < self.config.window_episodes as usize {
            return f32::NAN;
        }
        self.reset_outcomes.iter().filter(|s| **s).count() as f32 / self.reset_outcomes.len() as f32
    }

    /// Folds in a finished episode that started from the reset (for the graduation gate).
    pub fn record_reset(&mut self, success: bool) {
        if self.reset_only {
            return;
        }
        self.reset_outcomes.push_back(success);
        while self.reset_outcomes.len() > self.config.window_episodes as usize {
            self.reset_outcomes.pop_front();
        }
    }

    /// Whether the reset's own success lets the schedule graduate to the reset alone.
    fn may_graduate(&self) -> bool {
        let need = self.config.graduation_reset_success;
        need <= 0.0 || self.reset_success_rate() >= need
    }

    /// Folds in a finished expert-start episode; returns whether the frontier moved.
    pub fn record(&mut self, success: bool) -> bool {
        if self.reset_only {
            return false;
        }
        self.outcomes.push_back(success);
        while self.outcomes.len() > self.config.window_episodes as usize {
            self.outcomes.pop_front();
        }
        let rate = self.window_success_rate();
        if rate.is_nan() {
            return false;
        }
        let c = self.config;
        if rate >= c.advance_threshold {
            if self.k + c.step_k > c.max_k && !self.may_graduate() {
                // The frontier is at the end of the expert's episodes, but the reset itself
                // is not yet solved: hold, and judge a fresh window.
                self.outcomes.clear();
                return false;
            }
            self.k += c.step_k;
            if self.k > c.max_k {
                self.reset_only = true;
            }
        } else if rate < c.retreat_threshold && self.k > c.start_k {
            self.k = self.k.saturating_sub(c.step_k).max(c.start_k);
        } else {
            return false;
        }
        // A new frontier is judged on its own episodes.
        self.outcomes.clear();
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config() -> CurriculumConfig {
        CurriculumConfig {
            start_k: 20,
            step_k: 20,
            width: 30,
            window_episodes: 10,
            advance_threshold: 0.6,
            retreat_threshold: 0.2,
            reset_share: 0.25,
            max_k: 60,
            grasp_share: 0.0,
            grasp_max_rewind: 20,
            graduation_reset_success: 0.0,
        }
    }

    #[test]
    fn the_graduation_gate_holds_the_frontier_until_the_reset_succeeds() {
        let mut c = Curriculum::new(CurriculumConfig {
            graduation_reset_success: 0.5,
            ..config()
        });
        assert!(c.validate_ok());
        let all_succeed = |c: &mut Curriculum| {
            for _ in 0..10 {
                c.record(true);
            }
        };
        // Up to max_k it advances as before.
        all_succeed(&mut c);
        all_succeed(&mut c);
        assert_eq!(c.k, 60);
        // Past it only once the reset succeeds half the time over a full window.
        for _ in 0..4 {
            all_succeed(&mut c);
        }
        assert_eq!((c.k, c.reset_only), (60, false));
        assert!(c.reset_success_rate().is_nan());
        for i in 0..10 {
            c.record_reset(i >= 6);
        }
        assert_eq!(c.reset_success_rate(), 0.4);
        all_succeed(&mut c);
        assert_eq!(
            (c.k, c.reset_only),
            (60, false),
            "4 of 10 from the reset: hold"
        );
        c.record_reset(true);
        assert_eq!(
            c.reset_success_rate(),
            0.5,
            "the oldest fell out of the window"
        );
        all_succeed(&mut c);
        assert_eq!((c.k, c.reset_only), (80, true));
        // A collapse of the expert starts still retreats while it holds.
        let mut d = Curriculum::new(CurriculumConfig {
            graduation_reset_success: 0.5,
            ..config()
        });
        all_succeed(&mut d);
        all_succeed(&mut d);
        for _ in 0..10 {
            d.record(false);
        }
        assert_eq!(d.k, 40);
        // An older checkpoint's curriculum has neither field: the gate is off.
        let mut json: serde_json::Value = serde_json::to_value(Curriculum::new(config())).unwrap();
        json.as_object_mut().unwrap().remove("reset_outcomes");
        json["config"]
            .as_object_mut()
            .unwrap()
            .remove("graduation_reset_success");
        let old: Curriculum = serde_json::from_value(json).unwrap();
        assert_eq!(old, Curriculum::new(config()));
    }

    #[test]
    fn advances_retreats_keeps_the_reset_floor_and_ends_on_the_reset() {
        let mut c = Curriculum::new(config());
        assert!(c.validate_ok());
        let s = c.expert_starts();
        assert_eq!((s.min_rewind_steps, s.max_rewind_steps), (1, 20));
        assert_eq!(s.probability, 0.75, "a quarter always from the reset");
        assert_eq!(s.anchor, StartAnchor::Success);
        // Not judged before the window is full.
        for _ in 0..9 {
            assert!(!c.record(true));
        }
        assert!(c.record(true), "10 of 10 ≥ 0.6: advance");
        assert_eq!(c.k, 40);
        assert_eq!(c.expert_starts().min_rewind_steps, 10);
        // A collapse retreats, but never below the start.
        for _ in 0..9 {
            c.record(false);
        }
        assert!(c.record(false));
        assert_eq!(c.k, 20);
        for _ in 0..10 {
            c.record(false);
        }
        assert_eq!(c.k, 20, "the frontier never moves below its start");
        // Between the thresholds it holds.
        for i in 0..10 {
            c.record(i % 2 == 0);
        }
        assert_eq!(c.k, 20);
        // Past max_k: the reset alone.
        for _ in 0..3 {
            for _ in 0..10 {
                c.record(true);
            }
        }
        assert_eq!(c.k, 80);
        assert!(c.reset_only && c.expert_starts().probability == 0.0);
        assert!(!c.record(true), "the last phase is final");
        // Serialisable for checkpoints.
        let back: Curriculum = serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn bad_settings_are_named() {
        let bad = CurriculumConfig {
            retreat_threshold: 0.7,
            ..config()
        };
        assert!(bad.validate().unwrap_err().contains("retreat"));
        let bad = CurriculumConfig {
            reset_share: 1.5,
            ..config()
        };
        assert!(bad
            .validate()
            .unwrap_err()
            .contains("curriculum_reset_share"));
        for share in [-0.1, 1.0] {
            let bad = CurriculumConfig {
                grasp_share: share,
                ..config()
            };
            assert!(bad
                .validate()
                .unwrap_err()
                .contains("curriculum_grasp_share"));
        }
        for need in [-0.1, 1.5, f32::NAN] {
            let bad = CurriculumConfig {
                graduation_reset_success: need,
                ..config()
            };
            assert!(bad
                .validate()
                .unwrap_err()
                .contains("curriculum_graduation_reset_success"));
        }
        let no_resets = CurriculumConfig {
            graduation_reset_success: 0.3,
            reset_share: 0.0,
            ..config()
        };
        assert!(no_resets
            .validate()
            .unwrap_err()
            .contains("curriculum_reset_share"));
        let grasp = CurriculumConfig {
            grasp_share: 0.3,
            ..config()
        };
        assert!(grasp.validate().is_ok());
        let starts = Curriculum::new(grasp).expert_starts();
        assert_eq!(
            (starts.grasp_share, starts.grasp_max_rewind_steps),
            (0.3, 20)
        );
    }

    impl Curriculum {
        fn validate_ok(&self) -> bool {
            self.config.validate().is_ok()
        }
    }
}
