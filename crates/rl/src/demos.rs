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
use corvid_env::{Env, EnvError, ObsMode, ToolChoice};

use crate::sac::Replay;
use crate::trainer::TrainConfig;

/// Mixed into the run's seed for the demonstration episodes' env seeds (apart from the
/// workers' own episodes, which are seeded from `seed · 1000`).
const DEMO_SEED_SALT: u64 = 0xDE30_5EED_0000_0000;

/// Episodes tried per demonstration wanted before giving up (the expert succeeds in 88–96 %
/// of its episodes with any gain scale the config may name that still solves the task).
const MAX_TRIES_PER_EPISODE: usize = 4;

/// One expert episode from the reset of env seed `seed`: its transitions (raw state, the
/// expert's action clamped to [−1, 1], the env's reward, the next raw state, terminated), or
/// `None` if the expert did not succeed.
type Transition = (Vec<f32>, [f32; 4], f32, Vec<f32>, bool);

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
    let (mut obs, mut info) = env.reset(Some(seed), None)?;
    let mut out = Vec::new();
    loop {
        let shape = env
            .tool_shape()
            .cloned()
            .expect("an env mid-episode has its tool"); // reset above
        let a = expert.act(&info, &shape).map(|v| v.clamp(-1.0, 1.0));
        let step = env.step(&a)?;
        out.push((
            obs.state.to_vec(),
            a,
            step.reward,
            step.obs.state.to_vec(),
            step.terminated,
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
/// `sac_demo_gain_scale`, in the run's reward shaping and start settings. Failed episodes are
/// skipped (as the curriculum skips them). Deterministic: episode i is env seed
/// `(seed ^ salt) + i`, and the order of the kept ones is that of i.
pub fn expert_demonstrations(config: &TrainConfig) -> Result<Replay, EnvError> {
    let wanted = config.sac_demo_episodes;
    let tools: Vec<ToolChoice> = config
        .workers
        .iter()
        .map(|w| ToolChoice::parse(w))
        .collect::<Result<_, _>>()?;
    let base = config.seed ^ DEMO_SEED_SALT;
    let mut demos = Replay::new(usize::MAX);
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
            for (s, a, r, s2, t) in &ep {
                demos.push(s, a, *r, s2, *t);
            }
            kept += 1;
        }
    }
    Ok(demos)
}
