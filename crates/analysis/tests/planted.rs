//! The behaviour classifiers on scripted episodes that perform each behaviour on purpose
//! (the expert's modes): each planted behaviour is labelled as planted.

use corvid_analysis::behaviour::{label, EpisodeLabels};
use corvid_env::expert::{run_episode_with, Mode};
use corvid_env::{Env, ToolChoice, ToolKind};

fn episode(kind: ToolKind, mode: Mode, seed: u64) -> EpisodeLabels {
    let mut env = Env::new(ToolChoice::Fixed(kind));
    run_episode_with(&mut env, seed, true, mode).unwrap();
    label(
        env.trace().unwrap(),
        &format!("{mode:?}_{}_{seed}", kind.name()),
    )
}

fn names(e: &EpisodeLabels) -> Vec<&'static str> {
    e.labels.iter().map(|l| l.label).collect()
}

#[test]
fn hooks_and_sweeps_of_the_solving_expert() {
    for seed in 0..5 {
        let t = episode(ToolKind::T, Mode::Solve, seed);
        let i = episode(ToolKind::I, Mode::Solve, seed);
        for (e, want) in [(&t, "hook"), (&i, "sweep")] {
            if e.success {
                assert!(e.has(want), "{}: {:?}", e.trace, names(e));
            }
            assert!(!e.has("throwing"), "{}: {:?}", e.trace, names(e));
            assert!(!e.has("never_grasped") || !e.success);
        }
    }
}

#[test]
fn planted_hits_throws_and_corrections_are_labelled() {
    // (tool, mode, seeds where the scripted act physically happened, the label)
    let planted = [
        (ToolKind::T, Mode::Hit, vec![0, 3], "hitting"),
        (ToolKind::I, Mode::Hit, vec![0, 1, 2, 4], "hitting"),
        (ToolKind::T, Mode::Throw, vec![0, 1, 3, 4], "throwing"),
        (ToolKind::I, Mode::Throw, vec![0, 1, 2, 3, 4], "throwing"),
        (ToolKind::I, Mode::Correct, vec![2, 4], "correcting"),
    ];
    for (kind, mode, seeds, want) in planted {
        for seed in seeds {
            let e = episode(kind, mode, seed);
            assert!(e.has(want), "{}: {:?}", e.trace, names(&e));
            // Each label carries its evidence and a step range inside the episode.
            for l in &e.labels {
                assert!(!l.evidence.is_empty() && l.steps[0] <= l.steps[1]);
            }
            if mode != Mode::Throw {
                assert!(!e.has("throwing"), "{}: {:?}", e.trace, names(&e));
            }
        }
    }
}

#[test]
fn a_thrown_tool_is_not_a_hook_and_a_failed_grasp_is_a_failure_mode() {
    let e = episode(ToolKind::T, Mode::Throw, 0);
    assert!(!e.success && !e.has("hook"), "{:?}", names(&e));
    // An episode with no action at all: never grasped.
    let mut env = Env::new(ToolChoice::Fixed(ToolKind::LLeft));
    env.set_recording(true);
    env.reset(Some(3), None).unwrap();
    while !env.step(&[0.0; 4]).unwrap().truncated {}
    let idle = label(env.trace().unwrap(), "idle");
    assert!(
        idle.has("never_grasped") && !idle.success,
        "{:?}",
        names(&idle)
    );
    assert_eq!(idle.tool, "L");
}
