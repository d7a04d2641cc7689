//! The behaviour classifiers on scripted episodes that perform each behaviour on purpose
//! (the expert's modes): each planted behaviour is labelled as planted.

use corvid_analysis::behaviour::{label, EpisodeLabels};
use corvid_env::expert::{run_episode_with, Expert, Mode, Phase};
use corvid_env::{Env, ToolChoice, ToolKind};

fn episode(kind: ToolKind, mode: Mode, seed: u64) -> EpisodeLabels {
    let mut env = Env::new(ToolChoice::Fixed(kind));
    run_episode_with(&mut env, seed, true, mode).unwrap();
    label(
        env.trace().unwrap(),
        &format!("{mode:?}_{}_{seed}", kind.name()),
    )
}

/// A solving episode, and whether it ended during the expert's sweep (the planted hook or
/// sweep; an episode can also succeed by luck earlier, when the held tool drags the object
/// along on its way to the sweep's start).
fn solve_episode(kind: ToolKind, seed: u64) -> (EpisodeLabels, bool) {
    let mut env = Env::new(ToolChoice::Fixed(kind));
    env.set_recording(true);
    let (_, mut info) = env.reset(Some(seed), None).unwrap();
    let shape = env.tool_shape().unwrap().clone();
    let mut expert = Expert::new();
    let in_sweep = loop {
        let a = expert.act(&info, &shape);
        let step = env.step(&a).unwrap();
        info = step.info;
        if step.terminated || step.truncated {
            break step.terminated && expert.phase() == Phase::Sweep;
        }
    };
    let e = label(
        env.trace().unwrap(),
        &format!("Solve_{}_{seed}", kind.name()),
    );
    (e, in_sweep)
}

fn names(e: &EpisodeLabels) -> Vec<&'static str> {
    e.labels.iter().map(|l| l.label).collect()
}

#[test]
fn hooks_and_sweeps_of_the_solving_expert() {
    let mut planted = 0;
    for seed in 0..5 {
        let t = solve_episode(ToolKind::T, seed);
        let i = solve_episode(ToolKind::I, seed);
        for ((e, in_sweep), want) in [(&t, "hook"), (&i, "sweep")] {
            if *in_sweep {
                assert!(e.has(want), "{}: {:?}", e.trace, names(e));
                planted += 1;
            }
            assert!(!e.has("throwing"), "{}: {:?}", e.trace, names(e));
            assert!(!e.has("never_grasped") || !e.success);
        }
    }
    assert!(
        planted >= 7,
        "only {planted} of 10 episodes succeeded by sweeping"
    );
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
