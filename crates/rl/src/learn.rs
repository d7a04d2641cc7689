//! One learner step on a batch, whatever produced the batch: the losses and their backward pass,
//! the optimizer's step (K-FAC with the Fisher pass its factors need, or RMSprop), and the
//! step's measured KL. [`crate::trainer::Trainer::update`] calls it after its rollout, and the
//! learning tests (`tests/learning.rs`) call the very same function on small tasks of their own,
//! so a test that learns is a test of the trainer's update.
//!
//! Loss: 0.5·mean((R − v)²) − mean(adv·log π(a|s)) − 0.01·entropy (coefficients from the
//! config). Fisher loss (ACKTR): −mean log π(ã|s) − mean (v − t)², ã ~ π, t = v + N(0, 1).

use corvid_env::rng::Rng;

use crate::kfac::{Kfac, KfacConfig};
use crate::network::{Forward, Grads, Network, ACTION_DIM};
use crate::policy;
use crate::rmsprop::{Rmsprop, RmspropConfig};
use crate::trainer::{ImitationLoss, Learner, TrainConfig};

/// The optimizer a run updates its network with.
#[derive(Debug, Clone, PartialEq)]
pub enum Optimizer {
    /// ACKTR's K-FAC.
    Kfac(Box<Kfac>),
    /// A2C's RMSprop.
    Rmsprop(Rmsprop),
}

impl Optimizer {
    /// A fresh optimizer of `config.learner` for `net`.
    pub fn new(config: &TrainConfig, net: &Network) -> Optimizer {
        match config.learner {
            Learner::Acktr => Optimizer::Kfac(Box::new(Kfac::new(
                KfacConfig {
                    lr: config.kfac_lr,
                    momentum: config.kfac_momentum,
                    stat_decay: config.kfac_stat_decay,
                    damping: config.kfac_damping,
                    kl_clip: config.kfac_kl_clip,
                    eig_every: config.kfac_eig_every,
                    stat_rows_fraction: config.kfac_stat_rows_fraction,
                    stat_subsample: config.kfac_stat_subsample,
                    warmup_steps: config.kfac_warmup_updates,
                    stat_mean_start: config.kfac_stat_mean_start,
                    clip_total_step: config.kfac_clip_total_step,
                    precondition_log_std: config.kfac_precondition_log_std,
                    value_own_trust_region: config.kfac_value_own_trust_region,
                },
                net,
            ))),
            // SAC's own Adam steps the actor (crate::sac); this RMSprop is kept but not stepped.
            Learner::A2c | Learner::Ppo | Learner::Sac => {
                let shapes: Vec<(String, usize)> = net
                    .params()
                    .into_iter()
                    .map(|(n, p)| (n, p.len()))
                    .collect();
                let lr = if config.learner == Learner::Ppo {
                    config.ppo_lr
                } else {
                    config.a2c_lr
                };
                Optimizer::Rmsprop(Rmsprop::new(
                    RmspropConfig {
                        lr,
                        warm_start: config.a2c_rmsprop_warm_start,
                        ..Default::default()
                    },
                    &shapes,
                ))
            }
        }
    }
}

/// What the learner learns from: `batch` samples, each the network's input (conv1's patches,
/// in the forward pass, stand for the pixels), its forward pass
/// under the current parameters, the action taken, its advantage and its return.
pub struct Batch {
    /// The normalised proprioception the forward pass saw, `[batch, 32]`.
    pub proprio: Vec<f32>,
    /// The asymmetric critic's normalised state vectors, `[batch, 27]` (empty without
    /// `critic_sees_state`); `forward`'s values were computed from them.
    pub critic_state: Vec<f32>,
    /// The forward pass of `pixels` and `proprio` (conv1's patches included).
    pub forward: Forward,
    /// Actions taken, `[batch, 4]`.
    pub actions: Vec<f32>,
    /// Advantages (held constant in the policy loss), `[batch]`.
    pub advantages: Vec<f32>,
    /// Value targets, `[batch]`.
    pub returns: Vec<f32>,
    /// DAgger's labels: the expert's action for each sample's state, `[batch, 4]` (empty
    /// without DAgger).
    pub expert_actions: Vec<f32>,
    /// The auxiliary head's targets, `[batch, aux_outputs]` (empty without
    /// `aux_state_coef`).
    pub aux_targets: Vec<f32>,
    /// Correlated exploration (`action_noise_correlation` ρ > 0): each sample's previous
    /// standardised noise ε_{t−1}, `[batch, 4]`; its action is scored under the step's
    /// conditional distribution ([`policy::ar1_condition`]). Empty with i.i.d. noise.
    pub noise_prev: Vec<f32>,
    /// With `noise_prev`: for each sample, 1 + the index of the sample whose action made its
    /// previous noise (the same worker's step before, in the same episode and acted by the
    /// policy), or 0 where none is in the batch ([`policy::ar1_link_grads`]). Empty: no links.
    pub noise_links: Vec<u32>,
    /// Where the samples are a rollout, step-major: the samples between one worker's
    /// consecutive steps (the number of workers). K-FAC's exact conv1 factor then computes the
    /// products of the frames consecutive stacks share once ([`crate::patch_gram::frame_stream_gram`]:
    /// the same factor up to rounding, fewer multiply-adds). None: no such order.
    pub frame_stride: Option<usize>,
}

/// What one learner step did.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LearnReport {
    /// −mean(adv·log π).
    pub policy_loss: f32,
    /// mean((R − v)²).
    pub value_loss: f32,
    /// Mean entropy of the policy.
    pub entropy: f32,
    /// K-FAC's ν (1 for A2C, 0 for a skipped step).
    pub kl_scale: f32,
    /// Whether a guard refused the step.
    pub skipped: bool,
    /// The real KL(π_old ‖ π_new), mean over the batch, measured by a second forward pass after
    /// the step (NaN on updates that do not measure it, see `TrainConfig::kl_every`).
    pub kl: f32,
    /// The KL K-FAC's factors predict for the applied step (policy and value, see
    /// [`crate::kfac::StepReport::kl_predicted`]; NaN for A2C).
    pub kl_predicted: f32,
    /// The value head's share of the Fisher's model, measured: 2·mean((v_new − v_old)²) (the
    /// Fisher pass treats v as a Gaussian whose score has variance 4), so that `kl + kl_value`
    /// is what `kl_predicted` predicts (NaN when `kl` is).
    pub kl_value: f32,
    /// Time of the phases (ms): forward/backward, Fisher, factors, eig, precondition, KL.
    pub phases_ms: [f32; 6],
    /// DAgger: mean over the batch of ‖μ(s) − a*‖² / 4 before the step (NaN without DAgger).
    pub imitation_mse: f32,
    /// The auxiliary head's mean squared error over the batch and its outputs, before the step
    /// (NaN without it).
    pub aux_mse: f32,
}

/// The value head's share of the Fisher's KL model between two passes of a batch:
/// 2·mean((v_new − v_old)²) (the Fisher pass treats v as a Gaussian whose score has variance 4).
pub(crate) fn value_kl(before: &[f32], after: &[f32]) -> f32 {
    2.0 * mean(before.iter().zip(after).map(|(a, b)| (a - b).powi(2)))
}

/// Mean in f64 of `v` as f32 (NaN when empty).
pub(crate) fn mean(v: impl Iterator<Item = f32>) -> f32 {
    let (s, n) = v.fold((0.0f64, 0u32), |(s, n), x| (s + x as f64, n + 1));
    if n == 0 {
        f32::NAN
    } else {
        (s / n as f64) as f32
    }
}

/// KL(p ‖ q) of two diagonal Gaussians with rows of `dim`, mean over rows.
pub fn gaussian_kl(
    mean_p: &[f32],
    std_p: &[f32],
    mean_q: &[f32],
    std_q: &[f32],
    dim: usize,
) -> f64 {
    let rows = mean_p.len() / dim;
    let mut total = 0.0f64;
    for k in 0..mean_p.len() {
        let (mp, sp, mq, sq) = (
            mean_p[k] as f64,
            std_p[k] as f64,
            mean_q[k] as f64,
            std_q[k] as f64,
        );
        total += (sq / sp).ln() + (sp * sp + (mp - mq).powi(2)) / (2.0 * sq * sq) - 0.5;
    }
    total / rows.max(1) as f64
}

/// One learner step of `net` on `batch`. `update_index` is the number of updates done before
/// this one (it decides the K-FAC statistics' and the KL measurement's schedules). conv1's
/// patch buffer of the batch is handed back in `patch_buffer` for reuse.
pub fn learn(
    net: &mut Network,
    opt: &mut Optimizer,
    rng: &mut Rng,
    config: &TrainConfig,
    update_index: u64,
    batch: Batch,
    patch_buffer: &mut Vec<f32>,
) -> LearnReport {
    if config.learner == Learner::Ppo {
        return match opt {
            Optimizer::Rmsprop(rmsprop) => crate::ppo::learn_ppo(net, rmsprop, rng, config, batch),
            Optimizer::Kfac(_) => panic!("learner = \"ppo\" steps with RMSprop, not K-FAC"),
        };
    }
    let Batch {
        proprio,
        critic_state,
        forward: mut f,
        actions,
        mut advantages,
        returns,
        expert_actions,
        aux_targets,
        noise_prev,
        noise_links,
        frame_stride,
    } = batch;
    let total = f.batch;
    let t_fb = std::time::Instant::now();
    // The distribution each action was drawn from: the policy's, or with correlated noise its
    // conditional given the worker's previous noise; `chain` takes gradients with respect to
    // it back to the network's μ and σ.
    let rho = config.action_noise_correlation;
    let correlated = rho > 0.0 && !noise_prev.is_empty();
    let condition = |mean: &[f32], std: &[f32]| -> (Vec<f32>, Vec<f32>) {
        if correlated {
            policy::ar1_condition(mean, std, &noise_prev, rho)
        } else {
            (mean.to_vec(), std.to_vec())
        }
    };
    let chain = |(dm, ds): (Vec<f32>, Vec<f32>), std: &[f32]| -> (Vec<f32>, Vec<f32>) {
        if !correlated {
            return (dm, ds);
        }
        let (mut m, mut s) = policy::ar1_chain_grads(dm.clone(), ds, &noise_prev, rho);
        policy::ar1_link_grads(
            &dm,
            std,
            &noise_prev,
            &noise_links,
            rho,
            ACTION_DIM,
            &mut m,
            &mut s,
        );
        (m, s)
    };
    let (step_mean, step_std) = condition(&f.mean, &f.std);
    let logp = policy::log_prob(&step_mean, &step_std, &actions, ACTION_DIM);
    let ent = policy::entropy(&step_std, ACTION_DIM);
    let nf = total as f32;
    if config.normalize_advantages && advantages.len() > 1 {
        let m = mean(advantages.iter().copied());
        let sd = mean(advantages.iter().map(|a| (a - m).powi(2))).sqrt();
        for a in &mut advantages {
            *a = (*a - m) / (sd + 1e-8);
        }
    }
    let mut report = LearnReport {
        policy_loss: -mean(advantages.iter().zip(&logp).map(|(a, l)| a * l)),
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
    let dagger = config.dagger() && !expert_actions.is_empty();
    let grads = {
        // DAgger drops the policy gradient unless asked: the expert's steps are not the policy's.
        let pg = if dagger && !config.dagger_policy_gradient {
            0.0
        } else {
            1.0
        };
        let w: Vec<f32> = advantages.iter().map(|a| -pg * a / nf).collect();
        let (mut dm, mut ds) = chain(
            policy::log_prob_grads(&step_mean, &step_std, &actions, &w, ACTION_DIM),
            &f.std,
        );
        // The step's entropy is Σ ln(σ·√(1 − ρ²)) + const: d/dσ is 1/σ either way.
        for (d, s) in ds.iter_mut().zip(&f.std) {
            *d -= config.entropy_coef / (nf * s);
        }
        if dagger {
            // + coef · the imitation loss of the expert's actions.
            let (im, is) = imitation_grads(
                config.dagger_imitation_loss,
                &f.mean,
                &f.std,
                &expert_actions,
                config.dagger_imitation_coef,
            );
            for (d, g) in dm.iter_mut().zip(&im) {
                *d += g;
            }
            for (d, g) in ds.iter_mut().zip(&is) {
                *d += g;
            }
            report.imitation_mse = label_mse(&f.mean, &expert_actions);
        }
        let dv: Vec<f32> = f
            .value
            .iter()
            .zip(&returns)
            .map(|(v, r)| config.value_coef * 2.0 * (v - r) / nf)
            .collect();
        match aux_grads(&f, &aux_targets, config.aux_state_coef) {
            Some((d_aux, mse)) => {
                report.aux_mse = mse;
                net.backward_with_aux(&f, &dm, &ds, &dv, &d_aux)
            }
            None => net.backward(&f, &dm, &ds, &dv),
        }
    };
    report.phases_ms[0] = t_fb.elapsed().as_secs_f32() * 1e3;

    match opt {
        Optimizer::Kfac(kfac) => {
            // New factor statistics on every `kfac_stats_every`-th update (every update in the
            // paper's config); the step itself always runs on the running factors.
            if update_index % config.kfac_stats_every.max(1) == 0 {
                // Fisher pass: the taken actions (as the reference does) and a noisy value target.
                let w = vec![-1.0 / nf; total];
                let (dm, ds) = if correlated && config.kfac_sequence_fisher {
                    // The sequence's Fisher for a smoothly changing policy: the taken actions
                    // scored under the marginal N(μ, σ) (each (a − μ)/σ is N(0, 1)), the
                    // mean's score scaled so its square carries (1 − ρ)/(1 + ρ).
                    let (mut dm, ds) =
                        policy::log_prob_grads(&f.mean, &f.std, &actions, &w, ACTION_DIM);
                    let k = ((1.0 - rho) / (1.0 + rho)).sqrt();
                    for d in &mut dm {
                        *d *= k;
                    }
                    (dm, ds)
                } else {
                    chain(
                        policy::log_prob_grads(&step_mean, &step_std, &actions, &w, ACTION_DIM),
                        &f.std,
                    )
                };
                let dv: Vec<f32> = (0..total)
                    .map(|_| 2.0 * policy::standard_normal(rng) / nf)
                    .collect();
                let t = std::time::Instant::now();
                let fisher: Grads = net.backward_layer_outputs(&f, &dm, &ds, &dv);
                report.phases_ms[1] = t.elapsed().as_secs_f32() * 1e3;
                let t = std::time::Instant::now();
                let inputs = net.layer_inputs(&f, frame_stride);
                kfac.update_stats(&inputs, &fisher, total);
                report.phases_ms[2] = t.elapsed().as_secs_f32() * 1e3;
            }
            let step = kfac.step(net, &grads);
            report.phases_ms[3] = step.eig_ms;
            report.phases_ms[4] = step.precondition_ms;
            report.kl_scale = step.kl_scale;
            report.kl_predicted = step.kl_predicted;
            report.skipped = step.skipped.is_some();
        }
        Optimizer::Rmsprop(opt) => {
            let t = std::time::Instant::now();
            let grads = trained_grads(grads, config.freeze_trunk);
            opt.step(&grads.named, |name, delta| {
                if let Some(p) = net.param_mut(name) {
                    for (p, d) in p.iter_mut().zip(delta) {
                        *p += d;
                    }
                }
            });
            report.phases_ms[4] = t.elapsed().as_secs_f32() * 1e3;
        }
    }
    if config.state_independent_std && config.log_std_bounded {
        net.project_log_std();
    }
    // ── the step's real KL: the batch again, through the new parameters ──
    let patches = std::mem::take(&mut f.patches[0]);
    if config.kl_every > 0 && update_index % config.kl_every == 0 {
        let t = std::time::Instant::now();
        // conv1's patches depend only on the pixels: the batch's own serve again.
        let mut after = net.forward_from_conv1_patches(&patches, &proprio, total);
        if config.critic_sees_state {
            net.critic_from_state(&mut after, &critic_state);
        }
        let (after_mean, after_std) = if correlated && config.kfac_sequence_fisher {
            // The sequence's KL by its chain rule: each step's previous noise is the step
            // before's (a − μ)/σ under the new parameters where that step is in the batch.
            let mut prev = noise_prev.clone();
            for (i, &link) in noise_links.iter().enumerate() {
                if link > 0 {
                    let j = link as usize - 1;
                    for d in 0..ACTION_DIM {
                        let (a, m, s) = (
                            actions[j * ACTION_DIM + d],
                            after.mean[j * ACTION_DIM + d],
                            after.std[j * ACTION_DIM + d],
                        );
                        prev[i * ACTION_DIM + d] = (a - m) / s;
                    }
                }
            }
            policy::ar1_condition(&after.mean, &after.std, &prev, rho)
        } else {
            condition(&after.mean, &after.std)
        };
        report.kl = gaussian_kl(&step_mean, &step_std, &after_mean, &after_std, ACTION_DIM) as f32;
        report.kl_value = value_kl(&f.value, &after.value);
        report.phases_ms[5] = t.elapsed().as_secs_f32() * 1e3;
    }
    *patch_buffer = patches;
    report
}

/// Gradients (mean, σ) of `coef` · the imitation loss of `labels`, averaged over the batch.
fn imitation_grads(
    loss: ImitationLoss,
    means: &[f32],
    stds: &[f32],
    labels: &[f32],
    coef: f32,
) -> (Vec<f32>, Vec<f32>) {
    let n = (means.len() / ACTION_DIM) as f32;
    // −mean log π(a*|s): maximum likelihood of the expert's actions.
    let w = vec![-coef / n; means.len() / ACTION_DIM];
    let (dm, ds) = policy::log_prob_grads(means, stds, labels, &w, ACTION_DIM);
    match loss {
        ImitationLoss::Likelihood => (dm, ds),
        // The mean by its squared error; σ still by the likelihood, so it fits the residual.
        ImitationLoss::MeanSquaredError => (
            means
                .iter()
                .zip(labels)
                .map(|(m, a)| coef * 2.0 * (m - a) / n)
                .collect(),
            ds,
        ),
    }
}

/// The auxiliary head's output gradient of `coef` · mean((prediction − target)²) over the
/// batch and the outputs, and that mean before the step; `None` without the head or targets.
fn aux_grads(f: &Forward, targets: &[f32], coef: f32) -> Option<(Vec<f32>, f32)> {
    if coef <= 0.0 || targets.is_empty() || f.aux.is_empty() {
        return None;
    }
    assert_eq!(
        f.aux.len(),
        targets.len(),
        "auxiliary targets do not match the head's outputs"
    ); // caller bug
    let n = f.aux.len() as f32;
    let mse = mean(f.aux.iter().zip(targets).map(|(p, t)| (p - t).powi(2)));
    let d = f
        .aux
        .iter()
        .zip(targets)
        .map(|(p, t)| coef * 2.0 * (p - t) / n)
        .collect();
    Some((d, mse))
}

/// The gradients RMSprop steps: all of them, or (`freeze_trunk`) all but the pixel trunk's
/// (`trunk.*`), so the frozen trunk neither moves nor counts in the gradient-norm clip.
fn trained_grads(mut grads: Grads, freeze_trunk: bool) -> Grads {
    if freeze_trunk {
        grads.named.retain(|(name, _)| !name.starts_with("trunk."));
    }
    grads
}

/// The imitation error of a batch: the mean over samples of ‖μ(s) − a*‖² / 4.
fn label_mse(means: &[f32], labels: &[f32]) -> f32 {
    mean(
        means
            .chunks_exact(ACTION_DIM)
            .zip(labels.chunks_exact(ACTION_DIM))
            .map(|(m, a)| {
                m.iter().zip(a).map(|(m, a)| (m - a).powi(2)).sum::<f32>() / ACTION_DIM as f32
            }),
    )
}

/// One DAgger step on samples of the aggregated dataset (not the rollout's batch): the
/// gradient of `coef`·(−mean log π(a*|s)) (and of the auxiliary loss on `aux_targets`, with
/// `aux_state_coef` and non-empty targets), through a fresh forward pass of `pixels`
/// (stacked, `[batch, 4, 55, 48, 3]`) and the normalised `proprio` — for a state policy
/// (`actor_sees_state`) of the normalised `state` instead (`[batch, NetConfig::state_in]`; unread,
/// and may be empty, for a pixel policy) —, applied by RMSprop. The
/// value head is left alone (the dataset has no returns). Returns the batch's mean
/// ‖μ(s) − a*‖² / 4 before the step. [`crate::trainer::Trainer::update`] calls it after its
/// rollout's step, and the learning tests call it on a dataset of their own.
#[allow(clippy::too_many_arguments)]
pub fn imitate(
    net: &mut Network,
    opt: &mut Rmsprop,
    config: &TrainConfig,
    pixels: &[u8],
    proprio: &[f32],
    state: &[f32],
    labels: &[f32],
    aux_targets: &[f32],
    coef: f32,
    batch: usize,
) -> f32 {
    let mut f = net.forward(pixels, proprio, batch);
    if net.config.actor_sees_state {
        // A state policy's mean and σ come from the (normalised) state, not the trunk.
        net.critic_from_state(&mut f, state);
    }
    let (dm, ds) = imitation_grads(config.dagger_imitation_loss, &f.mean, &f.std, labels, coef);
    let mse = label_mse(&f.mean, labels);
    let dv = vec![0.0; batch];
    let grads = match aux_grads(&f, aux_targets, config.aux_state_coef) {
        Some((d_aux, _)) => net.backward_with_aux(&f, &dm, &ds, &dv, &d_aux),
        None => net.backward(&f, &dm, &ds, &dv),
    };
    let grads = trained_grads(grads, config.freeze_trunk);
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
    mse
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaussian_kl_is_zero_for_equal_and_matches_the_closed_form() {
        let (m, s) = (vec![0.3f32, -0.1], vec![0.5f32, 0.9]);
        assert!(gaussian_kl(&m, &s, &m, &s, 2).abs() < 1e-12);
        // KL(N(0,1) ‖ N(1,2²)) = ln 2 + (1 + 1)/8 − ½.
        let kl = gaussian_kl(&[0.0], &[1.0], &[1.0], &[2.0], 1);
        assert!((kl - (2f64.ln() + 0.25 - 0.5)).abs() < 1e-6, "{kl}");
    }
}
