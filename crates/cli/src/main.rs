//! The `corvid` command: parses arguments, validates them into typed settings, and calls the
//! libraries. It holds no logic of its own beyond wiring and printing.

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
        /// Tool variant: T, L_left, L_right, I, or all.
        #[arg(long, default_value = "all")]
        tool: String,
        /// Seed of the first episode; episode k uses seed + k.
        #[arg(long, default_value_t = 0)]
        seed: u64,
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
        #[arg(long, value_name = "N")]
        expert_handover: Option<u32>,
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
    /// Benchmarks.
    Bench {
        #[command(subcommand)]
        what: BenchWhat,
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

fn parse_tools(name: &str) -> Result<Vec<ToolKind>> {
    if name == "all" {
        return Ok(ToolKind::ALL.to_vec());
    }
    Ok(vec![ToolKind::parse(name)?])
}

fn median(mut v: Vec<f64>) -> f64 {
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

fn cmd_check_env() -> Result<()> {
    let results = check::check_env();
    let mut failed = 0;
    for r in &results {
        say!(
            "{} {:32} {}",
            if r.passed { "PASS" } else { "FAIL" },
            r.name,
            r.detail
        );
        failed += (!r.passed) as usize;
    }
    if failed > 0 {
        bail!("{failed} of {} environment checks failed", results.len());
    }
    say!("all {} environment checks passed", results.len());
    Ok(())
}

fn cmd_expert(episodes: u64, tool: &str, seed: u64, as_json: bool) -> Result<()> {
    if episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let tools = parse_tools(tool)?;
    let mut report = serde_json::Map::new();
    for kind in tools {
        let results: Vec<expert::EpisodeResult> = (0..episodes)
            .into_par_iter()
            .map(|k| {
                let mut env = Env::new(ToolChoice::Fixed(kind));
                expert::run_episode(&mut env, seed + k, false)
            })
            .collect::<Result<_, _>>()?;
        let n = results.len() as f64;
        let successes = results.iter().filter(|r| r.success).count() as f64;
        let steps: Vec<f64> = results.iter().map(|r| r.steps as f64).collect();
        let stats = json!({
            "success_rate": successes / n,
            "mean_steps": steps.iter().sum::<f64>() / n,
            "median_steps": median(steps.clone()),
            "mean_reward": results.iter().map(|r| r.reward as f64).sum::<f64>() / n,
        });
        if !as_json {
            say!(
                "{:8} success {:5.1} %  mean steps {:6.1}  median steps {:5.1}  mean reward {:7.1}",
                kind.name(),
                100.0 * stats["success_rate"].as_f64().unwrap_or(0.0),
                stats["mean_steps"].as_f64().unwrap_or(0.0),
                stats["median_steps"].as_f64().unwrap_or(0.0),
                stats["mean_reward"].as_f64().unwrap_or(0.0),
            );
        }
        report.insert(kind.name().to_string(), stats);
    }
    if as_json {
        say!(
            "{}",
            json!({"episodes_per_tool": episodes, "tools": report})
        );
    }
    Ok(())
}

fn cmd_demo(tool: &str, seed: u64, out: &Path, scale: u32, strip: Option<&Path>) -> Result<()> {
    if !(1..=16).contains(&scale) {
        bail!("--scale must be between 1 and 16, got {scale}");
    }
    let kind = ToolKind::parse(tool)?;
    let mut env = Env::new(ToolChoice::Fixed(kind));
    let result = expert::run_episode(&mut env, seed, true)?;
    let trace = env.trace().context("the episode was recorded")?.clone();
    let states = trace.states();
    let mut renderer = Renderer::new(scale);
    let (w, h) = (renderer.width(), renderer.height());
    // Every second step at 2/100 s per frame: real time.
    let frames: Vec<Vec<u8>> = states
        .iter()
        .step_by(2)
        .map(|s| renderer.render(&trace.tool_shape, s))
        .collect();
    video::write_gif(out, &frames, w, h, 2)?;
    say!(
        "{}: {} steps, {}, reward {:.1} -> {}",
        kind.name(),
        result.steps,
        if result.success { "success" } else { "failure" },
        result.reward,
        out.display()
    );
    if let Some(path) = strip {
        let n = 6;
        let last = states.len() - 1;
        let panels: Vec<Vec<u8>> = (0..n)
            .map(|k| {
                let i = k * last / (n - 1);
                let ghosts: Vec<_> = (1..=3)
                    .rev()
                    .filter_map(|g| i.checked_sub(g * 6))
                    .map(|j| states[j])
                    .collect();
                renderer.render_with_ghosts(&trace.tool_shape, &ghosts, &states[i])
            })
            .collect();
        let (img, total_w) = video::strip(&panels, w, h, 4);
        video::write_png(path, &img, total_w, h)?;
        say!("strip of {n} frames -> {}", path.display());
    }
    Ok(())
}

fn cmd_bench_env(as_json: bool, trials: usize) -> Result<()> {
    let trials = trials.max(1);
    // Full single-thread steps: physics, the 55×48 render and the frame stack.
    let steps = 3000;
    let mut single = Vec::new();
    for trial in 0..trials {
        let mut env = Env::new(ToolChoice::Random);
        let mut stack = FrameStack::new(PAPER_STACK);
        let (obs, _) = env.reset(Some(trial as u64), None)?;
        stack.reset(&obs);
        let t0 = Instant::now();
        for t in 0..steps {
            let s = env.step(&probe_action(t))?;
            stack.push(&s.obs);
            if s.terminated || s.truncated {
                let (obs, _) = env.reset(None, None)?;
                stack.reset(&obs);
            }
        }
        single.push(steps as f64 / t0.elapsed().as_secs_f64());
    }
    // Physics alone.
    let shape = ToolKind::T.shape();
    let mut rng = corvid_env::rng::Rng::new(1);
    let placement = sampler::sample(&mut rng, &shape).context("a T placement")?;
    let mut physics = Vec::new();
    for _ in 0..trials {
        let mut world = World::new(&shape, &placement);
        let t0 = Instant::now();
        for t in 0..steps {
            let a = probe_action(t);
            world.step([a[0] * 0.5, a[1] * 0.5, a[2] * 0.3], a[3] > 0.0);
        }
        physics.push(t0.elapsed().as_secs_f64() * 1e6 / steps as f64);
    }
    // Rendering alone.
    let world = World::new(&shape, &placement);
    let state = world.body_state();
    let mut renderer = Renderer::new(1);
    let mut buf = vec![0u8; corvid_env::env::PIXELS_LEN];
    let mut render = Vec::new();
    for _ in 0..trials {
        let t0 = Instant::now();
        for _ in 0..steps {
            renderer.render_into(&shape, &state, &mut buf);
        }
        render.push(t0.elapsed().as_secs_f64() * 1e6 / steps as f64);
    }
    // 12 environments on all cores.
    let mut vec_rates = Vec::new();
    let vec_steps = 300;
    for trial in 0..trials {
        let tools = ToolKind::ALL
            .iter()
            .flat_map(|k| [*k; 3])
            .map(ToolChoice::Fixed)
            .collect();
        let mut venv = VecEnv::new(tools, PAPER_STACK);
        venv.reset(trial as u64 * 100)?;
        let t0 = Instant::now();
        for t in 0..vec_steps {
            let actions: Vec<[f32; 4]> = (0..venv.len()).map(|i| probe_action(t + 7 * i)).collect();
            venv.step(&actions)?;
        }
        vec_rates.push((vec_steps * venv.len()) as f64 / t0.elapsed().as_secs_f64());
    }
    let report = json!({
        "single_thread_steps_per_s": median(single),
        "vec_steps_per_s": median(vec_rates),
        "physics_us_per_step": median(physics),
        "render_us_per_frame": median(render),
        "trials": trials,
        "threads": rayon::current_num_threads(),
    });
    if as_json {
        say!("{report}");
    } else {
        say!("{}", serde_json::to_string_pretty(&report)?);
    }
    Ok(())
}

fn cmd_train(
    config: &Path,
    run_dir: &Path,
    overrides: corvid_rl::run::Overrides,
    resume: bool,
    checkpoint_every: u64,
) -> Result<()> {
    use corvid_rl::run::{load_config, Run};
    use corvid_rl::trainer::Metrics;
    let mut run = if resume {
        let run = Run::resume(run_dir, overrides, checkpoint_every)?;
        if let Some(k) = overrides.reward_shaping_scale_m {
            say!(
                "update {}: reward_shaping_scale_m -> {k} (logged in {})",
                run.updates_done(),
                run_dir.join("config_changes.txt").display()
            );
        }
        say!(
            "resuming {} at update {}",
            corvid_rl::checkpoint::latest(run_dir)?.display(),
            run.updates_done()
        );
        run
    } else {
        Run::create(run_dir, load_config(config)?, overrides, checkpoint_every)?
    };
    let total = run.trainer.config.updates;
    let bar = indicatif::ProgressBar::new(total);
    bar.set_position(run.updates_done().min(total));
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:30} {pos}/{len} updates {elapsed_precise} eta {eta} {msg}",
        )
        .expect("the template is valid"), // a constant
    );
    let mut recent: std::collections::VecDeque<Metrics> = std::collections::VecDeque::new();
    while !run.is_done() {
        let m = run.step()?;
        recent.push_back(m);
        if recent.len() > 50 {
            recent.pop_front();
        }
        let avg = |f: &dyn Fn(&Metrics) -> f32| {
            let v: Vec<f32> = recent.iter().map(f).filter(|x| x.is_finite()).collect();
            if v.is_empty() {
                f32::NAN
            } else {
                v.iter().sum::<f32>() / v.len() as f32
            }
        };
        bar.set_message(format!(
            "{:.0} steps/s reward {:.1} length {:.0} grasp {:.2} success T {:.2} L {:.2} I {:.2}",
            avg(&|m| m.env_steps_per_s),
            avg(&|m| m.mean_episode_reward),
            avg(&|m| m.mean_episode_length),
            avg(&|m| m.grasp_rate),
            avg(&|m| m.success_rate_t),
            avg(&|m| m.success_rate_l),
            avg(&|m| m.success_rate_i),
        ));
        bar.inc(1);
    }
    bar.finish();
    run.flush()?;
    say!(
        "wrote {} ({} updates), TensorBoard events in {}, checkpoints in {}",
        run_dir.join("metrics.csv").display(),
        run.updates_done(),
        run_dir.join("tb").display(),
        run_dir.join("checkpoints").display()
    );
    Ok(())
}

/// A checkpoint folder from a path that is one, or a run folder holding checkpoints.
fn resolve_checkpoint(path: &Path) -> Result<PathBuf> {
    if path.join("state.json").exists() {
        return Ok(path.to_path_buf());
    }
    if path.join("checkpoints").exists() {
        return Ok(corvid_rl::checkpoint::latest(path)?);
    }
    bail!(
        "{}: neither a checkpoint folder (state.json) nor a run folder (checkpoints/)",
        path.display()
    )
}

#[allow(clippy::too_many_arguments)]
fn cmd_eval(
    checkpoint: Option<&Path>,
    use_expert: bool,
    episodes: usize,
    tools: &str,
    tool_files: &[PathBuf],
    policy: &str,
    seed: u64,
    expert_handover: Option<u32>,
    out: &Path,
    as_json: bool,
) -> Result<()> {
    use corvid_analysis::eval::{self, ActionMode, Agent, ToolGroup};
    if expert_handover.is_some() && use_expert {
        bail!("--expert-handover evaluates a checkpoint from the expert's states, not the expert");
    }
    if episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let mode = match policy {
        "mean" => ActionMode::Mean,
        "sample" => ActionMode::Sample,
        other => bail!("--policy must be mean or sample, got {other:?}"),
    };
    let mut groups = Vec::new();
    for t in tools.split(',').map(str::trim).filter(|t| !t.is_empty()) {
        groups.push(ToolGroup::builtin(t, episodes).map_err(|e| anyhow::anyhow!("--tools: {e}"))?);
    }
    for f in tool_files {
        let text =
            std::fs::read_to_string(f).with_context(|| format!("reading {}", f.display()))?;
        let shape = corvid_env::ToolShape::from_toml(&text)
            .map_err(|e| anyhow::anyhow!("{}: {e}", f.display()))?;
        groups.push(ToolGroup::custom(shape, episodes));
    }
    if groups.is_empty() {
        bail!("no tools to evaluate: give --tools or --tool-file");
    }
    let loaded;
    let (agent, source) = if use_expert {
        (Agent::Expert, "expert".to_string())
    } else {
        let dir = resolve_checkpoint(checkpoint.context("--checkpoint or --expert is needed")?)?;
        loaded = corvid_rl::checkpoint::load_policy(&dir)?;
        (
            Agent::Network {
                net: &loaded.1,
                norm: &loaded.2,
                mode,
            },
            dir.display().to_string(),
        )
    };
    let t0 = Instant::now();
    let eps = eval::evaluate_from(&agent, &groups, seed, expert_handover)?;
    eval::save_traces(&eps, &out.join("traces"))?;
    let table = eval::table1(&eps);
    let handed_over = eps.iter().filter(|e| e.expert_steps > 0).count();
    let report = json!({
        "agent": source,
        "policy": if use_expert { "expert" } else { policy },
        "seed": seed,
        "expert_handover_max_rewind": expert_handover,
        "episodes_handed_over": handed_over,
        "tools": table,
    });
    std::fs::write(
        out.join("eval.json"),
        serde_json::to_string_pretty(&report)?,
    )?;
    if as_json {
        say!("{report}");
    } else {
        say!(
            "Table 1 — {source} ({policy} actions, seeds {seed}…)",
            policy = if use_expert { "expert" } else { policy }
        );
        say!("{}", eval::table1_text(&table));
        say!(
            "{} episodes in {:.1} s; traces in {}, summary in {}",
            eps.len(),
            t0.elapsed().as_secs_f64(),
            out.join("traces").display(),
            out.join("eval.json").display()
        );
    }
    Ok(())
}

fn cmd_analyze(traces: &Path, out: Option<&Path>, as_json: bool) -> Result<()> {
    use corvid_analysis::{behaviour, tables};
    // `corvid eval --out DIR` writes DIR/eval.json and DIR/traces/: take the eval folder too.
    let sub = traces.join("traces");
    let traces = if sub.is_dir() { sub.as_path() } else { traces };
    let mut files: Vec<PathBuf> = Vec::new();
    let mut listed: Vec<PathBuf> = std::fs::read_dir(traces)
        .with_context(|| format!("reading {}", traces.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    listed.sort();
    for f in listed {
        // JSON that is not a trace (an eval.json, an analysis) is skipped with a notice; a file
        // that claims to be a trace, or is not JSON at all, must load or the command fails.
        let text =
            std::fs::read_to_string(&f).with_context(|| format!("reading {}", f.display()))?;
        let is_trace = match serde_json::from_str::<serde_json::Value>(&text) {
            Ok(v) => {
                v.get("format").and_then(|x| x.as_str()) == Some(corvid_env::trace::TRACE_FORMAT)
            }
            Err(_) => true,
        };
        if is_trace {
            files.push(f);
        } else {
            eprintln!("skipping {}: not an episode trace", f.display());
        }
    }
    if files.is_empty() {
        bail!("{}: no trace files (*.json)", traces.display());
    }
    let labelled: Vec<behaviour::EpisodeLabels> = files
        .par_iter()
        .map(|f| {
            let trace = corvid_env::trace::Trace::load(f)?;
            let name = f.file_name().and_then(|n| n.to_str()).unwrap_or("?");
            Ok(behaviour::label(&trace, name))
        })
        .collect::<Result<_>>()?;
    let t = tables::tables(&labelled);
    let report = json!({"episodes": labelled, "tables": t});
    if let Some(path) = out {
        std::fs::write(path, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if as_json {
        say!("{report}");
    } else {
        say!("{}", tables::tables_text(&t));
        let mut counts = std::collections::BTreeMap::new();
        for e in &labelled {
            for l in &e.labels {
                *counts.entry(l.label).or_insert(0usize) += 1;
            }
        }
        say!("labels over {} episodes: {counts:?}", labelled.len());
    }
    Ok(())
}

fn cmd_render(
    trace: &Path,
    out: Option<&Path>,
    scale: u32,
    strip: Option<&Path>,
    frames: Option<&str>,
) -> Result<()> {
    use corvid_analysis::pictures;
    if !(1..=16).contains(&scale) {
        bail!("--scale must be between 1 and 16, got {scale}");
    }
    if out.is_none() && strip.is_none() {
        bail!("nothing to do: give --out X.gif and/or --strip X.png --frames …");
    }
    let t = corvid_env::trace::Trace::load(trace)?;
    if let Some(path) = out {
        pictures::gif(&t, scale, path)?;
        say!("{} steps -> {}", t.steps.len(), path.display());
    }
    if let Some(path) = strip {
        let steps: Vec<usize> = frames
            .unwrap_or_default()
            .split(',')
            .map(|f| {
                f.trim()
                    .parse::<usize>()
                    .map_err(|_| anyhow::anyhow!("--frames: {f:?} is not a step number"))
            })
            .collect::<Result<_>>()?;
        pictures::strip(&t, &steps, scale, path).map_err(|e| anyhow::anyhow!("--frames: {e}"))?;
        say!("strip of {} frames -> {}", steps.len(), path.display());
    }
    Ok(())
}

fn cmd_plot(run_dirs: &[PathBuf], out: &Path, window: usize) -> Result<()> {
    use corvid_analysis::pictures;
    let runs = run_dirs
        .iter()
        .map(|d| pictures::read_metrics(d).map_err(|e| anyhow::anyhow!(e)))
        .collect::<Result<Vec<_>>>()?;
    let png = pictures::figure2(&runs, window.max(1)).map_err(|e| anyhow::anyhow!(e))?;
    std::fs::write(out, png).with_context(|| format!("writing {}", out.display()))?;
    say!("{} run(s) -> {}", runs.len(), out.display());
    Ok(())
}

fn load_traces(dir: &Path) -> Result<Vec<(String, corvid_env::trace::Trace)>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    files.sort();
    files
        .par_iter()
        .map(|f| {
            let name = f
                .file_name()
                .and_then(|n| n.to_str())
                .unwrap_or("?")
                .to_string();
            Ok((name, corvid_env::trace::Trace::load(f)?))
        })
        .collect()
}

fn cmd_report(
    run_dir: &Path,
    eval_dir: Option<&Path>,
    episodes: usize,
    per_label: usize,
    out: Option<&Path>,
) -> Result<()> {
    use corvid_analysis::{behaviour, eval, pictures, report, tables};
    let eval_dir = eval_dir
        .map(Path::to_path_buf)
        .unwrap_or_else(|| run_dir.join("eval"));
    let traces_dir = eval_dir.join("traces");
    if !traces_dir.exists() {
        say!(
            "no traces in {}: evaluating the latest checkpoint ({episodes} episodes per tool)",
            traces_dir.display()
        );
        cmd_eval(
            Some(run_dir),
            false,
            episodes,
            "T,L,I",
            &[],
            "mean",
            0,
            None,
            &eval_dir,
            false,
        )?;
    }
    let traces = load_traces(&traces_dir)?;
    if traces.is_empty() {
        bail!("{}: no trace files", traces_dir.display());
    }
    let eps: Vec<eval::Episode> = traces
        .iter()
        .enumerate()
        .map(|(k, (_, t))| eval::Episode {
            group: behaviour::tool_group(t),
            index: k,
            seed: t.seed.unwrap_or(0),
            trace: t.clone(),
            // The report evaluates from the reset.
            expert_steps: 0,
        })
        .collect();
    let table1 = eval::table1(&eps);
    let labelled: Vec<behaviour::EpisodeLabels> =
        traces.iter().map(|(n, t)| behaviour::label(t, n)).collect();
    let t = tables::tables(&labelled);
    let curves = pictures::read_metrics(run_dir).map_err(|e| anyhow::anyhow!(e))?;
    let figure = pictures::figure2(&[curves], 100).map_err(|e| anyhow::anyhow!(e))?;
    let gif_dir = run_dir.join("report_gifs");
    std::fs::create_dir_all(&gif_dir)?;
    let gallery: Vec<report::GalleryItem> = report::pick_gallery(&labelled, per_label)
        .into_par_iter()
        .map(|(e, l)| {
            let ep = &labelled[e];
            let lab = &ep.labels[l];
            let path = gif_dir.join(format!(
                "{}_{}.gif",
                lab.label,
                ep.trace.trim_end_matches(".json")
            ));
            let (frames, w, h) = pictures::frames(&traces[e].1, 2, 3);
            corvid_env::video::write_gif(&path, &frames, w, h, 3)?;
            Ok(report::GalleryItem {
                label: lab.label.to_string(),
                trace: ep.trace.clone(),
                evidence: lab.evidence.clone(),
                steps: lab.steps,
                success: ep.success,
                gif: std::fs::read(&path)?,
            })
        })
        .collect::<Result<_>>()?;
    let note = format!(
        "Run folder {}; {} evaluated episodes from {}.",
        run_dir.display(),
        eps.len(),
        traces_dir.display()
    );
    let page = report::html(
        "Corvid report",
        &note,
        &figure,
        &table1,
        &labelled,
        &t,
        &gallery,
    );
    let out = out
        .map(Path::to_path_buf)
        .unwrap_or_else(|| run_dir.join("report.html"));
    std::fs::write(&out, page).with_context(|| format!("writing {}", out.display()))?;
    say!("{}", eval::table1_text(&table1));
    say!("{}", tables::tables_text(&t));
    say!("report with {} GIFs -> {}", gallery.len(), out.display());
    Ok(())
}

fn cmd_bench_gemm(as_json: bool, reps: usize) -> Result<()> {
    use corvid_rl::gemm_bench::{cpu_model, kernel, learner_cases, peak_case, time_case};
    let peak = time_case(&peak_case(), reps.min(5));
    let rows: Vec<_> = learner_cases(12, 360)
        .iter()
        .map(|c| time_case(c, reps))
        .collect();
    if as_json {
        let products: Vec<_> = rows
            .iter()
            .map(|t| {
                json!({
                    "name": t.case.name, "what": t.case.what,
                    "m": t.case.m, "n": t.case.n, "k": t.case.k,
                    "ms": t.ms, "gflops": t.gflops, "share_of_peak": t.gflops / peak.gflops,
                })
            })
            .collect();
        say!(
            "{}",
            json!({
                "cpu": cpu_model(), "kernel": kernel(),
                "threads": rayon::current_num_threads(),
                "peak_gflops": peak.gflops, "products": products,
            })
        );
    } else {
        say!(
            "{} · kernel {} · {} threads · peak {:.0} GFLOP/s (2048³ product, median)",
            cpu_model(),
            kernel(),
            rayon::current_num_threads(),
            peak.gflops
        );
        say!(
            "{:<24} {:>7} {:>5} {:>7} {:>9} {:>8} {:>6}",
            "product",
            "m",
            "n",
            "k",
            "ms",
            "GFLOP/s",
            "peak"
        );
        for t in &rows {
            say!(
                "{:<24} {:>7} {:>5} {:>7} {:>9.2} {:>8.1} {:>5.0}%",
                t.case.name,
                t.case.m,
                t.case.n,
                t.case.k,
                t.ms,
                t.gflops,
                100.0 * t.gflops / peak.gflops
            );
        }
    }
    Ok(())
}

/// The two configs `corvid bench train` times, as shipped (embedded at build time so the bench
/// runs from any directory): the paper's exact K-FAC and the fast options.
const BENCH_CONFIGS: [(&str, &str); 2] = [
    ("exact", include_str!("../../../configs/paper.toml")),
    ("fast", include_str!("../../../configs/fast.toml")),
];

fn cmd_bench_train(as_json: bool, updates: u64) -> Result<()> {
    use corvid_rl::gemm_bench::{cpu_model, kernel, phase_work};
    use corvid_rl::trainer::{TrainConfig, Trainer};
    let updates = updates.max(1);
    let mut report = serde_json::Map::new();
    report.insert("cpu".into(), json!(cpu_model()));
    report.insert("kernel".into(), json!(kernel()));
    report.insert("threads".into(), json!(rayon::current_num_threads()));
    for (name, text) in BENCH_CONFIGS {
        let cfg: TrainConfig =
            toml::from_str(text).map_err(|e| anyhow::anyhow!("the embedded {name} config: {e}"))?;
        let batch = cfg.num_steps * cfg.workers.len();
        let mut trainer = Trainer::new(cfg.clone())?;
        for _ in 0..2 {
            trainer.update()?;
        }
        let mut rows = Vec::new();
        for _ in 0..updates {
            rows.push(trainer.update()?);
        }
        // Means over the timed updates: with `kfac_stats_every` or `kl_every` > 1 the updates
        // alternate between costs, and the mean is the run's throughput (a median would pick one).
        let avg = |f: &dyn Fn(&corvid_rl::trainer::Metrics) -> f32| {
            rows.iter().map(|m| f(m) as f64).sum::<f64>() / rows.len() as f64
        };
        let ms = avg(&|m| batch as f32 * 1e3 / m.env_steps_per_s);
        // GFLOP/s of the product-bound phases, over the updates that ran them.
        let work = phase_work(batch, cfg.kfac_stat_rows_fraction.min(1.0) as f64);
        let rate = |gflop: f64, f: &dyn Fn(&corvid_rl::trainer::Metrics) -> f32| {
            let ran: Vec<f64> = rows
                .iter()
                .map(|m| f(m) as f64)
                .filter(|ms| *ms > 0.0)
                .collect();
            if ran.is_empty() {
                f64::NAN
            } else {
                gflop / (ran.iter().sum::<f64>() / ran.len() as f64 / 1e3)
            }
        };
        report.insert(
            name.into(),
            json!({
                "env_steps_per_s": batch as f64 * 1e3 / ms,
                "ms_per_update": ms,
                "phases_ms": {
                    "rollout": avg(&|m| m.phases_ms.rollout),
                    "forward_backward": avg(&|m| m.phases_ms.forward_backward),
                    "fisher": avg(&|m| m.phases_ms.fisher),
                    "factors": avg(&|m| m.phases_ms.factors),
                    "eig": avg(&|m| m.phases_ms.eig),
                    "precondition": avg(&|m| m.phases_ms.precondition),
                    "kl": avg(&|m| m.phases_ms.kl),
                },
                "phases_gflops": {
                    "forward_backward": rate(work.forward_backward, &|m| m.phases_ms.forward_backward),
                    "fisher": rate(work.fisher, &|m| m.phases_ms.fisher),
                    "factors": rate(work.factors, &|m| m.phases_ms.factors),
                    "kl": rate(work.kl, &|m| m.phases_ms.kl),
                },
            }),
        );
    }
    let report = serde_json::Value::Object(report);
    if as_json {
        say!("{report}");
    } else {
        say!("{}", serde_json::to_string_pretty(&report)?);
    }
    Ok(())
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::CheckEnv => cmd_check_env(),
        Command::Expert {
            episodes,
            tool,
            seed,
            json,
        } => cmd_expert(episodes, &tool, seed, json),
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
        } => cmd_train(
            &config,
            &run_dir,
            corvid_rl::run::Overrides {
                updates,
                seed,
                reward_shaping_scale_m: reward_shaping_scale,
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
        } => cmd_eval(
            checkpoint.as_deref(),
            expert,
            episodes,
            &tools,
            &tool_file,
            &policy,
            seed,
            expert_handover,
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
        Command::Bench {
            what: BenchWhat::Gemm { json, reps },
        } => cmd_bench_gemm(json, reps),
        Command::Bench {
            what: BenchWhat::Train { json, updates },
        } => cmd_bench_train(json, updates),
    }
}

fn main() -> ExitCode {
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
