//! The matrix products the learner runs, timed on their own shapes (`corvid bench gemm`), beside
//! the machine's measured peak (a 2048³ product through the same kernels), so that every speed
//! figure is a share of what this processor can do rather than a guess. Also the floating-point
//! work of one update's phases, so `corvid bench train` can give each phase's GFLOP/s.

use std::time::Instant;

use crate::layers::Conv2d;
use crate::linalg::{gram, matmul, matmul_tn_rows, Mat};
use crate::network::{NetConfig, Network, IMAGE_HW, PROPRIO_IN, STACK, TRUNK_OUT};
use crate::patch_gram::{frame_stream_gram, patch_gram, FrameStream, PatchGrid};

/// How a product is computed (each maps to one function of [`crate::linalg`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// `[m, k] · [k, n]` by [`matmul`].
    Product,
    /// `xᵀx` of `x` `[k, m]` (m = n) by [`gram`]: the lower triangle only.
    Gram,
    /// `aᵀ·b` of `a` `[k, m]`, `b` `[k, n]` by [`matmul_tn_rows`] (weight gradients).
    TransposedRows,
    /// `xᵀx` of a conv's patch matrix `x` `[k, m]` from the tiles its patches share, by
    /// [`patch_gram`] (kernel twice the stride); counted as the Gram's work, so its GFLOP/s is
    /// an effective rate that can pass the peak.
    TiledGram(PatchGrid),
    /// The same from the frames and tiles that a rollout's consecutive stacks share, by
    /// [`frame_stream_gram`], on `k / positions` samples of `stride` workers' frame streams;
    /// an effective rate too.
    FrameStreamGram(PatchGrid, FrameStream),
}

/// One product of the learner.
#[derive(Debug, Clone, PartialEq)]
pub struct Case {
    /// Short name (`conv1.factor_a`).
    pub name: String,
    /// What it is, in words.
    pub what: &'static str,
    /// Output rows.
    pub m: usize,
    /// Output columns.
    pub n: usize,
    /// Inner dimension.
    pub k: usize,
    /// How it is computed.
    pub kind: Kind,
}

impl Case {
    /// Floating-point operations it does: 2mnk for a product, k·m·(m + 1) for a Gram (its
    /// triangle, the work that is needed).
    pub fn flops(&self) -> f64 {
        match self.kind {
            Kind::Gram | Kind::TiledGram(_) | Kind::FrameStreamGram(..) => {
                self.k as f64 * self.m as f64 * (self.m as f64 + 1.0)
            }
            _ => 2.0 * self.m as f64 * self.n as f64 * self.k as f64,
        }
    }
}

/// A timed case.
#[derive(Debug, Clone, PartialEq)]
pub struct Timing {
    /// The case.
    pub case: Case,
    /// Median wall time (ms).
    pub ms: f64,
    /// Achieved GFLOP/s at the median.
    pub gflops: f64,
}

/// The SIMD kernel family the products run on this processor: the matrix kernels (faer's, over
/// `private-gemm-x86` on x86-64) pick it at run time, so one binary runs everywhere.
pub fn kernel() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            return "avx512";
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            return "avx2+fma";
        }
        "scalar"
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        "portable"
    }
}

/// The processor's model name (`/proc/cpuinfo`), or "unknown".
pub fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| "unknown".into())
}

/// The square product that measures the machine's peak through the same kernels.
pub fn peak_case() -> Case {
    Case {
        name: "peak".into(),
        what: "2048 × 2048 × 2048 product: the machine's peak through these kernels",
        m: 2048,
        n: 2048,
        k: 2048,
        kind: Kind::Product,
    }
}

/// The products of one update of the paper's network: the rollout's forward at
/// `rollout_batch`, and the learner's forward, backward and factor products at `update_batch`.
pub fn learner_cases(rollout_batch: usize, update_batch: usize) -> Vec<Case> {
    let net = Network::new(NetConfig::default(), 0);
    let mut cases = Vec::new();
    let mut hw = IMAGE_HW;
    let convs = [&net.conv1, &net.conv2, &net.conv3];
    for (i, conv) in convs.iter().enumerate() {
        let (ho, wo) = conv.out_hw(hw.0, hw.1);
        let s = ho * wo;
        let (p, c) = (conv.patch_len(), conv.out_c);
        let l = i + 1;
        if i == 0 {
            cases.push(Case {
                name: format!("conv{l}.forward.rollout"),
                what: "patches · Wᵀ at the rollout's batch",
                m: rollout_batch * s,
                n: c,
                k: p,
                kind: Kind::Product,
            });
        }
        cases.push(Case {
            name: format!("conv{l}.forward"),
            what: "patches · Wᵀ at the update's batch",
            m: update_batch * s,
            n: c,
            k: p,
            kind: Kind::Product,
        });
        cases.push(Case {
            name: format!("conv{l}.weight_grad"),
            what: "dyᵀ · patches (inner dimension batch · positions)",
            m: c,
            n: p,
            k: update_batch * s,
            kind: Kind::TransposedRows,
        });
        if i > 0 {
            cases.push(Case {
                name: format!("conv{l}.input_grad"),
                what: "dy · W (before col2im)",
                m: update_batch * s,
                n: p,
                k: c,
                kind: Kind::Product,
            });
        }
        cases.push(Case {
            name: format!("conv{l}.factor_a"),
            what: "K-FAC's A: patchesᵀ · patches",
            m: p,
            n: p,
            k: update_batch * s,
            kind: Kind::Gram,
        });
        let grid = conv.patch_grid(hw.0, hw.1);
        if grid.tiles_apply() {
            cases.push(Case {
                name: format!("conv{l}.factor_a.tiled"),
                what: "K-FAC's A from the shared tiles (what the learner runs outside a rollout's frame stream; effective rate)",
                m: p,
                n: p,
                k: update_batch * s,
                kind: Kind::TiledGram(grid),
            });
            if i == 0 {
                cases.push(Case {
                    name: format!("conv{l}.factor_a.frames"),
                    what: "K-FAC's A from the frames and tiles a rollout's stacks share (what the learner runs on a rollout; effective rate)",
                    m: p,
                    n: p,
                    k: update_batch * s,
                    kind: Kind::FrameStreamGram(
                        grid,
                        FrameStream {
                            slots: STACK,
                            stride: rollout_batch,
                        },
                    ),
                });
            }
        }
        hw = (ho, wo);
    }
    cases.push(Case {
        name: "fc.forward".into(),
        what: "trunk FC at the update's batch",
        m: update_batch,
        n: TRUNK_OUT,
        k: net.fc.in_dim,
        kind: Kind::Product,
    });
    cases.push(Case {
        name: "fc.factor_g".into(),
        what: "K-FAC's G of the trunk FC: gᵀg",
        m: TRUNK_OUT,
        n: TRUNK_OUT,
        k: update_batch,
        kind: Kind::Gram,
    });
    cases.push(Case {
        name: "policy_fc1.forward".into(),
        what: "first policy layer (trunk + proprioception in)",
        m: update_batch,
        n: net.pi[0].out_dim,
        k: TRUNK_OUT + PROPRIO_IN,
        kind: Kind::Product,
    });
    cases
}

/// Times `case` (median of `reps`, after one untimed run) on deterministic data.
pub fn time_case(case: &Case, reps: usize) -> Timing {
    let fill = |len: usize, salt: usize| -> Vec<f32> {
        (0..len)
            .map(|i| (((i * 7919 + salt) % 1013) as f32 - 506.0) / 512.0)
            .collect()
    };
    let (m, n, k) = (case.m, case.n, case.k);
    let mut run: Box<dyn FnMut()> = match case.kind {
        Kind::Product => {
            let (a, b) = (fill(m * k, 1), fill(k * n, 2));
            let mut out = vec![0.0; m * n];
            Box::new(move || matmul(&mut out, Mat::new(&a, m, k), Mat::new(&b, k, n), false))
        }
        Kind::Gram => {
            let x = fill(k * m, 3);
            let mut out = vec![0.0; m * m];
            Box::new(move || gram(&mut out, &x, k, m, 1.0))
        }
        Kind::TiledGram(grid) => {
            let x = fill(k * m, 3);
            let mut out = vec![0.0; m * m];
            let batch = k / (grid.out_h * grid.out_w);
            Box::new(move || patch_gram(&mut out, &x, batch, grid, 1.0))
        }
        Kind::FrameStreamGram(grid, stream) => {
            // `stream.stride` workers' streams of distinct frames, stacked, step-major.
            let batch = k / (grid.out_h * grid.out_w);
            let (h, w) = (
                (grid.out_h - 1) * grid.stride + grid.k,
                (grid.out_w - 1) * grid.stride + grid.k,
            );
            let frame = grid.in_c / stream.slots * h * w;
            let steps = batch.div_ceil(stream.stride);
            let frames = fill((steps + stream.slots) * stream.stride * frame, 6);
            let mut planar = vec![0.0f32; batch * grid.in_c * h * w];
            for (sample, stack) in planar.chunks_exact_mut(grid.in_c * h * w).enumerate() {
                let (t, worker) = (sample / stream.stride, sample % stream.stride);
                for (slot, plane) in stack.chunks_exact_mut(frame).enumerate() {
                    let at = ((t + slot) * stream.stride + worker) * frame;
                    plane.copy_from_slice(&frames[at..at + frame]);
                }
            }
            let conv = Conv2d::new(
                grid.in_c,
                1,
                grid.k,
                grid.stride,
                &mut corvid_env::rng::Rng::new(0),
            );
            let mut x = vec![0.0; k * m];
            conv.im2col_planar_into(&planar, batch, h, w, &mut x);
            let mut out = vec![0.0; m * m];
            Box::new(move || {
                if !frame_stream_gram(&mut out, &x, batch, grid, stream, 1.0) {
                    patch_gram(&mut out, &x, batch, grid, 1.0);
                }
            })
        }
        Kind::TransposedRows => {
            let (a, b) = (fill(k * m, 4), fill(k * n, 5));
            let mut out = vec![0.0; m * n];
            Box::new(move || matmul_tn_rows(&mut out, &a, &b, k, m, n))
        }
    };
    run();
    let mut ms: Vec<f64> = (0..reps.max(1))
        .map(|_| {
            let t = Instant::now();
            run();
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    ms.sort_by(f64::total_cmp);
    let median = ms[ms.len() / 2];
    Timing {
        case: case.clone(),
        ms: median,
        gflops: case.flops() / (median * 1e6),
    }
}

/// Floating-point work (GFLOP) of one update's phases for the paper's network at
/// `update_batch`, with the factor statistics on `stat_fraction` of the conv rows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhaseWork {
    /// The learner's forward and loss backward (conv1's input gradient is not computed).
    pub forward_backward: f64,
    /// The Fisher backward (layer-output gradients only: no conv weight gradients).
    pub fisher: f64,
    /// The factor products (every A and G).
    pub factors: f64,
    /// The KL pass (one forward).
    pub kl: f64,
}

/// The work of one update's phases (products only: element-wise work is not counted).
pub fn phase_work(update_batch: usize, stat_fraction: f64) -> PhaseWork {
    let mut fwd = 0.0;
    let mut bwd = 0.0;
    let mut fisher = 0.0;
    let mut factors = 0.0;
    for c in learner_cases(1, update_batch) {
        let f = c.flops() / 1e9;
        if c.name.ends_with(".forward") {
            fwd += f;
        } else if c.name.ends_with(".weight_grad") {
            bwd += f;
        } else if c.name.ends_with(".input_grad") {
            bwd += f;
            fisher += f;
        } else if c.name.starts_with("conv") && c.name.ends_with(".factor_a") {
            factors += f * stat_fraction;
        } else if c.kind == Kind::Gram {
            factors += f;
        }
    }
    PhaseWork {
        forward_backward: fwd + bwd,
        fisher,
        factors,
        kl: fwd,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cases_follow_the_papers_network() {
        let cases = learner_cases(12, 360);
        let a1 = cases.iter().find(|c| c.name == "conv1.factor_a").unwrap();
        // conv1: 8 × 8 kernels over 12 channels, stride 4 on 55 × 48: 12 × 11 positions.
        assert_eq!((a1.m, a1.k), (768, 360 * 132));
        let r = cases
            .iter()
            .find(|c| c.name == "conv1.forward.rollout")
            .unwrap();
        assert_eq!((r.m, r.n, r.k), (12 * 132, 32, 768));
        let t = time_case(
            &Case {
                name: "tiny".into(),
                what: "",
                m: 8,
                n: 8,
                k: 8,
                kind: Kind::Gram,
            },
            3,
        );
        assert!(t.ms >= 0.0 && t.gflops.is_finite());
        let w = phase_work(360, 1.0);
        assert!(w.factors > 30.0 && w.factors < 40.0, "{w:?}"); // conv1's A alone ≈ 28 GFLOP
    }
}
