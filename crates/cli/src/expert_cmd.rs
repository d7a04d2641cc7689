//! `corvid expert`: the scripted expert's success rates.

use super::*;

pub(crate) fn cmd_expert(
    episodes: u64,
    start: &corvid_env::start::StartSettings,
    tool: &str,
    seed: u64,
    as_json: bool,
) -> Result<()> {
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
                env.set_start_settings(*start)?;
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
