//! Running mean and standard deviation of the proprioceptive inputs, updated on rollout data.

/// Per-feature running statistics (parallel-merge of batch moments).
#[derive(Debug, Clone, PartialEq)]
pub struct RunningNorm {
    /// Running mean.
    pub mean: Vec<f64>,
    /// Running variance.
    pub var: Vec<f64>,
    /// Samples seen (starts at a small ε so the first batch dominates).
    pub count: f64,
}

/// Normalised values are clipped to ±this many standard deviations.
pub const NORM_CLIP: f32 = 10.0;

impl RunningNorm {
    /// Statistics of `dim` features, starting at mean 0 and variance 1.
    pub fn new(dim: usize) -> RunningNorm {
        RunningNorm {
            mean: vec![0.0; dim],
            var: vec![1.0; dim],
            count: 1e-4,
        }
    }

    /// Folds in a batch of rows.
    pub fn update(&mut self, x: &[f32]) {
        let d = self.mean.len();
        let n = (x.len() / d) as f64;
        if n == 0.0 {
            return;
        }
        for j in 0..d {
            let m: f64 = x.iter().skip(j).step_by(d).map(|v| *v as f64).sum::<f64>() / n;
            let v: f64 = x
                .iter()
                .skip(j)
                .step_by(d)
                .map(|v| (*v as f64 - m).powi(2))
                .sum::<f64>()
                / n;
            let delta = m - self.mean[j];
            let total = self.count + n;
            self.mean[j] += delta * n / total;
            self.var[j] =
                (self.var[j] * self.count + v * n + delta * delta * self.count * n / total) / total;
        }
        self.count += n;
    }

    /// (x − mean) / √(var + ε), clipped.
    pub fn normalize(&self, x: &[f32]) -> Vec<f32> {
        let d = self.mean.len();
        x.iter()
            .enumerate()
            .map(|(k, v)| {
                let j = k % d;
                (((*v as f64 - self.mean[j]) / (self.var[j] + 1e-8).sqrt()) as f32)
                    .clamp(-NORM_CLIP, NORM_CLIP)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn running_stats_equal_the_whole_data_stats() {
        let data: Vec<f32> = (0..600)
            .map(|i| ((i * 37 % 101) as f32) * if i % 2 == 0 { 1.0 } else { 0.1 })
            .collect();
        let mut n = RunningNorm::new(2);
        for chunk in data.chunks(60) {
            n.update(chunk);
        }
        for j in 0..2 {
            let col: Vec<f64> = data.iter().skip(j).step_by(2).map(|v| *v as f64).collect();
            let m = col.iter().sum::<f64>() / col.len() as f64;
            let v = col.iter().map(|x| (x - m).powi(2)).sum::<f64>() / col.len() as f64;
            assert!((n.mean[j] - m).abs() < 1e-3 && (n.var[j] - v).abs() / v < 1e-3);
        }
        let z = n.normalize(&data);
        assert!(z.iter().all(|v| v.abs() <= NORM_CLIP));
    }
}
