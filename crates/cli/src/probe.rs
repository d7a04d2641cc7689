//! `corvid probe grasp`: how often simple exploration policies reach and grasp the handle.
//! `corvid probe imitation`: where a student's imitation error sits.
//! `corvid probe fit-labels`: whether the network can fit the teacher's labels at all.
//! `corvid probe head-fit`: whether a head on a frozen trunk can copy a state teacher.

use super::*;

pub(crate) fn cmd_probe_grasp(
    policy: &str,
    episodes: usize,
    seed: u64,
    checkpoint: Option<&Path>,
    start: &corvid_env::start::StartSettings,
    as_json: bool,
) -> Result<()> {
    use corvid_analysis::eval::{ActionMode, Agent};
    use corvid_analysis::probe::{probe, probe_network, ProbePolicy};
    if episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let report = if policy == "network" {
        let dir = resolve_checkpoint(checkpoint.context("--policy network needs --checkpoint")?)?;
        let (config, net, norm) = corvid_rl::checkpoint::load_policy(&dir)?;
        let state_norm = corvid_rl::checkpoint::load_state_norm(&dir)?;
        // It explores as its run does: correlated noise if the run's is.
        let agent = Agent::Network {
            net: &net,
            norm: &norm,
            state_norm: state_norm.as_ref(),
            mode: ActionMode::Sample,
            noise_correlation: config.action_noise_correlation,
            claws_open_until_m: None,
            state_noise: None,
            perceived_by: None,
        };
        probe_network(&agent, episodes, seed, start)?
    } else {
        if checkpoint.is_some() {
            bail!("--checkpoint goes with --policy network");
        }
        probe(
            ProbePolicy::parse(policy).map_err(|e| anyhow::anyhow!("--policy: {e}"))?,
            episodes,
            seed,
            start,
        )?
    };
    if as_json {
        say!("{}", serde_json::to_string(&report)?);
    } else {
        let c = &report.closest_m;
        say!(
            "{} policy, {} episodes (T, L_left, L_right, I in turn, seeds {}…{}): req1 {:.1} % [{:.1}, {:.1}], grasp {:.1} % [{:.1}, {:.1}]",
            report.policy,
            report.episodes,
            seed,
            if start.is_v0() {
                String::new()
            } else {
                let g = start.gripper();
                format!(
                    "; tool angle ±{:.2} rad of radial, handle {:.3}–{:.3} m from the base{}; claws {:.3} m long, open {:.3} m; handle {:.3} m wide; arena {:.4} m per pixel ({:.3} × {:.3} m)",
                    start.tool_angle_spread_rad,
                    start.handle_radius_m[0],
                    start.handle_radius_m[1],
                    match start.arm_behind_handle_m {
                        Some(d) => format!(
                            ", gripper {d:.2} m behind the handle{}",
                            match start.arm_upright_blend {
                                Some(b) => format!(", blended {b:.2} of the way to upright"),
                                None => String::new(),
                            }
                        ),
                        None => String::new(),
                    },
                    g.claw_length_m,
                    g.claw_max_opening_m,
                    start.handle_width_m.unwrap_or(corvid_env::params::TOOL_BAR_WIDTH_M),
                    start.arena().metres_per_pixel,
                    start.arena().width_m(),
                    start.arena().height_m(),
                )
            },
            100.0 * report.reach_rate,
            100.0 * report.reach_rate_ci95[0],
            100.0 * report.reach_rate_ci95[1],
            100.0 * report.grasp_rate,
            100.0 * report.grasp_rate_ci95[0],
            100.0 * report.grasp_rate_ci95[1],
        );
        say!(
            "closest approach of the pinch point to the handle: min {:.1} cm, 10 % {:.1}, median {:.1}, 90 % {:.1}",
            100.0 * c.min,
            100.0 * c.p10,
            100.0 * c.median,
            100.0 * c.p90
        );
    }
    Ok(())
}

pub(crate) fn cmd_probe_imitation(
    checkpoint: &Path,
    episodes: usize,
    steer: &str,
    policy: &str,
    seed: u64,
    as_json: bool,
) -> Result<()> {
    use corvid_analysis::imitation::{imitation_report, report_text, Steer, TeacherSpec};
    if episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let mode = action_mode(policy)?;
    let steers = steer
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| Steer::parse(s).map_err(|e| anyhow::anyhow!("--steer: {e}")))
        .collect::<Result<Vec<_>>>()?;
    if steers.is_empty() {
        bail!("--steer: give teacher, student or both");
    }
    let dir = resolve_checkpoint(checkpoint)?;
    let (cfg, net, norm) = corvid_rl::checkpoint::load_policy(&dir)?;
    if cfg.actor_sees_state {
        bail!(
            "{}: a state policy (actor_sees_state) is not a pixel student",
            dir.display()
        );
    }
    if cfg.action_repeat > 1 {
        // The imitation probes label and steer every env step; they do not hold actions.
        bail!(
            "{}: trained with action_repeat = {}; the imitation probes run a policy every env step",
            dir.display(),
            cfg.action_repeat
        );
    }
    let teacher = TeacherSpec::of_run(&cfg);
    let tools: Vec<ToolChoice> = ToolKind::ALL
        .iter()
        .map(|&k| ToolChoice::Fixed(k))
        .collect();
    let start = cfg.start_settings();
    let mut reports = Vec::new();
    for s in steers {
        let r = imitation_report(
            &net, &norm, &teacher, &tools, episodes, seed, &start, s, mode,
        )?;
        if !as_json {
            say!("{}", report_text(&r));
        }
        reports.push(r);
    }
    if as_json {
        say!(
            "{}",
            json!({
                "checkpoint": dir.display().to_string(),
                "teacher_gain_scale": cfg.dagger_teacher_gain_scale,
                "teacher_follows_arm_rad": cfg.dagger_teacher_follows_arm_rad,
                "label_smoothing": cfg.dagger_label_smoothing,
                "student_policy": policy,
                "seed": seed,
                "reports": reports,
            })
        );
    }
    Ok(())
}

fn action_mode(policy: &str) -> Result<corvid_analysis::eval::ActionMode> {
    use corvid_analysis::eval::ActionMode;
    match policy {
        "mean" => Ok(ActionMode::Mean),
        "sample" => Ok(ActionMode::Sample),
        other => bail!("--policy must be mean or sample, got {other:?}"),
    }
}

/// `corvid probe fit-labels`'s options.
pub(crate) struct FitArgs {
    pub episodes: usize,
    pub held_out: usize,
    pub steer: String,
    pub policy: String,
    pub first_steps: usize,
    pub init: String,
    pub steps: usize,
    pub batch: usize,
    pub lr: Option<f32>,
    pub eval_every: usize,
    pub seed: u64,
}

pub(crate) fn cmd_probe_fit_labels(checkpoint: &Path, a: FitArgs, as_json: bool) -> Result<()> {
    use corvid_analysis::imitation::{
        collect_label_set, fit_labels, fit_text, FitSettings, Steer, TeacherSpec,
    };
    if a.episodes < 2 {
        bail!("--episodes must be at least 2 (some to fit, some held out)");
    }
    let steer = Steer::parse(&a.steer).map_err(|e| anyhow::anyhow!("--steer: {e}"))?;
    let mode = action_mode(&a.policy)?;
    let dir = resolve_checkpoint(checkpoint)?;
    let (cfg, net, norm) = corvid_rl::checkpoint::load_policy(&dir)?;
    if cfg.actor_sees_state {
        bail!(
            "{}: a state policy (actor_sees_state) is not a pixel student",
            dir.display()
        );
    }
    if cfg.action_repeat > 1 {
        // The imitation probes label and steer every env step; they do not hold actions.
        bail!(
            "{}: trained with action_repeat = {}; the imitation probes run a policy every env step",
            dir.display(),
            cfg.action_repeat
        );
    }
    let start_net = match a.init.as_str() {
        "checkpoint" => net.clone(),
        "fresh" => corvid_rl::network::Network::new(cfg.net_config(), a.seed),
        other => bail!("--init must be checkpoint or fresh, got {other:?}"),
    };
    let lr = a.lr.unwrap_or(cfg.a2c_lr);
    if !(lr.is_finite() && lr > 0.0) {
        bail!("--lr must be a positive number, got {lr}");
    }
    let settings = FitSettings {
        steps: a.steps,
        batch: a.batch,
        eval_every: a.eval_every,
        lr,
        held_out_episodes: a.held_out,
        eval_cap: 3000,
        seed: a.seed,
    };
    let teacher = TeacherSpec::of_run(&cfg);
    let tools: Vec<ToolChoice> = ToolKind::ALL
        .iter()
        .map(|&k| ToolChoice::Fixed(k))
        .collect();
    // The checkpoint's policy steers (when the student does), whatever the fit starts from.
    let set = collect_label_set(
        &net,
        &norm,
        &teacher,
        &tools,
        a.episodes,
        a.seed,
        &cfg.start_settings(),
        steer,
        mode,
        a.first_steps,
    )?;
    eprintln!(
        "collected {} labelled steps in {} episodes; fitting ({} steps of {})",
        set.len(),
        set.episode_starts.len(),
        a.steps,
        a.batch
    );
    let report = fit_labels(&start_net, &norm, &cfg, &set, settings, |p| {
        eprintln!(
            "step {:>6}: torques' error {:.4} train, {:.4} held out",
            p.step, p.train.torques, p.held_out.torques
        )
    })
    .map_err(|e| anyhow::anyhow!(e))?;
    if as_json {
        say!(
            "{}",
            json!({
                "checkpoint": dir.display().to_string(),
                "steer": steer,
                "student_policy": a.policy,
                "init": a.init,
                "seed": a.seed,
                "report": report,
            })
        );
    } else {
        say!("{}", fit_text(&report));
    }
    Ok(())
}

pub(crate) fn cmd_probe_head_fit(
    checkpoint: &Path,
    teacher: &Path,
    settings: corvid_rl::head_fit::HeadFitSettings,
    as_json: bool,
) -> Result<()> {
    use corvid_rl::head_fit::head_fit;
    settings.validate().map_err(anyhow::Error::msg)?;
    let dir = resolve_checkpoint(checkpoint)?;
    let (cfg, net, norm) = corvid_rl::checkpoint::load_policy(&dir)?;
    if cfg.actor_sees_state {
        bail!(
            "{}: a state policy (actor_sees_state) has no pixel trunk",
            dir.display()
        );
    }
    let teacher = corvid_rl::dagger::StatePolicyTeacher::load(teacher)
        .map_err(|e| anyhow::anyhow!("--teacher: {e}"))?;
    let say = |s: String| {
        if !as_json {
            println!("{s}");
        }
    };
    say(format!(
        "head-fit: trunk of {}, width {}, {} rounds of {} episodes, {} Adam steps each (batch {}, lr {})",
        dir.display(),
        settings.width,
        settings.rounds,
        settings.episodes,
        settings.steps,
        settings.batch,
        settings.lr
    ));
    let bins = |v: &[f32; 4]| v.map(|x| format!("{x:.2}")).join(" / ");
    let reports = head_fit(&net, &norm, &teacher, &cfg, settings, |r| {
        say(format!(
            "round {}: {} samples, train {:.4}, held out {:.4} (label variance {:.4}); the teacher's own success {:.1} %; alone from the reset: success {:.1} %, grasp {:.1} %, closest approach median {:.1} cm, error on its own states {:.4}; perception's error on the teacher's states {:.4}, on its own {:.4}; its gap error (cm, pinch < 3 / 3-10 / > 10 cm from the handle / held) on the teacher's states {}, on its own {} ({} steps)",
            r.round,
            r.samples,
            r.train_mse,
            r.held_out_mse,
            r.held_out_label_variance,
            100.0 * r.teacher_success,
            100.0 * r.closed_loop_success,
            100.0 * r.closed_loop_grasp,
            100.0 * r.closed_loop_closest_median_m,
            r.closed_loop_mse,
            r.held_out_aux_mse,
            r.closed_loop_aux_mse,
            bins(&r.held_out_gap_error_cm),
            bins(&r.closed_loop_gap_error_cm),
            r.closed_loop_gap_steps.map(|n| n.to_string()).join(" / ")
        ))
    })
    .map_err(anyhow::Error::msg)?;
    if as_json {
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "checkpoint": dir,
                "settings": settings,
                "rounds": reports,
            }))?
        );
    }
    Ok(())
}
