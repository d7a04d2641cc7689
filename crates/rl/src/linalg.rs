//! Matrix products for row-major `f32` buffers with their shapes, over faer's matmul (its
//! x86 kernels pick AVX-512, AVX2+FMA or scalar code at run time: one binary for every CPU).
//! `corvid bench gemm` measures them on the learner's own shapes (docs/LEARNER_NOTES.md).

use faer::{Accum, MatMut, MatRef, Par};

/// Products smaller than this many multiply-adds run on one thread: rayon's fork costs more.
const PARALLEL_MIN_FLOPS: usize = 1 << 18;

/// A row-major matrix view: `rows × cols`, and whether to use its transpose.
#[derive(Clone, Copy)]
pub struct Mat<'a> {
    /// The elements, row-major.
    pub data: &'a [f32],
    /// Rows of the stored matrix.
    pub rows: usize,
    /// Columns of the stored matrix.
    pub cols: usize,
    /// Use the transpose.
    pub t: bool,
}

impl<'a> Mat<'a> {
    /// A row-major matrix.
    pub fn new(data: &'a [f32], rows: usize, cols: usize) -> Self {
        assert_eq!(
            data.len(),
            rows * cols,
            "matrix buffer does not match its shape"
        ); // caller bug
        Mat {
            data,
            rows,
            cols,
            t: false,
        }
    }

    /// Its transpose (no copy).
    pub fn t(self) -> Self {
        Mat { t: !self.t, ..self }
    }

    fn shape(&self) -> (usize, usize) {
        if self.t {
            (self.cols, self.rows)
        } else {
            (self.rows, self.cols)
        }
    }

    /// The logical matrix as a faer view (no copy).
    fn view(&self) -> MatRef<'a, f32> {
        let stored = MatRef::from_row_major_slice(self.data, self.rows, self.cols);
        if self.t {
            stored.transpose()
        } else {
            stored
        }
    }
}

/// `out = a · b` (or `out += a · b` with `accumulate`); `out` is row-major `m × n`.
///
/// # Shapes
/// `a`: `[m, k]` (after its transpose flag), `b`: `[k, n]`, `out`: `[m, n]`.
pub fn matmul(out: &mut [f32], a: Mat, b: Mat, accumulate: bool) {
    let (m, k) = a.shape();
    let (k2, n) = b.shape();
    assert_eq!(k, k2, "inner dimensions differ"); // caller bug
    assert_eq!(
        out.len(),
        m * n,
        "output buffer does not match the product's shape"
    ); // caller bug
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            out.fill(0.0);
        }
        return;
    }
    let par = if m * n * k >= PARALLEL_MIN_FLOPS {
        Par::rayon(0)
    } else {
        Par::Seq
    };
    faer::linalg::matmul::matmul(
        MatMut::from_row_major_slice_mut(out, m, n),
        if accumulate {
            Accum::Add
        } else {
            Accum::Replace
        },
        a.view(),
        b.view(),
        1.0f32,
        par,
    );
}

/// Row chunks of [`matmul_tn_rows`]: fixed (not the core count), so the summation order, and
/// with it every rounding, is the same on every machine.
pub const ROW_CHUNKS: usize = 8;

/// `out = aᵀ·b` for row-major `a` (`rows × m`) and `b` (`rows × n`), with the long `rows`
/// dimension split into [`ROW_CHUNKS`] chunks multiplied in parallel and summed in order. For
/// weight gradients (`dyᵀ·patches`), whose small output gives the kernel too few blocks to
/// spread over the cores.
pub fn matmul_tn_rows(out: &mut [f32], a: &[f32], b: &[f32], rows: usize, m: usize, n: usize) {
    use rayon::prelude::*;
    assert_eq!(a.len(), rows * m, "a does not match its shape"); // caller bug
    assert_eq!(b.len(), rows * n, "b does not match its shape"); // caller bug
    assert_eq!(out.len(), m * n, "output is not m × n"); // caller bug
    if rows < 4 * ROW_CHUNKS * 64 {
        return matmul(out, Mat::new(a, rows, m).t(), Mat::new(b, rows, n), false);
    }
    let per = rows.div_ceil(ROW_CHUNKS);
    let parts: Vec<Vec<f32>> = (0..ROW_CHUNKS)
        .into_par_iter()
        .map(|c| {
            let (r0, r1) = (c * per, ((c + 1) * per).min(rows));
            let mut part = vec![0.0; m * n];
            if r1 > r0 {
                faer::linalg::matmul::matmul(
                    MatMut::from_row_major_slice_mut(&mut part, m, n),
                    Accum::Replace,
                    MatRef::from_row_major_slice(&a[r0 * m..r1 * m], r1 - r0, m).transpose(),
                    MatRef::from_row_major_slice(&b[r0 * n..r1 * n], r1 - r0, n),
                    1.0f32,
                    Par::Seq,
                );
            }
            part
        })
        .collect();
    out.fill(0.0);
    for part in parts {
        for (o, p) in out.iter_mut().zip(part) {
            *o += p;
        }
    }
}

/// `out = scale · xᵀx` for row-major `x` of `rows × dim` (a symmetric rank-k update): the
/// kernel fills the lower triangle only, and the upper is mirrored from it, so it costs a
/// little over half of `matmul(xᵀ, x)`.
pub fn gram(out: &mut [f32], x: &[f32], rows: usize, dim: usize, scale: f32) {
    use faer::linalg::matmul::triangular::{matmul as tri_matmul, BlockStructure};
    assert_eq!(
        x.len(),
        rows * dim,
        "matrix buffer does not match its shape"
    ); // caller bug
    assert_eq!(out.len(), dim * dim, "output is not dim × dim"); // caller bug
    if dim == 0 {
        return;
    }
    out.fill(0.0);
    if rows == 0 {
        return;
    }
    let xm = MatRef::from_row_major_slice(x, rows, dim);
    tri_matmul(
        MatMut::from_row_major_slice_mut(out, dim, dim),
        BlockStructure::TriangularLower,
        Accum::Replace,
        xm.transpose(),
        BlockStructure::Rectangular,
        xm,
        BlockStructure::Rectangular,
        scale,
        if rows * dim * dim >= PARALLEL_MIN_FLOPS {
            Par::rayon(0)
        } else {
            Par::Seq
        },
    );
    for i in 0..dim {
        for j in i + 1..dim {
            out[i * dim + j] = out[j * dim + i];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chunked_transposed_product_equals_the_plain_one() {
        for &(rows, m, n) in &[(10, 3, 4), (5000, 32, 70), (4099, 7, 9)] {
            let a: Vec<f32> = (0..rows * m)
                .map(|i| ((i * 7 % 23) as f32 - 11.0) / 9.0)
                .collect();
            let b: Vec<f32> = (0..rows * n)
                .map(|i| ((i * 5 % 17) as f32 - 8.0) / 7.0)
                .collect();
            let mut want = vec![0.0; m * n];
            matmul(
                &mut want,
                Mat::new(&a, rows, m).t(),
                Mat::new(&b, rows, n),
                false,
            );
            let mut got = vec![f32::NAN; m * n];
            matmul_tn_rows(&mut got, &a, &b, rows, m, n);
            for (g, w) in got.iter().zip(&want) {
                assert!((g - w).abs() <= 1e-3 * w.abs().max(1.0), "{g} vs {w}");
            }
        }
    }

    #[test]
    fn gram_equals_the_full_product() {
        for &(rows, dim) in &[(7, 5), (300, 200), (50, 96), (33, 97)] {
            let x: Vec<f32> = (0..rows * dim)
                .map(|i| ((i * 7 % 23) as f32 - 11.0) / 9.0)
                .collect();
            let mut want = vec![0.0; dim * dim];
            matmul(
                &mut want,
                Mat::new(&x, rows, dim).t(),
                Mat::new(&x, rows, dim),
                false,
            );
            let mut got = vec![f32::NAN; dim * dim];
            gram(&mut got, &x, rows, dim, 0.5);
            for (g, w) in got.iter().zip(&want) {
                assert!((g - 0.5 * w).abs() <= 1e-4 * w.abs().max(1.0), "{g} vs {w}");
            }
        }
    }

    fn naive(a: &[f32], b: &[f32], m: usize, k: usize, n: usize) -> Vec<f32> {
        let mut c = vec![0.0; m * n];
        for i in 0..m {
            for j in 0..n {
                c[i * n + j] = (0..k).map(|p| a[i * k + p] * b[p * n + j]).sum();
            }
        }
        c
    }

    fn transpose(x: &[f32], r: usize, c: usize) -> Vec<f32> {
        (0..c)
            .flat_map(|j| (0..r).map(move |i| x[i * c + j]))
            .collect()
    }

    #[test]
    fn matches_naive_products_with_transposes_and_accumulation() {
        for &(m, k, n) in &[(3, 4, 5), (64, 70, 90), (1, 7, 1)] {
            let a: Vec<f32> = (0..m * k)
                .map(|i| ((i * 7 % 13) as f32 - 6.0) / 7.0)
                .collect();
            let b: Vec<f32> = (0..k * n)
                .map(|i| ((i * 5 % 11) as f32 - 5.0) / 5.0)
                .collect();
            let want = naive(&a, &b, m, k, n);
            let mut c = vec![0.0; m * n];
            matmul(&mut c, Mat::new(&a, m, k), Mat::new(&b, k, n), false);
            let at = transpose(&a, m, k);
            let bt = transpose(&b, k, n);
            let mut c2 = vec![1.0; m * n];
            matmul(
                &mut c2,
                Mat::new(&at, k, m).t(),
                Mat::new(&bt, n, k).t(),
                true,
            );
            for i in 0..m * n {
                assert!((c[i] - want[i]).abs() < 1e-4);
                assert!((c2[i] - 1.0 - want[i]).abs() < 1e-4);
            }
        }
    }
}
