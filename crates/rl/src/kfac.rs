//! K-FAC as the reference ACKTR implementation does it (DESIGN.md "K-FAC as the reference
//! implementation does it"), with the bias of every layer as a block of its own (the
//! reference's `SplitBias`).
//!
//! Per block: running factors A = E[a aᵀ] and G = E[g gᵀ], exponential average `stat_decay`
//! (the first statistics initialise them). For a layer with batch B and S output positions per
//! sample (S = 1 for linear layers), with x the GEMM input rows and g the gradient of the
//! (batch-mean) Fisher loss at the layer's pre-activation output:
//! - weight A = (x/S)ᵀ(x/S) / B, G = (B·S·g)ᵀ(B·S·g) / (B·S);
//! - bias A = `[1]`, G = (B·Σ_pos g)ᵀ(B·Σ_pos g) / B.
//!
//! The "fast" option computes a conv layer's weight factors on a share of its rows
//! ([`StatSubsample`]). Rows are laid out `sample · S + position`, so the subsample must be
//! drawn at random (rows or whole samples), afresh each update: a fixed stride over rows picks
//! the same grid positions of every sample (for conv2's 5 × 4 grid, every 8th row is column 0
//! only) and the factors never see the rest of the image (`tests/kfac_aliasing.rs`).
//!
//! Every `eig_every` steps both factors are eigendecomposed (eigenvalues below 1e-6 set to 0),
//! and the gradient is preconditioned: V = Q_g[(Q_gᵀ ∇W Q_a) ⊘ (d_g d_aᵀ + λ)]Q_aᵀ. The step is
//! scaled by ν = min(1, √(kl_clip / Σ(V·∇W)·lr²)) and applied by SGD with momentum at
//! lr·(1 − momentum). A non-finite factor, a failed eigendecomposition or Σ(V·∇W)·lr² ≤ 0
//! skips the step: it is reported, never applied.

use faer::{Mat, Side};
use serde::{Deserialize, Serialize};

use corvid_env::rng::Rng;

use crate::linalg::{gram, matmul, Mat as MatView};
use crate::network::{Grads, Network};
use crate::patch_gram::{frame_stream_gram, patch_gram, FrameStream, PatchGrid};

/// One layer's input to the factor statistics ([`Kfac::update_stats`]).
#[derive(Debug, Clone, Copy)]
pub struct StatInput<'a> {
    /// The layer's name (`trunk.conv1`): its blocks are `<layer>.weight` and `<layer>.bias`.
    pub layer: &'static str,
    /// Its input rows, `[batch · positions, in_dim]` (a conv's patches).
    pub x: &'a [f32],
    /// Rows per sample: a conv's output positions, 1 for a dense layer.
    pub positions: usize,
    /// A conv's patch layout, when the exact A may be built from the tiles its patches share
    /// ([`patch_gram`]: kernels of twice the stride, conv1 and conv2 of the paper's network).
    pub patch_grid: Option<PatchGrid>,
    /// With `patch_grid`: how the samples' stacked frames continue one another (conv1 of a
    /// rollout), so that the exact A may share them too ([`frame_stream_gram`]).
    pub frame_stream: Option<FrameStream>,
}

/// K-FAC's settings (the paper's values by default).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KfacConfig {
    /// Learning rate.
    pub lr: f32,
    /// SGD momentum.
    pub momentum: f32,
    /// Exponential decay of the running factors.
    pub stat_decay: f32,
    /// Damping λ.
    pub damping: f32,
    /// Trust region on the update's KL: Σ(V·∇W)·lr².
    pub kl_clip: f32,
    /// Eigendecompose the factors every this many steps.
    pub eig_every: u64,
    /// "Fast" option: the share of a conv layer's rows its weight factors are computed on
    /// (1.0 = every row, the reference's computation), picked as `stat_subsample` says.
    pub stat_rows_fraction: f32,
    /// How the share `stat_rows_fraction` of rows is picked.
    pub stat_subsample: StatSubsample,
    /// Guard (not the paper's; off = 0): the first this many steps only fold in statistics and
    /// move nothing, so the first natural-gradient step uses factors of several batches
    /// (OpenAI baselines' ACKTR accumulates statistics over cold iterations before its first
    /// K-FAC step). One batch's G of a 512-wide layer has rank ≤ batch, and its null space is
    /// stepped 1/λ times too far.
    pub warmup_steps: u64,
    /// Guard (not the paper's; off = `false`): average the first batches' statistics with equal
    /// weights (decay min(stat_decay, 1 − 1/k) for the k-th batch) instead of letting the first
    /// batch dominate the running average for hundreds of updates.
    pub stat_mean_start: bool,
    /// Guard (not the paper's; off = `false`): ν clips only the new gradient's share of the
    /// step; with momentum 0.9 the buffer carries steps of earlier, larger ν. This scales the
    /// whole step (momentum included, and the buffer with it) so that the KL its factors
    /// predict, ½ΔᵀFΔ, stays within ½·kl_clip (the clip's target for a steady-state step).
    pub clip_total_step: bool,
    /// Precondition the state-independent log-std (when the network has one) as its own block,
    /// as the reference does with its `AddBias` module: A = 1 and G the covariance of the
    /// per-sample log-σ scores of the Fisher pass. Off, it is stepped by its plain gradient
    /// (the behaviour before this option, kept so older runs resume exactly).
    pub precondition_log_std: bool,
    /// Not the paper's (off = one trust region for the whole network, as the paper and the
    /// reference): the value head (`value.*`) gets a KL clip of its own, so ν of the policy
    /// and trunk is computed from their share of Σ(V·∇W) alone, and the value's from its own
    /// (OpenAI baselines' continuous ACKTR fits its value function with a separate K-FAC
    /// optimizer). Measured need: in the reverse curriculum the value head took ≈ 90 % of the
    /// shared budget.
    pub value_own_trust_region: bool,
}

/// How a conv layer's factor statistics are subsampled when `stat_rows_fraction` < 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum StatSubsample {
    /// Rows (sample, position) drawn uniformly without replacement, afresh every update,
    /// reweighted so the factors are unbiased.
    #[default]
    RandomRows,
    /// Whole samples, every position of each, drawn uniformly without replacement, afresh
    /// every update.
    WholeSamples,
    /// **Broken; kept only to reproduce the runs made with it and for the regression tests.**
    /// Every k-th row, k = round(1 / fraction): it aliases with the conv output grid (for
    /// conv2's 5 × 4 grid and k = 8 only the grid's first column is ever seen). Every run in
    /// `results/` before the fix used it.
    AliasedStride,
}

/// Seed of the fast option's row draws (mixed with the step count and the layer).
const STAT_SUBSAMPLE_SEED: u64 = 0x5AB5_A3F1_E000_0001;

/// The rows of a `batch × positions` layer whose statistics are computed, ascending, for the
/// fast option's `fraction` (all rows when `fraction` ≥ 1 or the layer has one position).
pub fn stat_rows(
    how: StatSubsample,
    fraction: f32,
    batch: usize,
    positions: usize,
    rng: &mut Rng,
) -> Vec<usize> {
    let rows = batch * positions;
    if fraction >= 1.0 || positions == 1 {
        return (0..rows).collect();
    }
    // Partial Fisher–Yates: the first `k` of `pool` become a uniform draw without replacement.
    let draw = |n: usize, k: usize, rng: &mut Rng| {
        let mut pool: Vec<usize> = (0..n).collect();
        for i in 0..k {
            let j = i + rng.below((n - i) as u64) as usize;
            pool.swap(i, j);
        }
        pool.truncate(k);
        pool.sort_unstable();
        pool
    };
    let share = |n: usize| ((n as f64 * fraction as f64).round() as usize).clamp(1, n);
    match how {
        StatSubsample::RandomRows => draw(rows, share(rows), rng),
        StatSubsample::WholeSamples => draw(batch, share(batch), rng)
            .into_iter()
            .flat_map(|b| b * positions..(b + 1) * positions)
            .collect(),
        StatSubsample::AliasedStride => {
            let stride = (1.0 / fraction).round().max(1.0) as usize;
            (0..rows).step_by(stride).collect()
        }
    }
}

impl Default for KfacConfig {
    fn default() -> Self {
        KfacConfig {
            lr: 0.25,
            momentum: 0.9,
            stat_decay: 0.99,
            damping: 1e-2,
            kl_clip: 1e-3,
            eig_every: 10,
            stat_rows_fraction: 1.0,
            stat_subsample: StatSubsample::RandomRows,
            warmup_steps: 0,
            stat_mean_start: false,
            clip_total_step: false,
            precondition_log_std: false,
            value_own_trust_region: false,
        }
    }
}

/// The block name of the state-independent log-std when it is preconditioned.
pub const LOG_STD_BLOCK: &str = "policy.log_std";

/// A symmetric factor with its eigendecomposition.
#[derive(Debug, Clone, PartialEq)]
pub struct Factor {
    /// Dimension.
    pub dim: usize,
    /// Running average, row-major `[dim, dim]`.
    pub running: Vec<f32>,
    /// Eigenvectors (columns), row-major `[dim, dim]`.
    pub q: Vec<f32>,
    /// Eigenvalues (below 1e-6 set to 0).
    pub d: Vec<f32>,
}

impl Factor {
    fn new(dim: usize) -> Factor {
        Factor {
            dim,
            running: vec![0.0; dim * dim],
            q: vec![0.0; dim * dim],
            d: vec![0.0; dim],
        }
    }

    fn update(&mut self, stat: &[f32], decay: f32, first: bool) {
        if first {
            self.running.copy_from_slice(stat);
        } else {
            for (r, s) in self.running.iter_mut().zip(stat) {
                *r = decay * *r + (1.0 - decay) * s;
            }
        }
    }

    /// Eigendecomposes the running factor; `false` if it is not finite or faer fails.
    fn decompose(&mut self) -> bool {
        if self.running.iter().any(|v| !v.is_finite()) {
            return false;
        }
        let n = self.dim;
        let m = Mat::<f64>::from_fn(n, n, |i, j| self.running[i * n + j] as f64);
        let Ok(eig) = m.self_adjoint_eigen(Side::Lower) else {
            return false;
        };
        let u = eig.U();
        let s = eig.S().column_vector();
        for i in 0..n {
            let v = s[i];
            if !v.is_finite() {
                return false;
            }
            self.d[i] = if v < 1e-6 { 0.0 } else { v as f32 };
            for j in 0..n {
                self.q[i * n + j] = u[(i, j)] as f32;
            }
        }
        self.q.iter().all(|v| v.is_finite())
    }
}

/// One preconditioned block: a layer's weight or bias.
#[derive(Debug, Clone, PartialEq)]
pub struct Block {
    /// Parameter path (`trunk.conv1.weight`).
    pub param: String,
    /// Rows of the parameter (output features).
    pub out_dim: usize,
    /// Columns (input features; 1 for a bias).
    pub in_dim: usize,
    /// Activation factor.
    pub a: Factor,
    /// Gradient factor.
    pub g: Factor,
}

/// What one step did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepReport {
    /// ν, the KL-clip scale applied (0 when skipped); with `value_own_trust_region`, the policy
    /// and trunk's.
    pub kl_scale: f32,
    /// Why the step was skipped, if it was.
    pub skipped: Option<&'static str>,
    /// The KL that K-FAC's own running factors predict for the step applied (momentum
    /// included): ½ Σ_blocks vec(Δ)ᵀ(G ⊗ A)vec(Δ) = ½ Σ ⟨GΔA, Δ⟩ over the weights and biases
    /// (a state-independent log-std is in it only when it is preconditioned). It covers the value
    /// head as the Fisher pass models it (see `learn::LearnReport::kl_value`). 0 when skipped.
    pub kl_predicted: f32,
    /// Time spent eigendecomposing (ms; 0 on steps that reuse the eigenbases).
    pub eig_ms: f32,
    /// Time spent preconditioning and applying the step (ms).
    pub precondition_ms: f32,
}

/// The K-FAC optimizer's state: factors, eigenbases, momentum buffers, step count.
#[derive(Debug, Clone, PartialEq)]
pub struct Kfac {
    /// Settings.
    pub config: KfacConfig,
    /// One block per weight and per bias.
    pub blocks: Vec<Block>,
    /// Momentum buffers, by parameter path (every parameter of the network).
    pub momentum: Vec<(String, Vec<f32>)>,
    /// Steps taken (including skipped ones).
    pub steps: u64,
    /// Whether any statistics have been folded in (the first batch replaces the zero factors).
    pub stats_seen: bool,
    /// Batches of statistics folded in so far.
    pub stat_batches: u64,
}

/// `scale · xᵀx` for `x` of `rows × dim`, by a symmetric rank-k product.
fn covariance(x: &[f32], rows: usize, dim: usize, scale: f32) -> Vec<f32> {
    let mut out = vec![0.0; dim * dim];
    gram(&mut out, x, rows, dim, scale);
    out
}

impl Kfac {
    /// A fresh optimizer for `net`.
    pub fn new(config: KfacConfig, net: &Network) -> Kfac {
        let mut blocks = Vec::new();
        // A state policy has no trunk among its parameters (`NetConfig::uses_trunk`).
        let skip = if net.config.uses_trunk() { 0 } else { 4 };
        for (layer, out_dim, in_dim) in [
            ("trunk.conv1", net.conv1.out_c, net.conv1.patch_len()),
            ("trunk.conv2", net.conv2.out_c, net.conv2.patch_len()),
            ("trunk.conv3", net.conv3.out_c, net.conv3.patch_len()),
            ("trunk.fc", net.fc.out_dim, net.fc.in_dim),
            ("policy.fc1", net.pi[0].out_dim, net.pi[0].in_dim),
            ("policy.fc2", net.pi[1].out_dim, net.pi[1].in_dim),
            ("policy.fc3", net.pi[2].out_dim, net.pi[2].in_dim),
            ("value.fc1", net.v[0].out_dim, net.v[0].in_dim),
            ("value.fc2", net.v[1].out_dim, net.v[1].in_dim),
            ("value.fc3", net.v[2].out_dim, net.v[2].in_dim),
        ]
        .into_iter()
        .skip(skip)
        {
            blocks.push(Block {
                param: format!("{layer}.weight"),
                out_dim,
                in_dim,
                a: Factor::new(in_dim),
                g: Factor::new(out_dim),
            });
            blocks.push(Block {
                param: format!("{layer}.bias"),
                out_dim,
                in_dim: 1,
                a: Factor::new(1),
                g: Factor::new(out_dim),
            });
        }
        if config.precondition_log_std && net.config.state_independent_std {
            blocks.push(Block {
                param: LOG_STD_BLOCK.to_string(),
                out_dim: net.log_std.len(),
                in_dim: 1,
                a: Factor::new(1),
                g: Factor::new(net.log_std.len()),
            });
        }
        let momentum = net
            .params()
            .into_iter()
            .map(|(n, p)| (n, vec![0.0; p.len()]))
            .collect();
        Kfac {
            config,
            blocks,
            momentum,
            steps: 0,
            stats_seen: false,
            stat_batches: 0,
        }
    }

    /// Folds one batch's statistics into the running factors: the layers' inputs (from the
    /// forward pass) and their output gradients under the Fisher loss (from its backward pass).
    pub fn update_stats(&mut self, inputs: &[StatInput], fisher: &Grads, batch: usize) {
        let first = !self.stats_seen;
        let decay = if self.config.stat_mean_start {
            // The k-th batch (k ≥ 2) gets weight 1/k until that falls below 1 − stat_decay.
            let k = (self.stat_batches + 1) as f32;
            self.config.stat_decay.min(1.0 - 1.0 / k)
        } else {
            self.config.stat_decay
        };
        let stat_fraction = self.config.stat_rows_fraction.clamp(1e-3, 1.0);
        for (layer_index, input) in inputs.iter().enumerate() {
            let (layer, x, positions) = (&input.layer, input.x, &input.positions);
            let Some((_, g)) = fisher.layer_out.iter().find(|(n, _)| n == layer) else {
                continue;
            };
            let s = *positions as f32;
            let b = batch as f32;
            let rows = batch * positions;
            for block in self.blocks.iter_mut().filter(|bl| {
                bl.param.starts_with(layer) && bl.param[layer.len()..].starts_with('.')
            }) {
                let out = block.out_dim;
                if block.in_dim == 1 && block.param.ends_with(".bias") {
                    // Bias: A = 1; G from the gradient summed over positions, batch mean undone.
                    block.a.update(&[1.0], decay, first);
                    let mut gs = vec![0.0; batch * out];
                    for (r, row) in g.chunks_exact(out).enumerate() {
                        for (acc, v) in gs[(r / positions) * out..(r / positions + 1) * out]
                            .iter_mut()
                            .zip(row)
                        {
                            *acc += v * b;
                        }
                    }
                    block
                        .g
                        .update(&covariance(&gs, batch, out, 1.0 / b), decay, first);
                } else {
                    let in_dim = block.in_dim;
                    let mut rng = Rng::new(
                        STAT_SUBSAMPLE_SEED
                            ^ self.steps.wrapping_mul(0x9E37_79B9_7F4A_7C15)
                            ^ (layer_index as u64) << 56,
                    );
                    let picked = stat_rows(
                        self.config.stat_subsample,
                        stat_fraction,
                        batch,
                        *positions,
                        &mut rng,
                    );
                    // Reweighted so the expectations stay unbiased.
                    let w = rows as f32 / picked.len() as f32;
                    // The exact statistics read the layer's inputs in place (conv1's patches
                    // are 146 MB a batch); only a subsample is copied.
                    let (xs, gs): (std::borrow::Cow<[f32]>, Vec<f32>) = if picked.len() == rows {
                        (
                            std::borrow::Cow::Borrowed(x),
                            g.iter().map(|v| v * b * s).collect(),
                        )
                    } else {
                        (
                            picked
                                .iter()
                                .flat_map(|&r| x[r * in_dim..(r + 1) * in_dim].iter().copied())
                                .collect(),
                            picked
                                .iter()
                                .flat_map(|&r| g[r * out..(r + 1) * out].iter().map(|v| v * b * s))
                                .collect(),
                        )
                    };
                    let a_scale = w / (s * s * b);
                    let a = match input.patch_grid.filter(|g| g.tiles_apply()) {
                        Some(grid) if picked.len() == rows => {
                            // Exact statistics of a conv whose patches share tiles: the same
                            // XᵀX with ≈ 1.9× fewer multiply-adds, ≈ 0.6× fewer again where
                            // the samples are a rollout's stacks of frames.
                            let mut a = vec![0.0; in_dim * in_dim];
                            let shared = input.frame_stream.is_some_and(|stream| {
                                frame_stream_gram(&mut a, x, batch, grid, stream, a_scale)
                            });
                            if !shared {
                                patch_gram(&mut a, x, batch, grid, a_scale);
                            }
                            a
                        }
                        _ => covariance(&xs, picked.len(), in_dim, a_scale),
                    };
                    block.a.update(&a, decay, first);
                    block.g.update(
                        &covariance(&gs, picked.len(), out, w / (b * s)),
                        decay,
                        first,
                    );
                }
            }
        }
        if let Some(block) = self.blocks.iter_mut().find(|b| b.param == LOG_STD_BLOCK) {
            // The log-std is a bias on a zero input (the reference's `AddBias`): A = 1, and G
            // from the per-sample scores, the batch mean undone.
            let scores = fisher
                .layer_out
                .iter()
                .find(|(n, _)| n == LOG_STD_BLOCK)
                .map(|(_, g)| g)
                .expect(
                    "the Fisher pass gives per-sample log-std scores when the net has a log-std",
                );
            let b = batch as f32;
            let gs: Vec<f32> = scores.iter().map(|v| v * b).collect();
            block.a.update(&[1.0], decay, first);
            block.g.update(
                &covariance(&gs, batch, block.out_dim, 1.0 / b),
                decay,
                first,
            );
        }
        self.stats_seen = true;
        self.stat_batches += 1;
    }

    /// Preconditions `grads`, clips the step's KL and applies it to `net` by momentum SGD.
    pub fn step(&mut self, net: &mut Network, grads: &Grads) -> StepReport {
        let skip = |why| StepReport {
            kl_scale: 0.0,
            skipped: Some(why),
            kl_predicted: 0.0,
            eig_ms: 0.0,
            precondition_ms: 0.0,
        };
        let t_eig = std::time::Instant::now();
        self.steps += 1;
        if !self.stats_seen {
            return skip("no factor statistics yet");
        }
        if self.steps <= self.config.warmup_steps {
            // Warm-up: statistics only; not a guard's refusal.
            return StepReport {
                skipped: None,
                ..skip("")
            };
        }
        if (self.steps - 1) % self.config.eig_every == 0
            || self.blocks.iter().all(|b| b.a.d.iter().all(|v| *v == 0.0))
        {
            for b in &mut self.blocks {
                if !(b.a.decompose() && b.g.decompose()) {
                    return skip("eigendecomposition failed or a factor is not finite");
                }
            }
        }
        let eig_ms = t_eig.elapsed().as_secs_f32() * 1e3;
        let t_pre = std::time::Instant::now();
        let lambda = self.config.damping;
        let mut updates: Vec<(String, Vec<f32>)> = Vec::new();
        // Σ(V·∇W), in all and split into the value head's share and the rest's.
        let (mut vg, mut vg_value, mut vg_rest) = (0.0f64, 0.0f64, 0.0f64);
        for (name, g) in &grads.named {
            let v = match self.blocks.iter().find(|b| &b.param == name) {
                Some(b) => precondition(b, g, lambda),
                // The state-independent log-std without `precondition_log_std`: plain gradient.
                None => g.clone(),
            };
            let dot = v
                .iter()
                .zip(g)
                .map(|(a, b)| (*a as f64) * (*b as f64))
                .sum::<f64>();
            vg += dot;
            if name.starts_with("value.") {
                vg_value += dot;
            } else {
                vg_rest += dot;
            }
            updates.push((name.clone(), v));
        }
        let lr = self.config.lr as f64;
        let vg_lr2 = vg * lr * lr;
        if !(vg_lr2.is_finite() && vg_lr2 > 0.0) {
            return skip("Σ(V·∇W) is not positive");
        }
        let nu_of = |vg_lr2: f64| (self.config.kl_clip as f64 / vg_lr2).sqrt().min(1.0) as f32;
        let own = self.config.value_own_trust_region;
        let (nu, nu_value) = if own {
            let (rest, value) = (vg_rest * lr * lr, vg_value * lr * lr);
            if !(rest.is_finite() && rest > 0.0) {
                return skip("Σ(V·∇W) is not positive");
            }
            // A value head with no gradient (all returns met) takes no step.
            let nu_v = if value.is_finite() && value > 0.0 {
                nu_of(value)
            } else {
                0.0
            };
            (nu_of(rest), nu_v)
        } else {
            let nu = nu_of(vg_lr2);
            (nu, nu)
        };
        let (mom, step_lr) = (
            self.config.momentum,
            self.config.lr * (1.0 - self.config.momentum),
        );
        // The new momentum buffers, Δ = step_lr·buffer, and the KL the factors predict for Δ.
        let mut buffers: Vec<(String, Vec<f32>)> = Vec::with_capacity(updates.len());
        let mut kl_predicted = 0.0f64;
        for (name, v) in updates {
            let old = &self
                .momentum
                .iter()
                .find(|(n, _)| *n == name)
                .expect("every parameter has a buffer") // built from params()
                .1;
            let scale = if name.starts_with("value.") {
                nu_value
            } else {
                nu
            };
            let buf: Vec<f32> = old
                .iter()
                .zip(&v)
                .map(|(b, vi)| mom * b + scale * vi)
                .collect();
            if let Some(block) = self.blocks.iter().find(|b| b.param == name) {
                let delta: Vec<f32> = buf.iter().map(|b| step_lr * b).collect();
                kl_predicted += 0.5 * fisher_quadratic(block, &delta);
            }
            buffers.push((name, buf));
        }
        let target = 0.5 * self.config.kl_clip as f64;
        let total_scale = if self.config.clip_total_step && kl_predicted > target {
            (target / kl_predicted).sqrt() as f32
        } else {
            1.0
        };
        kl_predicted *= (total_scale as f64).powi(2);
        for (name, buf) in buffers {
            let p = net
                .param_mut(&name)
                .expect("gradients are named by parameter path"); // same names
            let slot = &mut self
                .momentum
                .iter_mut()
                .find(|(n, _)| *n == name)
                .expect("every parameter has a buffer") // built from params()
                .1;
            for ((pi, bi), new) in p.iter_mut().zip(slot.iter_mut()).zip(&buf) {
                *bi = total_scale * new;
                *pi -= step_lr * *bi;
            }
        }
        StepReport {
            kl_scale: nu,
            skipped: None,
            kl_predicted: kl_predicted as f32,
            eig_ms,
            precondition_ms: t_pre.elapsed().as_secs_f32() * 1e3,
        }
    }
}

/// ⟨GΔA, Δ⟩ = vec(Δ)ᵀ(G ⊗ A)vec(Δ) for a block's running factors and a step Δ `[out, in]`.
pub fn fisher_quadratic(b: &Block, delta: &[f32]) -> f64 {
    let (o, i) = (b.out_dim, b.in_dim);
    let mut gd = vec![0.0; o * i];
    matmul(
        &mut gd,
        MatView::new(&b.g.running, o, o),
        MatView::new(delta, o, i),
        false,
    );
    let mut gda = vec![0.0; o * i];
    matmul(
        &mut gda,
        MatView::new(&gd, o, i),
        MatView::new(&b.a.running, i, i),
        false,
    );
    gda.iter()
        .zip(delta)
        .map(|(x, d)| *x as f64 * *d as f64)
        .sum()
}

/// V = Q_g[(Q_gᵀ ∇W Q_a) ⊘ (d_g d_aᵀ + λ)]Q_aᵀ for a block, with ∇W `[out, in]`.
pub fn precondition(b: &Block, grad: &[f32], lambda: f32) -> Vec<f32> {
    let (o, i) = (b.out_dim, b.in_dim);
    let mut t1 = vec![0.0; o * i];
    matmul(
        &mut t1,
        MatView::new(&b.g.q, o, o).t(),
        MatView::new(grad, o, i),
        false,
    );
    let mut t2 = vec![0.0; o * i];
    matmul(
        &mut t2,
        MatView::new(&t1, o, i),
        MatView::new(&b.a.q, i, i),
        false,
    );
    for r in 0..o {
        for c in 0..i {
            t2[r * i + c] /= b.g.d[r] * b.a.d[c] + lambda;
        }
    }
    let mut t3 = vec![0.0; o * i];
    matmul(
        &mut t3,
        MatView::new(&b.g.q, o, o),
        MatView::new(&t2, o, i),
        false,
    );
    let mut v = vec![0.0; o * i];
    matmul(
        &mut v,
        MatView::new(&t3, o, i),
        MatView::new(&b.a.q, i, i).t(),
        false,
    );
    v
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::layers::Conv2d;
    use corvid_env::rng::Rng;

    fn spd(rng: &mut Rng, n: usize) -> Vec<f32> {
        let x: Vec<f32> = (0..n * (n + 2)).map(|_| rng.uniform(-1.0, 1.0)).collect();
        covariance(&x, n + 2, n, 1.0 / (n + 2) as f32)
    }

    /// Solves M v = b densely (Gaussian elimination with partial pivoting, f64).
    fn solve(mut m: Vec<f64>, mut b: Vec<f64>, n: usize) -> Vec<f64> {
        for c in 0..n {
            let p = (c..n)
                .max_by(|&x, &y| m[x * n + c].abs().total_cmp(&m[y * n + c].abs()))
                .unwrap();
            for k in 0..n {
                m.swap(c * n + k, p * n + k);
            }
            b.swap(c, p);
            for r in c + 1..n {
                let f = m[r * n + c] / m[c * n + c];
                for k in c..n {
                    m[r * n + k] -= f * m[c * n + k];
                }
                b[r] -= f * b[c];
            }
        }
        let mut x = vec![0.0; n];
        for r in (0..n).rev() {
            let s: f64 = (r + 1..n).map(|k| m[r * n + k] * x[k]).sum();
            x[r] = (b[r] - s) / m[r * n + r];
        }
        x
    }

    #[test]
    fn preconditioned_gradient_equals_the_dense_kronecker_solve() {
        let mut rng = Rng::new(11);
        let (o, i) = (3, 4);
        let mut block = Block {
            param: "x.weight".into(),
            out_dim: o,
            in_dim: i,
            a: Factor::new(i),
            g: Factor::new(o),
        };
        block.a.running = spd(&mut rng, i);
        block.g.running = spd(&mut rng, o);
        assert!(block.a.decompose() && block.g.decompose());
        let grad: Vec<f32> = (0..o * i).map(|_| rng.uniform(-1.0, 1.0)).collect();
        let lambda = 0.05;
        let v = precondition(&block, &grad, lambda);
        // (G ⊗ A + λI) vec(V) = vec(∇W), with vec row-major: index r·i + c.
        let n = o * i;
        let mut m = vec![0.0f64; n * n];
        for r in 0..o {
            for c in 0..i {
                for r2 in 0..o {
                    for c2 in 0..i {
                        m[(r * i + c) * n + r2 * i + c2] =
                            (block.g.running[r * o + r2] * block.a.running[c * i + c2]) as f64;
                    }
                }
                m[(r * i + c) * n + r * i + c] += lambda as f64;
            }
        }
        let want = solve(m, grad.iter().map(|v| *v as f64).collect(), n);
        for k in 0..n {
            assert!(
                (v[k] as f64 - want[k]).abs() < 1e-3 * want[k].abs().max(1.0),
                "{k}: {} vs {}",
                v[k],
                want[k]
            );
        }
    }

    /// Every conv layer of the paper's network (strides 4, 2 and 1), plus a small odd one: the
    /// factors from the layer's im2col rows equal a brute-force loop over samples and output
    /// positions that reads the patches straight from the NHWC input.
    #[test]
    fn conv_factors_equal_a_brute_force_per_sample_computation() {
        // (in_c, out_c, k, stride, h, w): conv1..3 of the paper's network and a small one.
        for (in_c, out_c, k, stride, h, w) in [
            (12, 32, 8, 4, 55, 48),
            (32, 64, 4, 2, 12, 11),
            (64, 32, 3, 1, 5, 4),
            (2, 3, 3, 2, 7, 7),
        ] {
            conv_factors_match_brute_force(in_c, out_c, k, stride, h, w);
        }
    }

    fn conv_factors_match_brute_force(
        in_c: usize,
        out_c: usize,
        k: usize,
        stride: usize,
        h: usize,
        w: usize,
    ) {
        let mut rng = Rng::new(12 + k as u64);
        let conv = Conv2d::new(in_c, out_c, k, stride, &mut rng);
        let batch = 2;
        let x: Vec<f32> = (0..batch * h * w * in_c)
            .map(|_| rng.uniform(-1.0, 1.0))
            .collect();
        let (_, patches) = conv.forward(&x, batch, h, w);
        let (ho, wo) = conv.out_hw(h, w);
        let s = ho * wo;
        let g: Vec<f32> = (0..batch * s * out_c)
            .map(|_| rng.uniform(-1.0, 1.0) / batch as f32)
            .collect();
        let net = Network::new(Default::default(), 0);
        let mut kfac = Kfac::new(KfacConfig::default(), &net);
        let p = in_c * k * k;
        // Put a block shaped like this conv in front.
        kfac.blocks = vec![
            Block {
                param: "trunk.conv1.weight".into(),
                out_dim: out_c,
                in_dim: p,
                a: Factor::new(p),
                g: Factor::new(out_c),
            },
            Block {
                param: "trunk.conv1.bias".into(),
                out_dim: out_c,
                in_dim: 1,
                a: Factor::new(1),
                g: Factor::new(out_c),
            },
        ];
        let grads = Grads {
            named: vec![],
            layer_out: vec![("trunk.conv1".into(), g.clone())],
        };
        let input = StatInput {
            layer: "trunk.conv1",
            x: &patches,
            positions: s,
            // Kernels of twice the stride (conv1, conv2) take the tiled product.
            patch_grid: Some(conv.patch_grid(h, w)),
            frame_stream: None,
        };
        kfac.update_stats(&[input], &grads, batch);
        // Brute force: loop over samples and positions, straight from the definitions; the
        // patch (feature order c_in·kh·kw) is read from the input, not from im2col.
        let (bf, sf) = (batch as f64, s as f64);
        let mut a = vec![0.0f64; p * p];
        let mut gg = vec![0.0f64; out_c * out_c];
        let mut gb = vec![0.0f64; out_c * out_c];
        let mut patch = vec![0.0f64; p];
        for b in 0..batch {
            let mut gsum = vec![0.0f64; out_c];
            for oy in 0..ho {
                for ox in 0..wo {
                    for c in 0..in_c {
                        for i in 0..k {
                            for j in 0..k {
                                let (y, xx) = (oy * stride + i, ox * stride + j);
                                patch[(c * k + i) * k + j] =
                                    x[((b * h + y) * w + xx) * in_c + c] as f64;
                            }
                        }
                    }
                    for u in 0..p {
                        for v in 0..p {
                            a[u * p + v] += (patch[u] / sf) * (patch[v] / sf) / bf;
                        }
                    }
                    let row = b * s + oy * wo + ox;
                    let gr = &g[row * out_c..(row + 1) * out_c];
                    for u in 0..out_c {
                        gsum[u] += gr[u] as f64 * bf;
                        for v in 0..out_c {
                            gg[u * out_c + v] +=
                                (gr[u] as f64 * bf * sf) * (gr[v] as f64 * bf * sf) / (bf * sf);
                        }
                    }
                }
            }
            for u in 0..out_c {
                for v in 0..out_c {
                    gb[u * out_c + v] += gsum[u] * gsum[v] / bf;
                }
            }
        }
        let close = |x: &[f32], y: &[f64]| {
            x.iter()
                .zip(y)
                .all(|(a, b)| ((*a as f64) - b).abs() < 1e-4 * b.abs().max(1.0))
        };
        let shape = format!("conv {in_c}->{out_c} k{k} s{stride} on {h}x{w}");
        assert!(close(&kfac.blocks[0].a.running, &a), "A of {shape}");
        assert!(close(&kfac.blocks[0].g.running, &gg), "G of {shape}");
        assert!(close(&kfac.blocks[1].g.running, &gb), "bias G of {shape}");
        assert_eq!(kfac.blocks[1].a.running, vec![1.0]);
    }

    /// The log-std block (the reference's `AddBias`) is built only when asked for, and its G
    /// estimates a Gaussian's Fisher of log σ, which is 2·I: E[(z² − 1)²] = 2 and
    /// E[(z_i² − 1)(z_j² − 1)] = 0 for i ≠ j. Statistics through the real Fisher pass.
    #[test]
    fn the_log_std_block_estimates_the_gaussian_fisher_of_log_sigma() {
        use crate::network::{NetConfig, ACTION_DIM, IMAGE_HW, PROPRIO_IN, STACK};
        let cfg = NetConfig {
            state_independent_std: true,
            ..NetConfig::default()
        };
        let mut net = Network::new(cfg, 2);
        net.log_std = vec![-0.5, 0.0, 0.3, -1.2];
        let plain = Kfac::new(KfacConfig::default(), &net);
        assert!(plain.blocks.iter().all(|b| b.param != LOG_STD_BLOCK));
        let on = KfacConfig {
            precondition_log_std: true,
            stat_mean_start: true,
            ..KfacConfig::default()
        };
        let paper_head = Network::new(NetConfig::default(), 2);
        assert!(
            Kfac::new(on, &paper_head)
                .blocks
                .iter()
                .all(|b| b.param != LOG_STD_BLOCK),
            "no block without a state-independent log-std"
        );
        let mut kfac = Kfac::new(on, &net);
        let mut rng = Rng::new(9);
        let (n, frame) = (64, IMAGE_HW.0 * IMAGE_HW.1 * 3);
        for _ in 0..48 {
            let px: Vec<u8> = (0..n * STACK * frame)
                .map(|_| rng.below(256) as u8)
                .collect();
            let pr: Vec<f32> = (0..n * PROPRIO_IN)
                .map(|_| rng.uniform(-1.0, 1.0))
                .collect();
            let f = net.forward(&px, &pr, n);
            let actions: Vec<f32> = f
                .mean
                .iter()
                .zip(&f.std)
                .map(|(m, s)| m + s * crate::policy::standard_normal(&mut rng))
                .collect();
            let w = vec![-1.0 / n as f32; n];
            let (dm, ds) = crate::policy::log_prob_grads(&f.mean, &f.std, &actions, &w, ACTION_DIM);
            let fisher = net.backward_layer_outputs(&f, &dm, &ds, &vec![0.0; n]);
            kfac.update_stats(&[], &fisher, n);
        }
        let block = kfac
            .blocks
            .iter()
            .find(|b| b.param == LOG_STD_BLOCK)
            .unwrap();
        assert_eq!(
            (block.out_dim, block.in_dim, &block.a.running),
            (4, 1, &vec![1.0])
        );
        for i in 0..4 {
            for j in 0..4 {
                let (g, want) = (block.g.running[i * 4 + j], if i == j { 2.0 } else { 0.0 });
                // 3,072 samples: the diagonal's standard error is √56/55 ≈ 0.14, the rest's 0.04.
                let tol = if i == j { 0.45 } else { 0.15 };
                assert!((g - want).abs() < tol, "G[{i}][{j}] = {g}, want {want}");
            }
        }
    }

    /// With its own trust region, the value head's gradient no longer shrinks the policy's
    /// step; with the shared one (the paper's) a large value gradient does.
    #[test]
    fn the_value_heads_own_trust_region_leaves_the_policys_step_alone() {
        let net = Network::new(Default::default(), 1);
        let mut rng = Rng::new(2);
        let base: Vec<(String, Vec<f32>)> = net
            .params()
            .into_iter()
            .map(|(n, p)| (n, p.iter().map(|_| rng.uniform(-1.0, 1.0)).collect()))
            .collect();
        let step = |own: bool, value_scale: f32| {
            let config = KfacConfig {
                value_own_trust_region: own,
                momentum: 0.0,
                ..KfacConfig::default()
            };
            let mut kfac = Kfac::new(config, &net);
            for b in &mut kfac.blocks {
                for f in [&mut b.a, &mut b.g] {
                    f.running = (0..f.dim * f.dim)
                        .map(|k| if k % (f.dim + 1) == 0 { 1.0 } else { 0.0 })
                        .collect();
                }
            }
            kfac.stats_seen = true;
            let grads = Grads {
                named: base
                    .iter()
                    .map(|(n, g)| {
                        let s = if n.starts_with("value.") {
                            value_scale
                        } else {
                            1.0
                        };
                        (n.clone(), g.iter().map(|v| v * s).collect())
                    })
                    .collect(),
                layer_out: vec![],
            };
            let mut moved = net.clone();
            let report = kfac.step(&mut moved, &grads);
            assert!(report.skipped.is_none());
            let delta = |name: &str| -> Vec<f32> {
                let (a, b) = (net.params(), moved.params());
                let i = a.iter().position(|(n, _)| n == name).unwrap();
                a[i].1.iter().zip(b[i].1).map(|(x, y)| y - x).collect()
            };
            (
                delta("policy.fc1.weight"),
                delta("value.fc1.weight"),
                report.kl_scale,
            )
        };
        let (p1, v1, nu1) = step(true, 1.0);
        let (p2, v2, nu2) = step(true, 1000.0);
        assert_eq!(
            (p1.clone(), nu1),
            (p2, nu2),
            "own region: the policy's step is unchanged"
        );
        assert!(nu1 < 1.0, "the clip binds in this test");
        assert!(v1.iter().zip(&v2).any(|(a, b)| a != b));
        let (s1, _, nu_s1) = step(false, 1.0);
        let (s2, _, nu_s2) = step(false, 1000.0);
        assert!(
            nu_s2 < nu_s1 && s1 != s2,
            "shared region: the value's gradient shrinks ν"
        );
    }

    #[test]
    fn guards_skip_bad_steps() {
        let mut net = Network::new(Default::default(), 0);
        let before = net.clone();
        let mut kfac = Kfac::new(KfacConfig::default(), &net);
        let zero = Grads {
            named: net
                .params()
                .into_iter()
                .map(|(n, p)| (n, vec![0.0; p.len()]))
                .collect(),
            layer_out: vec![],
        };
        assert_eq!(
            kfac.step(&mut net, &zero).skipped,
            Some("no factor statistics yet")
        );
        kfac.stats_seen = true;
        kfac.blocks[0].a.running[0] = f32::NAN;
        assert!(kfac
            .step(&mut net, &zero)
            .skipped
            .unwrap()
            .contains("eigendecomposition"));
        kfac.blocks[0].a.running[0] = 1.0;
        kfac.steps = 0;
        assert_eq!(
            kfac.step(&mut net, &zero).skipped,
            Some("Σ(V·∇W) is not positive")
        );
        assert_eq!(net, before, "skipped steps change nothing");
    }
}
