//! `corvid eval`: Table 1 of a checkpoint or the expert, with traces.

use super::*;

/// A checkpoint folder from a path that is one, or a run folder holding checkpoints.
pub(crate) fn resolve_checkpoint(path: &Path) -> Result<PathBuf> {
    Ok(corvid_rl::checkpoint::resolve(path)?)
}

#[allow(clippy::too_many_arguments)]
pub(crate) fn cmd_eval(
    checkpoint: Option<&Path>,
    use_expert: bool,
    episodes: usize,
    tools: &str,
    tool_files: &[PathBuf],
    policy: &str,
    seed: u64,
    expert_handover: Option<corvid_analysis::eval::Handover>,
    claws_open_until_m: Option<f32>,
    state_noise: Option<corvid_env::scene_noise::StateNoise>,
    perceived_by: Option<&Path>,
    perceived_parts: Option<corvid_rl::aux_state::ScenePart>,
    perceived_handle: Option<corvid_rl::aux_state::HandleFrom>,
    true_scene: bool,
    start: &corvid_env::start::StartSettings,
    out: &Path,
    as_json: bool,
) -> Result<()> {
    use corvid_analysis::eval::{self, ActionMode, Agent, ToolGroup};
    if expert_handover.is_some() && use_expert {
        bail!("--expert-handover and --handover-before-success evaluate a checkpoint from the expert's states, not the expert");
    }
    if let Some(m) = claws_open_until_m {
        if !(m.is_finite() && m >= 0.0) {
            bail!("--claws-open-until must be a distance in metres (finite, ≥ 0), got {m}");
        }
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
    // A teacher trained through a perceiver (`actor_perceived_by`) is evaluated as it acted:
    // through that perceiver, unless --perceived-by names another.
    // --true-scene runs it on the true state instead.
    let own_perceiver: Option<PathBuf> = match (checkpoint, use_expert, perceived_by) {
        (Some(c), false, None) if !true_scene => {
            let dir = resolve_checkpoint(c)?;
            let (cfg, _, _) = corvid_rl::checkpoint::load_policy(&dir)?;
            cfg.actor_perceived_by.map(PathBuf::from)
        }
        _ => None,
    };
    if let Some(p) = &own_perceiver {
        eprintln!(
            "note: the policy's actor was trained through the perceiver {} (actor_perceived_by): it reads the scene through it here too",
            p.display()
        );
    }
    let named = if perceived_by.is_some() {
        "--perceived-by"
    } else {
        "the policy's own perceiver (actor_perceived_by)"
    };
    let perceiver_loaded = perceived_by
        .or(own_perceiver.as_deref())
        .map(|p| -> Result<_> {
            let dir = resolve_checkpoint(p).with_context(|| format!("{named} {}", p.display()))?;
            let seen = corvid_rl::perception::ScenePerceiver::load(&dir)
                .map_err(|e| anyhow::anyhow!("{named}: {e}"))?;
            Ok((seen, dir))
        })
        .transpose()?;
    if perceiver_loaded.is_none() && (perceived_parts.is_some() || perceived_handle.is_some()) {
        bail!("--perceived-parts and --perceived-handle split a perceiver's scene: give --perceived-by (or a policy trained with actor_perceived_by)");
    }
    let perceived_parts = perceived_parts.unwrap_or(corvid_rl::aux_state::ScenePart::ALL);
    let perceived_handle = perceived_handle.unwrap_or_default();
    perceived_handle
        .check(perceived_parts)
        .map_err(|e| anyhow::anyhow!("--perceived-handle: {e}"))?;
    let perceiver = perceiver_loaded.as_ref().map(|(seen, _)| eval::Perceiver {
        net: &seen.net,
        norm: &seen.norm,
        targets: seen.targets,
        parts: perceived_parts,
        handle: perceived_handle,
    });
    let loaded;
    let (agent, source) = if use_expert {
        (Agent::Expert, "expert".to_string())
    } else {
        let dir = resolve_checkpoint(checkpoint.context("--checkpoint or --expert is needed")?)?;
        loaded = (
            corvid_rl::checkpoint::load_policy(&dir)?,
            corvid_rl::checkpoint::load_state_norm(&dir)?,
        );
        if loaded.1.is_some() {
            eprintln!(
                "note: a state policy (actor_sees_state): it reads the privileged state, so its results are a teacher's, not a pixel agent's"
            );
        }
        let (loaded, state_norm) = (&loaded.0, loaded.1.as_ref());
        let trained = loaded.0.start_settings();
        if trained != *start {
            // Allowed (a variant-trained policy on v0, or the reverse), but never unnoticed.
            eprintln!(
                "note: the checkpoint was trained with start settings {trained:?}; evaluating with {start:?}"
            );
        }
        (
            Agent::Network {
                net: &loaded.1,
                norm: &loaded.2,
                state_norm,
                mode,
                // Sampled actions explore as the run did.
                noise_correlation: loaded.0.action_noise_correlation,
                claws_open_until_m,
                state_noise,
                perceived_by: perceiver,
            },
            dir.display().to_string(),
        )
    };
    let t0 = Instant::now();
    let eps = eval::evaluate_from(&agent, &groups, seed, expert_handover, start)?;
    eval::save_traces(&eps, &out.join("traces"))?;
    let table = eval::table1(&eps);
    let handed_over = eps.iter().filter(|e| e.expert_steps > 0).count();
    let report = json!({
        "agent": source,
        "policy": if use_expert { "expert" } else { policy },
        "seed": seed,
        // Before: "expert_handover_max_rewind": N. Now {"before_grasp": {"max_rewind": N}} or
        // {"before_success": {"steps": K}}, or null.
        "expert_handover": expert_handover,
        // A diagnostic override of the policy's gripper command (m), or null.
        "claws_open_until_m": claws_open_until_m,
        // A diagnostic perturbation of a state policy's scene ({"sigma_m", "per_step"}), or null.
        "state_noise": state_noise,
        // A diagnostic: the pixel checkpoint whose auxiliary head gave a state policy its
        // scene, or null.
        "perceived_by": perceiver_loaded.as_ref().map(|p| p.1.display().to_string()),
        // With perceived_by: the scene parts the perceiver reported (the others true).
        "perceived_parts": perceiver_loaded.as_ref().map(|_| perceived_parts),
        // With perceived_by: where the perceived handle came from (gap, absolute, tool_pose).
        "perceived_handle": perceiver_loaded.as_ref().map(|_| perceived_handle),
        "noise_correlation": match &agent {
            Agent::Network { mode: ActionMode::Sample, noise_correlation, .. } => *noise_correlation,
            _ => 0.0,
        },
        "start": start,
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
            "Table 1 — {source} ({policy} actions, seeds {seed}…{variant}{claws}{noise}{perceived})",
            policy = if use_expert { "expert" } else { policy },
            variant = if start.is_v0() {
                String::new()
            } else {
                format!("; start-state variant {start:?}")
            },
            // A diagnostic's table must not pass for the policy's own.
            claws = match claws_open_until_m {
                Some(m) => format!(
                    "; DIAGNOSTIC: gripper overridden, claws open until the pinch is within {m} m of the handle"
                ),
                None => String::new(),
            },
            noise = match state_noise {
                Some(n) => format!(
                    "; DIAGNOSTIC: the scene seen to σ = {} m ({})",
                    n.sigma_m,
                    if n.per_step { "every step" } else { "once an episode" }
                ),
                None => String::new(),
            },
            perceived = match &perceiver_loaded {
                Some(p) => format!(
                    "; DIAGNOSTIC: the scene seen by the auxiliary head of {}",
                    p.1.display()
                ),
                None => String::new(),
            }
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
