//! Summary statistics with 95 % confidence intervals.

use serde::Serialize;

/// z for a two-sided 95 % interval.
pub const Z95: f64 = 1.959_964;

/// Wilson score interval for `k` successes in `n` trials (stays inside [0, 1] and is sensible
/// at 0 % and 100 %, where the normal approximation collapses to a point).
pub fn wilson(k: usize, n: usize) -> [f64; 2] {
    if n == 0 {
        return [f64::NAN, f64::NAN];
    }
    let (n, p) = (n as f64, k as f64 / n as f64);
    let z2 = Z95 * Z95;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = Z95 * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt() / (1.0 + z2 / n);
    [(centre - half).max(0.0), (centre + half).min(1.0)]
}

/// A mean with its 95 % interval (normal approximation, sample standard deviation).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MeanCi {
    /// The mean.
    pub mean: f64,
    /// [low, high].
    pub ci95: [f64; 2],
}

/// Mean of `xs` with a 95 % interval (NaN when empty; a zero-width interval for one value).
pub fn mean_ci(xs: &[f64]) -> MeanCi {
    let n = xs.len();
    if n == 0 {
        return MeanCi {
            mean: f64::NAN,
            ci95: [f64::NAN, f64::NAN],
        };
    }
    let mean = xs.iter().sum::<f64>() / n as f64;
    let var = if n > 1 {
        xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64
    } else {
        0.0
    };
    let half = Z95 * (var / n as f64).sqrt();
    MeanCi {
        mean,
        ci95: [mean - half, mean + half],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn intervals_match_hand_values() {
        // 62 of 100 (the paper's T): Wilson [0.522, 0.709].
        let [lo, hi] = wilson(62, 100);
        assert!(
            (lo - 0.5221).abs() < 1e-3 && (hi - 0.7090).abs() < 1e-3,
            "{lo} {hi}"
        );
        assert_eq!(wilson(0, 10)[0], 0.0);
        assert!(wilson(10, 10)[1] <= 1.0 && wilson(10, 10)[0] > 0.6);
        let m = mean_ci(&[1.0, 2.0, 3.0, 4.0]);
        // sd = 1.291, se = 0.6455, half = 1.265.
        assert!((m.mean - 2.5).abs() < 1e-12 && (m.ci95[1] - 3.7652).abs() < 1e-3);
        assert!(mean_ci(&[]).mean.is_nan());
    }
}
