//! An imperfect perception's error on the privileged state vector ([`crate::state_obs`]): the
//! scene — where the tool and the object lie — seen only to within σ metres, as a pixel
//! policy's perception (2.5 cm pixels) would see it, while the arm's own entries stay exact (a
//! pixel policy reads them as proprioception).
//!
//! Two uses. A diagnostic of a state policy (`corvid eval --state-noise-m`): how well a
//! teacher does with its scene seen to σ bounds what a pixel student that imitates it can do.
//! And a training aid (`TrainConfig::actor_state_noise_m`): a state teacher whose actor reads
//! the scene through this error learns to act on what a student could see.
//!
//! The model: the tool's centre and its handle move by one offset, each axis N(0, σ²); the
//! tool turns (its cosine and sine, and the handle about the centre) by
//! N(0, (σ / [`STATE_NOISE_LEVER_M`])²) rad, the turn that moves a point that far from the
//! centre by σ; the object moves by its own offset. Speeds are left true.

use serde::Serialize;

use crate::rng::Rng;
use crate::state_obs::STATE_DIM;
use crate::EnvError;

/// The lever arm of [`StateNoise`]'s turn (m): about half the tool's handle-to-centre span.
pub const STATE_NOISE_LEVER_M: f32 = 0.1;

/// Width of a [`SceneError`] as a row ([`SceneError::to_row`]): the tool's offset (2), its
/// turn (1), the object's offset (2).
pub const SCENE_ERROR_DIM: usize = 5;

/// The size of the error and how often it is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StateNoise {
    /// σ (m).
    pub sigma_m: f32,
    /// Drawn afresh every step (a jitter) rather than once an episode (a bias, as a
    /// perception's systematic error on one scene).
    pub per_step: bool,
}

impl StateNoise {
    /// Checks σ: finite and ≥ 0.
    pub fn new(sigma_m: f32, per_step: bool) -> Result<StateNoise, EnvError> {
        if !(sigma_m.is_finite() && sigma_m >= 0.0) {
            return Err(EnvError::BadSetting(format!(
                "the state noise's σ must be a distance in metres (finite, ≥ 0), got {sigma_m}"
            )));
        }
        Ok(StateNoise { sigma_m, per_step })
    }

    /// A draw from `rng`.
    pub fn draw(&self, rng: &mut Rng) -> SceneError {
        let s = self.sigma_m;
        let mut n = || rng.standard_normal();
        SceneError {
            tool: [s * n(), s * n()],
            turn_rad: s / STATE_NOISE_LEVER_M * n(),
            object: [s * n(), s * n()],
        }
    }

    /// The once-an-episode error of the episode whose reset began from the generator
    /// `rng_at_reset` (`vec_env::EpisodeLog::rng_at_reset`): a function of the episode alone,
    /// so a restored run draws the same errors without storing them.
    pub fn for_episode(&self, rng_at_reset: &Rng) -> SceneError {
        let mut r = rng_at_reset.clone();
        let mut own = Rng::new(r.next_u64() ^ 0x5CE7_E0BB_2A41_9D03);
        self.draw(&mut own)
    }
}

/// One draw of [`StateNoise`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SceneError {
    /// The tool's offset (m).
    pub tool: [f32; 2],
    /// The tool's turn (rad).
    pub turn_rad: f32,
    /// The object's offset (m).
    pub object: [f32; 2],
}

impl SceneError {
    /// The state vector (`crate::state_obs::STATE_NAMES`' order) as this error shows it.
    pub fn apply(&self, v: &mut [f32]) {
        assert_eq!(v.len(), STATE_DIM, "a state vector is STATE_DIM wide"); // caller bug
        let (c, s) = (self.turn_rad.cos(), self.turn_rad.sin());
        let turn = |x: f32, y: f32| (c * x - s * y, s * x + c * y);
        let (tc, ts) = turn(v[12], v[13]);
        let (hx, hy) = turn(v[17] - v[10], v[18] - v[11]);
        v[12] = tc;
        v[13] = ts;
        v[17] = v[10] + hx + self.tool[0];
        v[18] = v[11] + hy + self.tool[1];
        v[10] += self.tool[0];
        v[11] += self.tool[1];
        v[23] += self.object[0];
        v[24] += self.object[1];
    }

    /// As a row of [`SCENE_ERROR_DIM`] numbers (for a replay buffer).
    pub fn to_row(&self) -> [f32; SCENE_ERROR_DIM] {
        [
            self.tool[0],
            self.tool[1],
            self.turn_rad,
            self.object[0],
            self.object[1],
        ]
    }

    /// From [`SceneError::to_row`]'s row.
    pub fn from_row(r: &[f32]) -> SceneError {
        SceneError {
            tool: [r[0], r[1]],
            turn_rad: r[2],
            object: [r[3], r[4]],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::state_obs::{state_vector, STATE_NAMES};
    use crate::{Env, ToolChoice, ToolKind};

    fn scene() -> [f32; STATE_DIM] {
        let mut env = Env::new(ToolChoice::Fixed(ToolKind::T));
        let (_, info) = env.reset(Some(3), None).unwrap();
        state_vector(&info)
    }

    #[test]
    fn the_error_moves_the_scene_rigidly_and_leaves_the_arm_and_the_speeds_alone() {
        let v = scene();
        let noise = StateNoise::new(0.02, false).unwrap();
        let mut rng = Rng::new(11);
        for _ in 0..20 {
            let e = noise.draw(&mut rng);
            let mut w = v;
            e.apply(&mut w);
            let arm_and_speeds = STATE_NAMES.iter().enumerate().filter(|(_, n)| {
                n.starts_with('j')
                    || n.contains("claw")
                    || n.contains("pinch")
                    || n.contains("_v")
                    || n.contains("rate")
                    || n.starts_with("tool_is")
            });
            for (i, name) in arm_and_speeds {
                assert_eq!(w[i], v[i], "{name} is not the scene's");
            }
            // The tool is moved as a rigid body: the handle keeps its distance from the centre,
            // and the angle stays a unit vector turned by the error's turn.
            let d = |a: &[f32]| (a[17] - a[10]).hypot(a[18] - a[11]);
            assert!((d(&w) - d(&v)).abs() < 1e-5);
            assert!((w[12].hypot(w[13]) - 1.0).abs() < 1e-5);
            let turned = w[13].atan2(w[12]) - v[13].atan2(v[12]);
            assert!(turned.sin().abs() - e.turn_rad.sin().abs() < 1e-4);
            assert!(((w[10] - v[10]) - e.tool[0]).abs() < 1e-6);
            assert!(((w[24] - v[24]) - e.object[1]).abs() < 1e-6);
            assert_eq!(SceneError::from_row(&e.to_row()), e);
        }
        // σ = 0 sees the true state.
        let mut w = v;
        StateNoise::new(0.0, false)
            .unwrap()
            .draw(&mut rng)
            .apply(&mut w);
        assert_eq!(w, v);
    }

    #[test]
    fn an_episodes_error_is_its_own_and_the_same_every_time_it_is_asked_for() {
        let noise = StateNoise::new(0.01, false).unwrap();
        let (a, b) = (Rng::new(5), Rng::new(6));
        assert_eq!(noise.for_episode(&a), noise.for_episode(&a.clone()));
        assert_ne!(noise.for_episode(&a), noise.for_episode(&b));
        // Its size is σ's: over many episodes the offsets' spread is close to σ.
        let sd = {
            let xs: Vec<f32> = (0..4000)
                .map(|k| noise.for_episode(&Rng::new(k)).tool[0])
                .collect();
            (xs.iter().map(|x| x * x).sum::<f32>() / xs.len() as f32).sqrt()
        };
        assert!((sd - 0.01).abs() < 0.001, "spread {sd}");
    }

    #[test]
    fn a_noise_that_is_not_a_distance_is_refused() {
        for bad in [-0.01, f32::NAN, f32::INFINITY] {
            let e = StateNoise::new(bad, false).unwrap_err().to_string();
            assert!(e.contains("σ"), "{e}");
        }
    }
}
