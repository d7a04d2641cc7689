//! `corvid probe grasp`: how often simple exploration policies reach and grasp the handle.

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
        let (_, net, norm) = corvid_rl::checkpoint::load_policy(&dir)?;
        let agent = Agent::Network {
            net: &net,
            norm: &norm,
            mode: ActionMode::Sample,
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
                format!(
                    "; tool angle ±{:.2} rad of radial, handle {:.3}–{:.3} m from the base{}",
                    start.tool_angle_spread_rad,
                    start.handle_radius_m[0],
                    start.handle_radius_m[1],
                    match start.arm_behind_handle_m {
                        Some(d) => format!(", gripper {d:.2} m behind the handle"),
                        None => String::new(),
                    }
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
