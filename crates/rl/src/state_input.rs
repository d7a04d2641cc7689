//! What a state policy and the state critics read: the env's privileged state vector, with the
//! insertion's geometry appended when `state_insertion_features` is on, normalised.
//!
//! Why the features (issue 12, session 23): the grasp needs millimetres of the handle's
//! position *relative to the claws* and the gripper's heading *relative to the tool's axis*,
//! while the state vector gives both in the arena's frame (the tool's angle as cos, sin). A
//! 64 × 64 MLP fitted by plain regression to the stateless insertion's labels on a SAC
//! checkpoint's replay states reached a held-out error of 0.093 per action dimension from the
//! state vector (the checkpoint's own actor: 0.085; 256 × 256: 0.079) and 0.035 with these
//! features appended (256 × 256: 0.026): `crates/rl/examples/relabel_fit.rs`. The learned
//! policies stop 1–4 cm short of the handle with their mean action.

use std::borrow::Cow;

use corvid_env::STATE_DIM;

use crate::normalizer::RunningNorm;

/// Entries [`insertion_features`] appends.
pub const INSERTION_FEATURES: usize = 9;

/// Names of [`insertion_features`]' entries, in order, with their units.
pub const INSERTION_FEATURE_NAMES: [&str; INSERTION_FEATURES] = [
    "handle_along_tool_m",
    "handle_across_tool_m",
    "handle_along_gripper_m",
    "handle_across_gripper_m",
    "heading_error_cos",
    "heading_error_sin",
    "heading_error_rad",
    "handle_distance_m",
    "insertion_distance_m",
];

/// Width of the state input: the state vector, and the features if on.
pub fn input_dim(features: bool) -> usize {
    STATE_DIM + if features { INSERTION_FEATURES } else { 0 }
}

fn wrap(x: f32) -> f32 {
    let tau = std::f32::consts::TAU;
    (x + std::f32::consts::PI).rem_euclid(tau) - std::f32::consts::PI
}

/// The insertion's geometry in a raw state vector: the handle's point from the pinch point in
/// the tool's frame (along its axis, across it) and in the gripper's frame (along its heading,
/// across it), the gripper's heading less the tool's angle (cos, sin, and the angle wrapped to
/// ±π), the handle's distance from the pinch, and the insertion's distance
/// ([`corvid_env::state_obs::insertion_distance_of_state`]; NaN-free: a state where it is
/// undefined gives the handle's distance). Metres and radians.
pub fn insertion_features(v: &[f32; STATE_DIM]) -> [f32; INSERTION_FEATURES] {
    let (dx, dy) = (v[17] - v[8], v[18] - v[9]);
    let tool = v[13].atan2(v[12]);
    let grip = v[0] + v[1] + v[2];
    let (ct, st) = (tool.cos(), tool.sin());
    let (cg, sg) = (grip.cos(), grip.sin());
    let err = wrap(grip - tool);
    let distance = (dx * dx + dy * dy).sqrt();
    let insertion = corvid_env::state_obs::insertion_distance_of_state(v);
    [
        dx * ct + dy * st,
        -dx * st + dy * ct,
        dx * cg + dy * sg,
        -dx * sg + dy * cg,
        err.cos(),
        err.sin(),
        err,
        distance,
        if insertion.is_finite() {
            insertion
        } else {
            distance
        },
    ]
}

/// Rows of raw state vectors (`[n, STATE_DIM]`) as the state input's rows: themselves, or
/// each followed by its [`insertion_features`].
pub fn augment(raw: &[f32], features: bool) -> Cow<'_, [f32]> {
    debug_assert_eq!(raw.len() % STATE_DIM, 0, "rows of STATE_DIM"); // caller bug
    if !features {
        return Cow::Borrowed(raw);
    }
    let mut out = Vec::with_capacity(raw.len() / STATE_DIM * input_dim(true));
    for row in raw.chunks_exact(STATE_DIM) {
        let v: &[f32; STATE_DIM] = row.try_into().expect("a row of STATE_DIM");
        out.extend_from_slice(row);
        out.extend_from_slice(&insertion_features(v));
    }
    Cow::Owned(out)
}

/// The running normaliser of the state input. It takes raw state vectors and appends the
/// features itself, so that no caller can hand a state policy rows of the wrong width.
#[derive(Debug, Clone, PartialEq)]
pub struct StateNorm {
    /// Whether the input carries [`insertion_features`].
    pub features: bool,
    /// Statistics of the input's [`input_dim`] entries.
    pub norm: RunningNorm,
}

impl StateNorm {
    /// Fresh statistics (mean 0, variance 1).
    pub fn new(features: bool) -> StateNorm {
        StateNorm {
            features,
            norm: RunningNorm::new(input_dim(features)),
        }
    }

    /// The input's width.
    pub fn dim(&self) -> usize {
        input_dim(self.features)
    }

    /// Folds in rows of raw state vectors (`[n, STATE_DIM]`).
    pub fn update(&mut self, raw: &[f32]) {
        self.norm.update(&augment(raw, self.features));
    }

    /// Rows of raw state vectors (`[n, STATE_DIM]`) as normalised input rows (`[n, dim]`).
    pub fn normalize(&self, raw: &[f32]) -> Vec<f32> {
        self.norm.normalize(&augment(raw, self.features))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_features_read_the_handle_in_the_tools_and_the_grippers_frames() {
        let mut v = [0.0; STATE_DIM];
        // The gripper heads along +y (j1 = π/2, the rest 0), its pinch at (0.5, 0.5); the
        // tool's axis along +x; the handle 3 cm ahead of the pinch and 1 cm to its right.
        v[0] = std::f32::consts::FRAC_PI_2;
        (v[8], v[9]) = (0.5, 0.5);
        (v[12], v[13]) = (1.0, 0.0);
        (v[17], v[18]) = (0.51, 0.53);
        let f = insertion_features(&v);
        let close = |a: f32, b: f32| (a - b).abs() < 1e-6;
        assert!(close(f[0], 0.01) && close(f[1], 0.03), "tool frame {f:?}");
        assert!(
            close(f[2], 0.03) && close(f[3], -0.01),
            "gripper frame {f:?}"
        );
        assert!(close(f[4], 0.0) && close(f[5], 1.0), "heading error {f:?}");
        assert!(
            close(f[6], std::f32::consts::FRAC_PI_2),
            "heading error {f:?}"
        );
        assert!(close(f[7], (0.01f32.powi(2) + 0.03f32.powi(2)).sqrt()));
        assert!(f.iter().all(|x| x.is_finite()));
    }

    #[test]
    fn without_features_the_input_is_the_state_vector_and_with_them_each_row_grows() {
        let raw: Vec<f32> = (0..2 * STATE_DIM).map(|k| k as f32 * 0.01).collect();
        assert!(matches!(augment(&raw, false), Cow::Borrowed(_)));
        let wide = augment(&raw, true);
        assert_eq!(wide.len(), 2 * input_dim(true));
        let second = &wide[input_dim(true)..];
        assert_eq!(&second[..STATE_DIM], &raw[STATE_DIM..]);
        let v: &[f32; STATE_DIM] = raw[STATE_DIM..].try_into().unwrap();
        assert_eq!(&second[STATE_DIM..], &insertion_features(v));
        // Off, the normaliser is the plain one, bit for bit.
        let mut plain = RunningNorm::new(STATE_DIM);
        let mut wrapped = StateNorm::new(false);
        plain.update(&raw);
        wrapped.update(&raw);
        assert_eq!(plain.normalize(&raw), wrapped.normalize(&raw));
        let mut on = StateNorm::new(true);
        on.update(&raw);
        assert_eq!(on.normalize(&raw).len(), 2 * on.dim());
    }
}
