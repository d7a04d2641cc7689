//! Privileged state observations (`ObsMode::State`): what the simulator knows and the pixels only
//! show, as one flat vector with named entries and units. For training aids that a pixel policy
//! does not get at test time (an asymmetric critic, a state-based teacher), and for learners that
//! cannot read pixels (RLlib's MLPs, probes), as ManiSkill's and dm_control's state modes offer.
//!
//! Frames: the arena's (x right, y up, metres, origin at its bottom-left corner); angles in
//! radians. The tool's angle is given as its cosine and sine, so the vector has no wrap-around.

use serde::{Deserialize, Serialize};

use crate::env::Info;
use crate::tool::ToolKind;

/// What an observation carries besides its proprioception.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ObsMode {
    /// The paper's: the 55×48 RGB image (and the state vector, which costs nothing).
    #[default]
    Pixels,
    /// The state vector only: the image is not rendered (`Observation::pixels` is empty), which
    /// halves the cost of a step.
    State,
}

impl ObsMode {
    /// Parses `pixels` or `state`.
    pub fn parse(name: &str) -> Result<ObsMode, crate::EnvError> {
        match name {
            "pixels" => Ok(ObsMode::Pixels),
            "state" => Ok(ObsMode::State),
            other => Err(crate::EnvError::BadSetting(format!(
                "obs mode must be \"pixels\" or \"state\", got {other:?}"
            ))),
        }
    }
}

/// Length of the state vector.
pub const STATE_DIM: usize = 27;

/// The state vector's entries, in order, with their units.
pub const STATE_NAMES: [&str; STATE_DIM] = [
    "j1_rad",
    "j2_rad",
    "j3_rad",
    "claw_opening_m",
    "j1_rate_rad_s",
    "j2_rate_rad_s",
    "j3_rate_rad_s",
    "claw_opening_rate_m_s",
    "pinch_x_m",
    "pinch_y_m",
    "tool_x_m",
    "tool_y_m",
    "tool_cos",
    "tool_sin",
    "tool_vx_m_s",
    "tool_vy_m_s",
    "tool_rate_rad_s",
    "handle_x_m",
    "handle_y_m",
    "tool_is_T",
    "tool_is_L_left",
    "tool_is_L_right",
    "tool_is_I",
    "object_x_m",
    "object_y_m",
    "object_vx_m_s",
    "object_vy_m_s",
];

/// Lower bounds of the state vector (the observation space): the proprioception's, and for the
/// rest bounds no scene of this arena reaches — positions within 10 m of the arena's corner,
/// speeds of 100 m/s, spins of 1,000 rad/s (m, rad, s).
pub const STATE_LOW: [f32; STATE_DIM] = bounds(-1.0);
/// Upper bounds of the state vector; see [`STATE_LOW`].
pub const STATE_HIGH: [f32; STATE_DIM] = bounds(1.0);

const fn bounds(sign: f32) -> [f32; STATE_DIM] {
    let (lo, hi) = (crate::env::PROPRIO_LOW, crate::env::PROPRIO_HIGH);
    let mut b = [0.0; STATE_DIM];
    let mut i = 0;
    while i < 8 {
        b[i] = if sign < 0.0 { lo[i] } else { hi[i] };
        i += 1;
    }
    let pos = 10.0 * sign;
    let (speed, spin, unit) = (100.0 * sign, 1000.0 * sign, sign);
    // pinch, tool origin, cos/sin, tool velocity and spin, handle, kind, object, object velocity
    let rest = [
        pos, pos, pos, pos, unit, unit, speed, speed, spin, pos, pos, 0.0, 0.0, 0.0, 0.0, pos, pos,
        speed, speed,
    ];
    let mut j = 0;
    while j < rest.len() {
        b[8 + j] = rest[j];
        j += 1;
    }
    if sign > 0.0 {
        let mut k = 19;
        while k < 23 {
            b[k] = 1.0;
            k += 1;
        }
    }
    b
}

/// [`crate::task::insertion_distance`] read from a state vector (the pinch, the handle, the
/// joints' sum as the gripper's heading and the tool's angle from its cosine and sine), so a
/// learner can score any state it stored.
pub fn insertion_distance_of_state(v: &[f32; STATE_DIM]) -> f32 {
    crate::task::insertion_distance_at(
        [v[8], v[9]],
        [v[17], v[18]],
        v[0] + v[1] + v[2],
        v[13].atan2(v[12]),
    )
}

/// The state vector of a step's info: the joints and claw (as in the proprioception), the
/// gripper's pinch point, the tool's frame origin, angle (cos, sin), velocity and angular rate,
/// the handle's point (req1's target), the tool's kind one-hot (all zero for a custom shape), and
/// the object's centre and velocity.
pub fn state_vector(info: &Info) -> [f32; STATE_DIM] {
    let s = &info.state;
    let p = &info.points;
    let kind = |k: ToolKind| if info.tool == Some(k) { 1.0 } else { 0.0 };
    let mut v = [0.0; STATE_DIM];
    // The joints and the claw first, exactly as in the proprioception.
    v[..crate::env::PROPRIO_DIM].copy_from_slice(&crate::env::proprio(s));
    let rest = [
        p.gripper[0],
        p.gripper[1],
        s.tool_pose[0],
        s.tool_pose[1],
        s.tool_pose[2].cos(),
        s.tool_pose[2].sin(),
        s.tool_velocity[0],
        s.tool_velocity[1],
        s.tool_velocity[2],
        p.handle[0],
        p.handle[1],
        kind(ToolKind::T),
        kind(ToolKind::LLeft),
        kind(ToolKind::LRight),
        kind(ToolKind::I),
        s.object_position[0],
        s.object_position[1],
        s.object_velocity[0],
        s.object_velocity[1],
    ];
    v[crate::env::PROPRIO_DIM..].copy_from_slice(&rest);
    v
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::{Env, ToolChoice};

    #[test]
    fn the_state_vector_reads_the_info_and_the_state_mode_skips_only_the_image() {
        let mut pixels = Env::new(ToolChoice::Fixed(ToolKind::LLeft));
        let mut state = Env::new(ToolChoice::Fixed(ToolKind::LLeft));
        state.set_obs_mode(ObsMode::State);
        let (op, ip) = pixels.reset(Some(7), None).unwrap();
        let (os, is) = state.reset(Some(7), None).unwrap();
        assert_eq!(op.pixels.len(), crate::env::PIXELS_LEN);
        assert!(os.pixels.is_empty(), "state mode renders nothing");
        assert_eq!(op.state, os.state);
        assert_eq!(ip, is);
        let v = os.state;
        assert_eq!(
            &v[..4],
            &is.state
                .joints
                .iter()
                .chain([&is.state.claw_opening])
                .copied()
                .collect::<Vec<_>>()[..]
        );
        assert_eq!(
            v[STATE_NAMES
                .iter()
                .position(|n| *n == "tool_is_L_left")
                .unwrap()],
            1.0
        );
        assert_eq!(v[19..23].iter().sum::<f32>(), 1.0);
        let c = STATE_NAMES.iter().position(|n| *n == "tool_cos").unwrap();
        assert!((v[c].powi(2) + v[c + 1].powi(2) - 1.0).abs() < 1e-5);
        assert_eq!([v[23], v[24]], is.points.object);
        // The same actions give the same episode in both modes.
        for t in 0..40 {
            let a = [0.3, -0.5, 0.2, if t < 20 { -1.0 } else { 1.0 }];
            let (sp, ss) = (pixels.step(&a).unwrap(), state.step(&a).unwrap());
            assert_eq!(sp.obs.state, ss.obs.state);
            assert_eq!(sp.obs.proprio, ss.obs.proprio);
            assert_eq!(sp.reward, ss.reward);
            assert!(ss.obs.pixels.is_empty());
            assert_eq!(ss.obs.state, state_vector(&ss.info));
        }
        assert!(ObsMode::parse("depth").is_err());
        for (i, (lo, hi)) in STATE_LOW.iter().zip(&STATE_HIGH).enumerate() {
            assert!(lo < hi && (lo..=hi).contains(&&v[i]), "{}", STATE_NAMES[i]);
        }
    }

    #[test]
    fn the_insertion_distance_of_a_state_vector_is_the_infos() {
        let mut env = Env::new(ToolChoice::Fixed(ToolKind::I));
        env.set_obs_mode(ObsMode::State);
        env.reset(Some(11), None).unwrap();
        for t in 0..30 {
            let s = env.step(&[0.4, -0.2, 0.1 * t as f32 - 1.0, -1.0]).unwrap();
            let q = s.info.state.joints;
            let want = crate::task::insertion_distance(
                &s.info.points,
                q[0] + q[1] + q[2],
                s.info.state.tool_pose[2],
            );
            let got = insertion_distance_of_state(&s.obs.state);
            assert!((got - want).abs() < 1e-5, "step {t}: {got} vs {want}");
        }
    }
}
