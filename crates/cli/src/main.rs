//! The `corvid` command: parses arguments, validates them into typed settings, and calls the
//! libraries. It holds no logic of its own beyond wiring and printing. This file holds the
//! argument definitions and the dispatch; each command is a module of its own (`train.rs`,
//! `eval.rs`, `bench.rs`, …) that calls the libraries and prints.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use rayon::prelude::*;
use serde_json::json;

use corvid_env::check::probe_action;
use corvid_env::expert;
use corvid_env::frame_stack::{FrameStack, PAPER_STACK};
use corvid_env::render::Renderer;
use corvid_env::vec_env::VecEnv;
use corvid_env::world::World;
use corvid_env::{check, sampler, video, Env, ToolChoice, ToolKind};

#[derive(Parser)]
#[command(
    name = "corvid",
    version,
    about = "Corvid: emergent tool use in a reaching and dragging task (ReachDrag-v0)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the environment checker (spaces, determinism, varying observations and starts,
    /// render shapes, bad input); exits non-zero on any failure.
    CheckEnv,
    /// Run the scripted expert and print its success rate and episode lengths per tool.
    Expert {
        /// Episodes per tool.
        #[arg(long, default_value_t = 100)]
        episodes: u64,
        #[command(flatten)]
        start: StartArgs,
        /// Tool variant: T, L_left, L_right, I, or all.
        #[arg(long, default_value = "all")]
        tool: String,
        /// Seed of the first episode; episode k uses seed + k.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// The expert with its PD gains scaled by this (DAgger's `dagger_teacher_gain_scale`).
        #[arg(long, default_value_t = 1.0)]
        gain_scale: f32,
        /// The expert following the arm at this tolerance (rad; 0 = off; DAgger's
        /// `dagger_teacher_follows_arm_rad`).
        #[arg(long, default_value_t = 0.0)]
        follows_arm_rad: f32,
        /// I.i.d. Gaussian noise of this standard deviation on the expert's joint commands
        /// (action units; a Gaussian policy's exploration around the expert's actions); 0 = none.
        #[arg(long, default_value_t = 0.0)]
        torque_noise: f32,
        /// I.i.d. Gaussian noise of this standard deviation on the expert's gripper command (±1;
        /// the claws close while it is > 0): what a Gaussian policy whose mean is the expert's,
        /// at the tanh-bounded mean's extreme, does to the grasp; 0 = none.
        #[arg(long, default_value_t = 0.0)]
        claw_noise: f32,
        /// Noiseless, and every step's command, until K steps before the expert's own success,
        /// then --torque-noise and --hold-steps (the reverse curriculum's start at k = K);
        /// episodes the noiseless expert fails are left out.
        #[arg(long, value_name = "K")]
        noise_before_success: Option<u32>,
        /// Take the expert's command every N steps and hold it between (an action repeat of N).
        #[arg(long, default_value_t = 1)]
        hold_steps: u32,
        /// The insertion, from near the pre-grasp point, as a function of the state (a teacher
        /// whose labels a policy can fit; not the shipped expert).
        #[arg(long)]
        stateless_insert: bool,
        /// Print one JSON object instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Render an expert episode as an animated GIF, and optionally a strip of frames with
    /// semi-transparent ghosts of the preceding frames.
    Demo {
        /// Tool variant: T, L_left, L_right or I.
        #[arg(long, default_value = "T")]
        tool: String,
        /// Episode seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Output GIF path.
        #[arg(long)]
        out: PathBuf,
        /// Pixels per observation pixel (8 gives 384×440).
        #[arg(long, default_value_t = 8)]
        scale: u32,
        /// Also write a strip of frames (PNG) here.
        #[arg(long)]
        strip: Option<PathBuf>,
    },
    /// Train the actor-critic (ACKTR by default) with a progress bar; writes the resolved
    /// config and metrics.csv (one row per update) into the run folder.
    Train {
        /// Training config (TOML); the paper's settings by default.
        #[arg(long, default_value = "configs/paper.toml")]
        config: PathBuf,
        /// Run folder.
        #[arg(long, default_value = "runs/paper")]
        run_dir: PathBuf,
        /// Override the number of updates.
        #[arg(long)]
        updates: Option<u64>,
        /// Override the seed.
        #[arg(long)]
        seed: Option<u64>,
        /// Continue the run in --run-dir from its latest checkpoint, with the config saved in
        /// it (--updates may raise the total); the metrics continue exactly.
        #[arg(long)]
        resume: bool,
        /// Write a checkpoint every this many updates (and always at the end).
        #[arg(long, default_value_t = 100)]
        checkpoint_every: u64,
        /// Override the config's `reward_shaping_scale_m` (k_w of the shaping terms, m). With
        /// --resume it changes a running schedule from the checkpoint on (a curriculum); the
        /// change is appended to RUN/config_changes.txt.
        #[arg(long)]
        reward_shaping_scale: Option<f32>,
        /// Override the config's `kfac_lr`. With --resume it changes a running run's K-FAC
        /// learning rate from the checkpoint on (statistics and momentum carry over); the
        /// change is appended to RUN/config_changes.txt.
        #[arg(long)]
        kfac_lr: Option<f32>,
    },
    /// Evaluate a checkpoint (or the scripted expert) on N recorded episodes per tool and print
    /// the paper's Table 1 with 95 % confidence intervals; traces go to OUT/traces.
    Eval {
        /// A checkpoint folder, or a run folder (its latest checkpoint).
        #[arg(long, required_unless_present = "expert", conflicts_with = "expert")]
        checkpoint: Option<PathBuf>,
        /// Evaluate the scripted expert instead.
        #[arg(long)]
        expert: bool,
        /// Episodes per tool (L alternates tip-left and tip-right).
        #[arg(long, default_value_t = 100)]
        episodes: usize,
        /// Tool groups, comma-separated: T, L, I (or L_left, L_right); empty for none.
        #[arg(long, default_value = "T,L,I")]
        tools: String,
        /// Also evaluate on a tool from a description file (TOML; repeatable), e.g. one not
        /// seen in training.
        #[arg(long)]
        tool_file: Vec<PathBuf>,
        /// Network actions: the Gaussian's mean, or samples.
        #[arg(long, default_value = "mean")]
        policy: String,
        /// Seed of episode 0 of each tool; episode k uses seed + k.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output folder (traces/ and eval.json).
        #[arg(long)]
        out: PathBuf,
        /// Print one JSON object instead of the table.
        #[arg(long)]
        json: bool,
        /// Start every episode from an expert handover, as the training aid
        /// `expert_start_probability` does: the scripted expert plays the approach and the
        /// evaluated agent takes over 0 to N steps (drawn per episode) before the expert would
        /// close the claws on the handle. Not the paper's evaluation.
        #[arg(long, value_name = "N", conflicts_with = "handover_before_success")]
        expert_handover: Option<u32>,
        /// Start every episode from the scripted expert's state K steps before its own success
        /// in the same episode (the reverse curriculum's start states at k = K; an episode the
        /// expert fails starts from the reset). Not the paper's evaluation.
        #[arg(long, value_name = "K")]
        handover_before_success: Option<u32>,
        /// A diagnostic, not the paper's evaluation: replace the policy's gripper command by
        /// a simple rule (the scripted expert closes at an aim point on the tool's axis, and
        /// within req1 as a fallback): open unless the pinch is within M metres of the handle
        /// or the claws hold the tool (e.g. 0.03, req1's radius). Measures what the rest of
        /// the policy does when its claws cannot shut early.
        #[arg(long, value_name = "M", conflicts_with = "expert")]
        claws_open_until: Option<f32>,
        /// A diagnostic of a state policy (a teacher), not an evaluation: perturb the scene it
        /// reads as an imperfect perception would — the tool's centre and handle and the object
        /// each shifted by N(0, σ²) per axis, the tool turned by N(0, (σ / 0.1 m)²) rad — once
        /// an episode (a bias), or every step with --state-noise-per-step (a jitter). How well
        /// the teacher does with its scene seen to σ metres bounds what a pixel student with
        /// that perception can do.
        #[arg(long, value_name = "SIGMA", conflicts_with = "expert")]
        state_noise_m: Option<f32>,
        /// With --state-noise-m: draw the error afresh every step.
        #[arg(long, requires = "state_noise_m")]
        state_noise_per_step: bool,
        /// A diagnostic of a state policy (a teacher), not an evaluation: the scene it reads
        /// (the tool's pose, the handle, the object) is what this pixel checkpoint's auxiliary
        /// head sees in the rendered frames, every step; the arm and the speeds stay true. The
        /// teacher steered by a student's perception bounds what that student can do by
        /// copying it.
        #[arg(long, value_name = "PIXEL_CHECKPOINT", conflicts_with_all = ["expert", "state_noise_m"])]
        perceived_by: Option<PathBuf>,
        /// With --perceived-by: the scene parts the perceiver reports, a comma-separated list
        /// of tool (its centre and angle), handle, object; the others stay true. Which of the
        /// perceiver's errors cost the teacher its success.
        /// [default: tool,handle,object]
        #[arg(long, value_name = "PARTS")]
        perceived_parts: Option<String>,
        /// With --perceived-by: where the perceived handle comes from: gap (the arm's pinch
        /// plus the head's handle-minus-pinch offset), absolute (the head's handle position),
        /// or tool_pose (the head's tool pose carrying the handle's true offset in the tool's
        /// frame). [default: gap]
        #[arg(long, value_name = "SOURCE")]
        perceived_handle: Option<String>,
        /// A policy trained through a perceiver (actor_perceived_by) reads the scene through
        /// it here too unless this is given: then it reads the true state.
        #[arg(long, conflicts_with = "perceived_by")]
        true_scene: bool,
        #[command(flatten)]
        start: StartArgs,
    },
    /// Label every episode trace in a folder with behaviours and failure modes (with evidence)
    /// and print the paper's Tables 2–4.
    Analyze {
        /// Folder of trace files (`corvid eval` writes OUT/traces).
        #[arg(long)]
        traces: PathBuf,
        /// Also write the JSON here.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Print one JSON object instead of the tables.
        #[arg(long)]
        json: bool,
    },
    /// Render a trace as an animated GIF and/or a strip of frames with ghosts of the preceding
    /// frames (the paper's figures).
    Render {
        /// The trace file.
        #[arg(long)]
        trace: PathBuf,
        /// Output GIF.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Pixels per observation pixel.
        #[arg(long, default_value_t = 8)]
        scale: u32,
        /// Output strip (PNG).
        #[arg(long, requires = "frames")]
        strip: Option<PathBuf>,
        /// Steps shown in the strip, comma-separated (0 = the reset).
        #[arg(long)]
        frames: Option<String>,
    },
    /// Plot training curves (the paper's Figure 2): reward, episode length and grasp rate
    /// against updates, raw and running average, one column per run.
    Plot {
        /// Run folders (each with metrics.csv).
        #[arg(long, num_args = 1.., required = true)]
        run_dir: Vec<PathBuf>,
        /// Output PNG.
        #[arg(long)]
        out: PathBuf,
        /// Running-average window (rows).
        #[arg(long, default_value_t = 100)]
        window: usize,
    },
    /// Write one self-contained HTML page for a run: training curves, Tables 1–4 and a gallery
    /// of GIFs per behaviour label. Evaluates the run's latest checkpoint first unless the
    /// evaluation folder already holds traces.
    Report {
        /// The run folder.
        #[arg(long)]
        run_dir: PathBuf,
        /// Evaluation folder (traces/); default RUN_DIR/eval.
        #[arg(long)]
        eval_dir: Option<PathBuf>,
        /// Episodes per tool when the report has to evaluate.
        #[arg(long, default_value_t = 20)]
        episodes: usize,
        /// GIFs per label in the gallery.
        #[arg(long, default_value_t = 3)]
        per_label: usize,
        /// Output page; default RUN_DIR/report.html.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Probes of the task's difficulty.
    Probe {
        #[command(subcommand)]
        what: ProbeWhat,
    },
    /// Benchmarks.
    Bench {
        #[command(subcommand)]
        what: BenchWhat,
    },
}

/// An opt-in start-state and gripper variant (`corvid_env::start::StartSettings`); v0's by
/// default.
#[derive(clap::Args, Debug, Clone)]
struct StartArgs {
    /// Start-state variant: the spread of the tool's angle around the radial direction (rad),
    /// so the handle's grasp axis points away from the arm's base; π or more (the default) is
    /// ReachDrag-v0's uniform angle.
    #[arg(long, default_value_t = std::f32::consts::PI)]
    tool_angle_spread: f32,
    /// Start-state variant: the handle's distance from the base, MIN,MAX (m); v0's whole range
    /// (0.16 to 0.31) by default.
    #[arg(long, value_delimiter = ',')]
    handle_radius: Option<Vec<f32>>,
    /// Start-state variant: start the open gripper aligned with the handle's grasp axis, its
    /// pinch point this far behind the handle (m, 0.04 to 0.30); v0's arm starts upright.
    #[arg(long)]
    arm_behind_handle: Option<f32>,
    /// Start-state variant, with --arm-behind-handle: the arm starts this fraction of the way,
    /// joint by joint, from that aligned pose to v0's upright one (0 to 1; 0 by default).
    #[arg(long)]
    arm_upright_blend: Option<f32>,
    /// Gripper variant: the claws' length (m, 0.06 to 0.09; req1's radius is half of it);
    /// v0's 0.06 by default. The pinch point stays 8 cm ahead of the last joint.
    #[arg(long)]
    claw_length: Option<f32>,
    /// Gripper variant: the open claws' distance from the centre line to each inner face
    /// (m, 0.035 to 0.06); v0's 0.035 by default.
    #[arg(long)]
    claw_opening: Option<f32>,
    /// Tool variant: the width of the built-in tools' bars, the handle's included (m, 0.017
    /// to 0.025); v0's 0.025 by default.
    #[arg(long)]
    handle_width: Option<f32>,
    /// Arena variant: metres per observation pixel (0.016 to 0.025); v0's 0.025 by default.
    /// The arm, tools and object keep their sizes: a finer scale shrinks the arena around the
    /// arm and draws it larger. The paper's k_w (the reward's shaping scale) is the arena's
    /// width and follows it.
    #[arg(long)]
    metres_per_pixel: Option<f32>,
}

impl StartArgs {
    fn settings(&self) -> Result<corvid_env::start::StartSettings> {
        let mut s = corvid_env::start::StartSettings::V0;
        s.tool_angle_spread_rad = self.tool_angle_spread;
        if let Some(r) = &self.handle_radius {
            let [lo, hi] = r[..] else {
                bail!("--handle-radius takes MIN,MAX (two numbers), got {r:?}");
            };
            s.handle_radius_m = [lo, hi];
        }
        s.arm_behind_handle_m = self.arm_behind_handle;
        s.claw_length_m = self.claw_length;
        s.claw_max_opening_m = self.claw_opening;
        s.handle_width_m = self.handle_width;
        s.arena_metres_per_pixel = self.metres_per_pixel;
        s.arm_upright_blend = self.arm_upright_blend;
        s.validate().context(
            "--tool-angle-spread / --handle-radius / --arm-behind-handle / --arm-upright-blend / --claw-length / --claw-opening / --handle-width / --metres-per-pixel",
        )?;
        Ok(s)
    }
}

#[derive(Subcommand)]
enum ProbeWhat {
    /// How discoverable the grasp is: the share of episodes in which a simple exploration policy
    /// reaches req1 and req2, and the closest approach of the pinch point to the handle.
    Grasp {
        /// random (i.i.d. N(0, 1)), correlated (a ← 0.95a + 0.3ε), open-claws (correlated, claws
        /// open), held-K (i.i.d. N(0, 1), each action held K steps), stateless-insertion (the SAC
        /// recipes' relabelling label as the policy, everywhere), stateless-approach (the approach's
        /// label: the expert's route planned afresh from each state, then the insertion's), or
        /// network (a checkpoint's
        /// policy, sampled; needs --checkpoint).
        #[arg(long, default_value = "random")]
        policy: String,
        /// Episodes (T, L_left, L_right, I in turn).
        #[arg(long, default_value_t = 200)]
        episodes: usize,
        /// Seed of the first episode (the k-th uses seed + k).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// A checkpoint (or run folder) for --policy network.
        #[arg(long)]
        checkpoint: Option<PathBuf>,
        #[command(flatten)]
        start: StartArgs,
        /// Print JSON (every episode included).
        #[arg(long)]
        json: bool,
    },
    /// Whether the network can fit the teacher's labels at all: labelled episodes (by default
    /// on the student's own states) split by episode, the network trained on the first part
    /// by the squared error and scored on both, beside the labels' variance, the phase mean
    /// and the copycat.
    FitLabels {
        /// A checkpoint folder, or a run folder (its latest checkpoint).
        #[arg(long)]
        checkpoint: PathBuf,
        /// Labelled episodes in all (T, L_left, L_right, I in turn).
        #[arg(long, default_value_t = 24)]
        episodes: usize,
        /// Of them, how many (the last) are held out of training.
        #[arg(long, default_value_t = 6)]
        held_out: usize,
        /// Who executes while the teacher labels: teacher or student.
        #[arg(long, default_value = "student")]
        steer: String,
        /// The student's actions when it steers: its mean, or samples.
        #[arg(long, default_value = "sample")]
        policy: String,
        /// Keep only each episode's first this many steps (0: all): e.g. the states at the
        /// reset pose, where the label depends on where the tool lies.
        #[arg(long, default_value_t = 0)]
        first_steps: usize,
        /// Where the fit starts: the checkpoint's network, or a fresh one of its shape.
        #[arg(long, default_value = "checkpoint")]
        init: String,
        /// Gradient steps.
        #[arg(long, default_value_t = 3000)]
        steps: usize,
        /// Minibatch size.
        #[arg(long, default_value_t = 64)]
        batch: usize,
        /// RMSprop's learning rate (default: the checkpoint's a2c_lr).
        #[arg(long)]
        lr: Option<f32>,
        /// Score both splits every this many steps.
        #[arg(long, default_value_t = 250)]
        eval_every: usize,
        /// Seed of the first episode (the k-th uses seed + k) and of the minibatches.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Whether a fresh policy head can copy a trained state teacher from a pixel checkpoint's
    /// frozen trunk: the trunk's head input computed once per state, the head (the paper's
    /// shape) fitted by Adam to the teacher's labels on the teacher's states (round 0) and then
    /// on its own (each further round, aggregated), scored on held-out teacher episodes and in
    /// closed loop from the reset.
    HeadFit {
        /// The pixel checkpoint whose trunk gives the features (a checkpoint or run folder).
        #[arg(long)]
        checkpoint: PathBuf,
        /// The state teacher (a state policy's checkpoint or run folder).
        #[arg(long)]
        teacher: PathBuf,
        /// Labelled training episodes per round (the checkpoint's workers' tools in turn).
        #[arg(long, default_value_t = 48)]
        episodes: usize,
        /// Teacher-steered episodes held out of the fit.
        #[arg(long, default_value_t = 16)]
        held_out: usize,
        /// Episodes the fitted head steers alone from the reset, each round.
        #[arg(long, default_value_t = 48)]
        closed_loop: usize,
        /// Rounds: 0 on the teacher's states, each further one adds the head's own.
        #[arg(long, default_value_t = 3)]
        rounds: usize,
        /// Adam steps per round.
        #[arg(long, default_value_t = 6000)]
        steps: usize,
        /// Minibatch size.
        #[arg(long, default_value_t = 256)]
        batch: usize,
        /// Adam's learning rate.
        #[arg(long, default_value_t = 1e-3)]
        lr: f32,
        /// The head's hidden width (the paper's: 64).
        #[arg(long, default_value_t = 64)]
        width: usize,
        /// Torque noise of every other teacher episode.
        #[arg(long, default_value_t = 0.5)]
        torque_sd: f32,
        /// What the head reads: trunk (the policy head's own input), aux (the auxiliary
        /// head's scene outputs and the proprioception), state (the true state as the
        /// teacher reads it: the control) or perceived-state (the teacher's state with the
        /// scene as the auxiliary head reports it, as the teacher steered through the
        /// perceiver reads it) or perceived-scene-only (that, with the tool's and the object's
        /// speeds and the tool's kind, which the perceiver does not report, zeroed).
        #[arg(long, default_value = "trunk")]
        input: String,
        /// The teacher labels the state with the scene as the student's auxiliary head
        /// perceives it (the teacher steered through the perceiver), not the true scene.
        #[arg(long)]
        perceived_labels: bool,
        /// Seed of the episodes (the closed loop's k-th uses seed + k) and the minibatches.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Where a cloned or DAgger student's imitation error sits: the checkpoint's policy beside
    /// the teacher its run was trained on (the run's dagger_teacher_* and label smoothing), on
    /// the teacher's states and on the student's own, per action dimension and teacher phase,
    /// with the copycat (previous label) and phase-mean baselines.
    Imitation {
        /// A checkpoint folder, or a run folder (its latest checkpoint).
        #[arg(long)]
        checkpoint: PathBuf,
        /// Episodes per steering mode (T, L_left, L_right, I in turn).
        #[arg(long, default_value_t = 40)]
        episodes: usize,
        /// Who executes, comma-separated: teacher, student.
        #[arg(long, default_value = "teacher,student")]
        steer: String,
        /// The student's actions when it steers: its mean, or samples.
        #[arg(long, default_value = "mean")]
        policy: String,
        /// Seed of the first episode (the k-th uses seed + k).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Subcommand)]
enum BenchWhat {
    /// Training throughput of configs/paper.toml ("exact": K-FAC as the reference computes it)
    /// and configs/fast.toml ("fast"), as shipped: means over the timed updates, each phase's
    /// time and GFLOP/s, the processor and the kernel.
    Train {
        /// Print JSON.
        #[arg(long)]
        json: bool,
        /// Timed updates per variant (after 2 warm-up updates).
        #[arg(long, default_value_t = 24)]
        updates: u64,
    },
    /// The learner's matrix products on their own shapes, in GFLOP/s beside the machine's
    /// measured peak (a 2048³ product through the same kernels), with the processor and kernel.
    Gemm {
        /// Print JSON.
        #[arg(long)]
        json: bool,
        /// Timed repetitions per product; the median is reported.
        #[arg(long, default_value_t = 7)]
        reps: usize,
    },
    /// Environment throughput: full steps (physics, 55×48 render, frame stack).
    Env {
        /// Print JSON.
        #[arg(long)]
        json: bool,
        /// Timed trials; the median is reported.
        #[arg(long, default_value_t = 5)]
        trials: usize,
    },
}

/// `println!` that treats a closed stdout (`corvid … | head`) as the end of output, not a panic.
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        if writeln!(std::io::stdout(), $($arg)*).is_err() {
            std::process::exit(0);
        }
    }};
}

mod analyze;
mod bench;
mod check_env;
mod demo;
mod eval;
mod expert_cmd;
mod plot;
mod probe;
mod render;
mod report;
mod train;

use analyze::*;
use bench::*;
use check_env::*;
use demo::*;
use eval::*;
use expert_cmd::*;
use plot::*;
use probe::*;
use render::*;
use report::*;
use train::*;

pub(crate) fn parse_tools(name: &str) -> Result<Vec<ToolKind>> {
    if name == "all" {
        return Ok(ToolKind::ALL.to_vec());
    }
    Ok(vec![ToolKind::parse(name)?])
}

pub(crate) fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::CheckEnv => cmd_check_env(),
        Command::Expert {
            episodes,
            start,
            tool,
            seed,
            gain_scale,
            follows_arm_rad,
            torque_noise,
            claw_noise,
            noise_before_success,
            hold_steps,
            stateless_insert,
            json,
        } => {
            let controller = ExpertVariant {
                gain_scale,
                follows_arm_rad,
                torque_noise,
                claw_noise,
                noise_before_success,
                hold_steps,
                stateless_insert,
            };
            cmd_expert(episodes, &start.settings()?, &tool, seed, controller, json)
        }
        Command::Demo {
            tool,
            seed,
            out,
            scale,
            strip,
        } => cmd_demo(&tool, seed, &out, scale, strip.as_deref()),
        Command::Train {
            config,
            run_dir,
            updates,
            seed,
            resume,
            checkpoint_every,
            reward_shaping_scale,
            kfac_lr,
        } => cmd_train(
            &config,
            &run_dir,
            corvid_rl::run::Overrides {
                updates,
                seed,
                reward_shaping_scale_m: reward_shaping_scale,
                kfac_lr,
            },
            resume,
            checkpoint_every,
        ),
        Command::Eval {
            checkpoint,
            expert,
            episodes,
            tools,
            tool_file,
            policy,
            seed,
            out,
            json,
            expert_handover,
            handover_before_success,
            claws_open_until,
            state_noise_m,
            state_noise_per_step,
            perceived_by,
            perceived_parts,
            perceived_handle,
            true_scene,
            start,
        } => cmd_eval(
            checkpoint.as_deref(),
            expert,
            episodes,
            &tools,
            &tool_file,
            &policy,
            seed,
            match (expert_handover, handover_before_success) {
                (Some(max_rewind), _) => {
                    Some(corvid_analysis::eval::Handover::BeforeGrasp { max_rewind })
                }
                (None, Some(steps)) => {
                    Some(corvid_analysis::eval::Handover::BeforeSuccess { steps })
                }
                (None, None) => None,
            },
            claws_open_until,
            state_noise_m
                .map(|m| corvid_env::scene_noise::StateNoise::new(m, state_noise_per_step))
                .transpose()
                .map_err(|e| anyhow::anyhow!("--state-noise-m: {e}"))?,
            perceived_by.as_deref(),
            perceived_parts
                .map(|list| corvid_rl::aux_state::ScenePart::parse(&list))
                .transpose()
                .map_err(|e| anyhow::anyhow!("--perceived-parts: {e}"))?,
            perceived_handle
                .map(|name| corvid_rl::aux_state::HandleFrom::parse(&name))
                .transpose()
                .map_err(|e| anyhow::anyhow!("--perceived-handle: {e}"))?,
            true_scene,
            &start.settings()?,
            &out,
            json,
        ),
        Command::Analyze { traces, out, json } => cmd_analyze(&traces, out.as_deref(), json),
        Command::Render {
            trace,
            out,
            scale,
            strip,
            frames,
        } => cmd_render(
            &trace,
            out.as_deref(),
            scale,
            strip.as_deref(),
            frames.as_deref(),
        ),
        Command::Plot {
            run_dir,
            out,
            window,
        } => cmd_plot(&run_dir, &out, window),
        Command::Report {
            run_dir,
            eval_dir,
            episodes,
            per_label,
            out,
        } => cmd_report(
            &run_dir,
            eval_dir.as_deref(),
            episodes,
            per_label,
            out.as_deref(),
        ),
        Command::Bench {
            what: BenchWhat::Env { json, trials },
        } => cmd_bench_env(json, trials),
        Command::Probe {
            what:
                ProbeWhat::Grasp {
                    policy,
                    episodes,
                    seed,
                    checkpoint,
                    start,
                    json,
                },
        } => cmd_probe_grasp(
            &policy,
            episodes,
            seed,
            checkpoint.as_deref(),
            &start.settings()?,
            json,
        ),
        Command::Probe {
            what:
                ProbeWhat::HeadFit {
                    checkpoint,
                    teacher,
                    episodes,
                    held_out,
                    closed_loop,
                    rounds,
                    steps,
                    batch,
                    lr,
                    width,
                    torque_sd,
                    input,
                    perceived_labels,
                    seed,
                    json,
                },
        } => cmd_probe_head_fit(
            &checkpoint,
            &teacher,
            corvid_rl::head_fit::HeadFitSettings {
                episodes,
                held_out,
                closed_loop,
                rounds,
                steps,
                batch,
                lr,
                width,
                torque_sd,
                seed,
                input: corvid_rl::head_fit::HeadInput::parse(&input)
                    .map_err(|e| anyhow::anyhow!("--input: {e}"))?,
                perceived_labels,
            },
            json,
        ),
        Command::Probe {
            what:
                ProbeWhat::Imitation {
                    checkpoint,
                    episodes,
                    steer,
                    policy,
                    seed,
                    json,
                },
        } => cmd_probe_imitation(&checkpoint, episodes, &steer, &policy, seed, json),
        Command::Probe {
            what:
                ProbeWhat::FitLabels {
                    checkpoint,
                    episodes,
                    held_out,
                    steer,
                    policy,
                    first_steps,
                    init,
                    steps,
                    batch,
                    lr,
                    eval_every,
                    seed,
                    json,
                },
        } => cmd_probe_fit_labels(
            &checkpoint,
            FitArgs {
                episodes,
                held_out,
                steer,
                policy,
                first_steps,
                init,
                steps,
                batch,
                lr,
                eval_every,
                seed,
            },
            json,
        ),
        Command::Bench {
            what: BenchWhat::Gemm { json, reps },
        } => cmd_bench_gemm(json, reps),
        Command::Bench {
            what: BenchWhat::Train { json, updates },
        } => cmd_bench_train(json, updates),
    }
}

/// Keeps freed memory in the process for reuse. An update allocates and frees tens of MB of
/// buffers (forward passes, patch matrices, factor tiles); with glibc's defaults blocks above
/// its dynamic mmap threshold go back to the kernel when freed and come back as fresh zeroed
/// pages, ≈ 1.5 M page faults in a `corvid bench train` run (perf stat; 140 k with this).
/// The cost is that the process keeps its peak heap. Changes no result.
fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes malloc's tunables; called before any thread starts.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
    }
}

fn main() -> ExitCode {
    keep_freed_memory();
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            // --help and --version print in full; a bad argument gets clap's message.
            let _ = e.print();
            return if e.use_stderr() {
                ExitCode::from(2)
            } else {
                ExitCode::SUCCESS
            };
        }
    };
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
