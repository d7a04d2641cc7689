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

    /// Panics unless `patches` is `batch` samples of this grid and `out` is patch_len².
    fn assert_shapes(&self, out: &[f32], patches: &[f32], batch: usize) {
        let p = self.patch_len();
        assert_eq!(
            patches.len(),
            batch * self.out_h * self.out_w * p,
            "patches do not match their grid"
        ); // caller bug
        assert_eq!(out.len(), p * p, "output is not patch_len × patch_len"); // caller bug
    }

    /// The tile at tile position `pos` (row-major over the (out_h + 1) × (out_w + 1) tile grid)
    /// as (the output position of the patch it is read from, that patch's block row and
    /// column). A patch at even output coordinates where there is one (the last one for the
    /// grid's last tile), so that the four tiles of one patch come from the same cache lines.
    fn tile_source(&self, pos: usize) -> (usize, usize, usize) {
        let (oh, ow) = (self.out_h, self.out_w);
        let (ty, tx) = (pos / (ow + 1), pos % (ow + 1));
        let oy = if ty < oh { ty & !1 } else { oh - 1 };
        let ox = if tx < ow { tx & !1 } else { ow - 1 };
        (oy * ow + ox, ty - oy, tx - ox)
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
    grid.assert_shapes(out, patches, batch);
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
            let (pp, a, b) = grid.tile_source(pos);
            for (sample, tile) in rows.chunks_exact_mut(tl).enumerate() {
                let patch = &patches[(sample * oh * ow + pp) * p..][..p];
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
                // A grid one column wide has no inner segment.
                for g in [b, b + 1]
                    .into_iter()
                    .filter(|&g| segments[g].1 > segments[g].0)
                {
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

/// How the samples of a batch share frames: each sample's input channels are `slots` frames
/// of one stream, oldest first (channel `slot · in_c / slots + c`), and the sample `stride`
/// rows after a sample is, where the same worker went on, the same stack shifted by one frame
/// (the rollout is step-major: `stride` is the number of workers).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrameStream {
    /// Frames per sample (the paper's stack: 4).
    pub slots: usize,
    /// Samples between one worker's consecutive steps.
    pub stride: usize,
}

/// `out = scale · XᵀX` for the patch matrix of a batch of stacked frames, each tile-by-tile
/// product computed once per pair of *frames*, not per pair of a sample's slots.
///
/// Consecutive stacks of one worker share `slots − 1` frames, so the factor's slot-pair blocks
/// (f, g) repeat along the stream: block (f, f + l) is the sum over the frames a that slot f
/// saw of frame a's tiles against frame a + l's. Here the batch's frames are laid out once,
/// each run of consecutive stacks (a segment) followed by `slots − 1` zero frames, and for each
/// tile offset a single product gives every lag at once: the frame's tile (rows) against the
/// window of its `2·slots − 1` neighbouring frames (a row-overlapping view of the same
/// matrix). That sums every frame of a segment for every slot; the frames a slot did not see
/// (the first `f` and the last `slots − 1 − f` of each segment) are products of their own,
/// subtracted. About 0.6× the multiply-adds of [`patch_gram`] on a rollout of 12 workers ×
/// 30 steps.
///
/// Which stacks continue which is read from the data (a sample continues the one `stride`
/// before it when the tiles of its first `slots − 1` frames are bit for bit that one's last
/// `slots − 1`), so the result is XᵀX up to rounding whatever the batch holds. Returns false,
/// leaving `out` alone, where the frame layout does not apply or would not save work (e.g.
/// few consecutive stacks); the caller then takes [`patch_gram`]. Deterministic as
/// [`patch_gram`] is: each product on one thread, the sums in an order fixed by the batch.
pub fn frame_stream_gram(
    out: &mut [f32],
    patches: &[f32],
    batch: usize,
    grid: PatchGrid,
    stream: FrameStream,
    scale: f32,
) -> bool {
    let slots = stream.slots;
    if !grid.tiles_apply()
        || slots < 2
        || grid.in_c % slots != 0
        || stream.stride == 0
        || batch <= stream.stride
    {
        return false;
    }
    let (p, s, k) = (grid.patch_len(), grid.stride, grid.k);
    let (oh, ow) = (grid.out_h, grid.out_w);
    grid.assert_shapes(out, patches, batch);
    let cf = grid.in_c / slots; // channels of one frame
    let tl = cf * s * s; // entries of one frame's tile
    let lag = slots - 1;
    let (th, tw) = (oh + 1, ow + 1);
    let positions = th * tw;
    // Does sample t continue sample t − stride (same frames, shifted by one)? The patches at
    // even output positions (and the last row and column) hold every tile between them, and in
    // a patch row slot f's channels are one run of columns, so each check is a comparison of
    // one run of `lag` slots' columns per such patch, bit for bit.
    let cover = |n: usize| -> Vec<usize> {
        let mut v: Vec<usize> = (0..n).step_by(2).collect();
        if v.last() != Some(&(n - 1)) {
            v.push(n - 1);
        }
        v
    };
    let covering: Vec<usize> = cover(oh)
        .into_iter()
        .flat_map(|oy| cover(ow).into_iter().map(move |ox| oy * ow + ox))
        .collect();
    let slot_cols = p / slots;
    let bits = |x: &[f32]| -> &[u32] {
        // SAFETY: f32 and u32 have the same size and alignment, and every bit pattern is a u32.
        unsafe { std::slice::from_raw_parts(x.as_ptr().cast::<u32>(), x.len()) }
    };
    let continues: Vec<bool> = (0..batch)
        .into_par_iter()
        .map(|t| {
            t >= stream.stride
                && covering.iter().all(|&pp| {
                    let now = &patches[(t * oh * ow + pp) * p..][..p];
                    let before = &patches[((t - stream.stride) * oh * ow + pp) * p..][..p];
                    bits(&now[..lag * slot_cols]) == bits(&before[slot_cols..])
                })
        })
        .collect();
    // The frame list: `lag` zero frames, then each segment's frames followed by `lag` zero
    // frames. A segment of n stacks starting at `first` has n + lag frames: the first stack's
    // `slots`, then each later stack's newest.
    let mut frames: Vec<Option<(usize, usize)>> = vec![None; lag];
    let mut segments: Vec<(usize, usize)> = Vec::new(); // (index of its first frame, stacks)
    for chain in 0..stream.stride.min(batch) {
        let mut t = chain;
        while t < batch {
            let base = frames.len();
            frames.extend((0..slots).map(|f| Some((t, f))));
            let mut n = 1;
            while t + stream.stride < batch && continues[t + stream.stride] {
                t += stream.stride;
                frames.push(Some((t, lag)));
                n += 1;
            }
            frames.extend(std::iter::repeat_n(None, lag));
            segments.push((base, n));
            t += stream.stride;
        }
    }
    let nf = frames.len();
    // Work in tile-pair products of tl²: the frame layout's window products (offset (0, 0):
    // lags 0..lag; the other four: −lag..lag) over every frame and the edge corrections,
    // against the tiled product's 4.5 · slots² per sample.
    let per_row = 4 * (2 * lag + 1) + (lag + 1);
    let frame_work = (nf + 2 * lag * segments.len()) * per_row;
    let tiled_work = batch * slots * slots * 9 / 2;
    if 10 * frame_work > 9 * tiled_work {
        return false;
    }
    // The frame tiles, position-major: row `lag + pos · nf + frame` (and `lag` zero guard rows
    // at each end, so that every window below lies inside the matrix).
    let mut tiles = vec![0.0f32; (positions * nf + 2 * lag) * tl];
    tiles[lag * tl..(lag + positions * nf) * tl]
        .par_chunks_mut(nf * tl)
        .enumerate()
        .for_each(|(pos, rows)| {
            let (pp, a, b) = grid.tile_source(pos);
            for (frame, src) in frames.iter().enumerate() {
                let Some((sample, slot)) = *src else { continue };
                let patch = &patches[(sample * oh * ow + pp) * p..][..p];
                let tile = &mut rows[frame * tl..(frame + 1) * tl];
                for (r, run) in tile.chunks_exact_mut(s).enumerate() {
                    let (c, ii) = (r / s, r % s);
                    let x = ((slot * cf + c) * k + a * s + ii) * k + b * s;
                    run.copy_from_slice(&patch[x..x + s]);
                }
            }
        });
    // The edge frames: class c < lag is each segment's frame c, class lag + j its frame n + j.
    // Row `(c · positions + pos) · segments + segment`: the window of 2·lag + 1 frames around
    // it at that position.
    let classes = 2 * lag;
    let nseg = segments.len();
    let wl = (2 * lag + 1) * tl;
    let mut edges = vec![0.0f32; classes * positions * nseg * wl];
    edges
        .par_chunks_mut(nseg * wl)
        .enumerate()
        .for_each(|(cp, rows)| {
            let (c, pos) = (cp / positions, cp % positions);
            for (&(base, n), row) in segments.iter().zip(rows.chunks_exact_mut(wl)) {
                let idx = if c < lag { c } else { n + c - lag };
                let start = (pos * nf + base + idx) * tl; // the window's first row: its frame − lag
                row.copy_from_slice(&tiles[start..start + wl]);
            }
        });
    let segs = [(0, 1), (1, ow), (ow, ow + 1)];
    // One product per (class: None for every frame, Some(c) for an edge class; offset, tile
    // row, column segment): Σ over the rows' frames of their tile against their window at the
    // offset, a tl × (window) matrix.
    let mut tasks: Vec<(Option<usize>, usize, usize, usize)> = Vec::new();
    for class in std::iter::once(None).chain((0..classes).map(Some)) {
        for (o, &(dy, dx)) in OFFSETS.iter().enumerate() {
            for ty in 0..th {
                for (g, &(x0, x1)) in segs.iter().enumerate() {
                    if x1 > x0
                        && ty + dy < th
                        && x0 as isize + dx >= 0
                        && x1 as isize + dx <= tw as isize
                    {
                        tasks.push((class, o, ty, g));
                    }
                }
            }
        }
    }
    let window_cols = |o: usize| if o == 0 { (lag + 1) * tl } else { wl };
    let products: Vec<Vec<f32>> = tasks
        .par_iter()
        .map(|&(class, o, ty, g)| {
            let (dy, dx) = OFFSETS[o];
            let (x0, x1) = segs[g];
            let pos_a = ty * tw + x0;
            let pos_b = ((ty + dy) * tw) as isize + x0 as isize + dx;
            let pos_b = pos_b as usize;
            let cols = window_cols(o);
            let mut m = vec![0.0f32; tl * cols];
            let out = MatMut::from_row_major_slice_mut(&mut m, tl, cols);
            // The window's first column: lag 0 for offset (0, 0), −lag for the others.
            let skip = if o == 0 { lag * tl } else { 0 };
            let (x, y) = match class {
                None => {
                    let n = (x1 - x0) * nf;
                    let ra = lag + pos_a * nf;
                    let rb = lag + pos_b * nf;
                    let x = MatRef::from_row_major_slice(&tiles[ra * tl..(ra + n) * tl], n, tl);
                    let first = (rb - lag) * tl + skip;
                    let last = (rb - lag + n - 1) * tl + skip + cols;
                    assert!(last <= tiles.len(), "window inside the tiles"); // bug
                                                                             // SAFETY: rows `first + i·tl .. + cols` for i < n lie inside `tiles`
                                                                             // (checked above); the view only reads, and overlapping rows are allowed
                                                                             // for a shared view.
                    let y = unsafe {
                        MatRef::from_raw_parts(tiles.as_ptr().add(first), n, cols, tl as isize, 1)
                    };
                    (x, y)
                }
                Some(c) => {
                    let n = (x1 - x0) * nseg;
                    let ra = (c * positions + pos_a) * nseg;
                    let rb = (c * positions + pos_b) * nseg;
                    let rows_a = &edges[ra * wl..(ra + n) * wl];
                    let rows_b = &edges[rb * wl..(rb + n) * wl];
                    let x = MatRef::from_row_major_slice(rows_a, n, wl).subcols(lag * tl, tl);
                    let y = MatRef::from_row_major_slice(rows_b, n, wl).subcols(skip, cols);
                    (x, y)
                }
            };
            faer::linalg::matmul::matmul(out, Accum::Replace, x.transpose(), y, 1.0f32, Par::Seq);
            m
        })
        .collect();
    let index: std::collections::HashMap<(Option<usize>, usize, usize, usize), usize> =
        tasks.iter().enumerate().map(|(i, &t)| (t, i)).collect();
    let columns: Vec<Vec<usize>> = (0..4)
        .map(|q| (0..slots * tl).map(|u| grid.patch_column(q, u)).collect())
        .collect();
    // Each block pair (q, q′) of the patch's 2 × 2 tile blocks, in parallel: the sums over
    // block q's tile positions of the products for every frame and for each edge class, then
    // each slot pair's block, the frames that slot did not see taken out.
    let pairs: Vec<(usize, usize)> = (0..4).flat_map(|q| (q..4).map(move |q2| (q, q2))).collect();
    let blocks: Vec<Vec<(usize, usize, Vec<f32>)>> = pairs
        .par_iter()
        .map(|&(q, q2)| {
            let (a, b) = (q / 2, q % 2);
            let (dy, dx) = ((q2 / 2) - a, (q2 % 2) as isize - b as isize);
            let o = OFFSETS
                .iter()
                .position(|&d| d == (dy, dx))
                .expect("every block pair has an offset");
            let cols = window_cols(o);
            let sum = |class: Option<usize>| {
                let mut acc = vec![0.0f32; tl * cols];
                for ty in a..a + oh {
                    // A grid one column wide has no inner segment.
                    for g in [b, b + 1].into_iter().filter(|&g| segs[g].1 > segs[g].0) {
                        let m = &products[index[&(class, o, ty, g)]];
                        for (x, v) in acc.iter_mut().zip(m) {
                            *x += v;
                        }
                    }
                }
                acc
            };
            let all = sum(None);
            let edge: Vec<Vec<f32>> = (0..classes).map(|c| sum(Some(c))).collect();
            let mut out = Vec::new();
            for f in 0..slots {
                // The frames slot f did not see: each segment's first f and last lag − f.
                let unseen: Vec<&Vec<f32>> =
                    (0..f).chain(lag + f..classes).map(|c| &edge[c]).collect();
                for g2 in 0..slots {
                    if q == q2 && g2 < f {
                        continue;
                    }
                    let l = g2 as isize - f as isize;
                    let col0 = if o == 0 {
                        l as usize
                    } else {
                        (l + lag as isize) as usize
                    } * tl;
                    let mut block = vec![0.0f32; tl * tl];
                    for u in 0..tl {
                        for v in 0..tl {
                            let i = u * cols + col0 + v;
                            let mut x = all[i];
                            for e in &unseen {
                                x -= e[i];
                            }
                            block[u * tl + v] = x;
                        }
                    }
                    if q == q2 && f == g2 {
                        // A frame's tile with itself: symmetric; keep one triangle's rounding.
                        for u in 0..tl {
                            for v in u + 1..tl {
                                block[u * tl + v] = block[v * tl + u];
                            }
                        }
                    }
                    out.push((f, g2, block));
                }
            }
            out
        })
        .collect();
    for (&(q, q2), list) in pairs.iter().zip(&blocks) {
        for (f, g2, block) in list {
            for u in 0..tl {
                let r = columns[q][f * tl + u];
                for v in 0..tl {
                    let c = columns[q2][g2 * tl + v];
                    let x = scale * block[u * tl + v];
                    out[r * p + c] = x;
                    out[c * p + r] = x;
                }
            }
        }
    }
    true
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
        assert_close(&got, &want, p, 1e-4);
    }

    #[test]
    fn the_tiled_factor_equals_the_product_of_the_patches() {
        // conv1 and conv2 of the paper's network, small batches; odd grids and 1-wide ones.
        check(12, 8, 4, 55, 48, 3);
        check(32, 4, 2, 12, 11, 5);
        check(2, 2, 1, 5, 4, 2);
        check(3, 4, 2, 4, 9, 1);
        // One output column, and one output row.
        check(2, 2, 1, 3, 2, 3);
        check(2, 4, 2, 4, 9, 2);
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

    /// Patches of `workers × steps` stacks of `slots` frames (step-major), each worker's a
    /// stream of random frames, with a reset (the stack refilled with copies of one frame, as
    /// `FrameStack::reset` does) at the steps in `resets`.
    fn stream_patches(
        conv: &Conv2d,
        slots: usize,
        workers: usize,
        steps: usize,
        h: usize,
        w: usize,
        resets: &[(usize, usize)],
    ) -> Vec<f32> {
        let cf = conv.in_c / slots;
        let frame_len = cf * h * w;
        let mut rng = corvid_env::rng::Rng::new(3);
        let mut planar = vec![0.0f32; workers * steps * conv.in_c * h * w];
        for wk in 0..workers {
            let mut stack: Vec<Vec<f32>> = Vec::new();
            let new_frame = |rng: &mut corvid_env::rng::Rng| -> Vec<f32> {
                (0..frame_len).map(|_| rng.uniform(0.0, 1.0)).collect()
            };
            for t in 0..steps {
                if t == 0 || resets.contains(&(wk, t)) {
                    let f = new_frame(&mut rng);
                    stack = vec![f; slots];
                } else {
                    stack.remove(0);
                    stack.push(new_frame(&mut rng));
                }
                let sample = t * workers + wk;
                for (f, frame) in stack.iter().enumerate() {
                    let at = (sample * conv.in_c + f * cf) * h * w;
                    planar[at..at + frame_len].copy_from_slice(frame);
                }
            }
        }
        let (oh, ow) = conv.out_hw(h, w);
        let mut patches = vec![0.0; workers * steps * oh * ow * conv.patch_len()];
        conv.im2col_planar_into(&planar, workers * steps, h, w, &mut patches);
        patches
    }

    /// Each entry within `tol` of `want`'s, relative (absolute below 1).
    fn assert_close(got: &[f32], want: &[f32], p: usize, tol: f32) {
        for (i, (g, w)) in got.iter().zip(want).enumerate() {
            assert!(
                (g - w).abs() <= tol * w.abs().max(1.0),
                "entry {i} (row {}, column {}): {g} vs {w}",
                i / p,
                i % p
            );
        }
    }

    #[test]
    fn the_frame_stream_factor_equals_the_product_of_the_patches() {
        // conv1 of the paper's network on 12 workers × 30 steps with resets (one at the first
        // step after the rollout's start, one mid-rollout, two close together), then a small
        // odd grid with 3 frames of 2 channels.
        // (channels, kernel, stride, height, width, slots, resets as (worker, step)).
        type Case = (
            usize,
            usize,
            usize,
            usize,
            usize,
            usize,
            Vec<(usize, usize)>,
        );
        let cases: [Case; 3] = [
            (
                12,
                8,
                4,
                55,
                48,
                4,
                vec![(0, 1), (3, 17), (5, 28), (5, 29), (11, 2)],
            ),
            (6, 4, 2, 9, 11, 3, vec![(1, 1), (1, 2), (2, 5)]),
            // One output column (3 × 2 input, 2 × 2 kernel, stride 1).
            (6, 2, 1, 3, 2, 3, vec![(0, 7)]),
        ];
        for (in_c, k, stride, h, w, slots, resets) in cases {
            let conv = Conv2d::new(in_c, 4, k, stride, &mut corvid_env::rng::Rng::new(1));
            let (workers, steps) = if in_c == 12 { (12, 30) } else { (4, 30) }; // batch 120: not a multiple of every stride checked below
            let patches = stream_patches(&conv, slots, workers, steps, h, w, &resets);
            let grid = conv.patch_grid(h, w);
            let p = grid.patch_len();
            let batch = workers * steps;
            let mut want = vec![0.0; p * p];
            gram(&mut want, &patches, batch * grid.out_h * grid.out_w, p, 0.5);
            let mut got = vec![f32::NAN; p * p];
            let stream = FrameStream {
                slots,
                stride: workers,
            };
            assert!(frame_stream_gram(
                &mut got, &patches, batch, grid, stream, 0.5
            ));
            assert_close(&got, &want, p, 2e-4);
            // The same bits every time.
            let mut again = vec![0.0; p * p];
            assert!(frame_stream_gram(
                &mut again, &patches, batch, grid, stream, 0.5
            ));
            assert!(again == got);
        }
    }

    #[test]
    fn the_frame_stream_factor_declines_batches_without_a_stream() {
        let conv = Conv2d::new(12, 4, 8, 4, &mut corvid_env::rng::Rng::new(1));
        let patches = stream_patches(&conv, 4, 6, 10, 55, 48, &[]);
        let grid = conv.patch_grid(55, 48);
        let mut out = vec![f32::NAN; 768 * 768];
        // The wrong stride: no stack continues another, and the frame layout would cost more.
        let wrong = FrameStream {
            slots: 4,
            stride: 5,
        };
        assert!(!frame_stream_gram(&mut out, &patches, 60, grid, wrong, 1.0));
        assert!(out.iter().all(|v| v.is_nan()), "out left alone");
        // Channels that do not split into the slots, and a kernel that is not twice the stride.
        let three = FrameStream {
            slots: 5,
            stride: 6,
        };
        assert!(!frame_stream_gram(&mut out, &patches, 60, grid, three, 1.0));
        let conv3 = Conv2d::new(4, 4, 3, 1, &mut corvid_env::rng::Rng::new(1));
        let g3 = conv3.patch_grid(9, 9);
        let x3 = vec![0.5; 60 * g3.out_h * g3.out_w * g3.patch_len()];
        let mut o3 = vec![0.0; g3.patch_len() * g3.patch_len()];
        let s3 = FrameStream {
            slots: 4,
            stride: 6,
        };
        assert!(!frame_stream_gram(&mut o3, &x3, 60, g3, s3, 1.0));
    }
}
