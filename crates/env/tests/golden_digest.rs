//! Golden test: a fixed rollout (seed, tool, actions) must give bit-identical trajectories, and
//! its digest must equal the committed constant. A change of dynamics, reward or sampler shows
//! up here: if it was intended, bump the environment version (CHANGELOG.md) and the constant.

use corvid_env::{Env, ToolChoice, ToolKind};

/// Digest of `rollout()` for ReachDrag-v0.
const GOLDEN_DIGEST: u64 = 0x5773_6f60_e226_791b;

fn action(t: usize) -> [f32; 4] {
    let x = t as f32;
    [
        (x * 0.11).sin(),
        (x * 0.07).cos() * 0.8,
        (x * 0.19).sin() * 0.6,
        if t % 90 < 45 { -1.0 } else { 1.0 },
    ]
}

fn rollout(tool: ToolKind, seed: u64) -> u64 {
    let mut env = Env::new(ToolChoice::Fixed(tool));
    env.set_recording(true);
    env.reset(Some(seed), None).unwrap();
    for t in 0..300 {
        let s = env.step(&action(t)).unwrap();
        if s.terminated || s.truncated {
            break;
        }
    }
    env.trace().unwrap().digest()
}

#[test]
fn same_seed_and_actions_give_bit_identical_traces() {
    for tool in ToolKind::ALL {
        assert_eq!(rollout(tool, 9), rollout(tool, 9), "{tool:?}");
    }
    assert_ne!(rollout(ToolKind::T, 9), rollout(ToolKind::T, 10));
}

#[test]
fn fixed_rollout_matches_the_golden_digest() {
    let d = rollout(ToolKind::T, 42);
    assert_eq!(d, GOLDEN_DIGEST, "trace digest changed: got {d:#018x}");
}
