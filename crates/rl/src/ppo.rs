//! PPO's update (Schulman et al. 2017, "Proximal Policy Optimization Algorithms"), for a state
//! policy (`actor_sees_state`): not the paper's learner, a third one beside ACKTR and A2C for
//! the privileged teacher of issue 12, where ACKTR's one small natural-gradient step per batch
//! learned the grasp slowly (docs/LEARNER_NOTES.md, session 16).
//!
//! Each update's batch is passed over `ppo_epochs` times, in `ppo_minibatches` shuffled
//! minibatches; each minibatch is forwarded again through the current parameters from its
//! normalised states and takes one RMSprop step (`ppo_lr`, the gradient's global norm clipped
//! to 0.5) on
//!
//!   L = −mean(min(ρ·A, clip(ρ, 1 − ε, 1 + ε)·A)) + c_v·mean((v − R)²) − c_e·mean(H),
//!
//! with ρ = π(a | s) / π_old(a | s), π_old the rollout's policy, A the (optionally
//! standardised) advantages and R the returns, both fixed by the rollout.

use corvid_env::rng::Rng;

use crate::learn::{gaussian_kl, mean, value_kl, Batch, LearnReport};
use crate::network::{Network, ACTION_DIM, PROPRIO_IN};
use crate::policy;
use crate::rmsprop::Rmsprop;
use crate::trainer::TrainConfig;

/// Rows `idx` of the row-major matrix `m` whose rows are `width` long.
fn rows(m: &[f32], width: usize, idx: &[usize]) -> Vec<f32> {
    idx.iter()
        .flat_map(|&i| &m[i * width..(i + 1) * width])
        .copied()
        .collect()
}

/// The clipped surrogate's weight on each sample's d log π: −A·ρ / n where the clip does not
/// hold the objective flat, 0 where it does (ρ above 1 + ε with A > 0, or below 1 − ε with
/// A < 0). Returns the weights and the surrogate loss −mean(min(ρA, clip(ρ)A)).
pub fn clipped_surrogate(ratio: &[f32], advantages: &[f32], clip: f32) -> (Vec<f32>, f32) {
    let n = ratio.len() as f32;
    let mut loss = 0.0f64;
    let weights = ratio
        .iter()
        .zip(advantages)
        .map(|(&r, &a)| {
            let clipped = r.clamp(1.0 - clip, 1.0 + clip);
            let (open, flat) = (r * a, clipped * a);
            loss -= open.min(flat) as f64;
            if open <= flat {
                -a * r / n
            } else {
                0.0
            }
        })
        .collect();
    (weights, (loss / n as f64) as f32)
}

/// One PPO update of `net` on `batch` (a state policy's: `batch.critic_state` holds the
/// normalised states the policy acted on). `rng` shuffles the minibatches.
pub fn learn_ppo(
    net: &mut Network,
    opt: &mut Rmsprop,
    rng: &mut Rng,
    config: &TrainConfig,
    batch: Batch,
) -> LearnReport {
    let Batch {
        proprio,
        critic_state,
        forward: f,
        actions,
        mut advantages,
        returns,
        ..
    } = batch;
    assert!(
        net.config.actor_sees_state,
        "PPO needs a state policy: the minibatches are forwarded again from the states"
    );
    let t0 = std::time::Instant::now();
    let total = f.batch;
    if config.normalize_advantages && advantages.len() > 1 {
        let m = mean(advantages.iter().copied());
        let sd = mean(advantages.iter().map(|a| (a - m).powi(2))).sqrt();
        for a in &mut advantages {
            *a = (*a - m) / (sd + 1e-8);
        }
    }
    let old_logp = policy::log_prob(&f.mean, &f.std, &actions, ACTION_DIM);
    let ent = policy::entropy(&f.std, ACTION_DIM);
    let mut report = LearnReport {
        value_loss: mean(returns.iter().zip(&f.value).map(|(r, v)| (r - v).powi(2))),
        entropy: mean(ent.iter().copied()),
        kl_scale: 1.0,
        kl: f32::NAN,
        kl_predicted: f32::NAN,
        kl_value: f32::NAN,
        imitation_mse: f32::NAN,
        aux_mse: f32::NAN,
        ..Default::default()
    };
    let minibatches = config.ppo_minibatches.clamp(1, total);
    let mut order: Vec<usize> = (0..total).collect();
    let mut surrogate = Vec::with_capacity(config.ppo_epochs * minibatches);
    for _ in 0..config.ppo_epochs {
        // Fisher–Yates, from the learner's own generator (checkpointed: resume stays exact).
        for i in (1..total).rev() {
            let j = rng.below(i as u64 + 1) as usize;
            order.swap(i, j);
        }
        for m in 0..minibatches {
            let idx = &order[m * total / minibatches..(m + 1) * total / minibatches];
            let n = idx.len();
            let mut g = net.forward(&[], &rows(&proprio, PROPRIO_IN, idx), n);
            net.critic_from_state(&mut g, &rows(&critic_state, net.config.state_in(), idx));
            let act = rows(&actions, ACTION_DIM, idx);
            let logp = policy::log_prob(&g.mean, &g.std, &act, ACTION_DIM);
            let ratio: Vec<f32> = logp
                .iter()
                .zip(idx)
                .map(|(l, &i)| (l - old_logp[i]).exp())
                .collect();
            let adv: Vec<f32> = idx.iter().map(|&i| advantages[i]).collect();
            let (w, loss) = clipped_surrogate(&ratio, &adv, config.ppo_clip);
            surrogate.push(loss);
            let (dm, mut ds) = policy::log_prob_grads(&g.mean, &g.std, &act, &w, ACTION_DIM);
            for (d, s) in ds.iter_mut().zip(&g.std) {
                *d -= config.entropy_coef / (n as f32 * s);
            }
            let dv: Vec<f32> = g
                .value
                .iter()
                .zip(idx)
                .map(|(v, &i)| config.value_coef * 2.0 * (v - returns[i]) / n as f32)
                .collect();
            let grads = net.backward(&g, &dm, &ds, &dv);
            opt.step(&grads.named, |name, delta| {
                if let Some(p) = net.param_mut(name) {
                    for (p, d) in p.iter_mut().zip(delta) {
                        *p += d;
                    }
                }
            });
            if config.state_independent_std && config.log_std_bounded {
                net.project_log_std();
            }
        }
    }
    report.policy_loss = mean(surrogate.iter().copied());
    report.phases_ms[0] = t0.elapsed().as_secs_f32() * 1e3;
    // The update's real KL over the whole batch, as the other learners measure it.
    if config.kl_every > 0 {
        let t = std::time::Instant::now();
        let mut after = net.forward(&[], &proprio, total);
        net.critic_from_state(&mut after, &critic_state);
        report.kl = gaussian_kl(&f.mean, &f.std, &after.mean, &after.std, ACTION_DIM) as f32;
        report.kl_value = value_kl(&f.value, &after.value);
        report.phases_ms[5] = t.elapsed().as_secs_f32() * 1e3;
    }
    report
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_clip_holds_the_surrogate_flat_only_on_the_side_the_advantage_pushes() {
        // ε = 0.2: ρ 1.5 with A > 0 and ρ 0.5 with A < 0 are clipped (no gradient); ρ 1.5
        // with A < 0 and ρ 0.5 with A > 0 are not (the surrogate's min keeps them open).
        let ratio = [1.0, 1.5, 0.5, 1.5, 0.5];
        let adv = [1.0, 2.0, -1.0, -1.0, 3.0];
        let (w, loss) = clipped_surrogate(&ratio, &adv, 0.2);
        let n = 5.0;
        assert_eq!(w, vec![-1.0 / n, 0.0, 0.0, 1.5 / n, -1.5 / n]);
        // min(ρA, clip(ρ)A): 1, 2.4, −0.8, −1.5, 1.5.
        let want = -(1.0 + 2.4 - 0.8 - 1.5 + 1.5) / n;
        assert!((loss - want).abs() < 1e-6, "{loss} vs {want}");
    }
}
