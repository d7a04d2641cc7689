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

/// Resamples of [`bootstrap_mean_ci`].
pub const BOOTSTRAP_RESAMPLES: usize = 10_000;

/// Seed of [`bootstrap_mean_ci`]'s resampling: fixed, so the same episodes give the same
/// interval in every run.
const BOOTSTRAP_SEED: u64 = 0xB007_57A9;

/// Mean of `xs` with a 95 % percentile-bootstrap interval ([`BOOTSTRAP_RESAMPLES`] resamples
/// with replacement, the 2.5th and 97.5th percentiles of their means): for skewed quantities
/// such as episode rewards, where the normal interval of [`mean_ci`] can leave the values'
/// range (a reward interval below zero). The interval always lies within [min, max] of `xs`.
pub fn bootstrap_mean_ci(xs: &[f64]) -> MeanCi {
    let n = xs.len();
    if n == 0 {
        return mean_ci(xs);
    }
    let mean = xs.iter().sum::<f64>() / n as f64;
    let mut rng = corvid_env::rng::Rng::new(BOOTSTRAP_SEED);
    let mut means: Vec<f64> = (0..BOOTSTRAP_RESAMPLES)
        .map(|_| {
            (0..n)
                .map(|_| xs[rng.below(n as u64) as usize])
                .sum::<f64>()
                / n as f64
        })
        .collect();
    means.sort_by(f64::total_cmp);
    let at = |q: f64| means[(q * (BOOTSTRAP_RESAMPLES - 1) as f64).round() as usize];
    MeanCi {
        mean,
        ci95: [at(0.025), at(0.975)],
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
        // A skewed reward: 17 failures near 40 and 3 successes near 900 (the normal interval of
        // such a sample reaches below zero; the bootstrap's stays within the values).
        let mut r: Vec<f64> = (0..17).map(|i| 35.0 + i as f64 * 0.5).collect();
        r.extend([850.0, 900.0, 950.0]);
        let normal = mean_ci(&r);
        let boot = bootstrap_mean_ci(&r);
        assert!((boot.mean - normal.mean).abs() < 1e-9);
        assert!(boot.ci95[0] >= 35.0 && boot.ci95[1] <= 950.0, "{boot:?}");
        assert!(boot.ci95[0] < boot.mean && boot.mean < boot.ci95[1]);
        assert!(boot.ci95[0] > normal.ci95[0], "{boot:?} vs {normal:?}");
        assert_eq!(bootstrap_mean_ci(&r), boot, "deterministic");
        let one = bootstrap_mean_ci(&[7.0]);
        assert_eq!(one.ci95, [7.0, 7.0]);
    }
}
