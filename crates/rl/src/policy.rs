//! The diagonal Gaussian policy: sampling, log-probabilities, entropy, and their gradients with
//! respect to the means and standard deviations.

use corvid_env::rng::Rng;

const LOG_2PI: f32 = 1.837_877_1; // ln(2π)

/// A standard normal sample (Box–Muller).
pub fn standard_normal(rng: &mut Rng) -> f32 {
    let u1 = rng.unit().max(1e-12);
    let u2 = rng.unit();
    (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}

/// Samples `a = μ + σ·ε` for every row.
pub fn sample(mean: &[f32], std: &[f32], rng: &mut Rng) -> Vec<f32> {
    mean.iter()
        .zip(std)
        .map(|(m, s)| m + s * standard_normal(rng))
        .collect()
}

/// log π(a) per row of `dim` values.
pub fn log_prob(mean: &[f32], std: &[f32], action: &[f32], dim: usize) -> Vec<f32> {
    mean.chunks_exact(dim)
        .zip(std.chunks_exact(dim))
        .zip(action.chunks_exact(dim))
        .map(|((m, s), a)| {
            m.iter()
                .zip(s)
                .zip(a)
                .map(|((m, s), a)| -0.5 * ((a - m) / s).powi(2) - s.ln() - 0.5 * LOG_2PI)
                .sum()
        })
        .collect()
}

/// d log π(a) / dμ and / dσ, each element times `weight[row]`.
pub fn log_prob_grads(
    mean: &[f32],
    std: &[f32],
    action: &[f32],
    weight: &[f32],
    dim: usize,
) -> (Vec<f32>, Vec<f32>) {
    let mut dm = vec![0.0; mean.len()];
    let mut ds = vec![0.0; mean.len()];
    for k in 0..mean.len() {
        let w = weight[k / dim];
        let (m, s, a) = (mean[k], std[k], action[k]);
        dm[k] = w * (a - m) / (s * s);
        ds[k] = w * ((a - m).powi(2) / (s * s * s) - 1.0 / s);
    }
    (dm, ds)
}

/// Entropy per row: Σ ½·ln(2πe) + ln σ.
pub fn entropy(std: &[f32], dim: usize) -> Vec<f32> {
    std.chunks_exact(dim)
        .map(|s| s.iter().map(|s| 0.5 * (LOG_2PI + 1.0) + s.ln()).sum())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_prob_gradients_match_finite_differences_and_sampling_is_gaussian() {
        let (m, s, a) = (vec![0.3f32, -0.2], vec![0.5f32, 0.8], vec![0.1f32, 0.4]);
        let (dm, ds) = log_prob_grads(&m, &s, &a, &[2.0], 2);
        let eps = 1e-3;
        for k in 0..2 {
            let mut mp = m.clone();
            mp[k] += eps;
            let mut mn = m.clone();
            mn[k] -= eps;
            let num =
                2.0 * (log_prob(&mp, &s, &a, 2)[0] - log_prob(&mn, &s, &a, 2)[0]) / (2.0 * eps);
            assert!((num - dm[k]).abs() < 1e-2, "{num} vs {}", dm[k]);
            let mut sp = s.clone();
            sp[k] += eps;
            let mut sn = s.clone();
            sn[k] -= eps;
            let num =
                2.0 * (log_prob(&m, &sp, &a, 2)[0] - log_prob(&m, &sn, &a, 2)[0]) / (2.0 * eps);
            assert!((num - ds[k]).abs() < 1e-2, "{num} vs {}", ds[k]);
        }
        let mut rng = Rng::new(9);
        let xs: Vec<f32> = (0..20_000).map(|_| standard_normal(&mut rng)).collect();
        let mean = xs.iter().sum::<f32>() / xs.len() as f32;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / xs.len() as f32;
        assert!(mean.abs() < 0.03 && (var - 1.0).abs() < 0.05);
        assert!((entropy(&[1.0], 1)[0] - 1.418_938_5).abs() < 1e-5);
    }
}
