//! How well can a state MLP fit the stateless insertion's labels, with no critic pulling on it?
//! A diagnostic of issue 12 (session 23), not part of training: SAC's relabelled cloning left
//! the labels' error at 0.065–0.08 per action dimension whatever its weight (c_r 3: 0.19,
//! 10: 0.12, 30: 0.13 over the first 1 M env steps), and the learned policy stops 1–4 cm short
//! of the handle with its mean action. This fits MLPs of several widths by plain regression on
//! the labelled states of a SAC checkpoint's replay buffer, with and without geometric features
//! of the insertion (the handle in the tool's and the gripper's frames, the heading error),
//! and prints the held-out error beside the checkpoint's own actor's.
//!
//! ```text
//! cargo run --release --example relabel_fit -- CHECKPOINT_DIR [STEPS]
//! ```

use std::path::Path;

use corvid_env::expert::Expert;
use corvid_env::rng::Rng;
use corvid_env::STATE_DIM;
use corvid_rl::checkpoint;
use corvid_rl::layers::Linear;
use corvid_rl::network::{ACTION_DIM, PROPRIO_IN};
use corvid_rl::sac::Adam;
use corvid_rl::state_input::{insertion_features, INSERTION_FEATURES as FEATURES};

struct Mlp {
    layers: Vec<Linear>,
}

impl Mlp {
    fn new(dims: &[usize], rng: &mut Rng) -> Mlp {
        Mlp {
            layers: dims
                .windows(2)
                .map(|w| Linear::new(w[0], w[1], rng))
                .collect(),
        }
    }
    /// Every layer's input, and the tanh output.
    fn forward(&self, x: &[f32], b: usize) -> (Vec<Vec<f32>>, Vec<f32>) {
        let mut inputs = vec![x.to_vec()];
        let n = self.layers.len();
        for (i, l) in self.layers.iter().enumerate() {
            let mut y = l.forward(inputs.last().expect("an input"), b);
            if i + 1 < n {
                y.iter_mut().for_each(|v| *v = v.max(0.0));
                inputs.push(y);
            } else {
                y.iter_mut().for_each(|v| *v = v.tanh());
                return (inputs, y);
            }
        }
        unreachable!()
    }
    fn params(&self) -> Vec<(String, usize)> {
        self.layers
            .iter()
            .enumerate()
            .flat_map(|(i, l)| {
                [
                    (format!("{i}.w"), l.weight.len()),
                    (format!("{i}.b"), l.bias.len()),
                ]
            })
            .collect()
    }
    fn step(&mut self, adam: &mut Adam, x: &[f32], t: &[f32], b: usize) -> f32 {
        let (inputs, y) = self.forward(x, b);
        let mut dy: Vec<f32> = y
            .iter()
            .zip(t)
            .map(|(y, t)| 2.0 * (y - t) * (1.0 - y * y) / (b * ACTION_DIM) as f32)
            .collect();
        let loss =
            y.iter().zip(t).map(|(y, t)| (y - t).powi(2)).sum::<f32>() / (b * ACTION_DIM) as f32;
        let mut grads = Vec::new();
        for i in (0..self.layers.len()).rev() {
            let (dx, g) = self.layers[i].backward(&inputs[i], &dy, b);
            grads.push((format!("{i}.w"), g.weight));
            grads.push((format!("{i}.b"), g.bias));
            if i > 0 {
                dy = dx
                    .iter()
                    .zip(&inputs[i])
                    .map(|(d, x)| if *x <= 0.0 { 0.0 } else { *d })
                    .collect();
            }
        }
        let layers = &mut self.layers;
        adam.step(&grads, |name, delta| {
            let (i, kind) = name.split_once('.').expect("a parameter name");
            let l = &mut layers[i.parse::<usize>().expect("a layer index")];
            let p = if kind == "w" {
                &mut l.weight
            } else {
                &mut l.bias
            };
            p.iter_mut().zip(delta).for_each(|(p, d)| *p += d);
        });
        loss
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let dir = Path::new(
        args.get(1)
            .expect("usage: relabel_fit CHECKPOINT_DIR [STEPS]"),
    );
    let steps: usize = args.get(2).map_or(20_000, |s| s.parse().expect("STEPS"));
    let (config, net) = checkpoint::load_network(dir).expect("the checkpoint's network");
    let norm = checkpoint::load_state_norm(dir)
        .expect("the checkpoint's state normaliser")
        .expect("a state policy");
    let bytes = std::fs::read(dir.join("replay.safetensors")).expect("replay.safetensors");
    let st = safetensors::SafeTensors::deserialize(&bytes).expect("safetensors");
    let raw: Vec<f32> = st
        .tensor("sac.replay.states")
        .expect("the replay's states")
        .data()
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    let expert = Expert::new().with_gain_scale(config.sac_demo_gain_scale);
    let bar = corvid_env::params::TOOL_BAR_WIDTH_M;
    let (mut xs, mut labels) = (Vec::new(), Vec::new());
    for v in raw.chunks_exact(STATE_DIM) {
        let sv: &[f32; STATE_DIM] = v.try_into().expect("a state row");
        if let Some(l) = expert.insertion_label(sv, bar, config.sac_bc_relabel_max_distance_m) {
            xs.extend_from_slice(v);
            labels.extend_from_slice(&l.action);
        }
    }
    let n = labels.len() / ACTION_DIM;
    println!(
        "{} of {} replay states labelled; {}",
        n,
        raw.len() / STATE_DIM,
        dir.display()
    );
    // The checkpoint's own actor on these states (its mean).
    let s_norm = norm.normalize(&xs);
    let mut f = net.forward(&[], &vec![0.0; n * PROPRIO_IN], n);
    net.critic_from_state(&mut f, &s_norm);
    let mse = |pred: &[f32], idx: &[usize]| -> f32 {
        let mut s = 0.0;
        for &i in idx {
            for j in 0..ACTION_DIM {
                s += (pred[i * ACTION_DIM + j] - labels[i * ACTION_DIM + j]).powi(2);
            }
        }
        s / (idx.len() * ACTION_DIM) as f32
    };
    let mut rng = Rng::new(7);
    let mut order: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        order.swap(i, rng.below(i as u64 + 1) as usize);
    }
    let (test, train) = order.split_at(n / 10);
    let joints_mse = |pred: &[f32], idx: &[usize]| -> f32 {
        let mut s = 0.0;
        for &i in idx {
            for j in 0..3 {
                s += (pred[i * ACTION_DIM + j] - labels[i * ACTION_DIM + j]).powi(2);
            }
        }
        s / (idx.len() * 3) as f32
    };
    println!(
        "the checkpoint's actor (mean): held-out mse {:.4} (joints {:.4})",
        mse(&f.mean, test),
        joints_mse(&f.mean, test)
    );
    for with_features in [false, true] {
        let width = STATE_DIM + if with_features { FEATURES } else { 0 };
        let mut x = Vec::with_capacity(n * width);
        for (i, v) in xs.chunks_exact(STATE_DIM).enumerate() {
            x.extend_from_slice(&s_norm[i * STATE_DIM..(i + 1) * STATE_DIM]);
            if with_features {
                let v: &[f32; STATE_DIM] = v.try_into().expect("a state row");
                x.extend_from_slice(&insertion_features(v));
            }
        }
        // Standardise the features (the state's entries are normalised already).
        if with_features {
            for k in STATE_DIM..width {
                let m = (0..n).map(|i| x[i * width + k]).sum::<f32>() / n as f32;
                let var = (0..n).map(|i| (x[i * width + k] - m).powi(2)).sum::<f32>() / n as f32;
                let sd = var.sqrt().max(1e-6);
                (0..n).for_each(|i| x[i * width + k] = (x[i * width + k] - m) / sd);
            }
        }
        for hidden in [64, 256] {
            let mut rng = Rng::new(1);
            let mut mlp = Mlp::new(&[width, hidden, hidden, ACTION_DIM], &mut rng);
            let mut adam = Adam::new(1e-3, &mlp.params());
            let b = 256;
            let mut last = 0.0;
            for s in 0..steps {
                let rows: Vec<usize> = (0..b)
                    .map(|_| train[rng.below(train.len() as u64) as usize])
                    .collect();
                let bx: Vec<f32> = rows
                    .iter()
                    .flat_map(|&i| &x[i * width..(i + 1) * width])
                    .copied()
                    .collect();
                let bt: Vec<f32> = rows
                    .iter()
                    .flat_map(|&i| &labels[i * ACTION_DIM..(i + 1) * ACTION_DIM])
                    .copied()
                    .collect();
                last = 0.99 * last + 0.01 * mlp.step(&mut adam, &bx, &bt, b);
                if s == steps / 2 {
                    adam.lr = 3e-4;
                }
            }
            let tx: Vec<f32> = test
                .iter()
                .flat_map(|&i| &x[i * width..(i + 1) * width])
                .copied()
                .collect();
            let (_, y) = mlp.forward(&tx, test.len());
            let mut pred = vec![0.0; n * ACTION_DIM];
            for (k, &i) in test.iter().enumerate() {
                pred[i * ACTION_DIM..(i + 1) * ACTION_DIM]
                    .copy_from_slice(&y[k * ACTION_DIM..(k + 1) * ACTION_DIM]);
            }
            println!(
                "features {:5} hidden {:3}: train (running) {:.4}, held-out mse {:.4} (joints {:.4})",
                with_features,
                hidden,
                last,
                mse(&pred, test),
                joints_mse(&pred, test)
            );
        }
    }
}
