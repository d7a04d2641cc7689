//! Evaluation: N recorded episodes per tool with a trained policy or the scripted expert, and
//! the paper's Table 1 (success rate, mean reward, mean episode length) with 95 % intervals.

use std::collections::BTreeMap;
use std::path::Path;

use rayon::prelude::*;
use serde::Serialize;

use corvid_env::expert::{self, Expert};
use corvid_env::frame_stack::{FrameStack, PAPER_STACK};
use corvid_env::rng::Rng;
use corvid_env::scene_noise::StateNoise;
use corvid_env::start::StartSettings;
use corvid_env::trace::Trace;
use corvid_env::{Env, EnvError, ObsMode, ToolChoice, ToolKind, ToolShape};
use corvid_rl::network::Network;
use corvid_rl::normalizer::RunningNorm;
use corvid_rl::policy;

use crate::stats::{bootstrap_mean_ci, wilson, MeanCi};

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
        /// A state policy's state normaliser (`actor_sees_state`; `None` for a pixel policy):
        /// the episode then renders nothing and the policy reads the normalised state.
        state_norm: Option<&'a corvid_rl::state_input::StateNorm>,
        /// Mean or sampled actions.
        mode: ActionMode,
        /// With sampled actions, the training's `action_noise_correlation` ρ: the noise of
        /// each episode follows the same AR(1) process as in training, from a stationary
        /// draw (0: i.i.d., the paper's).
        noise_correlation: f32,
        /// A diagnostic, not an evaluation of the policy: the policy's gripper command is
        /// replaced by "open unless the pinch is within this distance of the handle (m) or the
        /// claws hold the tool" (a simpler rule than the scripted expert's aim point on the
        /// tool's axis), to measure what the rest of the policy does when its claws cannot
        /// shut early (`None`: the policy's own command).
        claws_open_until_m: Option<f32>,
        /// A diagnostic of a state policy, not an evaluation of it: the scene entries of the
        /// state it reads are perturbed as an imperfect perception would perturb them (`None`:
        /// the true state; see [`StateNoise`]). Refused for a pixel policy.
        state_noise: Option<StateNoise>,
        /// A diagnostic of a state policy, not an evaluation of it: the scene entries of the
        /// state it reads are what this pixel network's auxiliary head sees in the rendered
        /// frames (`None`: the true state; see [`Perceiver`]). How the teacher does when it
        /// sees through a student's perception bounds what a student that copies it can do.
        /// Refused for a pixel policy and with `state_noise`.
        perceived_by: Option<Perceiver<'a>>,
    },
}

/// A pixel network whose auxiliary head stands in for a state policy's perception
/// ([`Agent::Network::perceived_by`]).
#[derive(Debug, Clone, Copy)]
pub struct Perceiver<'a> {
    /// The network (with an auxiliary head).
    pub net: &'a Network,
    /// Its proprioception normaliser.
    pub norm: &'a RunningNorm,
    /// Its head's targets.
    pub targets: corvid_rl::aux_state::AuxTargetSet,
    /// The scene parts it reports; the others stay true (`ScenePart::ALL`: the whole scene).
    pub parts: corvid_rl::aux_state::ScenePart,
    /// Where its handle comes from (`HandleFrom::Gap`: the pinch plus the predicted gap).
    pub handle: corvid_rl::aux_state::HandleFrom,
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
    /// Steps the scripted expert played before handing over (0 without a handover).
    pub expert_steps: u32,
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
    /// Whether req2 (the grasp) held at some step.
    pub fn grasped(&self) -> bool {
        self.trace.steps.iter().any(|s| s.info.req.grasp_tool)
    }
}

/// Runs one recorded episode of `agent` on `tool` from `seed`.
pub fn run_episode(agent: &Agent, tool: ToolChoice, seed: u64) -> Result<Trace, EnvError> {
    run_episode_from(agent, tool, seed, None, &StartSettings::V0).map(|(trace, _)| trace)
}

/// Steps the scripted expert plays before it would start closing the claws on the handle in
/// the episode of `tool` from `seed`, or `None` if it does not get there (see
/// [`expert::approach_actions`]).
pub fn expert_close_step(
    tool: ToolChoice,
    seed: u64,
    start: &StartSettings,
) -> Result<Option<u32>, EnvError> {
    let mut env = Env::new(tool);
    env.set_start_settings(*start)?;
    let (_, info) = env.reset(Some(seed), None)?;
    Ok(expert::approach_actions(&mut env, info)?.map(|a| a.len() as u32))
}

/// Where the scripted expert hands an evaluated episode over to the agent (not the paper's
/// evaluation: a measure of what a policy does from the training aids' start states).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Handover {
    /// 0 to `max_rewind` steps (drawn per seed) before the expert would close the claws on the
    /// handle: the start states of `expert_start_probability`.
    BeforeGrasp {
        /// The longest rewind.
        max_rewind: u32,
    },
    /// Exactly `steps` steps before the expert's own success in the same episode (the
    /// reverse curriculum's start states at k = `steps`); no handover where the expert fails.
    BeforeSuccess {
        /// Steps before the expert's success.
        steps: u32,
    },
}

/// The step at which the scripted expert's own episode of `tool` from `seed` succeeds, or
/// `None` if it does not within the episode.
pub fn expert_success_step(
    tool: ToolChoice,
    seed: u64,
    start: &StartSettings,
) -> Result<Option<u32>, EnvError> {
    let mut env = Env::new(tool);
    env.set_start_settings(*start)?;
    env.set_obs_mode(ObsMode::State);
    let (_, mut info) = env.reset(Some(seed), None)?;
    let shape = env.tool_shape().expect("reset made an episode").clone(); // reset succeeded
    let mut expert = Expert::new();
    loop {
        let step = env.step(&expert.act(&info, &shape))?;
        info = step.info;
        if step.terminated {
            return Ok(Some(info.step));
        }
        if step.truncated {
            return Ok(None);
        }
    }
}

/// [`run_episode`], optionally starting from an expert handover (see [`Handover`]): with
/// `Some(Handover::BeforeGrasp { max_rewind })` the
/// scripted expert plays the episode's first steps and `agent` takes over 0 to `max_rewind`
/// steps (drawn from the seed) before the expert would close the claws on the handle — the
/// start states of the training aid `expert_start_probability`; with
/// `Some(Handover::BeforeSuccess { steps })` the expert plays until `steps` steps before its
/// own success. The trace holds every step, the expert's too. Returns the trace and the number
/// of steps the expert played (0 if the expert did not reach the handle or does not succeed,
/// or without a handover). The tool lies as `start` says
/// (ReachDrag-v0's: [`StartSettings::V0`]).
pub fn run_episode_from(
    agent: &Agent,
    tool: ToolChoice,
    seed: u64,
    handover: Option<Handover>,
    start: &StartSettings,
) -> Result<(Trace, u32), EnvError> {
    let handover = match handover {
        Some(Handover::BeforeGrasp { max_rewind }) => expert_close_step(tool.clone(), seed, start)?
            .map(|close| {
                let rewind = Rng::new(seed ^ 0x4A2D_0FE2_u64).below(max_rewind as u64 + 1) as u32;
                close.saturating_sub(rewind)
            }),
        Some(Handover::BeforeSuccess { steps }) => {
            expert_success_step(tool.clone(), seed, start)?.map(|s| s.saturating_sub(steps))
        }
        None => None,
    }
    .unwrap_or(0);
    let mut env = Env::new(tool);
    env.set_start_settings(*start)?;
    env.set_recording(true);
    let reads_state = matches!(agent, Agent::Network { net, .. } if net.config.actor_sees_state);
    let perceiver = match agent {
        Agent::Network {
            perceived_by: Some(p),
            state_noise,
            ..
        } => {
            if !reads_state {
                return Err(EnvError::BadSetting(
                    "a perceiver stands in for a state policy's perception; this is a pixel policy"
                        .into(),
                ));
            }
            if state_noise.is_some() {
                return Err(EnvError::BadSetting(
                    "a perceived scene and a state noise are two perceptions: choose one".into(),
                ));
            }
            if p.net.config.actor_sees_state || p.net.config.aux_outputs != p.targets.outputs() {
                return Err(EnvError::BadSetting(format!(
                    "the perceiver must be a pixel network with an auxiliary head of the {:?} targets ({} outputs); it has {}",
                    p.targets,
                    p.targets.outputs(),
                    p.net.config.aux_outputs
                )));
            }
            Some(*p)
        }
        _ => None,
    };
    // A state policy renders nothing, unless a perceiver reads the frames.
    if reads_state && perceiver.is_none() {
        env.set_obs_mode(ObsMode::State);
    }
    let (obs, mut info) = env.reset(Some(seed), None)?;
    let shape = env.tool_shape().expect("reset made an episode").clone(); // reset succeeded
    let mut stack = FrameStack::new(PAPER_STACK);
    let mut stacked = stack.reset(&obs);
    let mut expert = Expert::new();
    // The sampling stream is the episode's own, so episodes run in any order give the same.
    let mut rng = Rng::new(seed ^ 0x005E_ED0F_AC71);
    let mut noise: Vec<f32> = match agent {
        Agent::Network {
            mode: ActionMode::Sample,
            noise_correlation,
            ..
        } if *noise_correlation > 0.0 => {
            (0..4).map(|_| policy::standard_normal(&mut rng)).collect()
        }
        _ => Vec::new(),
    };
    // The scene error of a diagnostic run, from a stream of its own so that the policy's
    // samples are the same with and without it.
    let mut scene_rng = Rng::new(seed ^ 0x0005_CE7E_E440);
    let state_noise = match agent {
        Agent::Network {
            state_noise: Some(n),
            ..
        } => {
            if !reads_state {
                return Err(EnvError::BadSetting(
                    "state noise perturbs the state a state policy reads; this is a pixel policy"
                        .into(),
                ));
            }
            Some(*n)
        }
        _ => None,
    };
    let mut scene_error = state_noise.map(|n| n.draw(&mut scene_rng));

    // A policy trained with an action repeat decides every `repeat` steps from its first one.
    let mut held: Option<[f32; 4]> = None;
    loop {
        let expert_turn = matches!(agent, Agent::Expert) || info.step < handover;
        let action: [f32; 4] = match agent {
            _ if expert_turn => expert.act(&info, &shape),
            Agent::Expert => unreachable!("the expert always acts itself"),
            Agent::Network { net, .. }
                if held.is_some()
                    && (info.step - handover) % net.config.action_repeat.max(1) != 0 =>
            {
                held.expect("checked above")
            }
            Agent::Network {
                net,
                norm,
                state_norm,
                mode,
                noise_correlation,
                claws_open_until_m,
                ..
            } => {
                let pr = norm.normalize(&stacked.proprio);
                // A state policy reads no pixels (there are some when a perceiver reads them).
                let pixels: &[u8] = if reads_state { &[] } else { &stacked.pixels };
                let mut f = net.forward(pixels, &pr, 1);
                if reads_state {
                    let sn = state_norm.ok_or_else(|| {
                        EnvError::BadSetting(
                            "a state policy needs its state normaliser (checkpoint::load_state_norm)"
                                .into(),
                        )
                    })?;
                    let mut seen = stacked.state;
                    if let (Some(noise), Some(error)) = (state_noise, scene_error.as_mut()) {
                        if noise.per_step {
                            *error = noise.draw(&mut scene_rng);
                        }
                        error.apply(&mut seen);
                    }
                    if let Some(p) = perceiver {
                        let seen_by =
                            p.net
                                .forward(&stacked.pixels, &p.norm.normalize(&stacked.proprio), 1);
                        corvid_rl::aux_state::apply_predicted_parts(
                            p.targets,
                            &seen_by.aux,
                            p.parts,
                            p.handle,
                            &mut seen,
                        );
                    }
                    net.critic_from_state(&mut f, &sn.normalize(&seen));
                }
                let a = match mode {
                    ActionMode::Mean => f.mean.clone(),
                    ActionMode::Sample if *noise_correlation > 0.0 => {
                        let (a, next) = policy::sample_ar1(
                            &f.mean,
                            &f.std,
                            &noise,
                            *noise_correlation,
                            &mut rng,
                        );
                        noise = next;
                        a
                    }
                    ActionMode::Sample => policy::sample(&f.mean, &f.std, &mut rng),
                };
                let mut command = policy::env_command(&net.config, &a, &stacked.state);
                if let Some(radius) = claws_open_until_m {
                    let (g, h) = (info.points.gripper, info.points.handle);
                    let at_handle = (g[0] - h[0]).hypot(g[1] - h[1]) < *radius;
                    command[3] = if info.grasping || at_handle {
                        1.0
                    } else {
                        -1.0
                    };
                }
                held = Some(command);
                command
            }
        };
        let step = env.step(&action)?;
        stacked = stack.push(&step.obs);
        info = step.info;
        if step.terminated || step.truncated {
            break;
        }
    }
    let trace = env.trace().expect("recording was on").clone(); // set_recording(true) above
    Ok((trace, handover))
}

/// Runs every group's episodes (in parallel); episode k of a group uses seed `seed + k`.
pub fn evaluate(agent: &Agent, groups: &[ToolGroup], seed: u64) -> Result<Vec<Episode>, EnvError>
where
    for<'a> Agent<'a>: Sync,
{
    evaluate_from(agent, groups, seed, None, &StartSettings::V0)
}

/// [`evaluate`], every episode optionally starting from an expert handover, the tool placed
/// as `start` says (see [`run_episode_from`]).
pub fn evaluate_from(
    agent: &Agent,
    groups: &[ToolGroup],
    seed: u64,
    handover: Option<Handover>,
    start: &StartSettings,
) -> Result<Vec<Episode>, EnvError>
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
            let (trace, expert_steps) = run_episode_from(agent, tool, s, handover, start)?;
            Ok(Episode {
                trace,
                group,
                index,
                seed: s,
                expert_steps,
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
    /// Its 95 % percentile-bootstrap interval (rewards are skewed: a few successes are worth
    /// 10–20 failures).
    pub mean_reward_ci95: [f64; 2],
    /// Share of episodes that reached req2 (the grasp) at some step.
    pub grasp_rate: f64,
    /// Its 95 % Wilson interval.
    pub grasp_rate_ci95: [f64; 2],
    /// Mean episode length (steps).
    pub mean_length: f64,
    /// Its 95 % percentile-bootstrap interval.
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
            let grasped = eps.iter().filter(|e| e.grasped()).count();
            let r: MeanCi = bootstrap_mean_ci(&eps.iter().map(|e| e.reward()).collect::<Vec<_>>());
            let l = bootstrap_mean_ci(&eps.iter().map(|e| e.length() as f64).collect::<Vec<_>>());
            (
                g,
                ToolSummary {
                    success_rate: k as f64 / eps.len() as f64,
                    success_rate_ci95: wilson(k, eps.len()),
                    mean_reward: r.mean,
                    mean_reward_ci95: r.ci95,
                    grasp_rate: grasped as f64 / eps.len() as f64,
                    grasp_rate_ci95: wilson(grasped, eps.len()),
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
        "{:<8} {:>8} {:>19} {:>9} {:>21} {:>8} {:>17} {:>7}\n",
        "tool", "success", "95% CI", "reward", "95% CI", "length", "95% CI", "grasped"
    );
    for (g, r) in table {
        s += &format!(
            "{:<8} {:>7.1}% [{:>5.1}%, {:>5.1}%] {:>9.1} [{:>8.1}, {:>8.1}] {:>8.1} [{:>6.1}, {:>6.1}] {:>6.1}%   ({} episodes)\n",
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
            100.0 * r.grasp_rate,
            r.episodes
        );
    }
    s += "95% intervals: success and grasp rates Wilson score; reward and length percentile bootstrap of the mean (10,000 resamples)\n";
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

#[cfg(test)]
mod tests {
    use super::*;
    use corvid_rl::network::{NetConfig, PROPRIO_IN};

    /// An evaluation on a start-state variant plays that variant, and its traces say so.
    #[test]
    fn episodes_on_a_start_state_variant_start_there_and_say_so() {
        let tool = ToolChoice::Fixed(ToolKind::I);
        let behind = StartSettings {
            arm_behind_handle_m: Some(0.14),
            ..StartSettings::V0
        };
        let (v0, _) =
            run_episode_from(&Agent::Expert, tool.clone(), 2, None, &StartSettings::V0).unwrap();
        let (var, _) = run_episode_from(&Agent::Expert, tool, 2, None, &behind).unwrap();
        assert_eq!(v0.start, None);
        assert_eq!(var.start, Some(behind));
        assert_ne!(v0.initial.joints, var.initial.joints);
    }

    #[test]
    fn state_noise_is_a_state_policys_diagnostic_and_at_zero_changes_nothing() {
        let net = Network::new(NetConfig::default(), 3);
        let norm = RunningNorm::new(PROPRIO_IN);
        let agent = Agent::Network {
            net: &net,
            norm: &norm,
            state_norm: None,
            mode: ActionMode::Mean,
            noise_correlation: 0.0,
            claws_open_until_m: None,
            state_noise: Some(StateNoise::new(0.01, false).unwrap()),
            perceived_by: None,
        };
        let tool = ToolChoice::Fixed(ToolKind::I);
        let e = run_episode_from(&agent, tool, 6, None, &StartSettings::V0).unwrap_err();
        assert!(e.to_string().contains("pixel policy"), "{e}");
    }

    #[test]
    fn sampled_actions_explore_with_the_runs_correlated_noise() {
        let net = Network::new(NetConfig::default(), 3);
        let norm = RunningNorm::new(PROPRIO_IN);
        let actions = |rho: f32| -> Vec<[f32; 4]> {
            let agent = Agent::Network {
                net: &net,
                norm: &norm,
                state_norm: None,
                mode: ActionMode::Sample,
                noise_correlation: rho,
                claws_open_until_m: None,
                state_noise: None,
                perceived_by: None,
            };
            let tool = ToolChoice::Fixed(ToolKind::I);
            let (trace, _) = run_episode_from(&agent, tool, 6, None, &StartSettings::V0).unwrap();
            trace.steps.iter().take(200).map(|s| s.action).collect()
        };
        let lag_one = |a: &[[f32; 4]]| -> f32 {
            // Of the claw's command, whose mean barely moves: its noise's lag-one correlation.
            let x: Vec<f32> = a.iter().map(|a| a[3]).collect();
            let m = x.iter().sum::<f32>() / x.len() as f32;
            let var: f32 = x.iter().map(|v| (v - m).powi(2)).sum();
            let cov: f32 = x.windows(2).map(|w| (w[0] - m) * (w[1] - m)).sum();
            cov / var
        };
        let (iid, corr) = (actions(0.0), actions(0.95));
        assert_eq!(corr, actions(0.95), "seeded per episode");
        assert!(lag_one(&iid).abs() < 0.25, "i.i.d.: {}", lag_one(&iid));
        assert!(lag_one(&corr) > 0.7, "ρ 0.95: {}", lag_one(&corr));
    }

    #[test]
    fn the_claws_open_diagnostic_replaces_only_the_gripper_command_by_the_experts_rule() {
        let net = Network::new(NetConfig::default(), 3);
        let norm = RunningNorm::new(PROPRIO_IN);
        let agent = |claws_open_until_m| Agent::Network {
            net: &net,
            norm: &norm,
            state_norm: None,
            mode: ActionMode::Mean,
            noise_correlation: 0.0,
            claws_open_until_m,
            state_noise: None,
            perceived_by: None,
        };
        let tool = ToolChoice::Fixed(ToolKind::T);
        // Handed over at the handle (the expert's closing step), the network to the episode's end.
        let run = |a: &Agent| {
            let handover = Some(Handover::BeforeGrasp { max_rewind: 0 });
            run_episode_from(a, tool.clone(), 4, handover, &StartSettings::V0).unwrap()
        };
        let (own, handed) = run(&agent(None));
        let (ruled, handed_ruled) = run(&agent(Some(0.03)));
        assert_eq!(handed, handed_ruled);
        let h = handed as usize;
        // The untrained policy's own command is a real number, not the rule's ±1.
        assert!(own.steps[h..].iter().any(|s| s.action[3].abs() < 0.99));
        // With the rule: its first command closes (the pinch is at the handle); each command
        // follows the step before it; the torques are the policy's own where the states agree.
        assert_eq!(ruled.steps[h].action[3], 1.0);
        assert_eq!(ruled.steps[h].action[..3], own.steps[h].action[..3]);
        for k in h + 1..ruled.steps.len() {
            let before = &ruled.steps[k - 1].info;
            let (g, hd) = (before.points.gripper, before.points.handle);
            let near = (g[0] - hd[0]).hypot(g[1] - hd[1]) < 0.03;
            let rule = if before.grasping || near { 1.0 } else { -1.0 };
            assert_eq!(ruled.steps[k].action[3], rule, "step {k}");
        }
        // At radius 0 the claws never close on the bar, so they never hold it: always open.
        let (never, _) = run(&agent(Some(0.0)));
        assert!(never.steps[h..].iter().all(|s| s.action[3] == -1.0));
    }

    #[test]
    fn a_handover_starts_at_the_handle_and_is_deterministic() {
        let net = Network::new(NetConfig::default(), 3);
        let norm = RunningNorm::new(PROPRIO_IN);
        let agent = Agent::Network {
            net: &net,
            norm: &norm,
            state_norm: None,
            mode: ActionMode::Mean,
            noise_correlation: 0.0,
            claws_open_until_m: None,
            state_noise: None,
            perceived_by: None,
        };
        let tool = ToolChoice::Fixed(ToolKind::T);
        let close = expert_close_step(tool.clone(), 4, &StartSettings::V0)
            .unwrap()
            .expect("seed 4 is grasped");
        let (trace, handed) = run_episode_from(
            &agent,
            tool.clone(),
            4,
            Some(Handover::BeforeGrasp { max_rewind: 0 }),
            &StartSettings::V0,
        )
        .unwrap();
        // With no rewind the network takes over on the expert's closing step, at the handle.
        assert_eq!(handed, close);
        let at = &trace.steps[handed as usize - 1].info;
        assert!(at.req.reach_tool && !at.req.grasp_tool);
        // The expert's steps are the expert's own episode's.
        let (expert_trace, _) =
            run_episode_from(&Agent::Expert, tool.clone(), 4, None, &StartSettings::V0).unwrap();
        for k in 0..handed as usize {
            assert_eq!(
                trace.steps[k].action, expert_trace.steps[k].action,
                "step {k}"
            );
        }
        assert_eq!(
            run_episode_from(
                &agent,
                tool.clone(),
                4,
                Some(Handover::BeforeGrasp { max_rewind: 0 }),
                &StartSettings::V0
            )
            .unwrap()
            .0,
            trace
        );
        // A rewind hands over earlier (drawn per seed, at most the maximum).
        let (_, earlier) = run_episode_from(
            &agent,
            tool,
            4,
            Some(Handover::BeforeGrasp { max_rewind: 30 }),
            &StartSettings::V0,
        )
        .unwrap();
        assert!(earlier <= close && earlier + 30 >= close);
    }

    /// A handover before the expert's success starts exactly K steps before it: the expert's
    /// own steps until then, the agent's after; an episode the expert fails is not handed over.
    #[test]
    fn a_handover_before_success_is_k_steps_before_the_experts_success() {
        let net = Network::new(NetConfig::default(), 3);
        let norm = RunningNorm::new(PROPRIO_IN);
        let agent = Agent::Network {
            net: &net,
            norm: &norm,
            state_norm: None,
            mode: ActionMode::Mean,
            noise_correlation: 0.0,
            claws_open_until_m: None,
            state_noise: None,
            perceived_by: None,
        };
        let tool = ToolChoice::Fixed(ToolKind::T);
        let success = expert_success_step(tool.clone(), 4, &StartSettings::V0)
            .unwrap()
            .expect("the expert solves seed 4");
        let (expert_trace, _) =
            run_episode_from(&Agent::Expert, tool.clone(), 4, None, &StartSettings::V0).unwrap();
        assert_eq!(expert_trace.steps.len() as u32, success);
        let before = Handover::BeforeSuccess { steps: 25 };
        let (trace, handed) =
            run_episode_from(&agent, tool.clone(), 4, Some(before), &StartSettings::V0).unwrap();
        assert_eq!(handed, success - 25);
        for k in 0..handed as usize {
            assert_eq!(
                trace.steps[k].action, expert_trace.steps[k].action,
                "step {k}"
            );
        }
        assert_ne!(
            trace.steps[handed as usize].action,
            expert_trace.steps[handed as usize].action
        );
        // Past the expert's whole episode: from the reset.
        let all = Handover::BeforeSuccess { steps: success + 5 };
        assert_eq!(
            run_episode_from(&agent, tool, 4, Some(all), &StartSettings::V0)
                .unwrap()
                .1,
            0
        );
    }

    /// A state policy acts on the normalised state (nothing is rendered), the same episode
    /// twice; without its state normaliser the episode is refused, not run blind.
    #[test]
    fn a_state_policy_acts_on_the_state() {
        let config = NetConfig {
            critic_sees_state: true,
            actor_sees_state: true,
            ..NetConfig::default()
        };
        let net = Network::new(config, 3);
        let norm = RunningNorm::new(PROPRIO_IN);
        let state_norm = corvid_rl::state_input::StateNorm::new(false);
        let agent = |state_norm| Agent::Network {
            net: &net,
            norm: &norm,
            state_norm,
            mode: ActionMode::Sample,
            noise_correlation: 0.0,
            claws_open_until_m: None,
            state_noise: None,
            perceived_by: None,
        };
        let tool = ToolChoice::Fixed(ToolKind::T);
        let run = |a: &Agent| run_episode_from(a, tool.clone(), 2, None, &StartSettings::V0);
        let (trace, _) = run(&agent(Some(&state_norm))).unwrap();
        assert!(trace.steps.len() > 10);
        assert_eq!(run(&agent(Some(&state_norm))).unwrap().0, trace);
        let err = run(&agent(None)).unwrap_err().to_string();
        assert!(err.contains("state normaliser"), "{err}");
        // The diagnostic's scene error: none at σ = 0 (and the policy's samples are its own
        // stream's), another episode at 5 cm, the same one twice.
        let noisy = |sigma: f32| Agent::Network {
            net: &net,
            norm: &norm,
            state_norm: Some(&state_norm),
            mode: ActionMode::Sample,
            noise_correlation: 0.0,
            claws_open_until_m: None,
            state_noise: Some(StateNoise::new(sigma, true).unwrap()),
            perceived_by: None,
        };
        assert_eq!(run(&noisy(0.0)).unwrap().0, trace);
        let (moved, _) = run(&noisy(0.05)).unwrap();
        assert_ne!(moved.steps[1].action, trace.steps[1].action);
        assert_eq!(run(&noisy(0.05)).unwrap().0, moved);
        // The diagnostic's perceived scene: a pixel network's auxiliary head stands in for
        // the scene; another episode, the same one twice; refused for a mismatched head, with
        // a state noise, and for a pixel policy.
        use corvid_rl::aux_state::AuxTargetSet;
        let eyes = Network::new(
            NetConfig {
                aux_outputs: AuxTargetSet::SceneAndPinch.outputs(),
                ..NetConfig::default()
            },
            5,
        );
        let perceiver = |targets| Perceiver {
            net: &eyes,
            norm: &norm,
            targets,
            parts: corvid_rl::aux_state::ScenePart::ALL,
            handle: corvid_rl::aux_state::HandleFrom::Gap,
        };
        let seeing = |p: Perceiver<'_>, noise: Option<StateNoise>| {
            run(&Agent::Network {
                net: &net,
                norm: &norm,
                state_norm: Some(&state_norm),
                mode: ActionMode::Sample,
                noise_correlation: 0.0,
                claws_open_until_m: None,
                state_noise: noise,
                perceived_by: Some(p),
            })
        };
        let (seen, _) = seeing(perceiver(AuxTargetSet::SceneAndPinch), None).unwrap();
        assert_ne!(seen.steps[1].action, trace.steps[1].action);
        assert_eq!(
            seeing(perceiver(AuxTargetSet::SceneAndPinch), None)
                .unwrap()
                .0,
            seen
        );
        // Only the object perceived: its error moves the object, not the steps the policy's
        // grasp depends on first, and the run is still its own (repeatable).
        let object_only = Perceiver {
            parts: corvid_rl::aux_state::ScenePart::parse("object").unwrap(),
            ..perceiver(AuxTargetSet::SceneAndPinch)
        };
        let (object_seen, _) = seeing(object_only, None).unwrap();
        assert_ne!(object_seen.steps[1].action, trace.steps[1].action);
        assert_ne!(object_seen.steps[1].action, seen.steps[1].action);
        assert_eq!(seeing(object_only, None).unwrap().0, object_seen);
        let e = seeing(perceiver(AuxTargetSet::Scene), None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("auxiliary head"), "{e}");
        let e = seeing(
            perceiver(AuxTargetSet::SceneAndPinch),
            Some(StateNoise::new(0.01, false).unwrap()),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("choose one"), "{e}");
        let e = run(&Agent::Network {
            net: &eyes,
            norm: &norm,
            state_norm: None,
            mode: ActionMode::Mean,
            noise_correlation: 0.0,
            claws_open_until_m: None,
            state_noise: None,
            perceived_by: Some(perceiver(AuxTargetSet::SceneAndPinch)),
        })
        .unwrap_err()
        .to_string();
        assert!(e.contains("pixel policy"), "{e}");
        // In the PD action mode the env gets the PD law's torques, not the raw outputs.
        let pd = Network::new(
            NetConfig {
                joint_offset_actions: true,
                ..config
            },
            3,
        );
        let pd_agent = Agent::Network {
            net: &pd,
            norm: &norm,
            state_norm: Some(&state_norm),
            mode: ActionMode::Mean,
            noise_correlation: 0.0,
            claws_open_until_m: None,
            state_noise: None,
            perceived_by: None,
        };
        let (pd_trace, _) = run(&pd_agent).unwrap();
        let first = pd_trace.steps[0].action;
        let mut f = pd.forward(&[], &[0.0; PROPRIO_IN], 1);
        let mut env = Env::new(ToolChoice::Fixed(ToolKind::T));
        env.set_obs_mode(ObsMode::State);
        let (obs, _) = env.reset(Some(2), None).unwrap();
        pd.critic_from_state(&mut f, &state_norm.normalize(&obs.state));
        assert_eq!(first, policy::pd_torques(&f.mean, &obs.state));
        // With an action repeat of 3 the sampled action changes only every third step, from
        // the hand-over on (here a hand-over 40 steps before the expert's success).
        let held = Network::new(
            NetConfig {
                action_repeat: 3,
                ..config
            },
            3,
        );
        let held_agent = Agent::Network {
            net: &held,
            norm: &norm,
            state_norm: Some(&state_norm),
            mode: ActionMode::Sample,
            noise_correlation: 0.0,
            claws_open_until_m: None,
            state_noise: None,
            perceived_by: None,
        };
        let handover = Some(Handover::BeforeSuccess { steps: 40 });
        let (trace, from) =
            run_episode_from(&held_agent, tool.clone(), 2, handover, &StartSettings::V0).unwrap();
        let policy_steps: Vec<[f32; 4]> = trace.steps[from as usize..]
            .iter()
            .map(|s| s.action)
            .collect();
        assert!(
            from > 0 && policy_steps.len() > 9,
            "{from}, {}",
            policy_steps.len()
        );
        for (k, pair) in policy_steps.windows(2).enumerate() {
            let changed = pair[0] != pair[1];
            assert_eq!(changed, (k + 1) % 3 == 0, "policy step {}", k + 1);
        }
    }
}
