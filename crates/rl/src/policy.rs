//! The diagonal Gaussian policy: sampling, log-probabilities, entropy, and their gradients with
//! respect to the means and standard deviations.

use corvid_env::rng::Rng;

const LOG_2PI: f32 = 1.837_877_1; // ln(2π)

/// A standard normal sample ([`Rng::standard_normal`]).
pub fn standard_normal(rng: &mut Rng) -> f32 {
    rng.standard_normal()
}

/// The joint offset (rad) that an action of ±1 asks for in the PD action mode
/// (`NetConfig::joint_offset_actions`). The expert's proportional gains saturate the joints'
/// torques beyond ≈ 0.07, 0.075 and 0.13 rad; the range must also hold the expert's velocity
/// feed-forward (K_D/K_P·θ̇*, up to ≈ 0.1 rad). Measured (session 19, the expert's own labels
/// through this PD law, `dagger::tests`): at ±0.1 rad (sessions 15–18) j3 never got its full
/// torque and the expert solved 0 of 8 episodes; at ±0.3 rad 8 of 8.
pub const PD_OFFSET_MAX_RAD: f32 = 0.3;

/// The PD action mode (`NetConfig::joint_offset_actions`; not the paper's): the policy's
/// first three outputs are set-point offsets of the joints from where they are, in units of
/// [`PD_OFFSET_MAX_RAD`], and the env's torque commands are the scripted expert's PD law
/// towards them, τ = K_P·offset − K_D·q̇, as a share of each joint's maximum torque, clamped to
/// [−1, 1]. The gripper's command passes through. `state` is the env's raw state vector
/// (`corvid_env::STATE_NAMES`: joint angles at 0–2, their rates at 4–6). At a zero action the
/// joints are braked, where a torque of zero lets them coast.
pub fn pd_torques(action: &[f32], state: &[f32; corvid_env::STATE_DIM]) -> [f32; 4] {
    use corvid_env::expert::{KD, KP};
    use corvid_env::params::MAX_JOINT_TORQUE_NM;
    let mut out = [0.0; 4];
    for i in 0..3 {
        let tau = KP[i] * action[i] * PD_OFFSET_MAX_RAD - KD[i] * state[4 + i];
        out[i] = (tau / MAX_JOINT_TORQUE_NM[i]).clamp(-1.0, 1.0);
    }
    out[3] = action[3];
    out
}

/// The joint-target action mode (`NetConfig::joint_target_actions`; not the paper's): the
/// policy's first three outputs are absolute joint targets, −1 and +1 at each joint's limits
/// ([`joint_target_of_action`]), and the env's torque commands are the scripted expert's PD law
/// towards them, τ = K_P·(q* − q) − K_D·q̇, as a share of each joint's maximum torque, clamped
/// to [−1, 1]. The gripper's command passes through. `state` is the env's raw state vector.
/// Position control: a held action holds a pose, and the pose of a grasp is a smooth function
/// of where the handle lies.
pub fn joint_target_torques(action: &[f32], state: &[f32; corvid_env::STATE_DIM]) -> [f32; 4] {
    use corvid_env::expert::{KD, KP};
    use corvid_env::params::MAX_JOINT_TORQUE_NM;
    let target = joint_target_of_action(action);
    let mut out = [0.0; 4];
    for i in 0..3 {
        let tau = KP[i] * (target[i] - state[i]) - KD[i] * state[4 + i];
        out[i] = (tau / MAX_JOINT_TORQUE_NM[i]).clamp(-1.0, 1.0);
    }
    out[3] = action[3];
    out
}

/// Each joint's limits (rad): j1's absolute angle, j2's and j3's relative ones.
fn joint_limits(i: usize) -> [f32; 2] {
    use corvid_env::params::{J1_LIMITS_RAD, J23_LIMITS_RAD};
    if i == 0 {
        J1_LIMITS_RAD
    } else {
        J23_LIMITS_RAD
    }
}

/// The joint targets (rad) of a joint-target action: ±1 at the limits, clamped.
pub fn joint_target_of_action(action: &[f32]) -> [f32; 3] {
    [0, 1, 2].map(|i| {
        let [lo, hi] = joint_limits(i);
        lo + (action[i].clamp(-1.0, 1.0) + 1.0) * 0.5 * (hi - lo)
    })
}

/// The joint-target action (each in [−1, 1]) that asks for joint targets `target` (rad).
pub fn action_of_joint_target(target: [f32; 3]) -> [f32; 3] {
    [0, 1, 2].map(|i| {
        let [lo, hi] = joint_limits(i);
        (2.0 * (target[i] - lo) / (hi - lo) - 1.0).clamp(-1.0, 1.0)
    })
}

/// The env's command for a policy's action `a` in state `state`, in the action mode of
/// `config`: the torques themselves (the paper's), the PD law towards a set-point offset
/// ([`pd_torques`]) or towards an absolute joint target ([`joint_target_torques`]).
pub fn env_command(
    config: &crate::network::NetConfig,
    a: &[f32],
    state: &[f32; corvid_env::STATE_DIM],
) -> [f32; 4] {
    if config.joint_target_actions {
        joint_target_torques(a, state)
    } else if config.joint_offset_actions {
        pd_torques(a, state)
    } else {
        [a[0], a[1], a[2], a[3]]
    }
}

/// Samples `a = μ + σ·ε` for every row.
pub fn sample(mean: &[f32], std: &[f32], rng: &mut Rng) -> Vec<f32> {
    mean.iter()
        .zip(std)
        .map(|(m, s)| m + s * standard_normal(rng))
        .collect()
}

/// log π(a) per row of `dim` values.
pub fn log_prob(mean: &[f32], std: &[f32], action: &[f32], dim: usize) -> Vec<f32> {
    mean.chunks_exact(dim)
        .zip(std.chunks_exact(dim))
        .zip(action.chunks_exact(dim))
        .map(|((m, s), a)| {
            m.iter()
                .zip(s)
                .zip(a)
                .map(|((m, s), a)| -0.5 * ((a - m) / s).powi(2) - s.ln() - 0.5 * LOG_2PI)
                .sum()
        })
        .collect()
}

/// d log π(a) / dμ and / dσ, each element times `weight[row]`.
pub fn log_prob_grads(
    mean: &[f32],
    std: &[f32],
    action: &[f32],
    weight: &[f32],
    dim: usize,
) -> (Vec<f32>, Vec<f32>) {
    let mut dm = vec![0.0; mean.len()];
    let mut ds = vec![0.0; mean.len()];
    for k in 0..mean.len() {
        let w = weight[k / dim];
        let (m, s, a) = (mean[k], std[k], action[k]);
        dm[k] = w * (a - m) / (s * s);
        ds[k] = w * ((a - m).powi(2) / (s * s * s) - 1.0 / s);
    }
    (dm, ds)
}

/// Temporally correlated exploration (`TrainConfig::action_noise_correlation`, ρ): each
/// worker's standardised noise follows an AR(1) process, ε_t = ρ·ε_{t−1} + √(1 − ρ²)·ξ_t with
/// ξ_t ~ N(0, 1), and the action is a_t = μ_t + σ_t·ε_t. Marginally a_t ~ N(μ_t, σ_t²) as
/// without it; given the worker's previous noise ε_{t−1} (part of the sampler's state, like
/// gSDE's noise matrix), the step's distribution is N(μ_t + σ_t·ρ·ε_{t−1}, (σ_t·√(1 − ρ²))²).
/// The learner scores each action under that conditional distribution: its log-probability
/// and gradients are the plain Gaussian's at the conditioned mean and σ, chained back to the
/// network's μ and σ ([`ar1_condition`], [`ar1_chain_grads`]). Scoring under the marginal
/// instead would still be unbiased for μ but not for σ.
pub fn ar1_innovation_scale(rho: f32) -> f32 {
    (1.0 - rho * rho).max(0.0).sqrt()
}

/// Samples a_t = μ + σ·ε_t with ε_t = ρ·`prev` + √(1 − ρ²)·ξ; returns the actions and ε_t
/// (the next step's `prev`). The draws are [`sample`]'s, in its order.
pub fn sample_ar1(
    mean: &[f32],
    std: &[f32],
    prev: &[f32],
    rho: f32,
    rng: &mut Rng,
) -> (Vec<f32>, Vec<f32>) {
    let c = ar1_innovation_scale(rho);
    let noise: Vec<f32> = prev
        .iter()
        .map(|p| rho * p + c * standard_normal(rng))
        .collect();
    let actions = mean
        .iter()
        .zip(std)
        .zip(&noise)
        .map(|((m, s), e)| m + s * e)
        .collect();
    (actions, noise)
}

/// The conditional distribution of a step given the previous noise `prev`: mean μ + σ·ρ·prev
/// and σ·√(1 − ρ²), per element.
pub fn ar1_condition(mean: &[f32], std: &[f32], prev: &[f32], rho: f32) -> (Vec<f32>, Vec<f32>) {
    let c = ar1_innovation_scale(rho);
    let m = mean
        .iter()
        .zip(std)
        .zip(prev)
        .map(|((m, s), p)| m + s * rho * p)
        .collect();
    let s = std.iter().map(|s| s * c).collect();
    (m, s)
}

/// Gradients with respect to the conditioned mean and σ ([`ar1_condition`]) brought back to
/// the network's μ and σ: dμ = dμ', dσ = dμ'·ρ·prev + dσ'·√(1 − ρ²).
pub fn ar1_chain_grads(
    d_mean: Vec<f32>,
    d_std: Vec<f32>,
    prev: &[f32],
    rho: f32,
) -> (Vec<f32>, Vec<f32>) {
    let c = ar1_innovation_scale(rho);
    let ds = d_mean
        .iter()
        .zip(&d_std)
        .zip(prev)
        .map(|((dm, ds), p)| dm * rho * p + ds * c)
        .collect();
    (d_mean, ds)
}

/// The terms [`ar1_chain_grads`] leaves out: a step's previous noise is not the sampler's alone
/// but ε_{t−1} = (a_{t−1} − μ_{t−1})/σ_{t−1}, a function of the previous step's μ and σ, so
/// the log-probability of step t's action also depends on them. `d_cond_mean` is the gradient
/// (weighted) with respect to each step's conditioned mean, as [`log_prob_grads`] gives it at
/// [`ar1_condition`]'s mean and σ; `links[k]` is 1 + the index of the sample whose action made
/// sample k's previous noise, or 0 where there is none in the batch (a fresh draw at a reset,
/// the rollout's first step, or a step the policy did not act). Adds to `d_mean` and `d_std`
/// of the linked samples: ∂ log p_t/∂ε_{t−1} = g_t·σ_t·ρ, times ∂ε_{t−1}/∂μ_{t−1} = −1/σ_{t−1}
/// and ∂ε_{t−1}/∂σ_{t−1} = −ε_{t−1}/σ_{t−1}. With them the score is the whole action
/// sequence's (for μ: (ξ_t − ρ·ξ_{t+1})/(σ·√(1 − ρ²)) per step, the AR(1) precision matrix's
/// row), not only each step's given its past.
#[allow(clippy::too_many_arguments)]
pub fn ar1_link_grads(
    d_cond_mean: &[f32],
    std: &[f32],
    prev: &[f32],
    links: &[u32],
    rho: f32,
    dim: usize,
    d_mean: &mut [f32],
    d_std: &mut [f32],
) {
    for (k, &link) in links.iter().enumerate() {
        if link == 0 {
            continue;
        }
        let j = link as usize - 1;
        for d in 0..dim {
            let (kd, jd) = (k * dim + d, j * dim + d);
            let g = d_cond_mean[kd] * std[kd] * rho;
            d_mean[jd] -= g / std[jd];
            d_std[jd] -= g * prev[kd] / std[jd];
        }
    }
}

/// Entropy per row: Σ ½·ln(2πe) + ln σ.
pub fn entropy(std: &[f32], dim: usize) -> Vec<f32> {
    std.chunks_exact(dim)
        .map(|s| s.iter().map(|s| 0.5 * (LOG_2PI + 1.0) + s.ln()).sum())
        .collect()
}

#[cfg(test)]
mod tests {
    /// The PD action mode: a zero action brakes a moving joint, a full one asks for the joint's
    /// whole torque, and the gripper's command passes through.
    #[test]
    fn pd_torques_brake_at_zero_and_saturate_at_full_action() {
        let mut state = [0.0; corvid_env::STATE_DIM];
        state[4] = 2.0; // j1 turning at 2 rad/s
        state[6] = -3.0; // j3 the other way
        let braked = pd_torques(&[0.0, 0.0, 0.0, 0.7], &state);
        assert!(braked[0] < 0.0 && braked[2] > 0.0, "{braked:?}");
        assert_eq!(braked[1], 0.0);
        assert_eq!(braked[3], 0.7);
        // Every joint saturates (the wrist's K_P·0.3 rad is 1.8 N·m against its 0.8).
        let full = pd_torques(&[1.0, -1.0, 1.0, -1.0], &[0.0; corvid_env::STATE_DIM]);
        assert_eq!(full, [1.0, -1.0, 1.0, -1.0]);
        // A small offset on a joint at rest: the proportional law, K_P·offset / τ_max.
        let half = pd_torques(&[0.02, 0.0, 0.0, 0.0], &[0.0; corvid_env::STATE_DIM]);
        let want = corvid_env::expert::KP[0] * 0.02 * PD_OFFSET_MAX_RAD
            / corvid_env::params::MAX_JOINT_TORQUE_NM[0];
        assert!((half[0] - want).abs() < 1e-6, "{} {want}", half[0]);
    }

    use super::*;

    #[test]
    fn joint_targets_span_the_limits_and_their_pd_law_holds_a_pose() {
        use corvid_env::params::{J1_LIMITS_RAD, J23_LIMITS_RAD};
        assert_eq!(
            joint_target_of_action(&[-1.0, 1.0, 0.0, 0.0]),
            [J1_LIMITS_RAD[0], J23_LIMITS_RAD[1], 0.0]
        );
        // Clamped outside ±1; and the inverse maps back.
        assert_eq!(
            joint_target_of_action(&[-3.0, 0.0, 0.0, 0.0])[0],
            J1_LIMITS_RAD[0]
        );
        let q = [0.7, -1.1, 2.0];
        let a = action_of_joint_target(q);
        let back = joint_target_of_action(&[a[0], a[1], a[2], 0.0]);
        assert!((0..3).all(|i| (back[i] - q[i]).abs() < 1e-5), "{back:?}");
        // At its own target and at rest the arm gets no torque; displaced, it is pulled back.
        let mut state = [0.0; corvid_env::STATE_DIM];
        state[..3].copy_from_slice(&q);
        let hold = joint_target_torques(&[a[0], a[1], a[2], 0.4], &state);
        assert!(hold[..3].iter().all(|t| t.abs() < 1e-4), "{hold:?}");
        assert_eq!(hold[3], 0.4);
        state[2] = 1.98;
        let pulled = joint_target_torques(&[a[0], a[1], a[2], 0.4], &state);
        let want = corvid_env::expert::KP[2] * 0.02 / corvid_env::params::MAX_JOINT_TORQUE_NM[2];
        assert!((pulled[2] - want).abs() < 1e-4, "{} {want}", pulled[2]);
        // A moving joint at its target is braked.
        state[2] = 2.0;
        state[4] = 1.5;
        assert!(joint_target_torques(&[a[0], a[1], a[2], 0.0], &state)[0] < 0.0);
        let cfg = crate::network::NetConfig {
            joint_target_actions: true,
            ..Default::default()
        };
        assert_eq!(
            env_command(&cfg, &[a[0], a[1], a[2], 0.0], &state),
            joint_target_torques(&[a[0], a[1], a[2], 0.0], &state)
        );
        let torque = crate::network::NetConfig::default();
        assert_eq!(
            env_command(&torque, &[0.1, 0.2, 0.3, 0.4], &state),
            [0.1, 0.2, 0.3, 0.4]
        );
    }

    #[test]
    fn log_prob_gradients_match_finite_differences_and_sampling_is_gaussian() {
        let (m, s, a) = (vec![0.3f32, -0.2], vec![0.5f32, 0.8], vec![0.1f32, 0.4]);
        let (dm, ds) = log_prob_grads(&m, &s, &a, &[2.0], 2);
        let eps = 1e-3;
        for k in 0..2 {
            let mut mp = m.clone();
            mp[k] += eps;
            let mut mn = m.clone();
            mn[k] -= eps;
            let num =
                2.0 * (log_prob(&mp, &s, &a, 2)[0] - log_prob(&mn, &s, &a, 2)[0]) / (2.0 * eps);
            assert!((num - dm[k]).abs() < 1e-2, "{num} vs {}", dm[k]);
            let mut sp = s.clone();
            sp[k] += eps;
            let mut sn = s.clone();
            sn[k] -= eps;
            let num =
                2.0 * (log_prob(&m, &sp, &a, 2)[0] - log_prob(&m, &sn, &a, 2)[0]) / (2.0 * eps);
            assert!((num - ds[k]).abs() < 1e-2, "{num} vs {}", ds[k]);
        }
        let mut rng = Rng::new(9);
        let xs: Vec<f32> = (0..20_000).map(|_| standard_normal(&mut rng)).collect();
        let mean = xs.iter().sum::<f32>() / xs.len() as f32;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / xs.len() as f32;
        assert!(mean.abs() < 0.03 && (var - 1.0).abs() < 0.05);
        assert!((entropy(&[1.0], 1)[0] - 1.418_938_5).abs() < 1e-5);
    }

    /// log π(a | prev) through the conditioned distribution, as a function of the network's
    /// μ and σ.
    fn ar1_log_prob(m: &[f32], s: &[f32], prev: &[f32], a: &[f32], rho: f32) -> f32 {
        let (cm, cs) = ar1_condition(m, s, prev, rho);
        log_prob(&cm, &cs, a, m.len())[0]
    }

    #[test]
    fn correlated_noise_gradients_match_finite_differences_and_its_marginal_is_the_policy() {
        let rho = 0.9;
        let (m, s) = (vec![0.3f32, -0.2], vec![0.5f32, 0.8]);
        let (prev, a) = (vec![1.1f32, -0.7], vec![0.9f32, -0.5]);
        let (cm, cs) = ar1_condition(&m, &s, &prev, rho);
        let (dm, ds) = log_prob_grads(&cm, &cs, &a, &[2.0], 2);
        let (dm, ds) = ar1_chain_grads(dm, ds, &prev, rho);
        let eps = 1e-3;
        for k in 0..2 {
            let bump = |v: &[f32], by: f32| {
                let mut v = v.to_vec();
                v[k] += by;
                v
            };
            let num = 2.0
                * (ar1_log_prob(&bump(&m, eps), &s, &prev, &a, rho)
                    - ar1_log_prob(&bump(&m, -eps), &s, &prev, &a, rho))
                / (2.0 * eps);
            assert!((num - dm[k]).abs() < 1e-2, "dμ {num} vs {}", dm[k]);
            let num = 2.0
                * (ar1_log_prob(&m, &bump(&s, eps), &prev, &a, rho)
                    - ar1_log_prob(&m, &bump(&s, -eps), &prev, &a, rho))
                / (2.0 * eps);
            assert!((num - ds[k]).abs() < 1e-2, "dσ {num} vs {}", ds[k]);
        }
        // A long chain from a stationary start: each step's noise is N(0, 1) and the lag-one
        // correlation is ρ.
        let mut rng = Rng::new(4);
        let mut prev = vec![standard_normal(&mut rng)];
        let (mut sum, mut sq, mut lag) = (0.0f64, 0.0f64, 0.0f64);
        let n = 40_000;
        for _ in 0..n {
            let (a, e) = sample_ar1(&[0.0], &[1.0], &prev, rho, &mut rng);
            assert_eq!(a, e, "μ 0, σ 1: the action is the noise");
            sum += e[0] as f64;
            sq += (e[0] as f64).powi(2);
            lag += (e[0] * prev[0]) as f64;
            prev = e;
        }
        let (mean, var) = (sum / n as f64, sq / n as f64);
        assert!(mean.abs() < 0.1 && (var - 1.0).abs() < 0.1, "{mean} {var}");
        assert!(
            (lag / n as f64 - rho as f64).abs() < 0.05,
            "{}",
            lag / n as f64
        );
        // ρ = 0 is the i.i.d. policy, draw for draw.
        let (mut r1, mut r2) = (Rng::new(5), Rng::new(5));
        let (a, _) = sample_ar1(&m, &s, &prev_zero(2), 0.0, &mut r1);
        assert_eq!(a, sample(&m, &s, &mut r2));
    }

    #[test]
    fn the_linked_gradients_are_the_whole_sequences_score() {
        // Two steps of one worker, one dimension: log p(a0, a1) with ε0 = (a0 − μ0)/σ0 the
        // previous noise of step 1 and ε_{−1} a fresh draw.
        let rho = 0.8;
        let (a, eps_start) = ([0.7f32, -0.2], 0.4f32);
        let joint = |m: [f32; 2], s: [f32; 2]| -> f32 {
            let prev = [eps_start, (a[0] - m[0]) / s[0]];
            let (cm, cs) = ar1_condition(&m, &s, &prev, rho);
            log_prob(&cm, &cs, &a, 1).iter().sum()
        };
        let (m, s) = ([0.1f32, 0.3], [0.6f32, 0.9]);
        let prev = [eps_start, (a[0] - m[0]) / s[0]];
        let (cm, cs) = ar1_condition(&m, &s, &prev, rho);
        let (dmc, dsc) = log_prob_grads(&cm, &cs, &a, &[1.0, 1.0], 1);
        let (mut dm, mut ds) = ar1_chain_grads(dmc.clone(), dsc, &prev, rho);
        ar1_link_grads(&dmc, &s, &prev, &[0, 1], rho, 1, &mut dm, &mut ds);
        let eps = 1e-3;
        for k in 0..2 {
            let (mut mp, mut mn, mut sp, mut sn) = (m, m, s, s);
            mp[k] += eps;
            mn[k] -= eps;
            sp[k] += eps;
            sn[k] -= eps;
            let num_m = (joint(mp, s) - joint(mn, s)) / (2.0 * eps);
            let num_s = (joint(m, sp) - joint(m, sn)) / (2.0 * eps);
            assert!((num_m - dm[k]).abs() < 1e-2, "dμ{k}: {num_m} vs {}", dm[k]);
            assert!((num_s - ds[k]).abs() < 1e-2, "dσ{k}: {num_s} vs {}", ds[k]);
        }
    }

    fn prev_zero(n: usize) -> Vec<f32> {
        vec![0.0; n]
    }
}
