//! `corvid bench env|gemm|train`: throughput and the products' GFLOP/s.

use super::*;

pub(crate) fn cmd_bench_env(as_json: bool, trials: usize) -> Result<()> {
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

pub(crate) fn cmd_bench_gemm(as_json: bool, reps: usize) -> Result<()> {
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
pub(crate) const BENCH_CONFIGS: [(&str, &str); 2] = [
    ("exact", include_str!("../../../configs/paper.toml")),
    ("fast", include_str!("../../../configs/fast.toml")),
];

pub(crate) fn cmd_bench_train(as_json: bool, updates: u64) -> Result<()> {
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
