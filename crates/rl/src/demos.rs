//! Demonstrations for SAC (`sac_demo_episodes`; a declared training aid of issue 12, not the
//! paper's): the scripted expert's successful episodes from the reset, as transitions of the
//! privileged state, kept apart from the replay buffer for the whole run. SAC draws
//! `sac_demo_batch` of them into every gradient step: into the critics' batch, and into a
//! behaviour-cloning term of the actor that only counts where the critics rate the expert's
//! action above the policy's (the Q-filter of Nair et al. 2018, "Overcoming Exploration in
//! Reinforcement Learning with Demonstrations", whose resets to demonstration states are this
//! project's reverse curriculum).
//!
//! Why: the state teachers learn the drag from the curriculum's starts and stall where they
//! must find the approach and the grasp themselves (LEARNER_NOTES, sessions 15–18), and DAgger
//! cannot copy the expert onto the student's own states, since the expert's labels depend on
//! its plan and set-point, not on the state alone (session 19). Its own episodes are
//! consistent: on them the label is what the expert did next.
//!
//! The episodes are a function of the run's seed and settings alone, so they are rebuilt, not
//! checkpointed: a resumed run draws from the same demonstrations.

use rayon::prelude::*;

use corvid_env::expert::Expert;
use corvid_env::rng::Rng;
use corvid_env::{Env, EnvError, ObsMode, ToolChoice};

use crate::sac::Replay;
use crate::trainer::TrainConfig;

/// Mixed into the run's seed for the demonstration episodes' env seeds (apart from the
/// workers' own episodes, which are seeded from `seed · 1000`).
pub(crate) const DEMO_SEED_SALT: u64 = 0xDE30_5EED_0000_0000;

/// Episodes tried per demonstration wanted before giving up (the expert succeeds in 88–96 %
/// of its episodes with any gain scale the config may name that still solves the task).
const MAX_TRIES_PER_EPISODE: usize = 4;

/// Steps a flipped gripper command lasts once begun (`sac_demo_gripper_flip`, only while the
/// expert's command is to keep the claws open): long enough for the claws to close on nothing
/// (≈ 10 steps from open to shut).
pub const GRIPPER_FLIP_STEPS: u32 = 20;

/// Mixed into an episode's env seed for its noise generator.
const NOISE_SEED_SALT: u64 = 0x0DA7_0000_0000_0001;

/// One transition: raw state, the executed action, the learner's reward (the env's, or the
/// insertion-shaped one: `TrainConfig::learner_reward`), the next raw state,
/// terminated, and the expert's own action there (the behaviour-cloning target).
type Transition = (Vec<f32>, [f32; 4], f32, Vec<f32>, bool, [f32; 4]);

/// One expert episode from the reset of env seed `seed`: its transitions, or `None` if the
/// expert did not succeed. With DART's noise (`sac_demo_action_noise`, `sac_demo_gripper_flip`)
/// the executed action is the expert's perturbed — Gaussian noise on the torques (clamped),
/// and, before the grasp, spells of [`GRIPPER_FLIP_STEPS`] with the claws shut — while the
/// target stays the expert's own action: the demonstrations then hold the states a policy
/// drifts into (claws shut away from the handle, a pose off the expert's path) with the
/// expert's way back from them.
fn expert_episode(
    config: &TrainConfig,
    tool: ToolChoice,
    seed: u64,
) -> Result<Option<Vec<Transition>>, EnvError> {
    let mut env = Env::new(tool);
    env.set_obs_mode(ObsMode::State);
    env.set_shaping_scale(config.reward_shaping_scale_m)?;
    env.set_start_settings(config.start_settings())?;
    let mut expert = Expert::new();
    if config.sac_demo_gain_scale != 1.0 {
        expert = expert.with_gain_scale(config.sac_demo_gain_scale);
    }
    if config.sac_demo_stateless_insert {
        expert = expert.with_stateless_insert();
    }
    let (mut obs, mut info) = env.reset(Some(seed), None)?;
    let mut noise = Rng::new(seed ^ NOISE_SEED_SALT);
    let (sd, flip) = (config.sac_demo_action_noise, config.sac_demo_gripper_flip);
    let mut flipped_steps_left = 0u32;
    // The action mode that turns a demonstration's action into the env's command.
    let net = config.net_config();
    let mut out = Vec::new();
    loop {
        let shape = env
            .tool_shape()
            .cloned()
            .expect("an env mid-episode has its tool"); // reset above
                                                        // In the PD offset and joint-target modes the policy's actions (and so the
                                                        // demonstrations' actions and targets) are set-points, which the PD law turns into
                                                        // the env's torques.
        let target = if config.joint_target_actions {
            let (q, gripper) = expert.act_as_joint_targets(&info, &shape);
            let a = crate::policy::action_of_joint_target(q);
            [a[0], a[1], a[2], gripper]
        } else if config.joint_offset_actions {
            expert.act_as_joint_offsets(&info, &shape, crate::policy::PD_OFFSET_MAX_RAD)
        } else {
            expert.act(&info, &shape)
        }
        .map(|v| v.clamp(-1.0, 1.0));
        let mut a = target;
        if sd > 0.0 {
            for v in &mut a[..3] {
                *v = (*v + sd * crate::policy::standard_normal(&mut noise)).clamp(-1.0, 1.0);
            }
        }
        if flip > 0.0 {
            // Spells begin only while the expert keeps the claws open (before its grasp):
            // the learned teachers' failure is closing them there; a spell that opened the
            // claws on a held tool would drop it, and few such episodes succeed.
            if flipped_steps_left == 0 && target[3] < 0.0 && noise.unit() < flip {
                flipped_steps_left = GRIPPER_FLIP_STEPS;
            }
            if flipped_steps_left > 0 {
                a[3] = -a[3];
                flipped_steps_left -= 1;
            }
        }
        let executed = crate::policy::env_command(&net, &a, &obs.state);
        let step = env.step(&executed)?;
        out.push((
            obs.state.to_vec(),
            a,
            config.learner_reward(step.reward, &step.info)
                + config.insertion_potential_term(&obs.state, &step.obs.state, step.terminated),
            step.obs.state.to_vec(),
            step.terminated,
            target,
        ));
        if step.terminated {
            return Ok(Some(out));
        }
        if step.truncated {
            return Ok(None);
        }
        (obs, info) = (step.obs, step.info);
    }
}

/// The run's demonstrations: `sac_demo_episodes` successful expert episodes from the reset,
/// their tools taken in turn from the workers' tool choices, the expert's gains scaled by
/// `sac_demo_gain_scale`, in the run's reward shaping and start settings, with DART's noise
/// if asked. Failed episodes are skipped (as the curriculum skips them). Deterministic:
/// episode i is env seed `(seed ^ salt) + i`, and the order of the kept ones is that of i.
/// Returns the transitions (executed actions) and, with noise, their behaviour-cloning
/// targets (ACTION_DIM each; empty without noise, where the targets are the actions).
pub fn expert_demonstrations(config: &TrainConfig) -> Result<(Replay, Vec<f32>), EnvError> {
    let wanted = config.sac_demo_episodes;
    let tools: Vec<ToolChoice> = config
        .workers
        .iter()
        .map(|w| ToolChoice::parse(w))
        .collect::<Result<_, _>>()?;
    let base = config.seed ^ DEMO_SEED_SALT;
    let mut demos = Replay::new(usize::MAX);
    let mut targets = Vec::new();
    let noisy = config.sac_demo_action_noise > 0.0 || config.sac_demo_gripper_flip > 0.0;
    let mut kept = 0;
    let mut next = 0usize;
    // In rounds of `wanted − kept` episodes (in parallel; each is a function of its index).
    while kept < wanted {
        if next >= wanted * MAX_TRIES_PER_EPISODE {
            return Err(EnvError::BadAction(format!(
                "sac_demo_episodes: the expert succeeded in only {kept} of {next} episodes (sac_demo_gain_scale {})",
                config.sac_demo_gain_scale
            )));
        }
        let round: Vec<usize> = (next..next + (wanted - kept)).collect();
        next += round.len();
        let episodes: Vec<Option<Vec<Transition>>> = round
            .par_iter()
            .map(|&i| {
                let tool = tools[i % tools.len()].clone();
                expert_episode(config, tool, base.wrapping_add(i as u64))
            })
            .collect::<Result<_, _>>()?;
        for ep in episodes.into_iter().flatten() {
            for (s, a, r, s2, t, target) in &ep {
                demos.push(s, a, *r, s2, *t);
                if noisy {
                    targets.extend_from_slice(target);
                }
            }
            kept += 1;
        }
    }
    Ok((demos, targets))
}
