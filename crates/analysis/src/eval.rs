//! Evaluation: N recorded episodes per tool with a trained policy or the scripted expert, and
//! the paper's Table 1 (success rate, mean reward, mean episode length) with 95 % intervals.

use std::collections::BTreeMap;
use std::path::Path;

use rayon::prelude::*;
use serde::Serialize;

use corvid_env::expert::Expert;
use corvid_env::frame_stack::{FrameStack, PAPER_STACK};
use corvid_env::rng::Rng;
use corvid_env::trace::Trace;
use corvid_env::{Env, EnvError, ToolChoice, ToolKind, ToolShape};
use corvid_rl::network::Network;
use corvid_rl::normalizer::RunningNorm;
use corvid_rl::policy;

use crate::stats::{mean_ci, wilson, MeanCi};

/// How a network policy picks its action.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActionMode {
    /// The Gaussian's mean (deterministic).
    Mean,
    /// A sample from the Gaussian (seeded per episode).
    Sample,
}

/// What acts in the evaluated episodes.
pub enum Agent<'a> {
    /// The scripted expert (reads the true state).
    Expert,
    /// A trained network with its proprioception normaliser.
    Network {
        /// The network.
        net: &'a Network,
        /// The normaliser saved with it.
        norm: &'a RunningNorm,
        /// Mean or sampled actions.
        mode: ActionMode,
    },
}

/// A group of evaluated episodes: the paper's T, L (both tips) and I, or a custom shape.
#[derive(Debug, Clone)]
pub struct ToolGroup {
    /// The row name in Table 1 (`T`, `L`, `I`, or the shape's name).
    pub name: String,
    /// The env setting of each episode, in order.
    pub variants: Vec<ToolChoice>,
}

impl ToolGroup {
    /// The paper's group `T`, `L` (tip left and right alternate, so an even N splits evenly) or `I`.
    pub fn builtin(name: &str, episodes: usize) -> Result<ToolGroup, EnvError> {
        let kinds: Vec<ToolKind> = match name {
            "T" => vec![ToolKind::T],
            "L" => vec![ToolKind::LLeft, ToolKind::LRight],
            "I" => vec![ToolKind::I],
            other => ToolKind::parse(other).map(|k| vec![k])?,
        };
        Ok(ToolGroup {
            name: name.into(),
            variants: (0..episodes)
                .map(|k| ToolChoice::Fixed(kinds[k % kinds.len()]))
                .collect(),
        })
    }

    /// A group of `episodes` with a tool from a description (not seen in training).
    pub fn custom(shape: ToolShape, episodes: usize) -> ToolGroup {
        ToolGroup {
            name: shape.name.clone(),
            variants: (0..episodes)
                .map(|_| ToolChoice::Custom(shape.clone()))
                .collect(),
        }
    }
}

/// One evaluated episode.
#[derive(Debug, Clone)]
pub struct Episode {
    /// The group it belongs to.
    pub group: String,
    /// Its index in the group.
    pub index: usize,
    /// The reset seed.
    pub seed: u64,
    /// The whole recorded episode.
    pub trace: Trace,
}

impl Episode {
    /// Whether req4 was reached.
    pub fn success(&self) -> bool {
        self.trace.steps.last().is_some_and(|s| s.terminated)
    }
    /// Sum of rewards.
    pub fn reward(&self) -> f64 {
        self.trace.steps.iter().map(|s| s.reward as f64).sum()
    }
    /// Steps taken.
    pub fn length(&self) -> usize {
        self.trace.steps.len()
    }
}

/// Runs one recorded episode of `agent` on `tool` from `seed`.
pub fn run_episode(agent: &Agent, tool: ToolChoice, seed: u64) -> Result<Trace, EnvError> {
    let mut env = Env::new(tool);
    env.set_recording(true);
    let (obs, mut info) = env.reset(Some(seed), None)?;
    let shape = env.tool_shape().expect("reset made an episode").clone(); // reset succeeded
    let mut stack = FrameStack::new(PAPER_STACK);
    let mut stacked = stack.reset(&obs);
    let mut expert = Expert::new();
    // The sampling stream is the episode's own, so episodes run in any order give the same.
    let mut rng = Rng::new(seed ^ 0x005E_ED0F_AC71);
    loop {
        let action: [f32; 4] = match agent {
            Agent::Expert => expert.act(&info, &shape),
            Agent::Network { net, norm, mode } => {
                let pr = norm.normalize(&stacked.proprio);
                let f = net.forward(&stacked.pixels, &pr, 1);
                let a = match mode {
                    ActionMode::Mean => f.mean.clone(),
                    ActionMode::Sample => policy::sample(&f.mean, &f.std, &mut rng),
                };
                [a[0], a[1], a[2], a[3]]
            }
        };
        let step = env.step(&action)?;
        stacked = stack.push(&step.obs);
        info = step.info;
        if step.terminated || step.truncated {
            break;
        }
    }
    Ok(env.trace().expect("recording was on").clone()) // set_recording(true) above
}

/// Runs every group's episodes (in parallel); episode k of a group uses seed `seed + k`.
pub fn evaluate(agent: &Agent, groups: &[ToolGroup], seed: u64) -> Result<Vec<Episode>, EnvError>
where
    for<'a> Agent<'a>: Sync,
{
    let jobs: Vec<(String, usize, ToolChoice)> = groups
        .iter()
        .flat_map(|g| {
            g.variants
                .iter()
                .enumerate()
                .map(|(k, v)| (g.name.clone(), k, v.clone()))
        })
        .collect();
    jobs.into_par_iter()
        .map(|(group, index, tool)| {
            let s = seed.wrapping_add(index as u64);
            Ok(Episode {
                trace: run_episode(agent, tool, s)?,
                group,
                index,
                seed: s,
            })
        })
        .collect()
}

/// One row of Table 1.
#[derive(Debug, Clone, Serialize)]
pub struct ToolSummary {
    /// Share of episodes that reached req4.
    pub success_rate: f64,
    /// Its 95 % Wilson interval.
    pub success_rate_ci95: [f64; 2],
    /// Mean episode reward.
    pub mean_reward: f64,
    /// Its 95 % interval.
    pub mean_reward_ci95: [f64; 2],
    /// Mean episode length (steps).
    pub mean_length: f64,
    /// Its 95 % interval.
    pub mean_length_ci95: [f64; 2],
    /// Episodes.
    pub episodes: usize,
}

/// Table 1 by group, in the groups' order of first appearance.
pub fn table1(episodes: &[Episode]) -> BTreeMap<String, ToolSummary> {
    let mut by: BTreeMap<String, Vec<&Episode>> = BTreeMap::new();
    for e in episodes {
        by.entry(e.group.clone()).or_default().push(e);
    }
    by.into_iter()
        .map(|(g, eps)| {
            let k = eps.iter().filter(|e| e.success()).count();
            let r: MeanCi = mean_ci(&eps.iter().map(|e| e.reward()).collect::<Vec<_>>());
            let l = mean_ci(&eps.iter().map(|e| e.length() as f64).collect::<Vec<_>>());
            (
                g,
                ToolSummary {
                    success_rate: k as f64 / eps.len() as f64,
                    success_rate_ci95: wilson(k, eps.len()),
                    mean_reward: r.mean,
                    mean_reward_ci95: r.ci95,
                    mean_length: l.mean,
                    mean_length_ci95: l.ci95,
                    episodes: eps.len(),
                },
            )
        })
        .collect()
}

/// Table 1 as text, one row per group.
pub fn table1_text(table: &BTreeMap<String, ToolSummary>) -> String {
    let mut s = format!(
        "{:<8} {:>8} {:>19} {:>9} {:>21} {:>8} {:>17}\n",
        "tool", "success", "95% CI", "reward", "95% CI", "length", "95% CI"
    );
    for (g, r) in table {
        s += &format!(
            "{:<8} {:>7.1}% [{:>5.1}%, {:>5.1}%] {:>9.1} [{:>8.1}, {:>8.1}] {:>8.1} [{:>6.1}, {:>6.1}]   ({} episodes)\n",
            g,
            100.0 * r.success_rate,
            100.0 * r.success_rate_ci95[0],
            100.0 * r.success_rate_ci95[1],
            r.mean_reward,
            r.mean_reward_ci95[0],
            r.mean_reward_ci95[1],
            r.mean_length,
            r.mean_length_ci95[0],
            r.mean_length_ci95[1],
            r.episodes
        );
    }
    s
}

/// Writes each episode's trace as `DIR/<group>_<index>.json`.
pub fn save_traces(episodes: &[Episode], dir: &Path) -> Result<(), EnvError> {
    std::fs::create_dir_all(dir).map_err(|e| EnvError::Io(dir.display().to_string(), e))?;
    for e in episodes {
        let name: String = e
            .group
            .chars()
            .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
            .collect();
        e.trace
            .save(&dir.join(format!("{name}_{:03}.json", e.index)))?;
    }
    Ok(())
}
