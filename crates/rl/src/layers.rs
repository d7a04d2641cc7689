//! The network's layers written out, each with `forward` and `backward`, handing back what
//! K-FAC needs: every layer's input (for conv layers, its im2col patches) and the gradient at
//! its output. Tensors are row-major `f32` buffers; images are NHWC.

use rayon::prelude::*;

use crate::linalg::{matmul, matmul_tn_rows, Mat};
use corvid_env::rng::Rng;

/// Slope of the Leaky ReLU for negative inputs.
pub const LEAKY_SLOPE: f32 = 0.01;

/// Gradients of a layer's parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamGrads {
    /// d loss / d weight, same shape as the weight.
    pub weight: Vec<f32>,
    /// d loss / d bias.
    pub bias: Vec<f32>,
}

/// Uniform initialisation in ±√(6 / (fan_in + fan_out)) (Glorot), zero biases.
fn glorot(rng: &mut Rng, fan_in: usize, fan_out: usize) -> Vec<f32> {
    let a = (6.0 / (fan_in + fan_out) as f32).sqrt();
    (0..fan_in * fan_out).map(|_| rng.uniform(-a, a)).collect()
}

/// A fully connected layer, y = x·Wᵀ + b.
#[derive(Debug, Clone, PartialEq)]
pub struct Linear {
    /// Input features.
    pub in_dim: usize,
    /// Output features.
    pub out_dim: usize,
    /// Weight, `[out_dim, in_dim]`.
    pub weight: Vec<f32>,
    /// Bias, `[out_dim]`.
    pub bias: Vec<f32>,
}

impl Linear {
    /// A layer with Glorot-uniform weights and zero biases.
    pub fn new(in_dim: usize, out_dim: usize, rng: &mut Rng) -> Linear {
        Linear {
            in_dim,
            out_dim,
            weight: glorot(rng, in_dim, out_dim),
            bias: vec![0.0; out_dim],
        }
    }

    /// # Shapes
    /// `x`: `[batch, in_dim]` → `[batch, out_dim]`.
    pub fn forward(&self, x: &[f32], batch: usize) -> Vec<f32> {
        let mut y = vec![0.0; batch * self.out_dim];
        for row in y.chunks_exact_mut(self.out_dim) {
            row.copy_from_slice(&self.bias);
        }
        matmul(
            &mut y,
            Mat::new(x, batch, self.in_dim),
            Mat::new(&self.weight, self.out_dim, self.in_dim).t(),
            true,
        );
        y
    }

    /// Gradients from the forward input `x` and the output gradient `dy`.
    ///
    /// # Shapes
    /// `x`: `[batch, in_dim]`, `dy`: `[batch, out_dim]` → dx `[batch, in_dim]`.
    pub fn backward(&self, x: &[f32], dy: &[f32], batch: usize) -> (Vec<f32>, ParamGrads) {
        let mut dw = vec![0.0; self.out_dim * self.in_dim];
        matmul(
            &mut dw,
            Mat::new(dy, batch, self.out_dim).t(),
            Mat::new(x, batch, self.in_dim),
            false,
        );
        let mut db = vec![0.0; self.out_dim];
        for row in dy.chunks_exact(self.out_dim) {
            for (d, g) in db.iter_mut().zip(row) {
                *d += g;
            }
        }
        let mut dx = vec![0.0; batch * self.in_dim];
        matmul(
            &mut dx,
            Mat::new(dy, batch, self.out_dim),
            Mat::new(&self.weight, self.out_dim, self.in_dim),
            false,
        );
        (
            dx,
            ParamGrads {
                weight: dw,
                bias: db,
            },
        )
    }
}

/// A 2-D convolution without padding, as im2col + GEMM. Patch features are ordered
/// (C_in, kh, kw), the order K-FAC's conv factors use.
#[derive(Debug, Clone, PartialEq)]
pub struct Conv2d {
    /// Input channels.
    pub in_c: usize,
    /// Output channels.
    pub out_c: usize,
    /// Kernel size (square).
    pub k: usize,
    /// Stride.
    pub stride: usize,
    /// Weight, `[out_c, in_c·k·k]`.
    pub weight: Vec<f32>,
    /// Bias, `[out_c]`.
    pub bias: Vec<f32>,
}

impl Conv2d {
    /// A layer with Glorot-uniform weights and zero biases.
    pub fn new(in_c: usize, out_c: usize, k: usize, stride: usize, rng: &mut Rng) -> Conv2d {
        let fan_in = in_c * k * k;
        let fan_out = out_c * k * k;
        let a = (6.0 / (fan_in + fan_out) as f32).sqrt();
        let weight = (0..out_c * fan_in).map(|_| rng.uniform(-a, a)).collect();
        Conv2d {
            in_c,
            out_c,
            k,
            stride,
            weight,
            bias: vec![0.0; out_c],
        }
    }

    /// Output height and width for an input of `h × w`.
    pub fn out_hw(&self, h: usize, w: usize) -> (usize, usize) {
        (
            (h - self.k) / self.stride + 1,
            (w - self.k) / self.stride + 1,
        )
    }

    /// The layout of its patches for an input of `h × w` (for [`crate::patch_gram`]).
    pub fn patch_grid(&self, h: usize, w: usize) -> crate::patch_gram::PatchGrid {
        let (out_h, out_w) = self.out_hw(h, w);
        crate::patch_gram::PatchGrid {
            in_c: self.in_c,
            k: self.k,
            stride: self.stride,
            out_h,
            out_w,
        }
    }

    /// Length of one patch: in_c·k·k.
    pub fn patch_len(&self) -> usize {
        self.in_c * self.k * self.k
    }

    /// # Shapes
    /// `x`: `[batch, h, w, in_c]` → patches `[batch·ho·wo, in_c·k·k]`.
    pub fn im2col(&self, x: &[f32], batch: usize, h: usize, w: usize) -> Vec<f32> {
        let (ho, wo) = self.out_hw(h, w);
        let mut out = vec![0.0; batch * ho * wo * self.patch_len()];
        self.im2col_into(x, batch, h, w, &mut out);
        out
    }

    /// [`Conv2d::im2col`] into `out` (`[batch·ho·wo, in_c·k·k]`).
    pub fn im2col_into(&self, x: &[f32], batch: usize, h: usize, w: usize, out: &mut [f32]) {
        self.im2col_planar_into(
            &nhwc_to_planar(x, batch, h * w, self.in_c),
            batch,
            h,
            w,
            out,
        );
    }

    /// [`Conv2d::im2col_into`] from a channel-major input `[batch, in_c, h, w]`: a patch row
    /// is `in_c · k` runs of `k` neighbouring floats of the input, each copied whole (reading
    /// the NHWC input would gather one float at a time). The same patches, bit for bit.
    pub fn im2col_planar_into(
        &self,
        planar: &[f32],
        batch: usize,
        h: usize,
        w: usize,
        out: &mut [f32],
    ) {
        /// Patch rows per parallel task: enough work to be worth a task.
        const ROWS_PER_TASK: usize = 32;
        let (ho, wo) = self.out_hw(h, w);
        let (c, k, s, p) = (self.in_c, self.k, self.stride, self.patch_len());
        assert_eq!(
            out.len(),
            batch * ho * wo * p,
            "patch buffer does not match"
        ); // caller bug
        assert_eq!(planar.len(), batch * c * h * w, "input does not match"); // caller bug
        out.par_chunks_mut(p * ROWS_PER_TASK)
            .enumerate()
            .for_each(|(task, rows)| {
                for (r, patch) in rows.chunks_exact_mut(p).enumerate() {
                    let row = task * ROWS_PER_TASK + r;
                    let b = row / (ho * wo);
                    let (oy, ox) = ((row / wo) % ho, row % wo);
                    let image = &planar[b * c * h * w..(b + 1) * c * h * w];
                    for ci in 0..c {
                        for i in 0..k {
                            let src = (ci * h + oy * s + i) * w + ox * s;
                            patch[(ci * k + i) * k..][..k].copy_from_slice(&image[src..src + k]);
                        }
                    }
                }
            });
    }

    fn col2im(&self, dpatches: &[f32], batch: usize, h: usize, w: usize) -> Vec<f32> {
        let (ho, wo) = self.out_hw(h, w);
        let (c, k, s, p) = (self.in_c, self.k, self.stride, self.patch_len());
        let mut dx = vec![0.0; batch * h * w * c];
        for (row, patch) in dpatches.chunks_exact(p).enumerate() {
            let b = row / (ho * wo);
            let (oy, ox) = ((row / wo) % ho, row % wo);
            for ci in 0..c {
                for i in 0..k {
                    for j in 0..k {
                        let (y, xx) = (oy * s + i, ox * s + j);
                        dx[((b * h + y) * w + xx) * c + ci] += patch[(ci * k + i) * k + j];
                    }
                }
            }
        }
        dx
    }

    /// Returns the output and the patches (the input K-FAC's activation factor needs).
    ///
    /// # Shapes
    /// `x`: `[batch, h, w, in_c]` → y `[batch, ho, wo, out_c]`, patches `[batch·ho·wo, in_c·k·k]`.
    pub fn forward(&self, x: &[f32], batch: usize, h: usize, w: usize) -> (Vec<f32>, Vec<f32>) {
        let patches = self.im2col(x, batch, h, w);
        let y = self.forward_patches(&patches);
        (y, patches)
    }

    /// The output from patches already gathered (by [`Conv2d::im2col_into`]).
    pub fn forward_patches(&self, patches: &[f32]) -> Vec<f32> {
        let rows = patches.len() / self.patch_len();
        let mut y = vec![0.0; rows * self.out_c];
        for r in y.chunks_exact_mut(self.out_c) {
            r.copy_from_slice(&self.bias);
        }
        matmul(
            &mut y,
            Mat::new(patches, rows, self.patch_len()),
            Mat::new(&self.weight, self.out_c, self.patch_len()).t(),
            true,
        );
        y
    }

    /// Parameter gradients only (the first layer's input gradient is never needed).
    ///
    /// # Shapes
    /// `patches`: `[rows, in_c·k·k]`, `dy`: `[rows, out_c]`.
    pub fn backward_params(&self, patches: &[f32], dy: &[f32]) -> ParamGrads {
        let p = self.patch_len();
        let rows = patches.len() / p;
        let mut dw = vec![0.0; self.out_c * p];
        matmul_tn_rows(&mut dw, dy, patches, rows, self.out_c, p);
        let mut db = vec![0.0; self.out_c];
        for row in dy.chunks_exact(self.out_c) {
            for (d, g) in db.iter_mut().zip(row) {
                *d += g;
            }
        }
        ParamGrads {
            weight: dw,
            bias: db,
        }
    }

    /// Only the input gradient (`dy`: `[batch, ho, wo, out_c]` → dx `[batch, h, w, in_c]`).
    pub fn backward_input(&self, dy: &[f32], batch: usize, h: usize, w: usize) -> Vec<f32> {
        let p = self.patch_len();
        let rows = dy.len() / self.out_c;
        let mut dpatches = vec![0.0; rows * p];
        matmul(
            &mut dpatches,
            Mat::new(dy, rows, self.out_c),
            Mat::new(&self.weight, self.out_c, p),
            false,
        );
        self.col2im(&dpatches, batch, h, w)
    }

    /// Gradients from the forward patches and the output gradient.
    ///
    /// # Shapes
    /// `patches`: `[batch·ho·wo, in_c·k·k]`, `dy`: `[batch, ho, wo, out_c]` → dx `[batch, h, w, in_c]`.
    pub fn backward(
        &self,
        patches: &[f32],
        dy: &[f32],
        batch: usize,
        h: usize,
        w: usize,
    ) -> (Vec<f32>, ParamGrads) {
        let rows = patches.len() / self.patch_len();
        let p = self.patch_len();
        debug_assert_eq!(rows * p, patches.len());
        let params = self.backward_params(patches, dy);
        (self.backward_input(dy, batch, h, w), params)
    }
}

/// `[batch, positions, channels]` → `[batch, channels, positions]`.
pub fn nhwc_to_planar(x: &[f32], batch: usize, positions: usize, channels: usize) -> Vec<f32> {
    assert_eq!(
        x.len(),
        batch * positions * channels,
        "input does not match"
    ); // caller bug
    let mut out = vec![0.0; x.len()];
    for (src, dst) in x
        .chunks_exact(positions * channels)
        .zip(out.chunks_exact_mut(positions * channels))
    {
        for (pos, px) in src.chunks_exact(channels).enumerate() {
            for (ci, v) in px.iter().enumerate() {
                dst[ci * positions + pos] = *v;
            }
        }
    }
    out
}

/// Leaky ReLU, elementwise.
pub fn leaky_relu(x: &[f32]) -> Vec<f32> {
    x.iter()
        .map(|&v| if v > 0.0 { v } else { LEAKY_SLOPE * v })
        .collect()
}

/// Gradient of [`leaky_relu`] at the forward input `x`.
pub fn leaky_relu_backward(x: &[f32], dy: &[f32]) -> Vec<f32> {
    x.iter()
        .zip(dy)
        .map(|(&v, &g)| if v > 0.0 { g } else { LEAKY_SLOPE * g })
        .collect()
}

/// tanh, elementwise, by [`tanh_rational`]: the libm `tanhf` is a scalar call through
/// `expm1f`, and on the state policy's small head it took 27 % of a SAC run's time (perf,
/// session 20); this one vectorises (≈ 3.4× faster on 87k values at the x86-64 baseline).
pub fn tanh(x: &[f32]) -> Vec<f32> {
    x.iter().map(|&v| tanh_rational(v)).collect()
}

/// tanh(x) as a 13/6 rational function of x (the minimax fit of Eigen's
/// `generic_fast_tanh_float`) evaluated in f64, ±1 past |x| = 7.9053111 (where f32's tanh is
/// within 3e-7 of ±1), x itself where |x| < 0.0004. Within 2.8e-7 of the exact value and
/// monotone (tested against f64; evaluated in f32 the same fit errs by 4e-7 and is not
/// monotone near 6), NaN in gives NaN out; no fused multiply-adds, so every processor gives
/// the same bits.
#[inline]
pub fn tanh_rational(x: f32) -> f32 {
    const CLAMP: f64 = 7.905_311_107_635_498;
    const TINY: f64 = 0.0004;
    const A: [f64; 7] = [
        4.893_524_558_917_86e-3,
        6.372_619_288_754_36e-4,
        1.485_722_357_179_79e-5,
        5.122_297_090_371_14e-8,
        -8.604_671_522_137_35e-11,
        2.000_187_904_824_77e-13,
        -2.760_768_477_423_55e-16,
    ];
    const B: [f64; 4] = [
        4.893_525_185_543_85e-3,
        2.268_434_632_439e-3,
        1.185_347_056_866_54e-4,
        1.198_258_394_667_02e-6,
    ];
    let x = x as f64;
    let c = x.clamp(-CLAMP, CLAMP);
    let x2 = c * c;
    let mut p = A[6];
    for a in A[..6].iter().rev() {
        p = p * x2 + a;
    }
    let q = ((B[3] * x2 + B[2]) * x2 + B[1]) * x2 + B[0];
    let y = if x.abs() < TINY {
        x
    } else if x.abs() >= CLAMP {
        1.0f64.copysign(x)
    } else {
        p * c / q
    };
    y as f32
}

/// Gradient of [`tanh`] from its forward output `y`.
pub fn tanh_backward(y: &[f32], dy: &[f32]) -> Vec<f32> {
    y.iter().zip(dy).map(|(&t, &g)| (1.0 - t * t) * g).collect()
}

/// Standard-score normalisation of each row: (z − mean) / √(var + ε).
pub const STANDARDISE_EPS: f32 = 1e-5;

/// # Shapes
/// `x`: `[batch, dim]` → y `[batch, dim]`, and each row's 1/σ (for the backward pass).
pub fn standardise(x: &[f32], dim: usize) -> (Vec<f32>, Vec<f32>) {
    let mut y = vec![0.0; x.len()];
    let mut inv = Vec::with_capacity(x.len() / dim);
    for (row, out) in x.chunks_exact(dim).zip(y.chunks_exact_mut(dim)) {
        let mean = row.iter().sum::<f32>() / dim as f32;
        let var = row.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / dim as f32;
        let is = 1.0 / (var + STANDARDISE_EPS).sqrt();
        for (o, v) in out.iter_mut().zip(row) {
            *o = (v - mean) * is;
        }
        inv.push(is);
    }
    (y, inv)
}

/// Gradient of [`standardise`] from its output `y`, the rows' 1/σ and `dy`.
pub fn standardise_backward(y: &[f32], inv_std: &[f32], dy: &[f32], dim: usize) -> Vec<f32> {
    let mut dx = vec![0.0; y.len()];
    for (((yr, gr), out), is) in y
        .chunks_exact(dim)
        .zip(dy.chunks_exact(dim))
        .zip(dx.chunks_exact_mut(dim))
        .zip(inv_std)
    {
        let n = dim as f32;
        let mean_g = gr.iter().sum::<f32>() / n;
        let mean_gy = gr.iter().zip(yr).map(|(g, y)| g * y).sum::<f32>() / n;
        for ((o, g), y) in out.iter_mut().zip(gr).zip(yr) {
            *o = is * (g - mean_g - y * mean_gy);
        }
    }
    dx
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    #[test]
    fn the_rational_tanh_is_within_a_few_ulp_of_the_exact_one_everywhere() {
        let mut worst_rel = 0.0f64;
        let mut worst_abs = 0.0f64;
        let mut check = |x: f32| {
            let y = tanh_rational(x) as f64;
            let exact = (x as f64).tanh();
            assert!(y.abs() <= 1.0, "tanh({x}) = {y}");
            let abs = (y - exact).abs();
            worst_abs = worst_abs.max(abs);
            if exact.abs() > 1e-30 {
                worst_rel = worst_rel.max(abs / exact.abs());
            }
        };
        for i in -2_000_000..=2_000_000 {
            check(i as f32 * 5e-6); // [−10, 10]
        }
        for x in [
            0.0,
            -0.0,
            1e-38,
            3e-4,
            4e-4,
            7.905_311,
            9.0,
            1e30,
            f32::MAX,
            f32::INFINITY,
        ] {
            check(x);
            check(-x);
        }
        // f32's own rounding is up to 6e-8 relative.
        assert!(worst_rel < 3e-7, "worst relative error {worst_rel:e}");
        assert!(worst_abs < 3e-7, "worst absolute error {worst_abs:e}");
        eprintln!("worst relative error {worst_rel:e}, absolute {worst_abs:e}");
        assert!(tanh_rational(f32::NAN).is_nan());
        // Odd, and monotone on a fine grid.
        let (mut last, mut worst_drop) = (-1.0f32, 0.0f32);
        for i in -100_000..=100_000 {
            let x = i as f32 * 1e-4;
            let y = tanh_rational(x);
            assert_eq!(y, -tanh_rational(-x));
            worst_drop = worst_drop.max(last - y);
            last = y;
        }
        assert_eq!(worst_drop, 0.0, "falls by {worst_drop:e}");
    }

    /// ‖a − b‖ / max(‖a + b‖, tiny): the usual relative error of a gradient check.
    pub fn rel_err(a: &[f32], b: &[f32]) -> f32 {
        let num: f64 = a
            .iter()
            .zip(b)
            .map(|(x, y)| ((x - y) as f64).powi(2))
            .sum::<f64>()
            .sqrt();
        let den: f64 = a
            .iter()
            .zip(b)
            .map(|(x, y)| ((x + y) as f64).powi(2))
            .sum::<f64>()
            .sqrt();
        (num / den.max(1e-12)) as f32
    }

    /// Central finite differences of `loss` with respect to each element of `params`.
    pub fn numeric_grad(params: &mut [f32], loss: &mut dyn FnMut(&[f32]) -> f64) -> Vec<f32> {
        let eps = 1e-2f32;
        (0..params.len())
            .map(|i| {
                let orig = params[i];
                params[i] = orig + eps;
                let up = loss(params);
                params[i] = orig - eps;
                let down = loss(params);
                params[i] = orig;
                ((up - down) / (2.0 * eps as f64)) as f32
            })
            .collect()
    }

    fn random(rng: &mut Rng, n: usize) -> Vec<f32> {
        (0..n).map(|_| rng.uniform(-1.0, 1.0)).collect()
    }

    type ElementwiseFn = dyn Fn(&[f32]) -> Vec<f32>;

    fn dot(a: &[f32], b: &[f32]) -> f64 {
        a.iter()
            .zip(b)
            .map(|(x, y)| (*x as f64) * (*y as f64))
            .sum()
    }

    #[test]
    fn linear_backward_matches_finite_differences() {
        let mut rng = Rng::new(1);
        let layer = Linear::new(5, 3, &mut rng);
        let (batch, x) = (4, random(&mut rng, 20));
        let r = random(&mut rng, 12); // loss = Σ r ⊙ y
        let (dx, g) = layer.backward(&x, &r, batch);
        let mut xs = x.clone();
        let ndx = numeric_grad(&mut xs, &mut |xs| dot(&layer.forward(xs, batch), &r));
        let mut w = layer.weight.clone();
        let ndw = numeric_grad(&mut w, &mut |w| {
            let l = Linear {
                weight: w.to_vec(),
                ..layer.clone()
            };
            dot(&l.forward(&x, batch), &r)
        });
        let mut b = layer.bias.clone();
        let ndb = numeric_grad(&mut b, &mut |b| {
            let l = Linear {
                bias: b.to_vec(),
                ..layer.clone()
            };
            dot(&l.forward(&x, batch), &r)
        });
        assert!(rel_err(&dx, &ndx) < 1e-3, "dx {}", rel_err(&dx, &ndx));
        assert!(rel_err(&g.weight, &ndw) < 1e-3);
        assert!(rel_err(&g.bias, &ndb) < 1e-3);
    }

    #[test]
    fn conv_backward_matches_finite_differences() {
        let mut rng = Rng::new(2);
        let layer = Conv2d::new(2, 3, 3, 2, &mut rng);
        let (batch, h, w) = (2, 7, 6);
        let x = random(&mut rng, batch * h * w * 2);
        let (ho, wo) = layer.out_hw(h, w);
        assert_eq!((ho, wo), (3, 2));
        let r = random(&mut rng, batch * ho * wo * 3);
        let (_, patches) = layer.forward(&x, batch, h, w);
        let (dx, g) = layer.backward(&patches, &r, batch, h, w);
        let mut xs = x.clone();
        let ndx = numeric_grad(&mut xs, &mut |xs| {
            dot(&layer.forward(xs, batch, h, w).0, &r)
        });
        let mut wt = layer.weight.clone();
        let ndw = numeric_grad(&mut wt, &mut |wt| {
            let l = Conv2d {
                weight: wt.to_vec(),
                ..layer.clone()
            };
            dot(&l.forward(&x, batch, h, w).0, &r)
        });
        let mut b = layer.bias.clone();
        let ndb = numeric_grad(&mut b, &mut |b| {
            let l = Conv2d {
                bias: b.to_vec(),
                ..layer.clone()
            };
            dot(&l.forward(&x, batch, h, w).0, &r)
        });
        assert!(rel_err(&dx, &ndx) < 1e-3, "dx {}", rel_err(&dx, &ndx));
        assert!(rel_err(&g.weight, &ndw) < 1e-3);
        assert!(rel_err(&g.bias, &ndb) < 1e-3);
    }

    #[test]
    fn conv_matches_a_direct_convolution() {
        let mut rng = Rng::new(3);
        let layer = Conv2d::new(3, 2, 2, 1, &mut rng);
        let (h, w) = (3, 4);
        let x = random(&mut rng, h * w * 3);
        let (y, _) = layer.forward(&x, 1, h, w);
        let (ho, wo) = layer.out_hw(h, w);
        for oy in 0..ho {
            for ox in 0..wo {
                for o in 0..2 {
                    let mut s = layer.bias[o];
                    for c in 0..3 {
                        for i in 0..2 {
                            for j in 0..2 {
                                s += layer.weight[o * 12 + (c * 2 + i) * 2 + j]
                                    * x[((oy + i) * w + ox + j) * 3 + c];
                            }
                        }
                    }
                    assert!((y[(oy * wo + ox) * 2 + o] - s).abs() < 1e-5);
                }
            }
        }
    }

    #[test]
    fn activations_and_standardise_backward_match_finite_differences() {
        let mut rng = Rng::new(4);
        let x: Vec<f32> = random(&mut rng, 24)
            .iter()
            .map(|v| v * 2.0 + 0.05)
            .collect();
        let r = random(&mut rng, 24);
        let checks: Vec<(Vec<f32>, Box<ElementwiseFn>)> = vec![
            (leaky_relu_backward(&x, &r), Box::new(leaky_relu)),
            (tanh_backward(&tanh(&x), &r), Box::new(tanh)),
            (
                {
                    let (y, inv) = standardise(&x, 6);
                    standardise_backward(&y, &inv, &r, 6)
                },
                Box::new(|x: &[f32]| standardise(x, 6).0),
            ),
        ];
        for (analytic, f) in checks {
            let mut xs = x.clone();
            let numeric = numeric_grad(&mut xs, &mut |xs| dot(&f(xs), &r));
            assert!(
                rel_err(&analytic, &numeric) < 2e-3,
                "{}",
                rel_err(&analytic, &numeric)
            );
        }
        let (y, _) = standardise(&x, 6);
        for row in y.chunks(6) {
            let m: f32 = row.iter().sum::<f32>() / 6.0;
            assert!(m.abs() < 1e-5);
        }
    }
}
