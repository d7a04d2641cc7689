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
    /// A parameter tensor's square average starts at its first gradient's square (the first
    /// that is not all 0) instead of at 0 (PyTorch's start), so the first steps are ≈ `lr` per parameter rather than ≈ 10 `lr`
    /// in the gradient's sign (α = 0.99 leaves 0.01·g² after one step). For a warm-started or
    /// pretrained network, whose trunk those first steps would scramble. Off by default.
    pub warm_start: bool,
}

impl Default for RmspropConfig {
    fn default() -> Self {
        RmspropConfig {
            lr: 7e-4,
            alpha: 0.99,
            eps: 1e-5,
            max_grad_norm: 0.5,
            warm_start: false,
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
            // Stateless: a tensor whose average is still all 0 has seen no gradient (a
            // restored optimizer's is not 0), so a resumed run starts no average twice.
            let start = c.warm_start && sq.iter().all(|&s| s == 0.0);
            let delta: Vec<f32> = g
                .iter()
                .zip(sq.iter_mut())
                .map(|(g, s)| {
                    let g = g * clip;
                    *s = if start {
                        g * g
                    } else {
                        c.alpha * *s + (1.0 - c.alpha) * g * g
                    };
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

    #[test]
    fn a_warm_start_begins_the_average_at_the_first_square() {
        let config = RmspropConfig {
            warm_start: true,
            ..Default::default()
        };
        let mut opt = Rmsprop::new(config, &[("w".into(), 2), ("z".into(), 1)]);
        let mut got = vec![];
        let grads = |w: [f32; 2]| vec![("w".into(), w.to_vec()), ("z".into(), vec![0.0])];
        opt.step(&grads([0.3, -0.4]), |n, d| {
            if n == "w" {
                got = d.to_vec()
            }
        });
        // s = g²: the step is −lr·g/(|g| + ε) ≈ ∓lr.
        for (d, g) in got.iter().zip([0.3f32, -0.4]) {
            assert!((d - (-7e-4 * g / (g.abs() + 1e-5))).abs() < 1e-9);
        }
        // Then the usual average; the tensor that saw only zeros starts later.
        opt.step(&grads([0.1, 0.1]), |_, _| {});
        assert!((opt.square_avg[0].1[0] - (0.99 * 0.09 + 0.01 * 0.01)).abs() < 1e-7);
        assert_eq!(opt.square_avg[1].1, vec![0.0]);
    }
}
