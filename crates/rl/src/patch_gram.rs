//! K-FAC's activation factor XᵀX of a convolution whose kernel is twice its stride, built from
//! the tiles that neighbouring patches share.
//!
//! With k = 2s, every patch is a 2 × 2 block of s × s tiles of the input, and each tile belongs
//! to up to four patches. So every 768 × 768 product of conv1's patch matrix (8 × 8, stride 4,
//! 12 channels: 47,520 rows at the paper's batch) repeats each tile-by-tile product up to four
//! times. Here each is computed once: the factor's 4 × 4 blocks of 192 × 192 are sums, over
//! ranges of tile positions, of the cross-products of a tile with its neighbour at one of five
//! offsets. That is ≈ 1.9× fewer multiply-adds than the symmetric product of the patches
//! (conv1: 8.4 G against 15.8 G) and reads a tile matrix 3.4× smaller than the patches.
//!
//! The result is XᵀX exactly in real arithmetic; in floating point the sums run in another
//! order than [`crate::linalg::gram`]'s, in an order fixed by the shapes alone (each product
//! on one thread, the partial sums added in a fixed order), so it is deterministic.

use faer::linalg::matmul::triangular::{matmul as tri_matmul, BlockStructure};
use faer::{Accum, MatMut, MatRef, Par};
use rayon::prelude::*;

/// A convolution's patch layout: rows `sample · out_h · out_w + oy · out_w + ox`, columns
/// `(channel, ky, kx)` (the layout of [`crate::layers::Conv2d::im2col`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PatchGrid {
    /// Input channels.
    pub in_c: usize,
    /// Kernel size (square).
    pub k: usize,
    /// Stride.
    pub stride: usize,
    /// Output rows.
    pub out_h: usize,
    /// Output columns.
    pub out_w: usize,
}

/// The tile offsets (rows, columns) between the blocks of one patch that the factor pairs:
/// each block pair (q, q′), q ≤ q′, of the 2 × 2 blocks (0, 0), (0, 1), (1, 0), (1, 1).
const OFFSETS: [(usize, isize); 5] = [(0, 0), (0, 1), (1, 0), (1, 1), (1, -1)];

impl PatchGrid {
    /// Whether the tiled product applies: a kernel of twice the stride.
    pub fn tiles_apply(&self) -> bool {
        self.k == 2 * self.stride && self.stride > 0 && self.out_h > 0 && self.out_w > 0
    }

    /// Columns of a patch.
    pub fn patch_len(&self) -> usize {
        self.in_c * self.k * self.k
    }

    /// Entries of a tile.
    fn tile_len(&self) -> usize {
        self.in_c * self.stride * self.stride
    }

    /// The patch column of entry `u` (`(channel, ty, tx)` in the tile) of block `q`.
    fn patch_column(&self, q: usize, u: usize) -> usize {
        let s = self.stride;
        let (a, b) = (q / 2, q % 2);
        let (ci, ii, jj) = (u / (s * s), (u / s) % s, u % s);
        (ci * self.k + a * s + ii) * self.k + b * s + jj
    }
}

/// `out = scale · XᵀX` for the patch matrix `patches` of `batch` samples laid out as `grid`
/// says, which must have `k = 2 · stride` ([`PatchGrid::tiles_apply`]); equal to
/// [`crate::linalg::gram`] of the same matrix up to rounding.
pub fn patch_gram(out: &mut [f32], patches: &[f32], batch: usize, grid: PatchGrid, scale: f32) {
    assert!(grid.tiles_apply(), "the tiled product needs k = 2·stride"); // caller bug
    let (p, tl, s) = (grid.patch_len(), grid.tile_len(), grid.stride);
    let (oh, ow) = (grid.out_h, grid.out_w);
    assert_eq!(
        patches.len(),
        batch * oh * ow * p,
        "patches do not match their grid"
    ); // caller bug
    assert_eq!(out.len(), p * p, "output is not patch_len × patch_len"); // caller bug
    out.fill(0.0);
    if batch == 0 {
        return;
    }
    // The tiles, position-major (row `(ty · tw + tx) · batch + sample`) so that a run of
    // positions along a tile row is one contiguous block of rows. Tiles of the last row and
    // column come from the last patches' far blocks.
    let (th, tw) = (oh + 1, ow + 1);
    let mut tiles = vec![0.0f32; th * tw * batch * tl];
    tiles
        .par_chunks_mut(tl * batch)
        .enumerate()
        .for_each(|(pos, rows)| {
            let (ty, tx) = (pos / tw, pos % tw);
            let (oy, a) = if ty < oh { (ty, 0) } else { (oh - 1, 1) };
            let (ox, b) = if tx < ow { (tx, 0) } else { (ow - 1, 1) };
            for (sample, tile) in rows.chunks_exact_mut(tl).enumerate() {
                let patch = &patches[((sample * oh + oy) * ow + ox) * p..][..p];
                for ci in 0..grid.in_c {
                    for ii in 0..s {
                        let src = (ci * grid.k + a * s + ii) * grid.k + b * s;
                        tile[(ci * s + ii) * s..][..s].copy_from_slice(&patch[src..src + s]);
                    }
                }
            }
        });
    // Column segments of the tile grid: the first column, the inner ones, the last. A block
    // in patch column b covers tile columns [b, b + ow): segments {0, 1} for b = 0, {1, 2}
    // for b = 1.
    let segments = [(0, 1), (1, ow), (ow, ow + 1)];
    // One product per (offset, tile row, segment): Σ over the segment's positions τ of
    // t(τ)ᵀ-outer-t(τ + offset), as (rows of τ)ᵀ · (rows of τ + offset).
    let tasks: Vec<(usize, usize, usize)> = (0..OFFSETS.len())
        .flat_map(|o| (0..th).flat_map(move |ty| (0..3).map(move |g| (o, ty, g))))
        .filter(|&(o, ty, g)| {
            let (dy, dx) = OFFSETS[o];
            let (x0, x1) = segments[g];
            x1 > x0 && ty + dy < th && x0 as isize + dx >= 0 && x1 as isize + dx <= tw as isize
        })
        .collect();
    let products: Vec<Vec<f32>> = tasks
        .par_iter()
        .map(|&(o, ty, g)| {
            let (dy, dx) = OFFSETS[o];
            let (x0, x1) = segments[g];
            let n = (x1 - x0) * batch;
            let xa = (ty * tw + x0) * batch;
            let xb = ((ty + dy) * tw + (x0 as isize + dx) as usize) * batch;
            let mut m = vec![0.0f32; tl * tl];
            let x = MatRef::from_row_major_slice(&tiles[xa * tl..(xa + n) * tl], n, tl);
            let y = MatRef::from_row_major_slice(&tiles[xb * tl..(xb + n) * tl], n, tl);
            let out = MatMut::from_row_major_slice_mut(&mut m, tl, tl);
            if (dy, dx) == (0, 0) {
                // A tile with itself: symmetric, so the lower triangle only (mirrored below).
                tri_matmul(
                    out,
                    BlockStructure::TriangularLower,
                    Accum::Replace,
                    x.transpose(),
                    BlockStructure::Rectangular,
                    y,
                    BlockStructure::Rectangular,
                    1.0f32,
                    Par::Seq,
                );
            } else {
                faer::linalg::matmul::matmul(
                    out,
                    Accum::Replace,
                    x.transpose(),
                    y,
                    1.0f32,
                    Par::Seq,
                );
            }
            m
        })
        .collect();
    let product = |o: usize, ty: usize, g: usize| {
        tasks
            .iter()
            .position(|&t| t == (o, ty, g))
            .map(|i| &products[i])
    };
    let columns: Vec<Vec<usize>> = (0..4)
        .map(|q| (0..tl).map(|u| grid.patch_column(q, u)).collect())
        .collect();
    let mut block = vec![0.0f32; tl * tl];
    for q in 0..4 {
        for q2 in q..4 {
            let (a, b) = (q / 2, q % 2);
            let (dy, dx) = ((q2 / 2) - a, (q2 % 2) as isize - b as isize);
            let o = OFFSETS
                .iter()
                .position(|&d| d == (dy, dx))
                .expect("every block pair has an offset");
            // Block (q, q′) = Σ over the tiles τ of block q's positions, [a, a + oh) × [b, b + ow).
            block.fill(0.0);
            for ty in a..a + oh {
                for g in [b, b + 1] {
                    let m = product(o, ty, g).expect("each needed product was computed");
                    for (acc, v) in block.iter_mut().zip(m) {
                        *acc += v;
                    }
                }
            }
            if o == 0 {
                // The lower triangle was computed; its upper was left at zero.
                for u in 0..tl {
                    for v in u + 1..tl {
                        block[u * tl + v] = block[v * tl + u];
                    }
                }
            }
            for u in 0..tl {
                let r = columns[q][u];
                for v in 0..tl {
                    let c = columns[q2][v];
                    let x = scale * block[u * tl + v];
                    out[r * p + c] = x;
                    out[c * p + r] = x;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::layers::Conv2d;
    use crate::linalg::gram;

    fn check(in_c: usize, k: usize, stride: usize, h: usize, w: usize, batch: usize) {
        let conv = Conv2d::new(in_c, 4, k, stride, &mut corvid_env::rng::Rng::new(1));
        let x: Vec<f32> = (0..batch * h * w * in_c)
            .map(|i| ((i * 7919 % 263) as f32 - 131.0) / 97.0)
            .collect();
        let patches = conv.im2col(&x, batch, h, w);
        let grid = conv.patch_grid(h, w);
        let (oh, ow) = (grid.out_h, grid.out_w);
        let p = grid.patch_len();
        let mut want = vec![0.0; p * p];
        gram(&mut want, &patches, batch * oh * ow, p, 0.25);
        let mut got = vec![f32::NAN; p * p];
        patch_gram(&mut got, &patches, batch, grid, 0.25);
        for (i, (g, w)) in got.iter().zip(&want).enumerate() {
            assert!(
                (g - w).abs() <= 1e-4 * w.abs().max(1.0),
                "entry {i} (row {}, column {}): {g} vs {w}",
                i / p,
                i % p
            );
        }
    }

    #[test]
    fn the_tiled_factor_equals_the_product_of_the_patches() {
        // conv1 and conv2 of the paper's network, small batches; odd grids and 1-wide ones.
        check(12, 8, 4, 55, 48, 3);
        check(32, 4, 2, 12, 11, 5);
        check(2, 2, 1, 5, 4, 2);
        check(3, 4, 2, 4, 9, 1);
    }

    #[test]
    fn the_tiled_factor_is_the_same_bits_every_time() {
        let conv = Conv2d::new(12, 4, 8, 4, &mut corvid_env::rng::Rng::new(2));
        let x: Vec<f32> = (0..7 * 55 * 48 * 12)
            .map(|i| ((i * 104_729 % 509) as f32) / 509.0)
            .collect();
        let patches = conv.im2col(&x, 7, 55, 48);
        let grid = conv.patch_grid(55, 48);
        let run = || {
            let mut out = vec![0.0; 768 * 768];
            patch_gram(&mut out, &patches, 7, grid, 1.0);
            out
        };
        let first = run();
        for _ in 0..3 {
            assert!(run() == first);
        }
    }
}
