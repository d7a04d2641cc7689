//! Where a cloned or DAgger student's imitation error sits: a checkpoint's policy run beside the
//! teacher that labelled its training data, on the teacher's own states (the teacher steers, as
//! with β = 1) and on the student's (the student steers, as when acting alone), with the error
//! split by action dimension and by the teacher's phase. Beside it, two baselines on the same
//! labels: the *copycat* (each label predicted by the previous one: what a student that only
//! continues its own motion scores) and the *phase mean* (each label predicted by the mean label
//! of its phase in the same set of episodes: what a student that only knows the phase scores).
//! A student that beats both uses the state within each phase.

use rayon::prelude::*;
use serde::Serialize;

use corvid_env::expert::{Expert, Phase};
use corvid_env::frame_stack::{FrameStack, Stacked, PAPER_STACK};
use corvid_env::rng::Rng;
use corvid_env::start::StartSettings;
use corvid_env::{Env, EnvError, ToolChoice};
use corvid_rl::learn;
use corvid_rl::network::Network;
use corvid_rl::normalizer::RunningNorm;
use corvid_rl::policy;
use corvid_rl::rmsprop::{Rmsprop, RmspropConfig};
use corvid_rl::trainer::{ImitationLoss, TrainConfig};

use crate::eval::ActionMode;

/// Who executes the actions while the teacher labels every state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Steer {
    /// The teacher's label is executed (behaviour cloning's data, DAgger at β = 1).
    Teacher,
    /// The student's action is executed (DAgger at β = 0, the student alone).
    Student,
}

impl Steer {
    /// `teacher` or `student`.
    pub fn parse(s: &str) -> Result<Steer, String> {
        match s {
            "teacher" => Ok(Steer::Teacher),
            "student" => Ok(Steer::Student),
            other => Err(format!("expected teacher or student, got {other:?}")),
        }
    }
}

/// The teacher: the scripted expert as the run's config builds it, and its label filter.
#[derive(Debug, Clone)]
pub struct TeacherSpec {
    /// A fresh teacher for an episode (gains, arm following as the run had them).
    pub expert: Expert,
    /// The label's low-pass weight α (1 = the expert's own clamped actions).
    pub label_smoothing: f32,
}

impl TeacherSpec {
    /// The teacher a run was trained on: its config's `dagger_teacher_*` and label smoothing.
    pub fn of_run(config: &TrainConfig) -> TeacherSpec {
        TeacherSpec {
            expert: config.dagger_teacher(),
            label_smoothing: config.dagger_label_smoothing,
        }
    }
}

/// One labelled step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LabelledStep {
    /// The teacher's phase after labelling this state.
    pub phase: Phase,
    /// The teacher's label.
    pub label: [f32; 4],
    /// The student's mean action on the same observation.
    pub mean: [f32; 4],
    /// A fresh teacher's label for the same state (a clone of the template that has seen no
    /// earlier state, so no set-point, plan or elbow choice carried over): a label that is a
    /// function of the present state alone. It starts in Approach, so it is comparable in
    /// that phase only.
    pub fresh: [f32; 4],
    /// The arm's joint angles (rad) at this state.
    pub joints: [f32; 3],
}

/// Plays one episode from `seed` with `steer` executing, the teacher labelling every state and
/// the student's mean action computed on every observation. Actions of the student are its
/// mean or a sample (`mode`, seeded by the episode).
#[allow(clippy::too_many_arguments)]
pub fn labelled_episode(
    net: &Network,
    norm: &RunningNorm,
    teacher: &TeacherSpec,
    tool: ToolChoice,
    seed: u64,
    start: &StartSettings,
    steer: Steer,
    mode: ActionMode,
) -> Result<Vec<LabelledStep>, EnvError> {
    let mut steps = Vec::new();
    play_labelled(
        net,
        norm,
        teacher,
        tool,
        seed,
        start,
        steer,
        mode,
        |_, s| {
            steps.push(*s);
            true
        },
    )?;
    Ok(steps)
}

/// [`labelled_episode`]'s loop, handing every labelled step to `visit` with the stacked
/// observation it was labelled on (the network's input: pixels and raw proprioception);
/// the episode stops early where `visit` returns false.
#[allow(clippy::too_many_arguments)]
fn play_labelled(
    net: &Network,
    norm: &RunningNorm,
    teacher: &TeacherSpec,
    tool: ToolChoice,
    seed: u64,
    start: &StartSettings,
    steer: Steer,
    mode: ActionMode,
    mut visit: impl FnMut(&Stacked, &LabelledStep) -> bool,
) -> Result<(), EnvError> {
    let mut env = Env::new(tool);
    env.set_start_settings(*start)?;
    let (obs, mut info) = env.reset(Some(seed), None)?;
    let shape = env.tool_shape().expect("reset made an episode").clone(); // reset succeeded
    let mut stack = FrameStack::new(PAPER_STACK);
    let mut stacked = stack.reset(&obs);
    let mut expert = teacher.expert.clone();
    let mut filtered = [0.0f32; 4];
    let mut rng = Rng::new(seed ^ 0x1A1B_E11E_D000);
    loop {
        // The label exactly as the trainer's `dagger::Teacher` makes it.
        let a = expert.act(&info, &shape).map(|v| v.clamp(-1.0, 1.0));
        let alpha = teacher.label_smoothing;
        for (l, a) in filtered.iter_mut().zip(&a).take(3) {
            *l = (1.0 - alpha) * *l + alpha * a;
        }
        filtered[3] = a[3];
        let label = filtered;
        let fresh = {
            let f = teacher
                .expert
                .clone()
                .act(&info, &shape)
                .map(|v| v.clamp(-1.0, 1.0));
            let mut l = [0.0; 4];
            for (l, f) in l.iter_mut().zip(&f).take(3) {
                *l = alpha * f;
            }
            l[3] = f[3];
            l
        };
        let pr = norm.normalize(&stacked.proprio);
        let f = net.forward(&stacked.pixels, &pr, 1);
        let mean = [f.mean[0], f.mean[1], f.mean[2], f.mean[3]];
        let labelled = LabelledStep {
            phase: expert.phase(),
            label,
            mean,
            fresh,
            joints: info.state.joints,
        };
        if !visit(&stacked, &labelled) {
            break;
        }
        let action = match (steer, mode) {
            (Steer::Teacher, _) => label,
            (Steer::Student, ActionMode::Mean) => mean,
            (Steer::Student, ActionMode::Sample) => {
                let s = policy::sample(&f.mean, &f.std, &mut rng);
                [s[0], s[1], s[2], s[3]]
            }
        };
        let step = env.step(&action)?;
        stacked = stack.push(&step.obs);
        info = step.info;
        if step.terminated || step.truncated {
            break;
        }
    }
    Ok(())
}

/// Mean squared errors per action dimension (three torques, the gripper's command).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DimErrors {
    /// Per dimension.
    pub per_dim: [f64; 4],
    /// The torques' mean (dimensions 0–2), the figure the trainer logs as the imitation error.
    pub torques: f64,
}

impl DimErrors {
    fn from_sums(sums: [f64; 4], n: usize) -> DimErrors {
        let per_dim = sums.map(|s| s / n.max(1) as f64);
        DimErrors {
            per_dim,
            torques: per_dim[..3].iter().sum::<f64>() / 3.0,
        }
    }
}

/// The errors of one phase (or of all steps).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PhaseErrors {
    /// The teacher's phase (`all` for every step).
    pub phase: String,
    /// Labelled steps in it.
    pub steps: usize,
    /// Its share of all labelled steps.
    pub share: f64,
    /// The student's mean against the label.
    pub student: DimErrors,
    /// The previous step's label against the label (the first step's previous label is the
    /// filter's start, 0).
    pub copycat: DimErrors,
    /// The phase's mean label against the label (for `all`: each step's own phase's mean).
    pub phase_mean: DimErrors,
    /// A fresh teacher's label against the label ([`LabelledStep::fresh`]): how much of the
    /// label comes from what the teacher carried over from earlier states (Approach only;
    /// other phases compare different phases' laws).
    pub fresh_teacher: DimErrors,
}

/// The errors of a set of labelled episodes, overall and per phase in the expert's order.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ImitationReport {
    /// Who executed.
    pub steer: Steer,
    /// Episodes.
    pub episodes: usize,
    /// Every step.
    pub all: PhaseErrors,
    /// Per teacher phase that occurred, in the expert's order.
    pub phases: Vec<PhaseErrors>,
    /// Per span of steps since the reset ([`TIME_SPANS`]), where there were any.
    pub by_time: Vec<TimeErrors>,
}

/// The spans of steps since the reset that [`TimeErrors`] splits an episode into.
pub const TIME_SPANS: [(usize, usize); 6] = [
    (0, 10),
    (10, 30),
    (30, 100),
    (100, 200),
    (200, 300),
    (300, usize::MAX),
];

/// The errors of the steps in one span of time since the reset: whether the student goes
/// wrong at once or drifts, and how far the arm has moved.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TimeErrors {
    /// First step of the span.
    pub from: usize,
    /// One past its last step (`usize::MAX`: to the episode's end).
    pub to: usize,
    /// Labelled steps in it.
    pub steps: usize,
    /// The student's mean against the label.
    pub student: DimErrors,
    /// The span's mean label against the label (the labels' variance in the span).
    pub span_mean: DimErrors,
    /// A fresh teacher's label against the label.
    pub fresh_teacher: DimErrors,
    /// Mean over the span of the joints' largest distance from their angles at the reset (rad).
    pub joints_moved_rad: f64,
}

fn time_errors(episodes: &[Vec<LabelledStep>]) -> Vec<TimeErrors> {
    TIME_SPANS
        .iter()
        .filter_map(|&(from, to)| {
            let steps: Vec<(&LabelledStep, &LabelledStep)> = episodes
                .iter()
                .filter(|e| !e.is_empty())
                .flat_map(|e| e.iter().take(to).skip(from).map(move |s| (&e[0], s)))
                .collect();
            if steps.is_empty() {
                return None;
            }
            let n = steps.len();
            let mut mean = [0.0f64; 4];
            for (_, s) in &steps {
                for (m, l) in mean.iter_mut().zip(&s.label) {
                    *m += *l as f64 / n as f64;
                }
            }
            let (mut st, mut sp, mut fr, mut moved) = ([0.0f64; 4], [0.0f64; 4], [0.0f64; 4], 0.0);
            for (first, s) in &steps {
                for d in 0..4 {
                    let l = s.label[d] as f64;
                    st[d] += (s.mean[d] as f64 - l).powi(2);
                    sp[d] += (mean[d] - l).powi(2);
                    fr[d] += (s.fresh[d] as f64 - l).powi(2);
                }
                moved += s
                    .joints
                    .iter()
                    .zip(&first.joints)
                    .map(|(a, b)| (a - b).abs() as f64)
                    .fold(0.0, f64::max);
            }
            Some(TimeErrors {
                from,
                to,
                steps: n,
                student: DimErrors::from_sums(st, n),
                span_mean: DimErrors::from_sums(sp, n),
                fresh_teacher: DimErrors::from_sums(fr, n),
                joints_moved_rad: moved / n as f64,
            })
        })
        .collect()
}

/// Every phase, in the order an episode passes through them.
const PHASE_ORDER: [Phase; 12] = [
    Phase::Approach,
    Phase::Insert,
    Phase::Close,
    Phase::Retract,
    Phase::Rotate,
    Phase::Extend,
    Phase::Sweep,
    Phase::Strike,
    Phase::Recoil,
    Phase::Throw,
    Phase::Released,
    Phase::Poke,
];

fn phase_index(p: Phase) -> usize {
    PHASE_ORDER
        .iter()
        .position(|&q| q == p)
        .expect("PHASE_ORDER lists every phase")
}

/// Summarises labelled episodes (see [`PhaseErrors`] for the three predictors).
pub fn summarise(steer: Steer, episodes: &[Vec<LabelledStep>]) -> ImitationReport {
    let np = PHASE_ORDER.len();
    // Per phase: count, label sums (for the phase mean), and the squared-error sums.
    let mut count = vec![0usize; np];
    let mut label_sum = vec![[0.0f64; 4]; np];
    for s in episodes.iter().flatten() {
        let p = phase_index(s.phase);
        count[p] += 1;
        for (sum, l) in label_sum[p].iter_mut().zip(&s.label) {
            *sum += *l as f64;
        }
    }
    let phase_mean: Vec<[f64; 4]> = (0..np)
        .map(|p| label_sum[p].map(|v| v / count[p].max(1) as f64))
        .collect();
    let mut student = vec![[0.0f64; 4]; np];
    let mut copycat = vec![[0.0f64; 4]; np];
    let mut spread = vec![[0.0f64; 4]; np];
    let mut fresh = vec![[0.0f64; 4]; np];
    for ep in episodes {
        let mut previous = [0.0f32; 4];
        for s in ep {
            let p = phase_index(s.phase);
            for d in 0..4 {
                let l = s.label[d] as f64;
                student[p][d] += (s.mean[d] as f64 - l).powi(2);
                copycat[p][d] += (previous[d] as f64 - l).powi(2);
                spread[p][d] += (phase_mean[p][d] - l).powi(2);
                fresh[p][d] += (s.fresh[d] as f64 - l).powi(2);
            }
            previous = s.label;
        }
    }
    let total: usize = count.iter().sum();
    let row = |name: String, n: usize, sums: [[f64; 4]; 4]| PhaseErrors {
        phase: name,
        steps: n,
        share: n as f64 / total.max(1) as f64,
        student: DimErrors::from_sums(sums[0], n),
        copycat: DimErrors::from_sums(sums[1], n),
        phase_mean: DimErrors::from_sums(sums[2], n),
        fresh_teacher: DimErrors::from_sums(sums[3], n),
    };
    let add = |rows: &[[f64; 4]]| {
        rows.iter().fold([0.0; 4], |mut acc, r| {
            for d in 0..4 {
                acc[d] += r[d];
            }
            acc
        })
    };
    let phases = (0..np)
        .filter(|&p| count[p] > 0)
        .map(|p| {
            row(
                format!("{:?}", PHASE_ORDER[p]),
                count[p],
                [student[p], copycat[p], spread[p], fresh[p]],
            )
        })
        .collect();
    ImitationReport {
        steer,
        episodes: episodes.len(),
        all: row(
            "all".into(),
            total,
            [add(&student), add(&copycat), add(&spread), add(&fresh)],
        ),
        phases,
        by_time: time_errors(episodes),
    }
}

/// Runs `episodes` labelled episodes (tools `tools` in turn, episode k from `seed + k`, in
/// parallel) and summarises them.
#[allow(clippy::too_many_arguments)]
pub fn imitation_report(
    net: &Network,
    norm: &RunningNorm,
    teacher: &TeacherSpec,
    tools: &[ToolChoice],
    episodes: usize,
    seed: u64,
    start: &StartSettings,
    steer: Steer,
    mode: ActionMode,
) -> Result<ImitationReport, EnvError> {
    if tools.is_empty() {
        return Err(EnvError::BadAction(
            "no tools to label episodes with".into(),
        ));
    }
    let eps = (0..episodes)
        .into_par_iter()
        .map(|k| {
            labelled_episode(
                net,
                norm,
                teacher,
                tools[k % tools.len()].clone(),
                seed + k as u64,
                start,
                steer,
                mode,
            )
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(summarise(steer, &eps))
}

/// The report as a table: per phase, its share of steps and the torques' error of the student,
/// the copycat and the phase mean, then the student's error per dimension.
pub fn report_text(r: &ImitationReport) -> String {
    let mut s = format!(
        "{} steers, {} episodes: mean squared error against the teacher's label\n{:<9} {:>6} {:>6} | {:>8} {:>8} {:>8} {:>8} | student per dim: j1 j2 j3 gripper\n",
        match r.steer {
            Steer::Teacher => "the teacher",
            Steer::Student => "the student",
        },
        r.episodes,
        "phase",
        "steps",
        "share",
        "student",
        "copycat",
        "ph.mean",
        "fresh"
    );
    for p in std::iter::once(&r.all).chain(&r.phases) {
        s.push_str(&format!(
            "{:<9} {:>6} {:>5.1}% | {:>8.4} {:>8.4} {:>8.4} {:>8.4} | {:.4} {:.4} {:.4} {:.4}\n",
            p.phase,
            p.steps,
            100.0 * p.share,
            p.student.torques,
            p.copycat.torques,
            p.phase_mean.torques,
            p.fresh_teacher.torques,
            p.student.per_dim[0],
            p.student.per_dim[1],
            p.student.per_dim[2],
            p.student.per_dim[3],
        ));
    }
    s.push_str(&format!(
        "{:<9} {:>6} | {:>8} {:>8} {:>8} | joints moved (rad)\n",
        "steps", "count", "student", "sp.mean", "fresh"
    ));
    for t in &r.by_time {
        let span = if t.to == usize::MAX {
            format!("{}-", t.from)
        } else {
            format!("{}-{}", t.from, t.to - 1)
        };
        s.push_str(&format!(
            "{:<9} {:>6} | {:>8.4} {:>8.4} {:>8.4} | {:.3}\n",
            span,
            t.steps,
            t.student.torques,
            t.span_mean.torques,
            t.fresh_teacher.torques,
            t.joints_moved_rad
        ));
    }
    s
}

// ── Can the labels be fitted at all? ─────────────────────────────────────────────────────

/// Labelled episodes kept whole: the network's inputs with the teacher's labels, in episode
/// order, for [`fit_labels`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LabelSet {
    /// Stacked pixels, `[n, 4, 55, 48, 3]`.
    pub pixels: Vec<u8>,
    /// Raw (not normalised) stacked proprioception, `[n, 32]`.
    pub proprio: Vec<f32>,
    /// The teacher's labels, `[n, 4]`.
    pub labels: Vec<f32>,
    /// A fresh teacher's labels ([`LabelledStep::fresh`]), `[n, 4]`.
    pub fresh_labels: Vec<f32>,
    /// Each step's teacher phase.
    pub phases: Vec<Phase>,
    /// Where each episode begins (an index into the steps), ascending.
    pub episode_starts: Vec<usize>,
}

impl LabelSet {
    /// Labelled steps.
    pub fn len(&self) -> usize {
        self.labels.len() / 4
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.labels.is_empty()
    }

    fn append(&mut self, other: LabelSet) {
        let offset = self.len();
        self.episode_starts
            .extend(other.episode_starts.iter().map(|s| s + offset));
        self.pixels.extend(other.pixels);
        self.proprio.extend(other.proprio);
        self.labels.extend(other.labels);
        self.fresh_labels.extend(other.fresh_labels);
        self.phases.extend(other.phases);
    }

    fn label(&self, i: usize) -> &[f32] {
        &self.labels[4 * i..4 * i + 4]
    }
}

/// Plays `episodes` labelled episodes as [`imitation_report`] does, keeping their inputs:
/// of each episode its first `first_steps` steps (0: all of them).
#[allow(clippy::too_many_arguments)]
pub fn collect_label_set(
    net: &Network,
    norm: &RunningNorm,
    teacher: &TeacherSpec,
    tools: &[ToolChoice],
    episodes: usize,
    seed: u64,
    start: &StartSettings,
    steer: Steer,
    mode: ActionMode,
    first_steps: usize,
) -> Result<LabelSet, EnvError> {
    if tools.is_empty() {
        return Err(EnvError::BadAction(
            "no tools to label episodes with".into(),
        ));
    }
    let sets = (0..episodes)
        .into_par_iter()
        .map(|k| {
            let mut set = LabelSet {
                episode_starts: vec![0],
                ..LabelSet::default()
            };
            play_labelled(
                net,
                norm,
                teacher,
                tools[k % tools.len()].clone(),
                seed + k as u64,
                start,
                steer,
                mode,
                |obs, step| {
                    set.pixels.extend_from_slice(&obs.pixels);
                    set.proprio.extend_from_slice(&obs.proprio);
                    set.labels.extend_from_slice(&step.label);
                    set.fresh_labels.extend_from_slice(&step.fresh);
                    set.phases.push(step.phase);
                    first_steps == 0 || set.phases.len() < first_steps
                },
            )?;
            Ok(set)
        })
        .collect::<Result<Vec<_>, EnvError>>()?;
    let mut all = LabelSet::default();
    for s in sets {
        all.append(s);
    }
    Ok(all)
}

/// How [`fit_labels`] trains.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FitSettings {
    /// Gradient steps.
    pub steps: usize,
    /// Minibatch size.
    pub batch: usize,
    /// Errors are measured before the first step and every `eval_every` steps.
    pub eval_every: usize,
    /// RMSprop's learning rate.
    pub lr: f32,
    /// Episodes, from the end of the set, held out of training.
    pub held_out_episodes: usize,
    /// At most this many steps of each split are scored (evenly spaced).
    pub eval_cap: usize,
    /// Seed of the minibatch draws.
    pub seed: u64,
}

/// Errors at one point of the fit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FitPoint {
    /// Gradient steps taken.
    pub step: usize,
    /// On (a spaced subset of) the training steps.
    pub train: DimErrors,
    /// On the held-out episodes.
    pub held_out: DimErrors,
}

/// The fit's curve beside the baselines that need no state.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FitReport {
    /// How it trained.
    pub settings: FitSettings,
    /// Training episodes and steps.
    pub train_episodes: usize,
    /// Training steps.
    pub train_steps: usize,
    /// Held-out episodes.
    pub held_out_episodes: usize,
    /// Held-out steps.
    pub held_out_steps: usize,
    /// The training labels' mean, predicted everywhere: on the training steps (their
    /// variance) and on the held-out ones.
    pub mean_label_train: DimErrors,
    /// See `mean_label_train`.
    pub mean_label_held_out: DimErrors,
    /// Each training phase's mean label, predicted on the held-out steps of that phase (the
    /// training set's overall mean where a phase is missing from it).
    pub phase_mean_held_out: DimErrors,
    /// The previous label, on the held-out episodes.
    pub copycat_held_out: DimErrors,
    /// A fresh teacher's label, on the held-out steps in Approach (NaN without any): what a
    /// student that knew the true state exactly but not the teacher's history could score.
    pub fresh_teacher_held_out_approach: DimErrors,
    /// Errors along the fit.
    pub curve: Vec<FitPoint>,
}

fn errors_of(set: &LabelSet, rows: &[usize], predict: impl Fn(usize) -> [f32; 4]) -> DimErrors {
    let mut sums = [0.0f64; 4];
    for &i in rows {
        let p = predict(i);
        for (d, (p, l)) in p.iter().zip(set.label(i)).enumerate() {
            sums[d] += (*p as f64 - *l as f64).powi(2);
        }
    }
    DimErrors::from_sums(sums, rows.len())
}

/// [`errors_of`] for predictions made in the order of `rows`.
fn errors_of_predictions(set: &LabelSet, rows: &[usize], predictions: &[[f32; 4]]) -> DimErrors {
    let mut sums = [0.0f64; 4];
    for (&i, p) in rows.iter().zip(predictions) {
        for (d, (p, l)) in p.iter().zip(set.label(i)).enumerate() {
            sums[d] += (*p as f64 - *l as f64).powi(2);
        }
    }
    DimErrors::from_sums(sums, rows.len())
}

fn spaced(range: std::ops::Range<usize>, cap: usize) -> Vec<usize> {
    let n = range.len();
    if n <= cap {
        return range.collect();
    }
    (0..cap).map(|k| range.start + k * n / cap).collect()
}

/// The network's mean actions on `rows` of `set`, in chunks (conv1's patches of a few hundred
/// samples at a time).
fn predict_rows(
    net: &Network,
    norm: &RunningNorm,
    set: &LabelSet,
    rows: &[usize],
) -> Vec<[f32; 4]> {
    let (pl, rl) = (set.pixels.len() / set.len(), set.proprio.len() / set.len());
    let mut out = Vec::with_capacity(rows.len());
    for chunk in rows.chunks(256) {
        let mut px = Vec::with_capacity(chunk.len() * pl);
        let mut pr = Vec::with_capacity(chunk.len() * rl);
        for &i in chunk {
            px.extend_from_slice(&set.pixels[i * pl..(i + 1) * pl]);
            pr.extend_from_slice(&set.proprio[i * rl..(i + 1) * rl]);
        }
        let f = net.forward(&px, &norm.normalize(&pr), chunk.len());
        out.extend(f.mean.chunks(4).map(|m| [m[0], m[1], m[2], m[3]]));
    }
    out
}

/// Trains `net` (a copy) to predict `set`'s labels from its inputs by the squared error
/// ([`learn::imitate`] with [`ImitationLoss::MeanSquaredError`] under RMSprop, the
/// proprioception normalised by the frozen `norm`), on all episodes but the last
/// `held_out_episodes`, and scores it on both splits along the way. A training error that
/// falls well below the labels' variance says the labels are a function of what the network
/// sees and the network can represent it; a held-out error that follows says that many
/// episodes are enough to generalise. `progress` sees every point as it is scored.
pub fn fit_labels(
    net: &Network,
    norm: &RunningNorm,
    config: &TrainConfig,
    set: &LabelSet,
    settings: FitSettings,
    mut progress: impl FnMut(&FitPoint),
) -> Result<FitReport, String> {
    let episodes = set.episode_starts.len();
    if settings.held_out_episodes == 0 || settings.held_out_episodes >= episodes {
        return Err(format!(
            "held-out episodes must be between 1 and {} (the set has {episodes}), got {}",
            episodes.saturating_sub(1),
            settings.held_out_episodes
        ));
    }
    if settings.batch == 0 || settings.eval_every == 0 || settings.eval_cap == 0 {
        return Err("batch, eval_every and eval_cap must be at least 1".into());
    }
    let split = set.episode_starts[episodes - settings.held_out_episodes];
    let (train, held) = (0..split, split..set.len());
    let train_rows = spaced(train.clone(), settings.eval_cap);
    let held_rows = spaced(held.clone(), settings.eval_cap);
    // Baselines from the training labels.
    let n_train = train.len() as f64;
    let mut mean = [0.0f64; 4];
    let mut phase_sum = vec![([0.0f64; 4], 0usize); PHASE_ORDER.len()];
    for i in train.clone() {
        let p = phase_index(set.phases[i]);
        for (d, l) in set.label(i).iter().enumerate() {
            mean[d] += *l as f64 / n_train;
            phase_sum[p].0[d] += *l as f64;
        }
        phase_sum[p].1 += 1;
    }
    let mean = mean.map(|v| v as f32);
    let phase_mean: Vec<[f32; 4]> = phase_sum
        .iter()
        .map(|(s, n)| {
            if *n == 0 {
                mean
            } else {
                s.map(|v| (v / *n as f64) as f32)
            }
        })
        .collect();
    let held_all: Vec<usize> = held.clone().collect();
    let first_of_episode: std::collections::HashSet<usize> =
        set.episode_starts.iter().copied().collect();
    let copycat = |i: usize| {
        if first_of_episode.contains(&i) {
            [0.0; 4]
        } else {
            let l = set.label(i - 1);
            [l[0], l[1], l[2], l[3]]
        }
    };
    let mut config = config.clone();
    config.dagger_imitation_loss = ImitationLoss::MeanSquaredError;
    let mut net = net.clone();
    let shapes: Vec<(String, usize)> = net
        .params()
        .into_iter()
        .map(|(n, p)| (n, p.len()))
        .collect();
    let mut opt = Rmsprop::new(
        RmspropConfig {
            lr: settings.lr,
            ..Default::default()
        },
        &shapes,
    );
    let score = |net: &Network, step: usize| {
        let tp = predict_rows(net, norm, set, &train_rows);
        let hp = predict_rows(net, norm, set, &held_rows);
        FitPoint {
            step,
            train: errors_of_predictions(set, &train_rows, &tp),
            held_out: errors_of_predictions(set, &held_rows, &hp),
        }
    };
    let mut curve = vec![score(&net, 0)];
    progress(&curve[0]);
    let (pl, rl) = (set.pixels.len() / set.len(), set.proprio.len() / set.len());
    let mut rng = Rng::new(settings.seed);
    for step in 1..=settings.steps {
        let (mut px, mut pr, mut lb) = (Vec::new(), Vec::new(), Vec::new());
        for _ in 0..settings.batch {
            let i = rng.below(split as u64) as usize;
            px.extend_from_slice(&set.pixels[i * pl..(i + 1) * pl]);
            pr.extend_from_slice(&set.proprio[i * rl..(i + 1) * rl]);
            lb.extend_from_slice(set.label(i));
        }
        learn::imitate(
            &mut net,
            &mut opt,
            &config,
            &px,
            &norm.normalize(&pr),
            &[],
            &lb,
            &[],
            1.0,
            settings.batch,
        );
        if step % settings.eval_every == 0 || step == settings.steps {
            curve.push(score(&net, step));
            progress(&curve[curve.len() - 1]);
        }
    }
    Ok(FitReport {
        settings,
        train_episodes: episodes - settings.held_out_episodes,
        train_steps: train.len(),
        held_out_episodes: settings.held_out_episodes,
        held_out_steps: held.len(),
        mean_label_train: errors_of(set, &train.clone().collect::<Vec<_>>(), |_| mean),
        mean_label_held_out: errors_of(set, &held_all, |_| mean),
        phase_mean_held_out: errors_of(set, &held_all, |i| phase_mean[phase_index(set.phases[i])]),
        copycat_held_out: errors_of(set, &held_all, copycat),
        fresh_teacher_held_out_approach: {
            let rows: Vec<usize> = held_all
                .iter()
                .copied()
                .filter(|&i| set.phases[i] == Phase::Approach)
                .collect();
            let e = errors_of(set, &rows, |i| {
                let f = &set.fresh_labels[4 * i..4 * i + 4];
                [f[0], f[1], f[2], f[3]]
            });
            if rows.is_empty() {
                DimErrors::from_sums([f64::NAN; 4], 1)
            } else {
                e
            }
        },
        curve,
    })
}

/// The fit as a table of the torques' errors.
pub fn fit_text(r: &FitReport) -> String {
    let mut s = format!(
        "fit on {} episodes ({} steps), held out {} ({} steps); batch {}, lr {}\n\
         baselines on the torques: training labels' mean {:.4} (train) / {:.4} (held out), \
         phase mean {:.4}, copycat {:.4} (held out); a fresh teacher {:.4} (held out, Approach)\n{:>7} {:>9} {:>9}\n",
        r.train_episodes,
        r.train_steps,
        r.held_out_episodes,
        r.held_out_steps,
        r.settings.batch,
        r.settings.lr,
        r.mean_label_train.torques,
        r.mean_label_held_out.torques,
        r.phase_mean_held_out.torques,
        r.copycat_held_out.torques,
        r.fresh_teacher_held_out_approach.torques,
        "step",
        "train",
        "held out"
    );
    for p in &r.curve {
        s.push_str(&format!(
            "{:>7} {:>9.4} {:>9.4}\n",
            p.step, p.train.torques, p.held_out.torques
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn step(phase: Phase, label: [f32; 4], mean: [f32; 4]) -> LabelledStep {
        LabelledStep {
            phase,
            label,
            mean,
            fresh: label,
            joints: [0.0; 3],
        }
    }

    #[test]
    fn the_three_predictors_are_scored_per_phase_and_dimension() {
        let ep = vec![
            step(Phase::Approach, [1.0, 0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 1.0]),
            step(Phase::Approach, [0.0, 0.0, 0.0, 1.0], [1.0, 0.0, 0.0, -1.0]),
            step(Phase::Close, [0.5, 0.5, 0.5, -1.0], [0.5, 0.5, 0.5, -1.0]),
        ];
        let r = summarise(Steer::Teacher, &[ep]);
        assert_eq!(r.episodes, 1);
        assert_eq!(r.phases.len(), 2);
        let (a, c) = (&r.phases[0], &r.phases[1]);
        assert_eq!((a.phase.as_str(), a.steps), ("Approach", 2));
        assert_eq!((c.phase.as_str(), c.steps), ("Close", 1));
        // Student: wrong by 1 on j1 and by 2 on the gripper at Approach's second step.
        assert_eq!(a.student.per_dim, [0.5, 0.0, 0.0, 2.0]);
        assert!((a.student.torques - 0.5 / 3.0).abs() < 1e-12);
        assert_eq!(c.student.per_dim, [0.0; 4]);
        // Copycat: previous labels 0 (the filter's start) then [1, 0, 0, 1].
        assert_eq!(a.copycat.per_dim, [1.0, 0.0, 0.0, 0.5]);
        assert_eq!(c.copycat.per_dim, [0.25, 0.25, 0.25, 4.0]);
        // Phase mean: Approach's j1 mean is 0.5, each step off by 0.5; one-step phases exact.
        assert_eq!(a.phase_mean.per_dim, [0.25, 0.0, 0.0, 0.0]);
        assert_eq!(c.phase_mean.per_dim, [0.0; 4]);
        // All steps: the sums over phases, over 3 steps.
        assert_eq!(r.all.steps, 3);
        assert!((r.all.student.per_dim[3] - 4.0 / 3.0).abs() < 1e-12);
        assert!((r.all.phase_mean.per_dim[0] - 0.5 / 3.0).abs() < 1e-12);
        assert!((a.share - 2.0 / 3.0).abs() < 1e-12);
        // The helper's fresh label is the label itself.
        assert_eq!(r.all.fresh_teacher.per_dim, [0.0; 4]);
        // All three steps fall in the first span of time; its mean label is every step's.
        assert_eq!(r.by_time.len(), 1);
        let t = &r.by_time[0];
        assert_eq!((t.from, t.to, t.steps), (0, 10, 3));
        assert!((t.student.per_dim[3] - 4.0 / 3.0).abs() < 1e-12);
        // j1's labels 1, 0, 0.5 about their mean 0.5; the gripper's 1, 1, −1 about 1/3.
        assert!((t.span_mean.per_dim[0] - 0.5 / 3.0).abs() < 1e-12);
        assert!(
            (t.span_mean.per_dim[3]
                - (2.0 * (2.0f64 / 3.0).powi(2) + (4.0f64 / 3.0).powi(2)) / 3.0)
                .abs()
                < 1e-9
        );
        assert_eq!(t.joints_moved_rad, 0.0);
    }

    #[test]
    fn with_the_teacher_steering_the_labels_are_the_experts_own_episode() {
        use corvid_env::expert::run_controller;
        use corvid_env::ToolKind;
        use corvid_rl::network::NetConfig;
        let net = Network::new(NetConfig::default(), 3);
        let norm = RunningNorm::new(corvid_rl::network::PROPRIO_IN);
        let teacher = TeacherSpec {
            expert: Expert::new().with_gain_scale(0.3),
            label_smoothing: 1.0,
        };
        let tool = ToolChoice::Fixed(ToolKind::T);
        let steps = labelled_episode(
            &net,
            &norm,
            &teacher,
            tool.clone(),
            5,
            &StartSettings::V0,
            Steer::Teacher,
            ActionMode::Mean,
        )
        .unwrap();
        let mut env = Env::new(tool);
        let (result, actions) = run_controller(&mut env, 5, teacher.expert.clone()).unwrap();
        assert_eq!(steps.len(), result.steps as usize);
        let labels: Vec<[f32; 4]> = steps.iter().map(|s| s.label).collect();
        assert_eq!(labels, actions);
        assert_eq!(steps[0].phase, Phase::Approach);
        // At the first state the teacher has no history, so a fresh one agrees with it; later,
        // in other phases, it does not.
        assert_eq!(steps[0].fresh, steps[0].label);
        assert!(steps.iter().any(|s| s.fresh != s.label));
        // The expert moves the arm: more in later spans than in the first.
        let spans = time_errors(std::slice::from_ref(&steps));
        assert!(spans.len() >= 4, "{}", spans.len());
        assert!(spans[0].joints_moved_rad < spans[3].joints_moved_rad);
        assert!(
            steps.iter().any(|s| s.phase == Phase::Sweep),
            "the expert got to the sweep"
        );
        // The student's mean is the network's, finite, and not the label.
        assert!(steps.iter().all(|s| s.mean.iter().all(|v| v.is_finite())));
        assert!(steps.iter().any(|s| s.mean != s.label));
    }

    /// A set of `episodes` × `len` steps with a fixed image and random proprioception whose
    /// labels are `label(proprio)`.
    fn synthetic_set(
        episodes: usize,
        len: usize,
        label: impl Fn(&[f32], &mut Rng) -> [f32; 4],
    ) -> LabelSet {
        use corvid_rl::network::{IMAGE_HW, IN_CHANNELS, PROPRIO_IN};
        const PIXELS_IN: usize = IMAGE_HW.0 * IMAGE_HW.1 * IN_CHANNELS;
        let mut rng = Rng::new(11);
        let mut set = LabelSet::default();
        for e in 0..episodes {
            set.episode_starts.push(e * len);
            for _ in 0..len {
                set.pixels.extend(std::iter::repeat_n(128u8, PIXELS_IN));
                let pr: Vec<f32> = (0..PROPRIO_IN).map(|_| rng.uniform(-1.0, 1.0)).collect();
                let l = label(&pr, &mut rng);
                set.labels.extend(l);
                set.fresh_labels.extend(l);
                set.proprio.extend(pr);
                set.phases.push(Phase::Approach);
            }
        }
        set
    }

    fn fit(set: &LabelSet) -> FitReport {
        use corvid_rl::network::{NetConfig, PROPRIO_IN};
        let net = Network::new(NetConfig::default(), 3);
        let norm = RunningNorm::new(PROPRIO_IN);
        let settings = FitSettings {
            steps: 1500,
            batch: 32,
            eval_every: 500,
            lr: 1e-3,
            held_out_episodes: 2,
            eval_cap: 160,
            seed: 1,
        };
        fit_labels(&net, &norm, &TrainConfig::default(), set, settings, |_| {}).unwrap()
    }

    /// The fit learns labels that are a function of the input (held-out error far under the
    /// labels' variance) and cannot learn labels that are not (i.i.d. noise: the held-out
    /// error stays at the variance), so it tells the two apart.
    #[test]
    fn the_fit_learns_a_function_of_the_input_and_not_noise() {
        let function = synthetic_set(10, 40, |p, _| {
            [0.8 * (2.0 * p[0]).tanh(), -0.6 * p[1], 0.0, 0.0]
        });
        let r = fit(&function);
        let last = r.curve.last().unwrap();
        eprintln!("function: {}", fit_text(&r));
        assert_eq!(
            (r.train_episodes, r.train_steps, r.held_out_steps),
            (8, 320, 80)
        );
        assert_eq!(r.curve.len(), 4);
        assert!(
            last.held_out.torques < 0.35 * r.mean_label_held_out.torques,
            "held out {:.4} against the variance {:.4}",
            last.held_out.torques,
            r.mean_label_held_out.torques
        );
        let noise = synthetic_set(10, 40, |_, rng| {
            [
                rng.uniform(-1.0, 1.0),
                rng.uniform(-1.0, 1.0),
                rng.uniform(-1.0, 1.0),
                0.0,
            ]
        });
        let r = fit(&noise);
        let last = r.curve.last().unwrap();
        eprintln!("noise: {}", fit_text(&r));
        assert!(
            last.held_out.torques > 0.8 * r.mean_label_held_out.torques,
            "held out {:.4} against the variance {:.4}",
            last.held_out.torques,
            r.mean_label_held_out.torques
        );
    }

    #[test]
    fn a_fit_needs_episodes_on_both_sides() {
        let set = synthetic_set(2, 3, |_, _| [0.0; 4]);
        let net = Network::new(corvid_rl::network::NetConfig::default(), 3);
        let norm = RunningNorm::new(corvid_rl::network::PROPRIO_IN);
        let mut settings = FitSettings {
            steps: 1,
            batch: 2,
            eval_every: 1,
            lr: 1e-3,
            held_out_episodes: 2,
            eval_cap: 10,
            seed: 1,
        };
        let err =
            fit_labels(&net, &norm, &TrainConfig::default(), &set, settings, |_| {}).unwrap_err();
        assert!(err.contains("held-out episodes"), "{err}");
        settings.held_out_episodes = 1;
        let r = fit_labels(&net, &norm, &TrainConfig::default(), &set, settings, |_| {}).unwrap();
        assert_eq!((r.train_steps, r.held_out_steps), (3, 3));
    }

    #[test]
    fn a_label_set_keeps_each_episodes_first_steps() {
        use corvid_env::ToolKind;
        use corvid_rl::network::{NetConfig, PROPRIO_IN};
        let net = Network::new(NetConfig::default(), 3);
        let norm = RunningNorm::new(PROPRIO_IN);
        let teacher = TeacherSpec {
            expert: Expert::new().with_gain_scale(0.3),
            label_smoothing: 1.0,
        };
        let tools = [
            ToolChoice::Fixed(ToolKind::T),
            ToolChoice::Fixed(ToolKind::I),
        ];
        let set = collect_label_set(
            &net,
            &norm,
            &teacher,
            &tools,
            3,
            7,
            &StartSettings::V0,
            Steer::Teacher,
            ActionMode::Mean,
            4,
        )
        .unwrap();
        assert_eq!((set.len(), set.episode_starts.clone()), (12, vec![0, 4, 8]));
        assert_eq!(set.pixels.len(), 12 * 4 * 55 * 48 * 3);
        assert_eq!(set.proprio.len(), 12 * PROPRIO_IN);
        // The third episode is the first tool again, from seed 9: its labels are that
        // episode's own first four.
        let whole = labelled_episode(
            &net,
            &norm,
            &teacher,
            tools[0].clone(),
            9,
            &StartSettings::V0,
            Steer::Teacher,
            ActionMode::Mean,
        )
        .unwrap();
        let want: Vec<f32> = whole[..4].iter().flat_map(|s| s.label).collect();
        assert_eq!(&set.labels[32..], &want[..]);
    }

    #[test]
    fn copycat_restarts_at_each_episode() {
        let one = vec![step(Phase::Sweep, [1.0; 4], [1.0; 4])];
        let r = summarise(Steer::Student, &[one.clone(), one]);
        // Each episode's first label is compared with 0, not with the other episode's last.
        assert_eq!(r.all.copycat.per_dim, [1.0; 4]);
        assert_eq!(r.all.student.per_dim, [0.0; 4]);
    }
}
