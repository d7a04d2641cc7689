//! RMSprop as PyTorch and the reference A2C use it (lr 7e-4, α 0.99, ε 1e-5), with the
//! gradient's global norm clipped to 0.5 first.

/// Settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RmspropConfig {
    /// Learning rate.
    pub lr: f32,
    /// Decay of the squared-gradient average.
    pub alpha: f32,
    /// Added to the root of the average.
    pub eps: f32,
    /// Global gradient-norm clip.
    pub max_grad_norm: f32,
}

impl Default for RmspropConfig {
    fn default() -> Self {
        RmspropConfig {
            lr: 7e-4,
            alpha: 0.99,
            eps: 1e-5,
            max_grad_norm: 0.5,
        }
    }
}

/// Optimizer state: squared-gradient averages by parameter path.
#[derive(Debug, Clone, PartialEq)]
pub struct Rmsprop {
    /// Settings.
    pub config: RmspropConfig,
    /// Running averages of squared gradients.
    pub square_avg: Vec<(String, Vec<f32>)>,
}

impl Rmsprop {
    /// Fresh state for parameters shaped like `grads`.
    pub fn new(config: RmspropConfig, params: &[(String, usize)]) -> Rmsprop {
        Rmsprop {
            config,
            square_avg: params
                .iter()
                .map(|(n, l)| (n.clone(), vec![0.0; *l]))
                .collect(),
        }
    }

    /// One step; returns the gradient's norm before clipping. `apply(name, delta)` adds
    /// `delta` to the named parameter.
    pub fn step(
        &mut self,
        grads: &[(String, Vec<f32>)],
        mut apply: impl FnMut(&str, &[f32]),
    ) -> f32 {
        let norm = grads
            .iter()
            .flat_map(|(_, g)| g.iter())
            .map(|v| (*v as f64).powi(2))
            .sum::<f64>()
            .sqrt() as f32;
        let clip = if norm > self.config.max_grad_norm {
            self.config.max_grad_norm / (norm + 1e-6)
        } else {
            1.0
        };
        let c = self.config;
        for (name, g) in grads {
            let Some((_, sq)) = self.square_avg.iter_mut().find(|(n, _)| n == name) else {
                continue;
            };
            let delta: Vec<f32> = g
                .iter()
                .zip(sq.iter_mut())
                .map(|(g, s)| {
                    let g = g * clip;
                    *s = c.alpha * *s + (1.0 - c.alpha) * g * g;
                    -c.lr * g / (s.sqrt() + c.eps)
                })
                .collect();
            apply(name, &delta);
        }
        norm
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_step_matches_the_formula_and_clips() {
        let mut opt = Rmsprop::new(RmspropConfig::default(), &[("w".into(), 2)]);
        let mut got = vec![];
        let norm = opt.step(&[("w".into(), vec![3.0, 4.0])], |_, d| got = d.to_vec());
        assert!((norm - 5.0).abs() < 1e-6);
        // Clipped to norm 0.5: g = (0.3, 0.4); s = 0.01·g²; step = −lr·g/(√s + ε) ≈ −lr·10.
        for (d, g) in got.iter().zip([0.3f32, 0.4]) {
            let want = -7e-4 * g / ((0.01 * g * g).sqrt() + 1e-5);
            assert!((d - want).abs() < 1e-7);
        }
    }
}
