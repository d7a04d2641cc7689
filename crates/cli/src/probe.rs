//! `corvid probe grasp`: how often simple exploration policies reach and grasp the handle.

use super::*;

pub(crate) fn cmd_probe_grasp(
    policy: &str,
    episodes: usize,
    seed: u64,
    checkpoint: Option<&Path>,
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
        probe_network(&agent, episodes, seed)?
    } else {
        if checkpoint.is_some() {
            bail!("--checkpoint goes with --policy network");
        }
        probe(
            ProbePolicy::parse(policy).map_err(|e| anyhow::anyhow!("--policy: {e}"))?,
            episodes,
            seed,
        )?
    };
    if as_json {
        say!("{}", serde_json::to_string(&report)?);
    } else {
        let c = &report.closest_m;
        say!(
            "{} policy, {} episodes (T, L_left, L_right, I in turn, seeds {}…): req1 {:.1} % [{:.1}, {:.1}], grasp {:.1} % [{:.1}, {:.1}]",
            report.policy,
            report.episodes,
            seed,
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
