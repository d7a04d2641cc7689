//! The paper's actor-critic, written out layer by layer.
//!
//! Trunk: 12×55×48 pixels / 255 (4 stacked RGB frames) → conv 32@8×8 s4 → conv 64@4×4 s2 →
//! conv 32@3×3 s1 → FC 512, Leaky ReLU throughout, no pooling. The trunk's output is
//! standard-score normalised (per sample) and concatenated with the 4 × 8 proprioceptive values
//! (normalised outside, by running statistics) for the heads.
//! Policy: FC 64 tanh, FC 64 tanh, FC 8 tanh → 4 means and 4 standard deviations
//! (std = σ_min + (σ_max − σ_min)·(t + 1)/2 for the last 4 tanh outputs t, so σ_min is a floor),
//! or, as an option, a state-independent learned log-std (the reference implementation's).
//! Value: FC 64, FC 64, FC 1 with Leaky ReLU (the paper), the output activation an option.
//! Parameters are named by path (`trunk.conv1.weight`).

use crate::kfac::StatInput;
use crate::layers::{self, Conv2d, Linear, ParamGrads};
use crate::patch_gram::FrameStream;
use corvid_env::rng::Rng;

/// Stacked frames per observation.
pub const STACK: usize = 4;
/// Image height and width (pixels).
pub const IMAGE_HW: (usize, usize) = (55, 48);
/// Input channels: 4 RGB frames.
pub const IN_CHANNELS: usize = 3 * STACK;
/// Proprioceptive inputs: 4 × 8.
pub const PROPRIO_IN: usize = 8 * STACK;
/// Width of the trunk's output.
pub const TRUNK_OUT: usize = 512;
/// Action dimension.
pub const ACTION_DIM: usize = 4;
/// Floor of the policy's standard deviation.
pub const STD_MIN: f32 = 0.05;
/// Ceiling of the policy's standard deviation.
pub const STD_MAX: f32 = 1.0;

/// Choices the paper leaves open or the reference implementation makes differently.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NetConfig {
    /// Standard deviations from a learned state-independent log-std (reference ACKTR) instead of
    /// the policy head's last 4 outputs (the paper).
    pub state_independent_std: bool,
    /// Leaky ReLU on the value output (the paper); `false` leaves it linear.
    pub value_output_leaky: bool,
    /// How the weights are initialised.
    pub init: Init,
    /// An asymmetric critic (Pinto et al. 2018; not the paper's): the value head reads the
    /// env's privileged state input (`[batch, NetConfig::state_in]`, normalised, given by
    /// [`Network::critic_from_state`]) instead of the trunk ⊕ proprio, and its gradient does not
    /// reach the trunk. The policy still sees only pixels and proprioception.
    pub critic_sees_state: bool,
    /// Outputs of an auxiliary head (0 = none; not the paper's): a linear map of the
    /// standardised trunk output to privileged quantities of the scene (the trainer's
    /// `aux_state_coef`), trained by their squared error as a training aid, so the trunk must
    /// encode them. The policy does not read it; at test time it is ignored.
    pub aux_outputs: usize,
    /// A state policy (not the paper's; needs `critic_sees_state`): the policy head reads the
    /// same normalised state vector as the asymmetric critic, given by
    /// [`Network::critic_from_state`], instead of the trunk ⊕ proprio. Neither head then
    /// reads the pixels, so the conv trunk and its FC are not run, have no parameters in
    /// [`Network::params`] and no K-FAC blocks: a step costs the env's physics and two small
    /// MLPs. For a privileged teacher (issue 12): such a policy does not count at test time.
    pub actor_sees_state: bool,
    /// The PD action mode (not the paper's; a state policy's only): the policy's first three
    /// outputs are joint set-point offsets, turned into the env's torque commands by the
    /// expert's PD law ([`crate::policy::pd_torques`]) wherever the policy acts (training,
    /// evaluation, DAgger's labels). The network itself is unchanged.
    pub joint_offset_actions: bool,
    /// The joint-target action mode (not the paper's; a state policy's only): the policy's first three outputs are absolute joint targets, ±1 at the
    /// joints' limits, turned into torques by the expert's PD law
    /// ([`crate::policy::joint_target_torques`]): position control, where a held action holds
    /// a pose. The network itself is unchanged.
    pub joint_target_actions: bool,
    /// The policy decides every this many env steps and its action is held between (the
    /// trainer's `action_repeat`; 1 = every step, the paper's). The network is unchanged;
    /// whoever runs the policy holds its actions.
    pub action_repeat: u32,
    /// The state heads' input carries the insertion's geometry after the state vector
    /// ([`crate::state_input::insertion_features`]; the trainer's `state_insertion_features`,
    /// not the paper's): [`NetConfig::state_in`] entries instead of [`CRITIC_STATE_IN`].
    pub state_features: bool,
}

/// Width of the asymmetric critic's input without [`NetConfig::state_features`]: the env's
/// state vector.
pub const CRITIC_STATE_IN: usize = corvid_env::STATE_DIM;

/// Weight initialisation (biases start at 0 either way).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Init {
    /// Glorot-uniform (the paper names none).
    #[default]
    Glorot,
    /// The reference ACKTR's: orthogonal rows or columns (whichever fit), gain √2 for the trunk
    /// and the heads' hidden layers, 0.01 for the policy's output layer, 1 for the value's.
    Orthogonal,
}

/// Gain of the orthogonal init for layers followed by a (leaky) ReLU or tanh hidden layer.
const ORTHOGONAL_HIDDEN_GAIN: f32 = std::f32::consts::SQRT_2;
/// Gain of the policy's output layer: near-zero means and σ's mid-range at the start.
const ORTHOGONAL_POLICY_OUT_GAIN: f32 = 0.01;
/// Gain of the value's output layer.
const ORTHOGONAL_VALUE_OUT_GAIN: f32 = 1.0;

/// A `rows × cols` row-major matrix with orthonormal rows (rows ≤ cols) or columns, times
/// `gain`: modified Gram–Schmidt on a Gaussian matrix.
pub fn orthogonal(rows: usize, cols: usize, gain: f32, rng: &mut Rng) -> Vec<f32> {
    let (long, short) = (rows.max(cols), rows.min(cols));
    // `short` vectors of length `long`, orthonormalised.
    let mut v: Vec<Vec<f64>> = (0..short)
        .map(|_| {
            (0..long)
                .map(|_| crate::policy::standard_normal(rng) as f64)
                .collect()
        })
        .collect();
    for i in 0..short {
        for j in 0..i {
            let d: f64 = v[i].iter().zip(&v[j]).map(|(a, b)| a * b).sum();
            let (head, tail) = v.split_at_mut(i);
            for (x, y) in tail[0].iter_mut().zip(&head[j]) {
                *x -= d * y;
            }
        }
        let norm = v[i].iter().map(|x| x * x).sum::<f64>().sqrt().max(1e-12);
        v[i].iter_mut().for_each(|x| *x /= norm);
    }
    let mut w = vec![0.0; rows * cols];
    for r in 0..rows {
        for c in 0..cols {
            let x = if rows <= cols { v[r][c] } else { v[c][r] };
            w[r * cols + c] = gain * x as f32;
        }
    }
    w
}

impl Default for NetConfig {
    fn default() -> Self {
        NetConfig {
            state_independent_std: false,
            value_output_leaky: true,
            init: Init::Glorot,
            critic_sees_state: false,
            aux_outputs: 0,
            actor_sees_state: false,
            joint_offset_actions: false,
            joint_target_actions: false,
            action_repeat: 1,
            state_features: false,
        }
    }
}

impl NetConfig {
    /// Width of the state heads' input (`[batch, state_in]` in [`Network::critic_from_state`]).
    pub fn state_in(&self) -> usize {
        crate::state_input::input_dim(self.state_features)
    }

    /// Whether either head reads the conv trunk (false for a state policy, whose forward pass
    /// takes no pixels).
    pub fn uses_trunk(&self) -> bool {
        !self.actor_sees_state
    }
}

/// What conv1 reads in a forward pass.
enum Conv1Input<'a> {
    /// The pixels; their patches go into the buffer if one is given, else into the result.
    Pixels(&'a [u8], Option<&'a mut [f32]>),
    /// Patches already extracted from the same pixels.
    Patches(&'a [f32]),
}

/// The network's parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct Network {
    /// Settings.
    pub config: NetConfig,
    /// conv 32@8×8 s4.
    pub conv1: Conv2d,
    /// conv 64@4×4 s2.
    pub conv2: Conv2d,
    /// conv 32@3×3 s1.
    pub conv3: Conv2d,
    /// FC 192 → 512.
    pub fc: Linear,
    /// Policy head: 544 → 64 → 64 → 8.
    pub pi: [Linear; 3],
    /// Value head: 544 → 64 → 64 → 1.
    pub v: [Linear; 3],
    /// State-independent log standard deviations (used with `state_independent_std`).
    pub log_std: Vec<f32>,
    /// The auxiliary head, 512 → `aux_outputs` (with `aux_outputs` > 0).
    pub aux: Option<Linear>,
}

/// Everything the forward pass computed that the backward pass (and K-FAC) needs.
#[derive(Debug, Clone)]
pub struct Forward {
    /// Batch size.
    pub batch: usize,
    /// conv1..3 patches (conv1's is empty when the caller gave its own buffer, see
    /// [`Network::forward_into`]).
    pub patches: [Vec<f32>; 3],
    /// Pre-activations of conv1..3, NHWC.
    pub conv_pre: [Vec<f32>; 3],
    /// Spatial sizes of conv1..3's inputs (h, w).
    pub conv_in_hw: [(usize, usize); 3],
    /// conv3's output after Leaky ReLU, flattened: `[batch, 192]`.
    pub flat: Vec<f32>,
    /// FC pre-activation `[batch, 512]`.
    pub fc_pre: Vec<f32>,
    /// Standardised trunk output `[batch, 512]` and each row's 1/σ.
    pub trunk: (Vec<f32>, Vec<f32>),
    /// Head input: trunk ⊕ proprio, `[batch, 544]`.
    pub head_in: Vec<f32>,
    /// Policy layer inputs (head_in, h1, h2) and tanh outputs (h1, h2, out).
    pub pi_in: [Vec<f32>; 3],
    /// Policy tanh outputs of the 3 layers.
    pub pi_out: [Vec<f32>; 3],
    /// Value layer inputs and pre-activations.
    pub v_in: [Vec<f32>; 3],
    /// Value pre-activations.
    pub v_pre: [Vec<f32>; 3],
    /// Action means `[batch, 4]`.
    pub mean: Vec<f32>,
    /// Action standard deviations `[batch, 4]`.
    pub std: Vec<f32>,
    /// State values `[batch]`.
    pub value: Vec<f32>,
    /// The auxiliary head's predictions `[batch, aux_outputs]` (empty without it).
    pub aux: Vec<f32>,
}

impl Forward {
    /// The forward pass of the concatenated batches `parts` (in order): every buffer is
    /// batch-major, so this is concatenation. The trainer keeps the rollout's passes and joins
    /// them instead of recomputing the update's forward pass (the parameters do not change
    /// during a rollout, so it is the same computation, grouped differently).
    pub fn concat(parts: Vec<Forward>) -> Forward {
        // Reserve every buffer's whole length first: growing by doubling would copy the
        // conv1 patches (≈ 146 MB for the paper's batch) several times over.
        let n = parts.len();
        let mut it = parts.into_iter();
        let mut out = it.next().expect("at least one forward pass"); // callers pass ≥ 1
        let more = n - 1;
        for i in 0..3 {
            out.patches[i].reserve(out.patches[i].len() * more);
            out.conv_pre[i].reserve(out.conv_pre[i].len() * more);
            out.pi_in[i].reserve(out.pi_in[i].len() * more);
            out.pi_out[i].reserve(out.pi_out[i].len() * more);
            out.v_in[i].reserve(out.v_in[i].len() * more);
            out.v_pre[i].reserve(out.v_pre[i].len() * more);
        }
        for v in [
            &mut out.flat,
            &mut out.fc_pre,
            &mut out.trunk.0,
            &mut out.trunk.1,
            &mut out.head_in,
            &mut out.mean,
            &mut out.std,
            &mut out.value,
            &mut out.aux,
        ] {
            v.reserve(v.len() * more);
        }
        for p in it {
            assert_eq!(
                p.conv_in_hw, out.conv_in_hw,
                "forward passes of different shapes"
            ); // caller bug
            out.batch += p.batch;
            for i in 0..3 {
                out.patches[i].extend_from_slice(&p.patches[i]);
                out.conv_pre[i].extend_from_slice(&p.conv_pre[i]);
                out.pi_in[i].extend_from_slice(&p.pi_in[i]);
                out.pi_out[i].extend_from_slice(&p.pi_out[i]);
                out.v_in[i].extend_from_slice(&p.v_in[i]);
                out.v_pre[i].extend_from_slice(&p.v_pre[i]);
            }
            out.flat.extend(p.flat);
            out.fc_pre.extend(p.fc_pre);
            out.trunk.0.extend(p.trunk.0);
            out.trunk.1.extend(p.trunk.1);
            out.head_in.extend(p.head_in);
            out.mean.extend(p.mean);
            out.std.extend(p.std);
            out.value.extend(p.value);
            out.aux.extend(p.aux);
        }
        out
    }
}

/// What the policy head computed: its layers' inputs and tanh outputs, the actions' means and
/// standard deviations `[batch, 4]`.
struct PolicyHead {
    pi_in: [Vec<f32>; 3],
    pi_out: [Vec<f32>; 3],
    mean: Vec<f32>,
    std: Vec<f32>,
}

/// Gradients of every parameter, in the order and with the names of [`Network::params`].
#[derive(Debug, Clone, PartialEq)]
pub struct Grads {
    /// (name, gradient) pairs.
    pub named: Vec<(String, Vec<f32>)>,
    /// Each layer's gradient at its pre-activation output, by layer path (`trunk.conv1`):
    /// `[batch·positions, out]` for conv layers (NHWC rows), `[batch, out]` for linear ones.
    /// K-FAC's G factors are made of these.
    pub layer_out: Vec<(String, Vec<f32>)>,
}

impl Network {
    /// A freshly initialised network.
    pub fn new(config: NetConfig, seed: u64) -> Network {
        let mut rng = Rng::new(seed);
        let conv1 = Conv2d::new(IN_CHANNELS, 32, 8, 4, &mut rng);
        let conv2 = Conv2d::new(32, 64, 4, 2, &mut rng);
        let conv3 = Conv2d::new(64, 32, 3, 1, &mut rng);
        let flat = Self::flat_dim_of(&conv1, &conv2, &conv3);
        let head = TRUNK_OUT + PROPRIO_IN;
        let mut net = Network {
            config,
            conv1,
            conv2,
            conv3,
            fc: Linear::new(flat, TRUNK_OUT, &mut rng),
            pi: [
                Linear::new(
                    if config.actor_sees_state {
                        config.state_in()
                    } else {
                        head
                    },
                    64,
                    &mut rng,
                ),
                Linear::new(64, 64, &mut rng),
                Linear::new(64, 2 * ACTION_DIM, &mut rng),
            ],
            v: [
                Linear::new(
                    if config.critic_sees_state {
                        config.state_in()
                    } else {
                        head
                    },
                    64,
                    &mut rng,
                ),
                Linear::new(64, 64, &mut rng),
                Linear::new(64, 1, &mut rng),
            ],
            log_std: vec![0.0; ACTION_DIM],
            aux: None,
        };
        // Drawn after every other layer, so a network without it is initialised as before.
        let aux_rng = |rng: &mut Rng| Linear::new(TRUNK_OUT, config.aux_outputs, rng);
        if config.init == Init::Orthogonal {
            let hidden = ORTHOGONAL_HIDDEN_GAIN;
            for conv in [&mut net.conv1, &mut net.conv2, &mut net.conv3] {
                conv.weight = orthogonal(conv.out_c, conv.patch_len(), hidden, &mut rng);
            }
            let linears: [(&mut Linear, f32); 7] = {
                let [p1, p2, p3] = &mut net.pi;
                let [v1, v2, v3] = &mut net.v;
                [
                    (&mut net.fc, hidden),
                    (p1, hidden),
                    (p2, hidden),
                    (p3, ORTHOGONAL_POLICY_OUT_GAIN),
                    (v1, hidden),
                    (v2, hidden),
                    (v3, ORTHOGONAL_VALUE_OUT_GAIN),
                ]
            };
            for (l, gain) in linears {
                l.weight = orthogonal(l.out_dim, l.in_dim, gain, &mut rng);
            }
        }
        if config.aux_outputs > 0 {
            net.aux = Some(aux_rng(&mut rng));
        }
        net
    }

    fn flat_dim_of(c1: &Conv2d, c2: &Conv2d, c3: &Conv2d) -> usize {
        let (h1, w1) = c1.out_hw(IMAGE_HW.0, IMAGE_HW.1);
        let (h2, w2) = c2.out_hw(h1, w1);
        let (h3, w3) = c3.out_hw(h2, w2);
        h3 * w3 * c3.out_c
    }

    /// Parameters by path, in a fixed order.
    pub fn params(&self) -> Vec<(String, &Vec<f32>)> {
        let mut out = Vec::new();
        let trunk = [
            ("trunk.conv1", &self.conv1.weight, &self.conv1.bias),
            ("trunk.conv2", &self.conv2.weight, &self.conv2.bias),
            ("trunk.conv3", &self.conv3.weight, &self.conv3.bias),
            ("trunk.fc", &self.fc.weight, &self.fc.bias),
        ];
        // A state policy's trunk is never run: it is not a parameter of the model.
        let used = if self.config.uses_trunk() { 4 } else { 0 };
        for (name, w, b) in trunk.into_iter().take(used) {
            out.push((format!("{name}.weight"), w));
            out.push((format!("{name}.bias"), b));
        }
        for (head, layers) in [("policy", &self.pi), ("value", &self.v)] {
            for (i, l) in layers.iter().enumerate() {
                out.push((format!("{head}.fc{}.weight", i + 1), &l.weight));
                out.push((format!("{head}.fc{}.bias", i + 1), &l.bias));
            }
        }
        out.push(("policy.log_std".to_string(), &self.log_std));
        if let Some(aux) = &self.aux {
            out.push(("aux.fc.weight".to_string(), &aux.weight));
            out.push(("aux.fc.bias".to_string(), &aux.bias));
        }
        out
    }

    /// Mutable access to a parameter by path.
    pub fn param_mut(&mut self, name: &str) -> Option<&mut Vec<f32>> {
        if name == "policy.log_std" {
            return Some(&mut self.log_std);
        }
        let (layer, field) = name.rsplit_once('.')?;
        let (w, b) = match layer {
            "trunk.conv1" => (&mut self.conv1.weight, &mut self.conv1.bias),
            "trunk.conv2" => (&mut self.conv2.weight, &mut self.conv2.bias),
            "trunk.conv3" => (&mut self.conv3.weight, &mut self.conv3.bias),
            "trunk.fc" => (&mut self.fc.weight, &mut self.fc.bias),
            "aux.fc" => {
                let aux = self.aux.as_mut()?;
                (&mut aux.weight, &mut aux.bias)
            }
            _ => {
                let (head, fc) = layer.split_once('.')?;
                let i: usize = fc.strip_prefix("fc")?.parse().ok()?;
                let layers = match head {
                    "policy" => &mut self.pi,
                    "value" => &mut self.v,
                    _ => return None,
                };
                let l = layers.get_mut(i.checked_sub(1)?)?;
                (&mut l.weight, &mut l.bias)
            }
        };
        match field {
            "weight" => Some(w),
            "bias" => Some(b),
            _ => None,
        }
    }

    /// The K-FAC layers in order: each one's name, input rows as used by its GEMM and positions
    /// per sample. Conv inputs are the im2col patches `[batch·positions, in_c·k·k]`, with their
    /// layout (for the tiled factor of conv1 and conv2). `frame_stride`: where the batch is a
    /// step-major rollout, the number of workers, so that conv1's factor may share the frames
    /// consecutive stacks have in common ([`crate::patch_gram::frame_stream_gram`]).
    pub fn layer_inputs<'f>(
        &self,
        f: &'f Forward,
        frame_stride: Option<usize>,
    ) -> Vec<StatInput<'f>> {
        let convs = [&self.conv1, &self.conv2, &self.conv3];
        let conv = |i: usize, layer: &'static str| {
            let (h, w) = f.conv_in_hw[i];
            let grid = convs[i].patch_grid(h, w);
            StatInput {
                layer,
                x: &f.patches[i][..],
                positions: grid.out_h * grid.out_w,
                patch_grid: Some(grid),
                // Only conv1 sees the frames themselves.
                frame_stream: frame_stride.filter(|_| i == 0).map(|stride| FrameStream {
                    slots: STACK,
                    stride,
                }),
            }
        };
        let dense = |layer: &'static str, x: &'f [f32]| StatInput {
            layer,
            x,
            positions: 1,
            patch_grid: None,
            frame_stream: None,
        };
        let mut inputs = if self.config.uses_trunk() {
            vec![
                conv(0, "trunk.conv1"),
                conv(1, "trunk.conv2"),
                conv(2, "trunk.conv3"),
                dense("trunk.fc", &f.flat[..]),
            ]
        } else {
            Vec::new()
        };
        inputs.extend([
            dense("policy.fc1", &f.pi_in[0][..]),
            dense("policy.fc2", &f.pi_in[1][..]),
            dense("policy.fc3", &f.pi_in[2][..]),
            dense("value.fc1", &f.v_in[0][..]),
            dense("value.fc2", &f.v_in[1][..]),
            dense("value.fc3", &f.v_in[2][..]),
        ]);
        inputs
    }

    /// Number of scalar parameters.
    pub fn num_params(&self) -> usize {
        self.params().iter().map(|(_, p)| p.len()).sum()
    }

    /// # Shapes
    /// `pixels`: `[batch, 4, 55, 48, 3]` u8 (the frame stack's layout), `proprio`: `[batch, 32]`
    /// (already normalised).
    pub fn forward(&self, pixels: &[u8], proprio: &[f32], batch: usize) -> Forward {
        self.forward_impl(Conv1Input::Pixels(pixels, None), proprio, batch)
    }

    /// Rows × columns of conv1's patches for `batch` samples.
    pub fn conv1_patches_len(&self, batch: usize) -> usize {
        if !self.config.uses_trunk() {
            return 0; // a state policy reads no pixels
        }
        let (ho, wo) = self.conv1.out_hw(IMAGE_HW.0, IMAGE_HW.1);
        batch * ho * wo * self.conv1.patch_len()
    }

    /// [`Network::forward`], writing conv1's patches into `conv1_patches` (of
    /// [`Network::conv1_patches_len`]) instead of the result, whose `patches[0]` stays empty:
    /// the trainer gathers a whole rollout's patches in one buffer without copying.
    pub fn forward_into(
        &self,
        pixels: &[u8],
        proprio: &[f32],
        batch: usize,
        conv1_patches: &mut [f32],
    ) -> Forward {
        self.forward_impl(
            Conv1Input::Pixels(pixels, Some(conv1_patches)),
            proprio,
            batch,
        )
    }

    /// [`Network::forward`] from conv1's patches of the same pixels, extracted before (they do
    /// not depend on the parameters): the second pass over a batch after a step skips the pixel
    /// conversion and the im2col. The result's `patches[0]` stays empty.
    pub fn forward_from_conv1_patches(
        &self,
        conv1_patches: &[f32],
        proprio: &[f32],
        batch: usize,
    ) -> Forward {
        assert_eq!(
            conv1_patches.len(),
            self.conv1_patches_len(batch),
            "conv1 patches do not match the batch"
        ); // caller bug
        self.forward_impl(Conv1Input::Patches(conv1_patches), proprio, batch)
    }

    /// The pixels `[batch, 4, h, w, 3]` u8 as conv1's channel-major input `[batch, 12, h, w]`,
    /// channel = frame·3 + rgb, scaled to [0, 1] (whole runs of it make conv1's patch rows).
    fn pixels_planar(pixels: &[u8], batch: usize) -> Vec<f32> {
        let (h, w) = IMAGE_HW;
        let frame = h * w * 3;
        assert_eq!(
            pixels.len(),
            batch * STACK * frame,
            "pixels do not match [batch, 4, 55, 48, 3]"
        ); // caller bug
        let mut x = vec![0.0; batch * IN_CHANNELS * h * w];
        for (src, dst) in pixels
            .chunks_exact(frame)
            .zip(x.chunks_exact_mut(3 * h * w))
        {
            // One frame's RGB pixels → its three channel planes (channel f·3 + c of the sample).
            let (r, gb) = dst.split_at_mut(h * w);
            let (g, b) = gb.split_at_mut(h * w);
            for (p, rgb) in src.chunks_exact(3).enumerate() {
                r[p] = rgb[0] as f32 / 255.0;
                g[p] = rgb[1] as f32 / 255.0;
                b[p] = rgb[2] as f32 / 255.0;
            }
        }
        x
    }

    fn forward_impl(&self, conv1_in: Conv1Input, proprio: &[f32], batch: usize) -> Forward {
        assert_eq!(
            proprio.len(),
            batch * PROPRIO_IN,
            "proprio does not match [batch, 32]"
        ); // caller bug
        if !self.config.uses_trunk() {
            return self.forward_without_trunk(conv1_in, batch);
        }
        let mut hw = IMAGE_HW;
        let mut patches: [Vec<f32>; 3] = Default::default();
        let mut pre: [Vec<f32>; 3] = Default::default();
        let mut in_hw = [(0, 0); 3];
        in_hw[0] = hw;
        let z1 = match conv1_in {
            Conv1Input::Pixels(pixels, buf) => {
                let x = Self::pixels_planar(pixels, batch);
                match buf {
                    Some(buf) => {
                        self.conv1.im2col_planar_into(&x, batch, hw.0, hw.1, buf);
                        self.conv1.forward_patches(buf)
                    }
                    None => {
                        let mut p = vec![0.0; self.conv1_patches_len(batch)];
                        self.conv1.im2col_planar_into(&x, batch, hw.0, hw.1, &mut p);
                        let z = self.conv1.forward_patches(&p);
                        patches[0] = p;
                        z
                    }
                }
            }
            Conv1Input::Patches(p) => self.conv1.forward_patches(p),
        };
        let mut input = layers::leaky_relu(&z1);
        pre[0] = z1;
        hw = self.conv1.out_hw(hw.0, hw.1);
        for (i, conv) in [(1, &self.conv2), (2, &self.conv3)] {
            in_hw[i] = hw;
            let (z, p) = conv.forward(&input, batch, hw.0, hw.1);
            patches[i] = p;
            input = layers::leaky_relu(&z);
            pre[i] = z;
            hw = conv.out_hw(hw.0, hw.1);
        }
        let flat = input; // NHWC flattening: [batch, h3·w3·32]
        let fc_pre = self.fc.forward(&flat, batch);
        let trunk = layers::standardise(&layers::leaky_relu(&fc_pre), TRUNK_OUT);
        let head = TRUNK_OUT + PROPRIO_IN;
        let mut head_in = vec![0.0; batch * head];
        for b in 0..batch {
            head_in[b * head..b * head + TRUNK_OUT]
                .copy_from_slice(&trunk.0[b * TRUNK_OUT..(b + 1) * TRUNK_OUT]);
            head_in[b * head + TRUNK_OUT..(b + 1) * head]
                .copy_from_slice(&proprio[b * PROPRIO_IN..(b + 1) * PROPRIO_IN]);
        }
        let PolicyHead {
            pi_in,
            pi_out,
            mean,
            std,
        } = self.policy_head(head_in.clone(), batch);
        // Value head (an asymmetric critic's comes later, from the state).
        let (v_in, v_pre, value) = if self.config.critic_sees_state {
            (
                Default::default(),
                Default::default(),
                vec![f32::NAN; batch],
            )
        } else {
            self.value_head(head_in.clone(), batch)
        };
        let aux = match &self.aux {
            Some(l) => l.forward(&trunk.0, batch),
            None => Vec::new(),
        };
        Forward {
            batch,
            patches,
            conv_pre: pre,
            conv_in_hw: in_hw,
            flat,
            fc_pre,
            trunk,
            head_in,
            pi_in,
            pi_out,
            v_in,
            v_pre,
            mean,
            std,
            value,
            aux,
        }
    }

    /// A state policy's forward pass (`actor_sees_state`): no pixels, no trunk; both heads
    /// wait for [`Network::critic_from_state`], so the actions' means and deviations and the
    /// values are NaN until then.
    fn forward_without_trunk(&self, conv1_in: Conv1Input, batch: usize) -> Forward {
        let no_pixels = match conv1_in {
            Conv1Input::Pixels(px, buf) => px.is_empty() && buf.is_none_or(|b| b.is_empty()),
            Conv1Input::Patches(p) => p.is_empty(),
        };
        assert!(no_pixels, "a state policy reads no pixels"); // caller bug
        let nan = |len: usize| vec![f32::NAN; len];
        Forward {
            batch,
            patches: Default::default(),
            conv_pre: Default::default(),
            conv_in_hw: [(0, 0); 3],
            flat: Vec::new(),
            fc_pre: Vec::new(),
            trunk: (Vec::new(), Vec::new()),
            head_in: Vec::new(),
            pi_in: Default::default(),
            pi_out: Default::default(),
            v_in: Default::default(),
            v_pre: Default::default(),
            mean: nan(batch * ACTION_DIM),
            std: nan(batch * ACTION_DIM),
            value: nan(batch),
            aux: Vec::new(),
        }
    }

    /// The policy head on its input `[batch, in]`.
    fn policy_head(&self, mut a: Vec<f32>, batch: usize) -> PolicyHead {
        let mut pi_in: [Vec<f32>; 3] = Default::default();
        let mut pi_out: [Vec<f32>; 3] = Default::default();
        for (i, l) in self.pi.iter().enumerate() {
            pi_in[i] = a;
            a = layers::tanh(&l.forward(&pi_in[i], batch));
            pi_out[i] = a.clone();
        }
        let out = &pi_out[2];
        let mut mean = vec![0.0; batch * ACTION_DIM];
        let mut std = vec![0.0; batch * ACTION_DIM];
        for b in 0..batch {
            for j in 0..ACTION_DIM {
                mean[b * ACTION_DIM + j] = out[b * 2 * ACTION_DIM + j];
                std[b * ACTION_DIM + j] = if self.config.state_independent_std {
                    self.log_std[j].exp()
                } else {
                    STD_MIN
                        + (STD_MAX - STD_MIN) * (out[b * 2 * ACTION_DIM + ACTION_DIM + j] + 1.0)
                            / 2.0
                };
            }
        }
        PolicyHead {
            pi_in,
            pi_out,
            mean,
            std,
        }
    }

    /// The value head on its input `[batch, in]`: the layers' inputs, pre-activations and the
    /// values.
    fn value_head(
        &self,
        mut a: Vec<f32>,
        batch: usize,
    ) -> ([Vec<f32>; 3], [Vec<f32>; 3], Vec<f32>) {
        let mut v_in: [Vec<f32>; 3] = Default::default();
        let mut v_pre: [Vec<f32>; 3] = Default::default();
        for (i, l) in self.v.iter().enumerate() {
            v_in[i] = a.clone();
            let z = l.forward(&a, batch);
            a = if i < 2 || self.config.value_output_leaky {
                layers::leaky_relu(&z)
            } else {
                z.clone()
            };
            v_pre[i] = z;
        }
        (v_in, v_pre, a)
    }

    /// The asymmetric critic (`critic_sees_state`): fills `f`'s value head (its values and
    /// what the backward pass and K-FAC need) from the normalised state vectors
    /// `[f.batch, NetConfig::state_in]` of the same samples; for a state policy
    /// (`actor_sees_state`) the policy head too.
    pub fn critic_from_state(&self, f: &mut Forward, state: &[f32]) {
        assert!(
            self.config.critic_sees_state,
            "critic_from_state needs critic_sees_state"
        ); // caller bug
        assert_eq!(
            state.len(),
            f.batch * self.config.state_in(),
            "critic state does not match [batch, {}]",
            self.config.state_in()
        ); // caller bug
        let (v_in, v_pre, value) = self.value_head(state.to_vec(), f.batch);
        (f.v_in, f.v_pre, f.value) = (v_in, v_pre, value);
        if self.config.actor_sees_state {
            let head = self.policy_head(state.to_vec(), f.batch);
            (f.pi_in, f.pi_out, f.mean, f.std) = (head.pi_in, head.pi_out, head.mean, head.std);
        }
    }

    /// Gradients of a loss from its gradients with respect to the outputs.
    ///
    /// # Shapes
    /// `d_mean`, `d_std`: `[batch, 4]`; `d_value`: `[batch]`.
    pub fn backward(&self, f: &Forward, d_mean: &[f32], d_std: &[f32], d_value: &[f32]) -> Grads {
        self.backward_impl(f, d_mean, d_std, d_value, None, true)
    }

    /// [`Network::backward`] with the auxiliary head's output gradient `d_aux`
    /// (`[batch, aux_outputs]`), which reaches the trunk as the heads' do. Without `d_aux`
    /// (or in [`Network::backward`]) the auxiliary head's gradients are zero.
    pub fn backward_with_aux(
        &self,
        f: &Forward,
        d_mean: &[f32],
        d_std: &[f32],
        d_value: &[f32],
        d_aux: &[f32],
    ) -> Grads {
        self.backward_impl(f, d_mean, d_std, d_value, Some(d_aux), true)
    }

    /// Projects the state-independent log-std into [ln STD_MIN, ln STD_MAX], the σ range of
    /// the paper's head (see `TrainConfig::log_std_bounded`).
    pub fn project_log_std(&mut self) {
        for l in &mut self.log_std {
            *l = l.clamp(STD_MIN.ln(), STD_MAX.ln());
        }
    }

    /// [`Network::backward`] for K-FAC's Fisher pass, which needs only the layers' output
    /// gradients (`layer_out`): the conv layers' parameter gradients (the costliest products
    /// of the pass) are not computed and come back empty.
    pub fn backward_layer_outputs(
        &self,
        f: &Forward,
        d_mean: &[f32],
        d_std: &[f32],
        d_value: &[f32],
    ) -> Grads {
        self.backward_impl(f, d_mean, d_std, d_value, None, false)
    }

    fn backward_impl(
        &self,
        f: &Forward,
        d_mean: &[f32],
        d_std: &[f32],
        d_value: &[f32],
        d_aux: Option<&[f32]>,
        conv_params: bool,
    ) -> Grads {
        let batch = f.batch;
        let head = TRUNK_OUT + PROPRIO_IN;
        let mut named: Vec<(String, ParamGrads)> = Vec::new();
        let mut layer_out: Vec<(String, Vec<f32>)> = Vec::new();
        // Policy head.
        let mut d_out = vec![0.0; batch * 2 * ACTION_DIM];
        let mut d_log_std = vec![0.0; ACTION_DIM];
        for b in 0..batch {
            for j in 0..ACTION_DIM {
                d_out[b * 2 * ACTION_DIM + j] = d_mean[b * ACTION_DIM + j];
                if self.config.state_independent_std {
                    d_log_std[j] += d_std[b * ACTION_DIM + j] * f.std[b * ACTION_DIM + j];
                } else {
                    d_out[b * 2 * ACTION_DIM + ACTION_DIM + j] =
                        d_std[b * ACTION_DIM + j] * (STD_MAX - STD_MIN) / 2.0;
                }
            }
        }
        let mut d = d_out;
        let mut pi_grads = Vec::new();
        for i in (0..3).rev() {
            let dz = layers::tanh_backward(&f.pi_out[i], &d);
            let (dx, g) = self.pi[i].backward(&f.pi_in[i], &dz, batch);
            pi_grads.push((format!("policy.fc{}", i + 1), g));
            layer_out.push((format!("policy.fc{}", i + 1), dz));
            d = dx;
        }
        let d_head_pi = d;
        // Value head.
        let mut d = d_value.to_vec();
        let mut v_grads = Vec::new();
        for i in (0..3).rev() {
            let dz = if i < 2 || self.config.value_output_leaky {
                layers::leaky_relu_backward(&f.v_pre[i], &d)
            } else {
                d.clone()
            };
            let (dx, g) = self.v[i].backward(&f.v_in[i], &dz, batch);
            v_grads.push((format!("value.fc{}", i + 1), g));
            layer_out.push((format!("value.fc{}", i + 1), dz));
            d = dx;
        }
        pi_grads.reverse();
        v_grads.reverse();
        if !self.config.uses_trunk() {
            // A state policy: both heads read the state, and nothing lies below them.
            return Self::collect_grads(
                named,
                pi_grads,
                v_grads,
                d_log_std,
                None,
                f,
                d_std,
                self.config,
                layer_out,
            );
        }
        // Trunk: only the trunk part of the head input carries gradient into the network (and
        // none of an asymmetric critic's, whose input is the state).
        let from_value = !self.config.critic_sees_state;
        let mut d_trunk = vec![0.0; batch * TRUNK_OUT];
        for b in 0..batch {
            for j in 0..TRUNK_OUT {
                d_trunk[b * TRUNK_OUT + j] =
                    d_head_pi[b * head + j] + if from_value { d[b * head + j] } else { 0.0 };
            }
        }
        // The auxiliary head reads the standardised trunk output too.
        let aux_grads = self.aux.as_ref().map(|aux| match d_aux {
            Some(d_aux) => {
                assert_eq!(
                    d_aux.len(),
                    batch * aux.out_dim,
                    "d_aux does not match [batch, aux_outputs]"
                ); // caller bug
                let (dx, g) = aux.backward(&f.trunk.0, d_aux, batch);
                for (d, x) in d_trunk.iter_mut().zip(&dx) {
                    *d += x;
                }
                g
            }
            None => ParamGrads {
                weight: vec![0.0; aux.weight.len()],
                bias: vec![0.0; aux.bias.len()],
            },
        });
        let d_act = layers::standardise_backward(&f.trunk.0, &f.trunk.1, &d_trunk, TRUNK_OUT);
        let d_fc = layers::leaky_relu_backward(&f.fc_pre, &d_act);
        let (mut d, g_fc) = self.fc.backward(&f.flat, &d_fc, batch);
        layer_out.push(("trunk.fc".into(), d_fc));
        let convs = [&self.conv1, &self.conv2, &self.conv3];
        let mut conv_grads = Vec::new();
        for i in (0..3).rev() {
            let dz = layers::leaky_relu_backward(&f.conv_pre[i], &d);
            let (hh, ww) = f.conv_in_hw[i];
            let none = || ParamGrads {
                weight: Vec::new(),
                bias: Vec::new(),
            };
            if i == 0 {
                // The pixels need no gradient: skip conv1's input gradient (a col2im).
                let g = if conv_params {
                    convs[0].backward_params(&f.patches[0], &dz)
                } else {
                    none()
                };
                conv_grads.push(("trunk.conv1".to_string(), g));
                layer_out.push(("trunk.conv1".to_string(), dz));
                break;
            }
            let (dx, g) = if conv_params {
                convs[i].backward(&f.patches[i], &dz, batch, hh, ww)
            } else {
                (convs[i].backward_input(&dz, batch, hh, ww), none())
            };
            conv_grads.push((format!("trunk.conv{}", i + 1), g));
            layer_out.push((format!("trunk.conv{}", i + 1), dz));
            d = dx;
        }
        conv_grads.reverse();
        named.extend(conv_grads);
        named.push(("trunk.fc".into(), g_fc));
        Self::collect_grads(
            named,
            pi_grads,
            v_grads,
            d_log_std,
            aux_grads,
            f,
            d_std,
            self.config,
            layer_out,
        )
    }

    /// The gradients in [`Network::params`]'s order: `named` (the trunk's, if any), the heads',
    /// the log-std's and the auxiliary head's; with K-FAC's per-sample log-σ statistics.
    #[allow(clippy::too_many_arguments)]
    fn collect_grads(
        mut named: Vec<(String, ParamGrads)>,
        pi_grads: Vec<(String, ParamGrads)>,
        v_grads: Vec<(String, ParamGrads)>,
        d_log_std: Vec<f32>,
        aux_grads: Option<ParamGrads>,
        f: &Forward,
        d_std: &[f32],
        config: NetConfig,
        mut layer_out: Vec<(String, Vec<f32>)>,
    ) -> Grads {
        named.extend(pi_grads);
        named.extend(v_grads);
        let mut flat: Vec<(String, Vec<f32>)> = Vec::new();
        for (name, g) in named {
            flat.push((format!("{name}.weight"), g.weight));
            flat.push((format!("{name}.bias"), g.bias));
        }
        flat.push(("policy.log_std".into(), d_log_std));
        if let Some(g) = aux_grads {
            flat.push(("aux.fc.weight".into(), g.weight));
            flat.push(("aux.fc.bias".into(), g.bias));
        }
        if config.state_independent_std {
            // Per-sample log-σ gradients: K-FAC's statistics for the log-std block.
            let per_sample: Vec<f32> = d_std.iter().zip(&f.std).map(|(d, s)| d * s).collect();
            layer_out.push(("policy.log_std".into(), per_sample));
        }
        Grads {
            named: flat,
            layer_out,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn joined_forward_passes_equal_one_pass_over_the_whole_batch() {
        let net = Network::new(NetConfig::default(), 3);
        let mut rng = Rng::new(4);
        let frame = IMAGE_HW.0 * IMAGE_HW.1 * 3;
        let px: Vec<u8> = (0..5 * STACK * frame)
            .map(|_| rng.below(256) as u8)
            .collect();
        let pr: Vec<f32> = (0..5 * PROPRIO_IN)
            .map(|_| rng.uniform(-1.0, 1.0))
            .collect();
        let whole = net.forward(&px, &pr, 5);
        let parts = vec![
            net.forward(&px[..2 * STACK * frame], &pr[..2 * PROPRIO_IN], 2),
            net.forward(&px[2 * STACK * frame..], &pr[2 * PROPRIO_IN..], 3),
        ];
        let joined = Forward::concat(parts);
        let close = |a: &[f32], b: &[f32]| {
            a.len() == b.len()
                && a.iter()
                    .zip(b)
                    .all(|(x, y)| (x - y).abs() <= 1e-5 * x.abs().max(1.0))
        };
        assert_eq!(joined.batch, 5);
        assert!(close(&joined.patches[0], &whole.patches[0]));
        assert!(close(&joined.head_in, &whole.head_in));
        assert!(close(&joined.mean, &whole.mean) && close(&joined.std, &whole.std));
        assert!(close(&joined.value, &whole.value));
        let d = vec![0.1; 5 * ACTION_DIM];
        let g1 = net.backward(&joined, &d, &d, &[0.2; 5]);
        let g2 = net.backward(&whole, &d, &d, &[0.2; 5]);
        for ((n, a), (_, b)) in g1.named.iter().zip(&g2.named) {
            assert!(close(a, b), "{n}");
        }
        // The Fisher pass's cheaper backward gives the same layer-output gradients.
        let g3 = net.backward_layer_outputs(&whole, &d, &d, &[0.2; 5]);
        assert_eq!(g3.layer_out.len(), g2.layer_out.len());
        for ((n, a), (m, b)) in g3.layer_out.iter().zip(&g2.layer_out) {
            assert_eq!(n, m);
            assert!(close(a, b), "{n}");
        }
    }
    use crate::layers::tests::rel_err;

    fn inputs(batch: usize, seed: u64) -> (Vec<u8>, Vec<f32>) {
        let mut rng = Rng::new(seed);
        let pixels = (0..batch * STACK * 55 * 48 * 3)
            .map(|_| rng.below(256) as u8)
            .collect();
        let proprio = (0..batch * PROPRIO_IN)
            .map(|_| rng.uniform(-1.0, 1.0))
            .collect();
        (pixels, proprio)
    }

    #[test]
    fn shapes_and_names_are_the_papers() {
        let net = Network::new(NetConfig::default(), 0);
        assert_eq!(net.conv1.out_hw(55, 48), (12, 11));
        assert_eq!(net.fc.in_dim, 3 * 2 * 32);
        let (pixels, proprio) = inputs(3, 1);
        let f = net.forward(&pixels, &proprio, 3);
        assert_eq!((f.mean.len(), f.std.len(), f.value.len()), (12, 12, 3));
        assert!(f.std.iter().all(|s| (STD_MIN..=STD_MAX).contains(s)));
        let names: Vec<String> = net.params().into_iter().map(|(n, _)| n).collect();
        assert_eq!(names[0], "trunk.conv1.weight");
        assert!(names.contains(&"value.fc3.bias".to_string()));
        let grads = net.backward(&f, &[0.0; 12], &[0.0; 12], &[0.0; 3]);
        let gnames: Vec<&String> = grads.named.iter().map(|(n, _)| n).collect();
        assert_eq!(gnames, names.iter().collect::<Vec<_>>());
        let mut net2 = net.clone();
        net2.param_mut("policy.fc2.bias").unwrap()[0] = 1.0;
        assert_ne!(net2, net);
        assert!(net2.param_mut("policy.fc9.bias").is_none());
    }

    fn check_whole_network(config: NetConfig) {
        let batch = 2;
        let mut net = Network::new(config, 5);
        let (pixels, proprio) = inputs(batch, 6);
        let mut rng = Rng::new(7);
        let rm: Vec<f32> = (0..batch * ACTION_DIM)
            .map(|_| rng.uniform(-1.0, 1.0))
            .collect();
        let rs: Vec<f32> = (0..batch * ACTION_DIM)
            .map(|_| rng.uniform(-1.0, 1.0))
            .collect();
        let rv: Vec<f32> = (0..batch).map(|_| rng.uniform(-1.0, 1.0)).collect();
        let ra: Vec<f32> = (0..batch * config.aux_outputs)
            .map(|_| rng.uniform(-1.0, 1.0))
            .collect();
        let state: Vec<f32> = (0..batch * CRITIC_STATE_IN)
            .map(|_| rng.uniform(-1.0, 1.0))
            .collect();
        // A state policy reads no pixels.
        let px: &[u8] = if config.uses_trunk() { &pixels } else { &[] };
        let fwd = |n: &Network| {
            let mut f = n.forward(px, &proprio, batch);
            if config.critic_sees_state {
                n.critic_from_state(&mut f, &state);
            }
            f
        };
        let loss = |n: &Network| -> f64 {
            let f = fwd(n);
            let d = |a: &[f32], b: &[f32]| {
                a.iter()
                    .zip(b)
                    .map(|(x, y)| (*x as f64) * (*y as f64))
                    .sum::<f64>()
            };
            d(&f.mean, &rm) + d(&f.std, &rs) + d(&f.value, &rv) + d(&f.aux, &ra)
        };
        let f = fwd(&net);
        let grads = if config.aux_outputs > 0 {
            net.backward_with_aux(&f, &rm, &rs, &rv, &ra)
        } else {
            net.backward(&f, &rm, &rs, &rv)
        };
        for (name, g) in &grads.named {
            if name == "policy.log_std" && !config.state_independent_std {
                assert!(g.iter().all(|v| *v == 0.0));
                continue;
            }
            // A sample of coordinates of every tensor, by central differences in f64 terms.
            let len = g.len();
            let idx: Vec<usize> = (0..8).map(|k| (k * 7919 + 13) % len).collect();
            let mut analytic = Vec::new();
            let mut numeric = Vec::new();
            for &i in &idx {
                let eps = 1e-3;
                let orig = net.param_mut(name).unwrap()[i];
                net.param_mut(name).unwrap()[i] = orig + eps;
                let up = loss(&net);
                net.param_mut(name).unwrap()[i] = orig - eps;
                let down = loss(&net);
                net.param_mut(name).unwrap()[i] = orig;
                numeric.push(((up - down) / (2.0 * eps as f64)) as f32);
                analytic.push(g[i]);
            }
            let err = rel_err(&analytic, &numeric);
            let scale = analytic.iter().map(|v| v.abs()).fold(0.0, f32::max);
            assert!(
                err < 5e-2 || scale < 1e-4,
                "{name}: relative error {err} (analytic {analytic:?}, numeric {numeric:?})"
            );
        }
    }

    #[test]
    fn whole_network_gradient_matches_finite_differences() {
        check_whole_network(NetConfig::default());
    }

    /// The auxiliary head: its gradients and the trunk's share of them are right, it changes
    /// nothing else about the network, and without its output gradient it is left alone.
    #[test]
    fn whole_network_gradient_with_an_auxiliary_head() {
        let config = NetConfig {
            aux_outputs: 3,
            ..NetConfig::default()
        };
        check_whole_network(config);
        let (plain, net) = (
            Network::new(NetConfig::default(), 5),
            Network::new(config, 5),
        );
        let (pixels, proprio) = inputs(2, 6);
        let (fp, f) = (
            plain.forward(&pixels, &proprio, 2),
            net.forward(&pixels, &proprio, 2),
        );
        assert_eq!((f.mean.clone(), f.value.clone()), (fp.mean, fp.value));
        assert_eq!(f.aux.len(), 6);
        let names: Vec<String> = net.params().into_iter().map(|(n, _)| n).collect();
        assert_eq!(&names[names.len() - 2..], ["aux.fc.weight", "aux.fc.bias"]);
        let g = net.backward(&f, &[0.1; 8], &[0.1; 8], &[0.1; 2]);
        let gnames: Vec<&String> = g.named.iter().map(|(n, _)| n).collect();
        assert_eq!(gnames, names.iter().collect::<Vec<_>>());
        assert!(g
            .named
            .iter()
            .rev()
            .take(2)
            .all(|(_, v)| v.iter().all(|x| *x == 0.0)));
    }

    #[test]
    fn orthogonal_init_has_orthonormal_rows_or_columns() {
        let mut rng = Rng::new(4);
        for (rows, cols) in [(3, 7), (7, 3), (5, 5)] {
            let w = orthogonal(rows, cols, 2.0, &mut rng);
            let (n, dot): (usize, Box<dyn Fn(usize, usize) -> f32>) = if rows <= cols {
                (
                    rows,
                    Box::new(|i, j| (0..cols).map(|c| w[i * cols + c] * w[j * cols + c]).sum()),
                )
            } else {
                (
                    cols,
                    Box::new(|i, j| (0..rows).map(|r| w[r * cols + i] * w[r * cols + j]).sum()),
                )
            };
            for i in 0..n {
                for j in 0..n {
                    let want = if i == j { 4.0 } else { 0.0 };
                    assert!((dot(i, j) - want).abs() < 1e-4, "{rows}x{cols} ({i},{j})");
                }
            }
        }
    }

    #[test]
    fn whole_network_gradient_with_the_reference_options() {
        check_whole_network(NetConfig {
            state_independent_std: true,
            value_output_leaky: false,
            init: Init::Orthogonal,
            critic_sees_state: false,
            aux_outputs: 0,
            actor_sees_state: false,
            joint_offset_actions: false,
            joint_target_actions: false,
            action_repeat: 1,
            state_features: false,
        });
    }

    /// The asymmetric critic: its gradients are right, and the value's loss leaves the trunk
    /// and the policy untouched.
    #[test]
    fn whole_network_gradient_with_an_asymmetric_critic() {
        let config = NetConfig {
            critic_sees_state: true,
            ..NetConfig::default()
        };
        check_whole_network(config);
        let net = Network::new(config, 5);
        assert_eq!(net.v[0].in_dim, CRITIC_STATE_IN);
        let (pixels, proprio) = inputs(2, 6);
        let mut f = net.forward(&pixels, &proprio, 2);
        assert!(
            f.value.iter().all(|v| v.is_nan()),
            "no value before the state is given"
        );
        net.critic_from_state(&mut f, &vec![0.3; 2 * CRITIC_STATE_IN]);
        assert!(f.value.iter().all(|v| v.is_finite()));
        let g = net.backward(&f, &[0.0; 8], &[0.0; 8], &[1.0, -2.0]);
        for (name, v) in &g.named {
            let zero = v.iter().all(|x| *x == 0.0);
            assert_eq!(zero, !name.starts_with("value."), "{name}");
        }
    }

    /// The state policy: both heads read the state; its gradients are right; the trunk is not
    /// a parameter, has no K-FAC input and is never run (no pixels are read).
    #[test]
    fn whole_network_gradient_of_a_state_policy() {
        let config = NetConfig {
            critic_sees_state: true,
            actor_sees_state: true,
            ..NetConfig::default()
        };
        check_whole_network(config);
        let net = Network::new(config, 5);
        assert_eq!(net.pi[0].in_dim, CRITIC_STATE_IN);
        let names: Vec<String> = net.params().into_iter().map(|(n, _)| n).collect();
        assert_eq!(names[0], "policy.fc1.weight");
        assert!(names.iter().all(|n| !n.starts_with("trunk.")));
        assert_eq!(net.conv1_patches_len(12), 0);
        let (_, proprio) = inputs(2, 6);
        let mut f = net.forward(&[], &proprio, 2);
        assert!(
            f.mean.iter().chain(&f.value).all(|v| v.is_nan()),
            "nothing before the state"
        );
        let state: Vec<f32> = (0..2 * CRITIC_STATE_IN)
            .map(|i| (i as f32 * 0.37).sin())
            .collect();
        net.critic_from_state(&mut f, &state);
        assert!(f
            .mean
            .iter()
            .chain(&f.std)
            .chain(&f.value)
            .all(|v| v.is_finite()));
        // The policy's means depend on the state.
        let mut other = f.clone();
        net.critic_from_state(&mut other, &vec![0.0; 2 * CRITIC_STATE_IN]);
        assert_ne!(other.mean, f.mean);
        let g = net.backward(&f, &[0.1; 8], &[0.1; 8], &[1.0, -2.0]);
        let gnames: Vec<&String> = g.named.iter().map(|(n, _)| n).collect();
        assert_eq!(gnames, names.iter().collect::<Vec<_>>());
        let layers: Vec<&str> = net
            .layer_inputs(&f, Some(2))
            .iter()
            .map(|i| i.layer)
            .collect();
        assert_eq!(layers[0], "policy.fc1");
        assert_eq!(layers.len(), 6);
        let kfac = crate::kfac::Kfac::new(crate::kfac::KfacConfig::default(), &net);
        assert!(kfac.blocks.iter().all(|b| !b.param.starts_with("trunk.")));
        assert_eq!(kfac.blocks.len(), 12);
    }

    #[test]
    #[should_panic(expected = "a state policy reads no pixels")]
    fn a_state_policy_refuses_pixels() {
        let config = NetConfig {
            critic_sees_state: true,
            actor_sees_state: true,
            ..NetConfig::default()
        };
        let (pixels, proprio) = inputs(1, 6);
        Network::new(config, 5).forward(&pixels, &proprio, 1);
    }
}
