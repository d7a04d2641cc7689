//! The environment checker, in the spirit of Gymnasium's `check_env`: spaces, seed
//! determinism, step determinism, observations that are not constant, initial states that
//! vary, render shapes, and bad input rejected with an error.

use crate::env::{Env, ToolChoice, ACTION_DIM, PIXELS_LEN, PROPRIO_DIM, PROPRIO_HIGH, PROPRIO_LOW};
use crate::params::*;
use crate::render::Renderer;
use crate::tool::ToolKind;
use crate::EnvError;

/// One check's outcome.
#[derive(Debug, Clone)]
pub struct CheckResult {
    /// What was checked.
    pub name: &'static str,
    /// Whether it passed.
    pub passed: bool,
    /// Details (the failure's reason, or a short summary).
    pub detail: String,
}

/// A fixed pseudo-random action sequence for the checks and benchmarks: smooth torques, and a
/// gripper that opens and closes every 40 steps.
pub fn probe_action(t: usize) -> [f32; 4] {
    let x = t as f32;
    [
        (x * 0.37).sin(),
        (x * 0.23).cos(),
        (x * 0.51).sin(),
        if (t / 40) % 2 == 0 { -1.0 } else { 1.0 },
    ]
}

/// A rollout's trace digest, images and proprioception.
type Rollout = (u64, Vec<Vec<u8>>, Vec<[f32; 8]>);

fn rollout(seed: u64, tool: ToolChoice, steps: usize) -> Result<Rollout, EnvError> {
    let mut env = Env::new(tool);
    env.set_recording(true);
    let (obs, _) = env.reset(Some(seed), None)?;
    let mut pixels = vec![obs.pixels];
    let mut proprio = vec![obs.proprio];
    for t in 0..steps {
        let s = env.step(&probe_action(t))?;
        pixels.push(s.obs.pixels);
        proprio.push(s.obs.proprio);
        if s.terminated || s.truncated {
            break;
        }
    }
    let digest = env.trace().map(|t| t.digest()).unwrap_or(0);
    Ok((digest, pixels, proprio))
}

/// Runs every check; the result lists each one.
pub fn check_env() -> Vec<CheckResult> {
    let mut out = Vec::new();
    let mut push = |name: &'static str, r: Result<String, String>| {
        let (passed, detail) = match r {
            Ok(d) => (true, d),
            Err(d) => (false, d),
        };
        out.push(CheckResult {
            name,
            passed,
            detail,
        });
    };

    push(
        "spaces",
        (|| {
            let mut env = Env::new(ToolChoice::Random);
            let (obs, _) = env.reset(Some(0), None).map_err(|e| e.to_string())?;
            if obs.pixels.len() != PIXELS_LEN || obs.proprio.len() != PROPRIO_DIM {
                return Err(format!(
                    "observation has {} pixels bytes and {} proprio values",
                    obs.pixels.len(),
                    obs.proprio.len()
                ));
            }
            if obs.proprio.iter().any(|v| !v.is_finite()) {
                return Err("non-finite proprioception".into());
            }
            // A violent rollout stays inside the documented bounds.
            let mut probe = Env::new(ToolChoice::Fixed(ToolKind::I));
            probe.reset(Some(4), None).map_err(|e| e.to_string())?;
            for t in 0..300 {
                let swing = if t % 50 < 25 { 1.0 } else { -1.0 };
                let a = [swing, (t as f32 * 0.3).sin(), -swing, (t % 7) as f32 - 3.0];
                let s = probe.step(&a).map_err(|e| e.to_string())?;
                for (i, v) in s.obs.proprio.iter().enumerate() {
                    if !(PROPRIO_LOW[i]..=PROPRIO_HIGH[i]).contains(v) {
                        return Err(format!(
                            "proprio[{i}] = {v} outside [{}, {}]",
                            PROPRIO_LOW[i], PROPRIO_HIGH[i]
                        ));
                    }
                }
            }
            let s = env
                .step(&[1.0, -1.0, 0.5, 1.0])
                .map_err(|e| e.to_string())?;
            if !s.reward.is_finite() {
                return Err("non-finite reward".into());
            }
            Ok(format!("pixels u8 [{OBS_HEIGHT}, {OBS_WIDTH}, 3], proprio f32 [{PROPRIO_DIM}], action f32 [{ACTION_DIM}] in [-1, 1]"))
        })(),
    );

    push(
        "seed determinism",
        (|| {
            let a = rollout(11, ToolChoice::Random, 200).map_err(|e| e.to_string())?;
            let b = rollout(11, ToolChoice::Random, 200).map_err(|e| e.to_string())?;
            if a.0 != b.0 || a.1 != b.1 {
                return Err("the same seed and actions gave different episodes".into());
            }
            Ok(format!("trace digest {:016x} twice", a.0))
        })(),
    );

    push(
        "step determinism across resets",
        (|| {
            // The same seed after other episodes ran in the same env gives the same episode.
            let mut env = Env::new(ToolChoice::Fixed(ToolKind::T));
            env.set_recording(true);
            let mut digests = Vec::new();
            for warmup in [0usize, 3] {
                for _ in 0..warmup {
                    env.reset(None, None).map_err(|e| e.to_string())?;
                    env.step(&probe_action(1)).map_err(|e| e.to_string())?;
                }
                env.reset(Some(5), None).map_err(|e| e.to_string())?;
                for t in 0..100 {
                    env.step(&probe_action(t)).map_err(|e| e.to_string())?;
                }
                digests.push(env.trace().map(|t| t.digest()).unwrap_or(0));
            }
            if digests[0] != digests[1] {
                return Err("reset(seed) did not restore the episode".into());
            }
            Ok("reset(seed=5) reproduces after other episodes".into())
        })(),
    );

    push(
        "observations not constant",
        (|| {
            let (_, pixels, proprio) =
                rollout(3, ToolChoice::Fixed(ToolKind::I), 120).map_err(|e| e.to_string())?;
            if pixels.windows(2).all(|w| w[0] == w[1]) {
                return Err("pixels never change".into());
            }
            let first = proprio[0];
            let varying = (0..8)
                .filter(|&i| proprio.iter().any(|p| p[i] != first[i]))
                .count();
            if varying < 8 {
                return Err(format!("only {varying} of 8 proprioceptive values change"));
            }
            let distinct: std::collections::HashSet<u8> = pixels[0].iter().copied().collect();
            if distinct.len() < 7 {
                return Err(format!(
                    "the first image has only {} distinct byte values",
                    distinct.len()
                ));
            }
            Ok("pixels and all 8 proprioceptive values vary".into())
        })(),
    );

    push(
        "initial states vary",
        (|| {
            let mut env = Env::new(ToolChoice::Random);
            env.reset(Some(0), None).map_err(|e| e.to_string())?;
            let mut starts = std::collections::HashSet::new();
            let mut tools = std::collections::HashSet::new();
            let mut halves = std::collections::HashSet::new();
            for _ in 0..40 {
                let (_, info) = env.reset(None, None).map_err(|e| e.to_string())?;
                starts.insert((
                    info.points.object[0].to_bits(),
                    info.points.handle[0].to_bits(),
                ));
                tools.insert(info.tool);
                halves.insert(info.start_half);
            }
            if starts.len() < 40 || tools.len() < 4 || halves.len() < 2 {
                return Err(format!(
                    "{} distinct starts, {} tools, {} halves in 40 resets",
                    starts.len(),
                    tools.len(),
                    halves.len()
                ));
            }
            Ok("40 distinct starts, all 4 tools, both arena halves".into())
        })(),
    );

    push(
        "render shapes",
        (|| {
            let mut env = Env::new(ToolChoice::Fixed(ToolKind::LLeft));
            env.reset(Some(1), None).map_err(|e| e.to_string())?;
            for scale in [1u32, 4, 8] {
                let frame = env.render(scale).ok_or("no frame")?;
                let r = Renderer::new(scale);
                if frame.len() != (r.width() * r.height() * 3) as usize
                    || r.width() != OBS_WIDTH as u32 * scale
                {
                    return Err(format!("scale {scale}: {} bytes", frame.len()));
                }
            }
            Ok("48×55, 192×220 and 384×440 RGB frames".into())
        })(),
    );

    push(
        "bad input is an error",
        (|| {
            let mut env = Env::new(ToolChoice::Fixed(ToolKind::T));
            if !matches!(env.step(&[0.0; 4]), Err(EnvError::NotReset)) {
                return Err("step before reset was accepted".into());
            }
            env.reset(Some(0), None).map_err(|e| e.to_string())?;
            for bad in [
                vec![f32::NAN, 0.0, 0.0, 0.0],
                vec![0.0, f32::INFINITY, 0.0, 0.0],
                vec![0.0; 3],
                vec![0.0; 5],
            ] {
                if !matches!(env.step(&bad), Err(EnvError::BadAction(_))) {
                    return Err(format!("action {bad:?} was accepted"));
                }
            }
            Ok("NaN, infinity, wrong lengths and step-before-reset rejected".into())
        })(),
    );
    out
}
