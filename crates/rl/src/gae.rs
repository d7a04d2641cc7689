//! Generalised advantage estimation with time-limit truncation bootstrapped from the value of
//! the episode's final observation (not treated as terminal).

/// One env's rollout step, as GAE needs it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition {
    /// Reward.
    pub reward: f32,
    /// V(s_t).
    pub value: f32,
    /// The task ended: no bootstrap.
    pub terminated: bool,
    /// The time limit ended the episode: bootstrap from `final_value`.
    pub truncated: bool,
    /// V of the finished episode's final observation (used when `truncated`).
    pub final_value: f32,
}

/// Advantages and returns (advantage + value) of one env's `steps`, with `last_value` = V of
/// the observation after the last step.
pub fn gae(steps: &[Transition], last_value: f32, gamma: f32, lambda: f32) -> (Vec<f32>, Vec<f32>) {
    let n = steps.len();
    let mut adv = vec![0.0; n];
    let mut next_adv = 0.0;
    for t in (0..n).rev() {
        let s = steps[t];
        let ended = s.terminated || s.truncated;
        let next_value = if s.terminated {
            0.0
        } else if s.truncated {
            s.final_value
        } else if t + 1 < n {
            steps[t + 1].value
        } else {
            last_value
        };
        let delta = s.reward + gamma * next_value - s.value;
        next_adv = delta
            + if ended {
                0.0
            } else {
                gamma * lambda * next_adv
            };
        adv[t] = next_adv;
    }
    let ret = adv.iter().zip(steps).map(|(a, s)| a + s.value).collect();
    (adv, ret)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tr(
        reward: f32,
        value: f32,
        terminated: bool,
        truncated: bool,
        final_value: f32,
    ) -> Transition {
        Transition {
            reward,
            value,
            terminated,
            truncated,
            final_value,
        }
    }

    #[test]
    fn hand_example_with_truncation_and_termination() {
        // t0 → t1 (truncated, final V = 10) | t2 → t3 (terminated) | t4, bootstrap V = 2.
        let steps = [
            tr(1.0, 0.5, false, false, 0.0),
            tr(2.0, 1.0, false, true, 10.0),
            tr(0.0, 3.0, false, false, 0.0),
            tr(5.0, 4.0, true, false, 0.0),
            tr(1.0, 1.5, false, false, 0.0),
        ];
        let (g, l) = (0.9, 0.5);
        let (adv, ret) = gae(&steps, 2.0, g, l);
        let d4 = 1.0 + g * 2.0 - 1.5;
        let d3 = 5.0 - 4.0;
        let d2 = 0.0 + g * 4.0 - 3.0;
        let d1 = 2.0 + g * 10.0 - 1.0;
        let d0 = 1.0 + g * 1.0 - 0.5;
        let want = [d0 + g * l * d1, d1, d2 + g * l * d3, d3, d4];
        for t in 0..5 {
            assert!(
                (adv[t] - want[t]).abs() < 1e-6,
                "t{t}: {} vs {}",
                adv[t],
                want[t]
            );
            assert!((ret[t] - (want[t] + steps[t].value)).abs() < 1e-6);
        }
    }
}
