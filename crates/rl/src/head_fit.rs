//! Can the policy head copy a state teacher from a frozen pixel trunk's features? (`corvid probe
//! head-fit`; issue 12, session 29.)
//!
//! DAgger into a pixel student whose trunk is the pretrained perceiver collapsed once β fell,
//! with the trunk frozen as well as without (`results/dagger_frozen_trunk_240k_seed1`): alone,
//! the student brings the pinch to 6–7 cm of the handle and never grasps, while the teacher
//! steered by the same trunk's perception succeeds in 25.8 % of episodes. Inside DAgger the head
//! gets few gradient steps (RMSprop, ≈ 10,000 of 128 samples) on a dataset that moves under it.
//! This probe separates the fit from the loop: the frozen trunk's output (the head's input,
//! `Forward::head_in`: the standardised trunk features and the normalised proprioception) is
//! computed once per state, and a fresh head of the paper's shape (`head_in → w → w → 4`, tanh
//! after each layer, as the policy head's mean outputs) is fitted by Adam to the teacher's
//! labels (its mean actions on the true state) with the squared error. Round 0's states are the
//! teacher's own (its torques perturbed by N(0, σ²) in every other episode, as the perception
//! pool's); each further round adds the states the fitted head reaches steering alone (DAgger
//! offline: the dataset aggregated, the head refitted from where it was). Every round scores
//! the head on held-out teacher episodes and in closed loop from the reset.

use rayon::prelude::*;
use serde::Serialize;

use corvid_env::frame_stack::{FrameStack, PAPER_STACK};
use corvid_env::rng::Rng;
use corvid_env::state_obs::state_vector;
use corvid_env::{Env, EnvError, ToolChoice, STATE_DIM};

use crate::aux_state::{AuxTargetSet, GAP_TARGETS};
use crate::dagger::StatePolicyTeacher;
use crate::layers::{self, Linear};
use crate::network::{Network, ACTION_DIM};
use crate::normalizer::RunningNorm;
use crate::perception::{error_bin, median, state_index};
use crate::sac::Adam;
use crate::trainer::TrainConfig;

/// How the probe collects and fits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct HeadFitSettings {
    /// Labelled training episodes collected per round.
    pub episodes: usize,
    /// Teacher-steered episodes held out of every fit (scored each round).
    pub held_out: usize,
    /// Episodes the fitted head steers alone from the reset, each round (seeds `seed + k`, as
    /// `corvid eval`'s).
    pub closed_loop: usize,
    /// Rounds: 0 on the teacher's states, then each on the head's own states as well.
    pub rounds: usize,
    /// Adam steps per round.
    pub steps: usize,
    /// Minibatch size.
    pub batch: usize,
    /// Adam's learning rate.
    pub lr: f32,
    /// The head's hidden width (the paper's: 64).
    pub width: usize,
    /// The torque noise of the perturbed half of round 0's teacher episodes.
    pub torque_sd: f32,
    /// Seed of the episodes and the minibatches.
    pub seed: u64,
    /// What the head reads of the frozen trunk.
    pub input: HeadInput,
    /// The teacher labels the state with the scene as the student's perceiver reports it
    /// (`aux_state::apply_predicted_scene`), not the true one: the labels are then the
    /// teacher steered through the perceiver, a function of what the student's trunk sees,
    /// rather than of a truth it sees to 1–2 cm.
    pub perceived_labels: bool,
}

/// What the fitted head reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum HeadInput {
    /// The policy head's own input: the standardised trunk features ⊕ the normalised
    /// proprioception (`Forward::head_in`, 544 wide).
    Trunk,
    /// The auxiliary head's scene outputs ⊕ the normalised proprioception: the head reads the
    /// scene only as the perceiver reports it (a bottleneck of its 14 numbers, as the teacher
    /// reads a low-dimensional state).
    Aux,
    /// The true state as the teacher reads it (normalised by the teacher's statistics): the
    /// control, which needs no pixels — how well a head of this shape copies the teacher from
    /// the teacher's own input.
    State,
    /// The teacher's state with the scene as the perceiver reports it
    /// (`aux_state::apply_predicted_scene`: the tool's pose, the handle and the object
    /// perceived; the arm, the tool's kind and every speed true), normalised by the teacher's
    /// statistics — what the teacher steered through the perceiver reads. Against `aux` it
    /// separates the perception's error from what the 14 scene numbers leave out; against
    /// `state` it is the perception's cost to the copy alone.
    PerceivedState,
    /// [`HeadInput::PerceivedState`] with only what a pixel policy could know: the tool's and
    /// the object's speeds and the tool's kind zeroed (the perceiver reports none of them),
    /// the arm's entries true (functions of the proprioception: the joints, their rates, the
    /// claws, the pinch by forward kinematics). Against `perceived-state` it measures what
    /// those privileged entries buy the copy.
    PerceivedSceneOnly,
}

/// The state entries [`HeadInput::PerceivedSceneOnly`] zeroes.
const UNPERCEIVED: [&str; 9] = [
    "tool_vx_m_s",
    "tool_vy_m_s",
    "tool_rate_rad_s",
    "tool_is_T",
    "tool_is_L_left",
    "tool_is_L_right",
    "tool_is_I",
    "object_vx_m_s",
    "object_vy_m_s",
];

impl HeadInput {
    /// `trunk`, `aux`, `state`, `perceived-state` or `perceived-scene-only`.
    pub fn parse(s: &str) -> Result<HeadInput, String> {
        match s {
            "trunk" => Ok(HeadInput::Trunk),
            "aux" => Ok(HeadInput::Aux),
            "state" => Ok(HeadInput::State),
            "perceived-state" => Ok(HeadInput::PerceivedState),
            "perceived-scene-only" => Ok(HeadInput::PerceivedSceneOnly),
            other => Err(format!(
                "expected trunk, aux, state, perceived-state or perceived-scene-only, got {other:?}"
            )),
        }
    }
}

impl HeadFitSettings {
    /// Refuses settings that cannot run.
    pub fn validate(&self) -> Result<(), String> {
        if self.episodes == 0 || self.held_out == 0 || self.rounds == 0 {
            return Err("head-fit: --episodes, --held-out and --rounds must be at least 1".into());
        }
        if self.steps == 0 || self.batch == 0 || self.width == 0 {
            return Err("head-fit: --steps, --batch and --width must be at least 1".into());
        }
        if !(self.lr > 0.0 && self.lr.is_finite()) {
            return Err(format!("head-fit: --lr must be > 0, got {}", self.lr));
        }
        if !(self.torque_sd >= 0.0 && self.torque_sd.is_finite()) {
            return Err(format!(
                "head-fit: --torque-sd must be ≥ 0, got {}",
                self.torque_sd
            ));
        }
        Ok(())
    }
}

/// One labelled state: the head's input and the teacher's label.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// The frozen trunk's head input, `[head_in]`.
    pub input: Vec<f32>,
    /// The teacher's action at the true state.
    pub label: [f32; ACTION_DIM],
}

/// A policy head: `input → width → width → 4`, tanh after each layer.
#[derive(Debug, Clone, PartialEq)]
pub struct Head {
    /// The three layers.
    pub layers: [Linear; 3],
}

impl Head {
    /// A Glorot-initialised head.
    pub fn new(input: usize, width: usize, rng: &mut Rng) -> Head {
        Head {
            layers: [
                Linear::new(input, width, rng),
                Linear::new(width, width, rng),
                Linear::new(width, ACTION_DIM, rng),
            ],
        }
    }

    /// Each layer's tanh output for the rows `x` `[batch, input]`.
    fn forward(&self, x: &[f32], batch: usize) -> [Vec<f32>; 3] {
        let h1 = layers::tanh(&self.layers[0].forward(x, batch));
        let h2 = layers::tanh(&self.layers[1].forward(&h1, batch));
        let out = layers::tanh(&self.layers[2].forward(&h2, batch));
        [h1, h2, out]
    }

    /// The actions `[batch, 4]` at the rows `x`.
    pub fn actions(&self, x: &[f32], batch: usize) -> Vec<f32> {
        let [_, _, out] = self.forward(x, batch);
        out
    }

    fn names() -> [String; 6] {
        [
            "fc1.weight",
            "fc1.bias",
            "fc2.weight",
            "fc2.bias",
            "fc3.weight",
            "fc3.bias",
        ]
        .map(String::from)
    }

    fn shapes(&self) -> Vec<(String, usize)> {
        let lens = self
            .layers
            .iter()
            .flat_map(|l| [l.weight.len(), l.bias.len()]);
        Self::names().into_iter().zip(lens).collect()
    }

    /// The gradients of mean((a − label)²) over the batch's entries; returns them and the loss.
    fn grads(&self, x: &[f32], labels: &[f32], batch: usize) -> (Vec<(String, Vec<f32>)>, f32) {
        let outs = self.forward(x, batch);
        let n = labels.len() as f32;
        let loss = outs[2]
            .iter()
            .zip(labels)
            .map(|(a, l)| (a - l).powi(2))
            .sum::<f32>()
            / n;
        let mut d: Vec<f32> = outs[2]
            .iter()
            .zip(labels)
            .map(|(a, l)| 2.0 * (a - l) / n)
            .collect();
        let ins = [x, &outs[0][..], &outs[1][..]];
        let mut named = Vec::new();
        for i in (0..3).rev() {
            let dz = layers::tanh_backward(&outs[i], &d);
            let (dx, g) = self.layers[i].backward(ins[i], &dz, batch);
            named.push((format!("fc{}.bias", i + 1), g.bias));
            named.push((format!("fc{}.weight", i + 1), g.weight));
            d = dx;
        }
        (named, loss)
    }

    fn param_mut(&mut self, name: &str) -> Option<&mut Vec<f32>> {
        let (layer, field) = name.split_once('.')?;
        let i: usize = layer.strip_prefix("fc")?.parse().ok()?;
        let l = self.layers.get_mut(i.checked_sub(1)?)?;
        match field {
            "weight" => Some(&mut l.weight),
            "bias" => Some(&mut l.bias),
            _ => None,
        }
    }
}

/// A head and its optimizer, fitted round after round.
#[derive(Debug, Clone)]
pub struct HeadFit {
    /// The head.
    pub head: Head,
    adam: Adam,
    rng: Rng,
}

impl HeadFit {
    /// A fresh head for inputs of `input` features.
    pub fn new(input: usize, width: usize, lr: f32, seed: u64) -> HeadFit {
        let mut rng = Rng::new(seed);
        let head = Head::new(input, width, &mut rng);
        let adam = Adam::new(lr, &head.shapes());
        HeadFit { head, adam, rng }
    }

    /// `steps` Adam steps on minibatches drawn uniformly (with replacement) from `data`;
    /// returns the mean loss of the last tenth of the steps.
    pub fn fit(&mut self, data: &[Sample], steps: usize, batch: usize) -> f32 {
        assert!(!data.is_empty(), "no samples to fit"); // caller bug
        let width = data[0].input.len();
        let tail = (steps / 10).max(1);
        let mut tail_loss = 0.0;
        for s in 0..steps {
            let mut x = Vec::with_capacity(batch * width);
            let mut labels = Vec::with_capacity(batch * ACTION_DIM);
            for _ in 0..batch {
                let d = &data[self.rng.below(data.len() as u64) as usize];
                x.extend_from_slice(&d.input);
                labels.extend_from_slice(&d.label);
            }
            let (grads, loss) = self.head.grads(&x, &labels, batch);
            if s + tail >= steps {
                tail_loss += loss / tail as f32;
            }
            let head = &mut self.head;
            self.adam.step(&grads, |name, delta| {
                if let Some(p) = head.param_mut(name) {
                    for (p, d) in p.iter_mut().zip(delta) {
                        *p += d;
                    }
                }
            });
        }
        tail_loss
    }
}

/// The head's mean squared error per action entry on `data` (NaN when empty).
pub fn mse(head: &Head, data: &[Sample]) -> f32 {
    if data.is_empty() {
        return f32::NAN;
    }
    let mut sum = 0.0f64;
    for chunk in data.chunks(512) {
        let x: Vec<f32> = chunk.iter().flat_map(|d| d.input.iter().copied()).collect();
        let a = head.actions(&x, chunk.len());
        for (d, a) in chunk.iter().zip(a.chunks_exact(ACTION_DIM)) {
            sum += d
                .label
                .iter()
                .zip(a)
                .map(|(l, a)| ((a - l) as f64).powi(2))
                .sum::<f64>();
        }
    }
    (sum / (data.len() * ACTION_DIM) as f64) as f32
}

/// The labels' variance per action entry (the error of predicting their mean).
pub fn label_variance(data: &[Sample]) -> f32 {
    if data.is_empty() {
        return f32::NAN;
    }
    let n = data.len() as f64;
    (0..ACTION_DIM)
        .map(|j| {
            let m = data.iter().map(|d| d.label[j] as f64).sum::<f64>() / n;
            data.iter()
                .map(|d| (d.label[j] as f64 - m).powi(2))
                .sum::<f64>()
                / n
        })
        .sum::<f64>() as f32
        / ACTION_DIM as f32
}

/// Who acts in an episode while the teacher labels every state.
#[derive(Debug, Clone, Copy)]
pub enum Steer<'a> {
    /// The teacher's label, its torques perturbed by N(0, sd²).
    Teacher {
        /// Torque noise.
        torque_sd: f32,
    },
    /// The fitted head on the frozen trunk's features.
    Head(&'a Head),
}

/// One episode's samples and outcome.
#[derive(Debug, Clone)]
pub struct Episode {
    /// Every step's labelled state.
    pub samples: Vec<Sample>,
    /// The episode succeeded.
    pub success: bool,
    /// The claws held the tool at some step.
    pub grasped: bool,
    /// The pinch's closest approach to the handle before any grasp (m).
    pub closest_m: f32,
    /// The student's auxiliary head's mean squared error against its targets over the
    /// episode's states (NaN without an auxiliary head): the perception's error where the
    /// episode went.
    pub aux_mse: f32,
    /// Every step's true pinch-to-handle distance (m; −1 with the tool held) and the
    /// perceiver's error on the handle-minus-pinch gap there (cm; only with the
    /// `scene_and_pinch` targets): where near the grasp the perception goes wrong.
    pub gap_errors: Vec<(f32, f32)>,
}

/// Runs one episode from the reset of env seed `seed`: every step the frozen `student` trunk
/// reads the stacked frames (its proprioception normalised by `norm`), the teacher labels the
/// true state, and `steer` acts.
#[allow(clippy::too_many_arguments)]
pub fn episode(
    student: &Network,
    norm: &RunningNorm,
    teacher: &StatePolicyTeacher,
    steer: Steer,
    config: &TrainConfig,
    (input, perceived_labels): (HeadInput, bool),
    tool: ToolChoice,
    seed: u64,
    noise_seed: u64,
) -> Result<Episode, EnvError> {
    let mut env = Env::new(tool);
    env.set_start_settings(config.start_settings())?;
    let (obs, mut info) = env.reset(Some(seed), None)?;
    let mut stack = FrameStack::new(PAPER_STACK);
    let mut stacked = stack.reset(&obs);
    let mut noise = Rng::new(noise_seed);
    let (pinch, handle) = (
        [state_index("pinch_x_m"), state_index("pinch_y_m")],
        [state_index("handle_x_m"), state_index("handle_y_m")],
    );
    let mut out = Episode {
        samples: Vec::new(),
        success: false,
        grasped: false,
        closest_m: f32::INFINITY,
        aux_mse: f32::NAN,
        gap_errors: Vec::new(),
    };
    let gap_targets = config.aux_state_targets == AuxTargetSet::SceneAndPinch;
    let targets = student
        .aux
        .as_ref()
        .map(|_| crate::aux_state::AuxTargets::new(config.aux_state_targets));
    let (mut aux_sq, mut aux_n) = (0.0f64, 0usize);
    loop {
        let v: [f32; STATE_DIM] = state_vector(&info);
        out.grasped |= info.grasping;
        let gap_m = (v[handle[0]] - v[pinch[0]]).hypot(v[handle[1]] - v[pinch[1]]);
        if !out.grasped {
            out.closest_m = out.closest_m.min(gap_m);
        }
        let proprio = norm.normalize(&stacked.proprio);
        let f = student.forward(&stacked.pixels, &proprio, 1);
        if let Some(t) = &targets {
            let y = t.targets(&v);
            for (p, y) in f.aux.iter().zip(&y) {
                aux_sq += ((p - y) as f64).powi(2);
                aux_n += 1;
            }
            if gap_targets {
                // The gap's targets are in dm.
                let [x, z] = GAP_TARGETS;
                let err_cm = 10.0 * (f.aux[x] - y[x]).hypot(f.aux[z] - y[z]);
                let binned = if info.grasping { -1.0 } else { gap_m };
                out.gap_errors.push((binned, err_cm));
            }
        }
        // The state with the perceiver's scene in it, computed once when the input or the
        // labels read it.
        let perceived = (perceived_labels
            || matches!(
                input,
                HeadInput::PerceivedState | HeadInput::PerceivedSceneOnly
            ))
        .then(|| {
            let mut seen = v;
            crate::aux_state::apply_predicted_scene(config.aux_state_targets, &f.aux, &mut seen);
            seen
        });
        let features = match input {
            HeadInput::Trunk => f.head_in,
            HeadInput::Aux => [f.aux.clone(), proprio].concat(),
            HeadInput::State => teacher.norm.normalize(&v),
            HeadInput::PerceivedState | HeadInput::PerceivedSceneOnly => {
                let mut seen = perceived.expect("computed for these inputs");
                if input == HeadInput::PerceivedSceneOnly {
                    for name in UNPERCEIVED {
                        seen[state_index(name)] = 0.0;
                    }
                }
                teacher.norm.normalize(&seen)
            }
        };
        let labelled = if perceived_labels {
            perceived.expect("computed for perceived labels")
        } else {
            v
        };
        let label: [f32; ACTION_DIM] = teacher
            .labels(&[labelled])
            .try_into()
            .expect("one label of ACTION_DIM entries"); // StatePolicyTeacher::labels
        let action: Vec<f32> = match steer {
            Steer::Teacher { torque_sd } => {
                let mut a = label.to_vec();
                if torque_sd > 0.0 {
                    for x in &mut a[..3] {
                        *x = (*x + torque_sd * crate::policy::standard_normal(&mut noise))
                            .clamp(-1.0, 1.0);
                    }
                }
                a
            }
            Steer::Head(head) => head.actions(&features, 1),
        };
        out.samples.push(Sample {
            input: features,
            label,
        });
        let step = env.step(&action)?;
        stacked = stack.push(&step.obs);
        info = step.info;
        if step.terminated || step.truncated {
            out.success = info.success;
            out.grasped |= info.grasping;
            if aux_n > 0 {
                out.aux_mse = (aux_sq / aux_n as f64) as f32;
            }
            return Ok(out);
        }
    }
}

/// Episodes `first..first + n` (seeds `seed_base + k`, the tools of `config.workers` in turn),
/// in parallel; `steer_of(k)` says who acts in the k-th.
#[allow(clippy::too_many_arguments)]
fn episodes<'a>(
    student: &Network,
    norm: &RunningNorm,
    teacher: &StatePolicyTeacher,
    config: &TrainConfig,
    input: (HeadInput, bool),
    n: usize,
    seed_base: u64,
    steer_of: impl Fn(usize) -> Steer<'a> + Sync,
) -> Result<Vec<Episode>, EnvError> {
    let tools = config
        .workers
        .iter()
        .map(|w| ToolChoice::parse(w))
        .collect::<Result<Vec<_>, _>>()?;
    (0..n)
        .into_par_iter()
        .map(|k| {
            let seed = seed_base.wrapping_add(k as u64);
            episode(
                student,
                norm,
                teacher,
                steer_of(k),
                config,
                input,
                tools[k % tools.len()].clone(),
                seed,
                seed ^ 0x04EA_DF17,
            )
        })
        .collect()
}

/// What one round measured.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RoundReport {
    /// The round (0: the teacher's states only).
    pub round: usize,
    /// Samples the head was fitted on.
    pub samples: usize,
    /// The fit's loss over its last tenth of steps.
    pub train_mse: f32,
    /// The error on the held-out teacher episodes.
    pub held_out_mse: f32,
    /// The held-out labels' variance (the error of their mean).
    pub held_out_label_variance: f32,
    /// The teacher's own success on the unperturbed half of the held-out episodes (mean
    /// actions; through the perceiver with `perceived_labels`).
    pub teacher_success: f32,
    /// The head alone from the reset: success rate.
    pub closed_loop_success: f32,
    /// ... grasp rate.
    pub closed_loop_grasp: f32,
    /// ... median closest approach of the pinch to the handle (m).
    pub closed_loop_closest_median_m: f32,
    /// ... its error against the teacher's labels on its own states.
    pub closed_loop_mse: f32,
    /// The perception's error (the student's auxiliary head against its targets, mean over
    /// episodes) on the held-out teacher episodes ...
    pub held_out_aux_mse: f32,
    /// ... and on the head's own closed-loop episodes (NaN without an auxiliary head).
    pub closed_loop_aux_mse: f32,
    /// The perceiver's median error on the handle-minus-pinch gap (cm) by the pinch's true
    /// distance from the handle (`perception::ERROR_BINS`: < 3 cm, 3–10 cm, > 10 cm, held) on
    /// the held-out teacher episodes (NaN without the `scene_and_pinch` targets) ...
    pub held_out_gap_error_cm: [f32; 4],
    /// ... and on the head's own closed-loop episodes ...
    pub closed_loop_gap_error_cm: [f32; 4],
    /// ... with the closed loop's steps in each bin.
    pub closed_loop_gap_steps: [usize; 4],
}

/// The whole probe: round 0 on teacher episodes, then `rounds − 1` rounds each adding episodes
/// the head steers. `progress` gets each round's report as it is made.
pub fn head_fit(
    student: &Network,
    norm: &RunningNorm,
    teacher: &StatePolicyTeacher,
    config: &TrainConfig,
    s: HeadFitSettings,
    mut progress: impl FnMut(&RoundReport),
) -> Result<Vec<RoundReport>, String> {
    s.validate()?;
    if !student.config.uses_trunk() {
        return Err("head-fit: the student must be a pixel network (it is a state policy)".into());
    }
    let env_err = |e: EnvError| format!("head-fit: {e}");
    let teacher_steer = |k: usize| Steer::Teacher {
        torque_sd: if k % 2 == 1 { s.torque_sd } else { 0.0 },
    };
    if (s.perceived_labels
        || matches!(
            s.input,
            HeadInput::Aux | HeadInput::PerceivedState | HeadInput::PerceivedSceneOnly
        ))
        && student.aux.is_none()
    {
        return Err(
            "head-fit: --input aux and perceived-state and --perceived-labels need a student with an auxiliary head"
                .into(),
        );
    }
    let held_episodes = episodes(
        student,
        norm,
        teacher,
        config,
        (s.input, s.perceived_labels),
        s.held_out,
        s.seed.wrapping_add(HELD_OUT_SEEDS),
        teacher_steer,
    )
    .map_err(env_err)?;
    let held_out_aux_mse = mean_aux(&held_episodes);
    // The teacher's own success with its mean actions (the unperturbed half of the held-out
    // episodes): what the copy copies, through the perceiver with `perceived_labels`.
    let unperturbed: Vec<&Episode> = held_episodes.iter().step_by(2).collect();
    let teacher_success =
        unperturbed.iter().filter(|e| e.success).count() as f32 / unperturbed.len().max(1) as f32;
    let (held_out_gap_error_cm, _) = gap_error_bins(&held_episodes);
    let held: Vec<Sample> = held_episodes.into_iter().flat_map(|e| e.samples).collect();
    let mut data: Vec<Sample> = Vec::new();
    let input = held.first().map_or(0, |d| d.input.len());
    let mut fit = HeadFit::new(input, s.width, s.lr, s.seed ^ 0x4EAD);
    let mut reports = Vec::new();
    for round in 0..s.rounds {
        let base = s.seed.wrapping_add(TRAIN_SEEDS * (round as u64 + 1));
        let head = fit.head.clone();
        let new = episodes(
            student,
            norm,
            teacher,
            config,
            (s.input, s.perceived_labels),
            s.episodes,
            base,
            |k| {
                if round == 0 {
                    teacher_steer(k)
                } else {
                    Steer::Head(&head)
                }
            },
        )
        .map_err(env_err)?;
        data.extend(new.into_iter().flat_map(|e| e.samples));
        let train_mse = fit.fit(&data, s.steps, s.batch);
        let head = fit.head.clone();
        let alone = episodes(
            student,
            norm,
            teacher,
            config,
            (s.input, s.perceived_labels),
            s.closed_loop,
            s.seed,
            |_| Steer::Head(&head),
        )
        .map_err(env_err)?;
        let n = alone.len().max(1) as f32;
        let mut closest: Vec<f32> = alone.iter().map(|e| e.closest_m).collect();
        closest.sort_by(f32::total_cmp);
        let own: Vec<Sample> = alone.iter().flat_map(|e| e.samples.clone()).collect();
        let (closed_loop_gap_error_cm, closed_loop_gap_steps) = gap_error_bins(&alone);
        let report = RoundReport {
            round,
            samples: data.len(),
            train_mse,
            held_out_mse: mse(&fit.head, &held),
            held_out_label_variance: label_variance(&held),
            teacher_success,
            closed_loop_success: alone.iter().filter(|e| e.success).count() as f32 / n,
            closed_loop_grasp: alone.iter().filter(|e| e.grasped).count() as f32 / n,
            closed_loop_closest_median_m: closest
                .get(closest.len() / 2)
                .copied()
                .unwrap_or(f32::NAN),
            closed_loop_mse: mse(&fit.head, &own),
            held_out_aux_mse,
            closed_loop_aux_mse: mean_aux(&alone),
            held_out_gap_error_cm,
            closed_loop_gap_error_cm,
            closed_loop_gap_steps,
        };
        progress(&report);
        reports.push(report);
    }
    Ok(reports)
}

/// The episodes' mean auxiliary error (NaN when none has one).
fn mean_aux(episodes: &[Episode]) -> f32 {
    let v: Vec<f32> = episodes
        .iter()
        .map(|e| e.aux_mse)
        .filter(|x| x.is_finite())
        .collect();
    if v.is_empty() {
        f32::NAN
    } else {
        v.iter().sum::<f32>() / v.len() as f32
    }
}

/// The episodes' median gap errors (cm) and steps by `perception::ERROR_BINS` (NaN in an empty
/// bin).
fn gap_error_bins(episodes: &[Episode]) -> ([f32; 4], [usize; 4]) {
    let mut bins: [Vec<f32>; 4] = Default::default();
    for &(gap_m, err) in episodes.iter().flat_map(|e| &e.gap_errors) {
        if let Some(b) = error_bin(gap_m) {
            bins[b].push(err);
        }
    }
    let steps = [0, 1, 2, 3].map(|b| bins[b].len());
    (bins.map(|mut v| median(&mut v)), steps)
}

/// Seed offsets of the held-out episodes and of each round's training episodes (the closed
/// loop's are `seed + k`, as `corvid eval`'s).
const HELD_OUT_SEEDS: u64 = 10_000;
const TRAIN_SEEDS: u64 = 100_000;

#[cfg(test)]
mod tests {
    use super::*;

    /// Synthetic inputs: 40 features uniform in ±1.
    fn inputs(rng: &mut Rng, n: usize) -> Vec<Vec<f32>> {
        (0..n)
            .map(|_| (0..40).map(|_| rng.uniform(-1.0, 1.0)).collect())
            .collect()
    }

    /// A head learns labels that are a function of its inputs (held out far under their
    /// variance) and does not learn labels that are noise (held out at their variance or above).
    #[test]
    fn the_head_fits_a_function_of_its_inputs_and_not_noise() {
        let mut rng = Rng::new(3);
        let label_of = |x: &[f32]| {
            [
                (x[0] - 0.5 * x[3]).tanh(),
                (x[1] * x[2]).tanh(),
                0.8 * x[5],
                if x[7] > 0.0 { 0.9 } else { -0.9 },
            ]
        };
        let make = |rng: &mut Rng, n: usize, noise: bool| -> Vec<Sample> {
            inputs(rng, n)
                .into_iter()
                .map(|input| {
                    let label = if noise {
                        [0; ACTION_DIM].map(|_| rng.uniform(-0.9, 0.9))
                    } else {
                        label_of(&input)
                    };
                    Sample { input, label }
                })
                .collect()
        };
        for noise in [false, true] {
            let (train, held) = (make(&mut rng, 2000, noise), make(&mut rng, 500, noise));
            let mut fit = HeadFit::new(40, 64, 3e-3, 1);
            let before = mse(&fit.head, &held);
            fit.fit(&train, 1500, 64);
            let (after, var) = (mse(&fit.head, &held), label_variance(&held));
            if noise {
                assert!(
                    after > 0.9 * var,
                    "noise was learnt: {after:.4} against {var:.4}"
                );
            } else {
                assert!(
                    after < 0.15 * var && after < 0.5 * before,
                    "the function was not learnt: {before:.4} → {after:.4} (variance {var:.4})"
                );
            }
        }
    }

    /// The probe end to end on an untrained student and teacher: the rounds aggregate, every
    /// figure is a number, the same seed gives the same report, and a state policy is refused
    /// as the student.
    #[test]
    fn the_probe_runs_end_to_end_and_repeats_itself() {
        use crate::state_input::StateNorm;
        use crate::trainer::Learner;
        let config = TrainConfig {
            workers: vec!["T".into(), "I".into()],
            aux_state_coef: 1.0,
            aux_state_targets: AuxTargetSet::SceneAndPinch,
            ..TrainConfig::default()
        };
        let student = Network::new(config.net_config(), 1);
        assert!(student.aux.is_some());
        let norm = RunningNorm::new(crate::network::PROPRIO_IN);
        let state_config = TrainConfig {
            learner: Learner::Sac,
            actor_sees_state: true,
            critic_sees_state: true,
            ..TrainConfig::default()
        };
        let teacher = StatePolicyTeacher {
            net: Network::new(state_config.net_config(), 2),
            norm: StateNorm::new(false),
            perceiver: None,
        };
        let settings = HeadFitSettings {
            episodes: 2,
            held_out: 1,
            closed_loop: 2,
            rounds: 2,
            steps: 20,
            batch: 16,
            lr: 1e-3,
            width: 8,
            torque_sd: 0.5,
            seed: 7,
            input: HeadInput::Trunk,
            perceived_labels: false,
        };
        let run = || head_fit(&student, &norm, &teacher, &config, settings, |_| {}).unwrap();
        let (a, b) = (run(), run());
        // (Compared as text: an empty bin's NaN is not equal to itself.)
        assert_eq!(
            format!("{a:?}"),
            format!("{b:?}"),
            "the same seed gave another report"
        );
        assert_eq!(a.len(), 2);
        assert!(a[1].samples > a[0].samples, "round 1 added no samples");
        for r in &a {
            let figures = [
                r.train_mse,
                r.held_out_mse,
                r.closed_loop_mse,
                r.held_out_aux_mse,
                r.closed_loop_aux_mse,
            ];
            assert!(figures.iter().all(|x| x.is_finite()), "{r:?}");
            // Every closed-loop step is binned by the pinch's distance from the handle.
            assert!(r.closed_loop_gap_steps.iter().sum::<usize>() > 0, "{r:?}");
            assert!(
                r.held_out_gap_error_cm.iter().any(|x| x.is_finite()),
                "{r:?}"
            );
        }
        // The teacher reading the perceived scene, the head reading it too: other labels,
        // other figures, and still repeatable.
        let perceived = HeadFitSettings {
            input: HeadInput::PerceivedState,
            perceived_labels: true,
            ..settings
        };
        let run_p = || head_fit(&student, &norm, &teacher, &config, perceived, |_| {}).unwrap();
        let (p, q) = (run_p(), run_p());
        assert_eq!(
            format!("{p:?}"),
            format!("{q:?}"),
            "the same seed gave another report"
        );
        assert_ne!(p[0].train_mse, a[0].train_mse);
        // Without the unperceived entries the head reads other inputs (and fits otherwise).
        let scene_only = HeadFitSettings {
            input: HeadInput::PerceivedSceneOnly,
            ..perceived
        };
        let r = head_fit(&student, &norm, &teacher, &config, scene_only, |_| {}).unwrap();
        assert_ne!(r[0].train_mse, p[0].train_mse);
        assert_eq!(
            HeadInput::parse("perceived-scene-only"),
            Ok(HeadInput::PerceivedSceneOnly)
        );
        assert!(HeadInput::parse("pixels").is_err());
        let err = head_fit(&teacher.net, &norm, &teacher, &config, settings, |_| {}).unwrap_err();
        assert!(err.contains("pixel network"), "{err}");
        let aux = HeadFitSettings {
            input: HeadInput::Aux,
            ..settings
        };
        let blind = Network::new(TrainConfig::default().net_config(), 1);
        for s in [aux, perceived] {
            let err = head_fit(&blind, &norm, &teacher, &config, s, |_| {}).unwrap_err();
            assert!(err.contains("auxiliary head"), "{err}");
        }
    }

    /// The head's gradient is the loss's (finite differences on a few weights).
    #[test]
    fn the_heads_gradient_matches_finite_differences() {
        let mut rng = Rng::new(5);
        let head = Head::new(6, 5, &mut rng);
        let x: Vec<f32> = (0..3 * 6).map(|_| rng.uniform(-1.0, 1.0)).collect();
        let labels: Vec<f32> = (0..3 * ACTION_DIM)
            .map(|_| rng.uniform(-0.9, 0.9))
            .collect();
        let (grads, _) = head.grads(&x, &labels, 3);
        for (name, g) in &grads {
            for i in [0, g.len() / 2, g.len() - 1] {
                let at = |delta: f32| {
                    let mut h = head.clone();
                    h.param_mut(name).unwrap()[i] += delta;
                    h.grads(&x, &labels, 3).1 as f64
                };
                let numeric = (at(1e-2) - at(-1e-2)) / 2e-2;
                assert!(
                    (numeric - g[i] as f64).abs() < 2e-3,
                    "{name}[{i}]: analytic {} numeric {numeric}",
                    g[i]
                );
            }
        }
    }
}
