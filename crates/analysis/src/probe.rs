//! How discoverable is the grasp? Simple exploration policies on ReachDrag-v0, and the share of
//! their episodes that reach req1 (the pinch point at the handle) and req2 (the grasp), with the
//! distribution of the closest approach of the pinch point to the handle. The measure of the
//! grasp's discoverability for every env variant (`corvid probe grasp`).
//!
//! Policies (actions in [−1, 1]⁴: three joint torques and the gripper, > 0 closes):
//! - `random`: i.i.d. N(0, 1) per dimension each step (clipped by the env);
//! - `correlated`: a ← 0.95·a + 0.3·ε, ε ~ N(0, 1) (temporally correlated torques);
//! - `open-claws`: `correlated` with the gripper held open (−1);
//! - `held-K`: i.i.d. N(0, 1) actions, each held for K steps (white noise at a slower control
//!   rate: what a Gaussian policy explores with an action repeat of K);
//! - `stateless-insertion`: the label of the SAC recipes' relabelled cloning taken as the
//!   policy, everywhere ([`corvid_env::expert::Expert::insertion_label`] with no distance
//!   bound, the expert's gains × [`LABELLER_GAIN_SCALE`]; claws shut where it gives no label):
//!   how far the labels alone would carry a learner that fitted them exactly;
//!   `stateless-approach` the approach's label
//!   ([`corvid_env::expert::Expert::approach_label`]: the expert's route planned afresh from
//!   each state) outside the insertion's domain;
//! - a network: a checkpoint's policy, sampling its Gaussian (an untrained network of the
//!   paper's is a checkpoint at update 0 or a few updates in).

use rayon::prelude::*;
use serde::Serialize;

use corvid_env::rng::Rng;
use corvid_env::start::StartSettings;
use corvid_env::{Env, EnvError, ObsMode, ToolChoice, ToolKind};

use crate::eval::{self, Agent};
use crate::stats::wilson;

/// An exploration policy of the probe.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProbePolicy {
    /// I.i.d. N(0, 1) actions.
    Random,
    /// a ← 0.95a + 0.3ε.
    Correlated,
    /// `Correlated` with the claws held open.
    OpenClaws,
    /// I.i.d. N(0, 1) actions, each held for this many steps.
    Held(u32),
    /// The stateless insertion's label as the policy, with no distance bound.
    StatelessInsertion,
    /// [`corvid_env::expert::Expert::approach_label`] as the policy (the expert's approach
    /// planned afresh from each state, then the insertion), the label everywhere.
    StatelessApproach,
}

/// [`ProbePolicy::StatelessApproach`]'s insertion domain (m of the insertion's distance): the
/// SAC recipes' `sac_bc_relabel_max_distance_m`.
pub const APPROACH_PROBE_INSERTION_DOMAIN_M: f32 = 0.15;

/// The gain scale of [`ProbePolicy::StatelessInsertion`]'s labeller: the SAC recipes'
/// `sac_demo_gain_scale` (torques that do not chatter).
pub const LABELLER_GAIN_SCALE: f32 = 0.3;

impl ProbePolicy {
    /// Parses `random`, `correlated`, `open-claws` or `held-K` (K ≥ 1 steps).
    pub fn parse(name: &str) -> Result<ProbePolicy, EnvError> {
        let bad = || {
            EnvError::BadSetting(format!(
                "probe policy must be random, correlated, open-claws, held-K (K ≥ 1 steps), stateless-insertion, stateless-approach or network, got {name:?}"
            ))
        };
        match name {
            "random" => Ok(ProbePolicy::Random),
            "correlated" => Ok(ProbePolicy::Correlated),
            "open-claws" => Ok(ProbePolicy::OpenClaws),
            "stateless-insertion" => Ok(ProbePolicy::StatelessInsertion),
            "stateless-approach" => Ok(ProbePolicy::StatelessApproach),
            other => match other.strip_prefix("held-").map(str::parse::<u32>) {
                Some(Ok(k)) if k >= 1 => Ok(ProbePolicy::Held(k)),
                _ => Err(bad()),
            },
        }
    }

    /// The policy's name, as [`ProbePolicy::parse`] reads it.
    pub fn name(&self) -> String {
        match self {
            ProbePolicy::Random => "random".into(),
            ProbePolicy::Correlated => "correlated".into(),
            ProbePolicy::OpenClaws => "open-claws".into(),
            ProbePolicy::Held(k) => format!("held-{k}"),
            ProbePolicy::StatelessInsertion => "stateless-insertion".into(),
            ProbePolicy::StatelessApproach => "stateless-approach".into(),
        }
    }
}

/// One probed episode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ProbeEpisode {
    /// The tool.
    pub tool: ToolKind,
    /// The episode's seed.
    pub seed: u64,
    /// req1 at some step.
    pub reached: bool,
    /// req2 at some step.
    pub grasped: bool,
    /// Closest distance of the pinch point to the handle over the episode (m).
    pub closest_m: f32,
}

/// Quantiles of the closest approach (m).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Closest {
    /// Minimum.
    pub min: f32,
    /// 10th percentile.
    pub p10: f32,
    /// Median.
    pub median: f32,
    /// 90th percentile.
    pub p90: f32,
}

/// What the probe measured.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ProbeReport {
    /// The policy's name.
    pub policy: String,
    /// Episodes (cycling T, L_left, L_right, I).
    pub episodes: usize,
    /// Share of episodes reaching req1.
    pub reach_rate: f64,
    /// Its 95 % Wilson interval.
    pub reach_rate_ci95: [f64; 2],
    /// Share of episodes reaching req2.
    pub grasp_rate: f64,
    /// Its 95 % Wilson interval.
    pub grasp_rate_ci95: [f64; 2],
    /// The closest approach's distribution.
    pub closest_m: Closest,
    /// How the tool lay at reset (ReachDrag-v0's unless a variant was probed).
    pub start: StartSettings,
    /// Every episode.
    pub per_episode: Vec<ProbeEpisode>,
}

/// The tools of the probe's episodes, in turn.
const TOOLS: [ToolKind; 4] = [ToolKind::T, ToolKind::LLeft, ToolKind::LRight, ToolKind::I];

fn gaussian(rng: &mut Rng) -> f32 {
    // Box–Muller on the env's own generator (deterministic everywhere).
    let u1 = rng.unit().max(f32::MIN_POSITIVE);
    let u2 = rng.unit();
    (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}

/// Plays one episode of `policy` from `seed` with `tool`, the tool placed as `start` says.
pub fn probe_episode(
    policy: ProbePolicy,
    tool: ToolKind,
    seed: u64,
    start: &StartSettings,
) -> Result<ProbeEpisode, EnvError> {
    let mut env = Env::new(ToolChoice::Fixed(tool));
    env.set_start_settings(*start)?;
    env.set_obs_mode(ObsMode::State); // nothing rendered: the probe reads the state
    let (_, mut info) = env.reset(Some(seed), None)?;
    let mut rng = Rng::new(seed ^ 0x9E0B_E000_0000_0001);
    let mut a = [0.0f32; 4];
    let labeller = corvid_env::expert::Expert::new().with_gain_scale(LABELLER_GAIN_SCALE);
    let bar = start
        .handle_width_m
        .unwrap_or(corvid_env::params::TOOL_BAR_WIDTH_M);
    let dist = |i: &corvid_env::Info| {
        let (g, h) = (i.points.gripper, i.points.handle);
        ((g[0] - h[0]).powi(2) + (g[1] - h[1]).powi(2)).sqrt()
    };
    let (mut reached, mut grasped, mut closest) = (false, false, dist(&info));
    let mut t = 0u32;
    loop {
        let fresh = match policy {
            ProbePolicy::Held(k) => t % k == 0,
            ProbePolicy::StatelessInsertion | ProbePolicy::StatelessApproach => false,
            _ => true,
        };
        t += 1;
        for v in a.iter_mut().filter(|_| fresh) {
            let e = gaussian(&mut rng);
            *v = match policy {
                ProbePolicy::Random | ProbePolicy::Held(_) => e,
                _ => 0.95 * *v + 0.3 * e,
            };
        }
        if policy == ProbePolicy::OpenClaws {
            a[3] = -1.0;
        }
        if policy == ProbePolicy::StatelessApproach {
            let v = corvid_env::state_obs::state_vector(&info);
            a = labeller
                .approach_label(
                    &v,
                    bar,
                    APPROACH_PROBE_INSERTION_DOMAIN_M,
                    corvid_env::expert::APPROACH_LABEL_SPEED_SCALE,
                )
                .map_or([0.0, 0.0, 0.0, 1.0], |l| l.action);
        }
        if policy == ProbePolicy::StatelessInsertion {
            let v = corvid_env::state_obs::state_vector(&info);
            // No label: the claws are shut on the bar (hold them shut, the arm unpowered).
            a = labeller
                .insertion_label(&v, bar, f32::INFINITY)
                .map_or([0.0, 0.0, 0.0, 1.0], |l| l.action);
        }
        let step = env.step(&a)?;
        info = step.info;
        reached |= info.req.reach_tool;
        grasped |= info.req.grasp_tool;
        closest = closest.min(dist(&info));
        if step.terminated || step.truncated {
            break;
        }
    }
    Ok(ProbeEpisode {
        tool,
        seed,
        reached,
        grasped,
        closest_m: closest,
    })
}

/// Plays one episode of a network policy (sampled actions) from `seed` with `tool`, the tool
/// placed as `start` says.
pub fn probe_network_episode(
    agent: &Agent,
    tool: ToolKind,
    seed: u64,
    start: &StartSettings,
) -> Result<ProbeEpisode, EnvError> {
    let (trace, _) = eval::run_episode_from(agent, ToolChoice::Fixed(tool), seed, None, start)?;
    let mut e = ProbeEpisode {
        tool,
        seed,
        reached: false,
        grasped: false,
        closest_m: f32::INFINITY,
    };
    for s in &trace.steps {
        let (g, h) = (s.info.points.gripper, s.info.points.handle);
        e.closest_m = e
            .closest_m
            .min(((g[0] - h[0]).powi(2) + (g[1] - h[1]).powi(2)).sqrt());
        e.reached |= s.info.req.reach_tool;
        e.grasped |= s.info.req.grasp_tool;
    }
    Ok(e)
}

/// Summarises probed episodes.
pub fn report(policy: &str, per_episode: Vec<ProbeEpisode>, start: StartSettings) -> ProbeReport {
    let n = per_episode.len();
    let reached = per_episode.iter().filter(|e| e.reached).count();
    let grasped = per_episode.iter().filter(|e| e.grasped).count();
    let mut d: Vec<f32> = per_episode.iter().map(|e| e.closest_m).collect();
    d.sort_by(f32::total_cmp);
    let q = |p: f64| {
        if d.is_empty() {
            f32::NAN
        } else {
            d[((p * (d.len() - 1) as f64).round()) as usize]
        }
    };
    ProbeReport {
        policy: policy.to_string(),
        episodes: n,
        reach_rate: reached as f64 / n.max(1) as f64,
        reach_rate_ci95: wilson(reached, n),
        grasp_rate: grasped as f64 / n.max(1) as f64,
        grasp_rate_ci95: wilson(grasped, n),
        closest_m: Closest {
            min: q(0.0),
            p10: q(0.1),
            median: q(0.5),
            p90: q(0.9),
        },
        start,
        per_episode,
    }
}

/// Probes `episodes` episodes of `policy` (seeds `seed`, `seed + 1`, …; tools T, L_left,
/// L_right, I in turn), in parallel, the tool placed as `start` says.
pub fn probe(
    policy: ProbePolicy,
    episodes: usize,
    seed: u64,
    start: &StartSettings,
) -> Result<ProbeReport, EnvError> {
    start.validate()?;
    let per: Vec<ProbeEpisode> = (0..episodes)
        .into_par_iter()
        .map(|k| probe_episode(policy, TOOLS[k % 4], seed + k as u64, start))
        .collect::<Result<_, _>>()?;
    Ok(report(&policy.name(), per, *start))
}

/// [`probe`] for a network policy.
pub fn probe_network(
    agent: &Agent,
    episodes: usize,
    seed: u64,
    start: &StartSettings,
) -> Result<ProbeReport, EnvError> {
    start.validate()?;
    let per: Vec<ProbeEpisode> = (0..episodes)
        .into_par_iter()
        .map(|k| probe_network_episode(agent, TOOLS[k % 4], seed + k as u64, start))
        .collect::<Result<_, _>>()?;
    Ok(report("network", per, *start))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_probe_is_deterministic_and_its_distances_are_the_envs() {
        let a = probe(ProbePolicy::OpenClaws, 8, 3, &StartSettings::V0).unwrap();
        let b = probe(ProbePolicy::OpenClaws, 8, 3, &StartSettings::V0).unwrap();
        assert_eq!(a, b);
        assert_eq!(a.episodes, 8);
        assert_eq!(a.per_episode[1].tool, ToolKind::LLeft);
        let c = &a.closest_m;
        assert!(c.min <= c.p10 && c.p10 <= c.median && c.median <= c.p90);
        // A closest approach is within the arena and positive.
        assert!(c.min > 0.0 && c.p90 < 1.5, "{c:?}");
        // Reaching the handle means coming within req1's distance of it at some step.
        for e in &a.per_episode {
            if e.reached {
                assert!(e.closest_m < 0.06, "{e:?}");
            }
            assert!(!e.grasped || e.reached);
        }
        let r = probe(ProbePolicy::Random, 4, 3, &StartSettings::V0).unwrap();
        assert_ne!(r.per_episode[0].closest_m, a.per_episode[0].closest_m);
        assert!(ProbePolicy::parse("greedy").is_err());
        assert_eq!(ProbePolicy::parse("held-4").unwrap(), ProbePolicy::Held(4));
        assert_eq!(ProbePolicy::Held(4).name(), "held-4");
        for name in ["stateless-insertion", "stateless-approach"] {
            assert_eq!(ProbePolicy::parse(name).unwrap().name(), name);
        }
        // The labels as the policy: the approach's grasps at least as often as the insertion's.
        let i = probe(ProbePolicy::StatelessInsertion, 8, 0, &StartSettings::V0).unwrap();
        let s = probe(ProbePolicy::StatelessApproach, 8, 0, &StartSettings::V0).unwrap();
        assert!(
            s.grasp_rate >= 0.75 && s.grasp_rate >= i.grasp_rate,
            "{} {}",
            s.grasp_rate,
            i.grasp_rate
        );
        for bad in ["held-0", "held-", "held-x"] {
            assert!(ProbePolicy::parse(bad).is_err(), "{bad}");
        }
        // Held for one step is the random policy, draw for draw.
        let h1 = probe(ProbePolicy::Held(1), 4, 3, &StartSettings::V0).unwrap();
        assert_eq!(h1.per_episode, r.per_episode);
        // A variant changes the starts and is reported; bad settings are an error.
        let radial = StartSettings {
            tool_angle_spread_rad: 0.2,
            ..StartSettings::V0
        };
        let v = probe(ProbePolicy::OpenClaws, 8, 3, &radial).unwrap();
        assert_eq!(v.start, radial);
        assert_ne!(v.per_episode, a.per_episode);
        let bad = StartSettings {
            tool_angle_spread_rad: f32::NAN,
            ..StartSettings::V0
        };
        assert!(probe(ProbePolicy::Random, 4, 3, &bad).is_err());
    }
}
