//! The Gymnasium-style contract: bad input is an error, episode ends, the vector env, traces.

use corvid_env::env::{Half, ResetOptions, PIXELS_LEN};
use corvid_env::frame_stack::PAPER_STACK;
use corvid_env::trace::Trace;
use corvid_env::vec_env::{ExpertStarts, VecEnv};
use corvid_env::{expert, Env, EnvError, ToolChoice, ToolKind, ToolShape};

#[test]
fn bad_actions_and_calls_are_errors_not_panics() {
    let mut env = Env::new(ToolChoice::Fixed(ToolKind::T));
    assert!(matches!(env.step(&[0.0; 4]), Err(EnvError::NotReset)));
    env.reset(Some(0), None).unwrap();
    let e = env.step(&[0.0, f32::NAN, 0.0, 0.0]).unwrap_err();
    assert!(e.to_string().contains("value 1 is NaN"), "{e}");
    assert!(matches!(env.step(&[0.0; 2]), Err(EnvError::BadAction(_))));
    assert!(matches!(
        env.step(&[f32::NEG_INFINITY, 0.0, 0.0, 0.0]),
        Err(EnvError::BadAction(_))
    ));
    // Out-of-range values are clipped, not rejected.
    assert!(env.step(&[5.0, -7.0, 0.0, 3.0]).is_ok());
    assert!(matches!(
        ToolChoice::parse("hammer"),
        Err(EnvError::UnknownTool(_))
    ));
    let mut bad = ToolKind::T.shape();
    bad.rects.clear();
    let opts = ResetOptions {
        tool: Some(ToolChoice::Custom(bad)),
    };
    assert!(matches!(
        env.reset(Some(1), Some(opts)),
        Err(EnvError::BadToolShape(_))
    ));
    for bad in [0.0, -0.2, f32::NAN, f32::INFINITY] {
        let e = env.set_shaping_scale(bad).unwrap_err();
        assert!(e.to_string().contains("reward shaping scale"), "{e}");
    }
    assert_eq!(env.shaping_scale(), corvid_env::task::K_W_M);
}

#[test]
fn the_shaping_scale_changes_rewards_not_dynamics() {
    let run = |scale: Option<f32>| {
        let mut env = Env::new(ToolChoice::Fixed(ToolKind::T));
        if let Some(k) = scale {
            env.set_shaping_scale(k).unwrap();
        }
        env.reset(Some(3), None).unwrap();
        let mut out = Vec::new();
        for t in 0..40 {
            let a = [(t as f32 * 0.1).sin(), 0.5, -0.3, 1.0];
            let s = env.step(&a).unwrap();
            out.push((s.info.state.joints, s.reward));
        }
        out
    };
    let (paper, short) = (run(None), run(Some(0.2)));
    for ((qa, ra), (qb, rb)) in paper.iter().zip(&short) {
        assert_eq!(qa, qb);
        assert!(
            rb < ra,
            "a shorter scale lowers r_c1 away from the handle: {ra} vs {rb}"
        );
    }
}

#[test]
fn truncation_at_500_steps_and_no_step_after_the_end() {
    let mut env = Env::new(ToolChoice::Fixed(ToolKind::I));
    env.reset(Some(3), None).unwrap();
    let mut last = None;
    for _ in 0..500 {
        last = Some(env.step(&[0.0, 0.0, 0.0, -1.0]).unwrap());
    }
    let last = last.unwrap();
    assert!(last.truncated && !last.terminated && last.info.step == 500);
    assert!(matches!(env.step(&[0.0; 4]), Err(EnvError::EpisodeOver)));
}

#[test]
fn success_terminates_with_the_bonus() {
    let mut env = Env::new(ToolChoice::Fixed(ToolKind::T));
    let mut found = false;
    for seed in 0..10 {
        let r = expert::run_episode(&mut env, seed, false).unwrap();
        if r.success {
            let info = env.info().unwrap();
            assert!(info.req.object_reach_target && info.success);
            assert_eq!(info.terms.stage, 4);
            assert_eq!(info.terms.reward, 300.0 + 3.0 * (500 - r.steps) as f32);
            found = true;
            break;
        }
    }
    assert!(found, "the expert succeeds within 10 seeds");
}

#[test]
fn vector_env_matches_single_envs_and_keeps_final_observations() {
    let tools = vec![
        ToolChoice::Fixed(ToolKind::T),
        ToolChoice::Fixed(ToolKind::I),
    ];
    let mut venv = VecEnv::new(tools.clone(), PAPER_STACK);
    let first = venv.reset(100).unwrap();
    let mut singles: Vec<Env> = tools.into_iter().map(Env::new).collect();
    for (i, env) in singles.iter_mut().enumerate() {
        let (obs, _) = env.reset(Some(100 + i as u64), None).unwrap();
        assert_eq!(&first[i].0.pixels[..PIXELS_LEN], &obs.pixels[..]);
    }
    assert!(matches!(
        venv.step(&[[0.0; 4]]),
        Err(EnvError::BadAction(_))
    ));
    let mut ended = 0;
    for t in 0..520 {
        let a = [((t as f32) * 0.1).sin(), 0.3, -0.2, 1.0];
        let out = venv.step(&[a, a]).unwrap();
        for (i, env) in singles.iter_mut().enumerate() {
            let s = env.step(&a).unwrap();
            assert_eq!(out[i].reward, s.reward);
            assert_eq!(out[i].info, s.info);
            if s.terminated || s.truncated {
                ended += 1;
                let fin = out[i].final_obs.as_ref().expect("final observation kept");
                assert_eq!(
                    &fin.pixels[(PAPER_STACK - 1) * PIXELS_LEN..],
                    &s.obs.pixels[..]
                );
                // The next observation is the new episode's first: all stacked frames equal.
                let o = &out[i].obs.pixels;
                assert_eq!(&o[..PIXELS_LEN], &o[(PAPER_STACK - 1) * PIXELS_LEN..]);
                env.reset(None, None).unwrap();
            } else {
                assert!(out[i].final_obs.is_none());
            }
        }
    }
    assert!(ended >= 2, "both envs were truncated at 500 steps");
}

#[test]
fn traces_round_trip_and_bad_files_are_clear_errors() {
    let mut env = Env::new(ToolChoice::Fixed(ToolKind::LLeft));
    expert::run_episode(&mut env, 4, true).unwrap();
    let trace = env.trace().unwrap().clone();
    assert!(!trace.steps.is_empty());
    assert!(matches!(trace.start_half, Half::Upper | Half::Lower));
    let dir = std::env::temp_dir().join(format!("corvid-trace-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("episode.json");
    trace.save(&path).unwrap();
    let back = Trace::load(&path).unwrap();
    assert_eq!(back.digest(), trace.digest());
    std::fs::write(&path, "{\"format\": \"something-else\"").unwrap();
    assert!(matches!(Trace::load(&path), Err(EnvError::Trace(_))));
    assert!(matches!(
        Trace::load(&dir.join("missing.json")),
        Err(EnvError::Io(..))
    ));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_tool_from_a_description_file_needs_no_code() {
    // A long hook: a new shape, described in TOML.
    let text = r#"
        name = "hook"
        handle = [0.035, 0.0]
        end_effector = [0.29, 0.04]
        tip_length = 0.08
        [[rects]]
        cx = 0.15
        cy = 0.0
        hx = 0.15
        hy = 0.0125
        [[rects]]
        cx = 0.29
        cy = 0.03
        hx = 0.0125
        hy = 0.04
    "#;
    let shape = ToolShape::from_toml(text).unwrap();
    let mut env = Env::new(ToolChoice::Custom(shape));
    let (_, info) = env.reset(Some(2), None).unwrap();
    assert_eq!(info.tool, None);
    let s = env.step(&[0.1, 0.0, 0.0, 1.0]).unwrap();
    assert!(s.reward.is_finite());
}

#[test]
fn a_vector_env_rebuilt_from_its_logs_continues_exactly() {
    let tools = || {
        vec![
            ToolChoice::Random,
            ToolChoice::Fixed(ToolKind::LLeft),
            ToolChoice::Fixed(ToolKind::I),
        ]
    };
    let mut venv = VecEnv::new(tools(), PAPER_STACK);
    venv.reset(7).unwrap();
    // Deterministic pseudo-random actions; 520 steps cross every env's autoreset.
    let action = |t: usize, i: usize| {
        let x = ((t * 31 + i * 17) % 97) as f32 / 48.0 - 1.0;
        [x, -x, 0.5 * x, if (t / 20) % 2 == 0 { 1.0 } else { -1.0 }]
    };
    for t in 0..520 {
        let acts: Vec<[f32; 4]> = (0..3).map(|i| action(t, i)).collect();
        venv.step(&acts).unwrap();
    }
    let logs = venv.logs().to_vec();
    assert!(
        logs.iter().all(|l| l.actions.len() == 20),
        "autoreset cleared the logs"
    );
    let (mut rebuilt, current) = VecEnv::restore(
        tools(),
        PAPER_STACK,
        logs,
        corvid_env::task::K_W_M,
        Default::default(),
        corvid_env::ObsMode::Pixels,
    )
    .unwrap();
    for (env, (_, info)) in venv.envs().iter().zip(&current) {
        assert_eq!(env.info().unwrap(), info);
    }
    for t in 520..1100 {
        let acts: Vec<[f32; 4]> = (0..3).map(|i| action(t, i)).collect();
        let a = venv.step(&acts).unwrap();
        let b = rebuilt.step(&acts).unwrap();
        for (x, y) in a.iter().zip(&b) {
            assert_eq!(x.obs, y.obs, "step {t}");
            assert_eq!(x.info, y.info, "step {t}");
            assert_eq!(x.reward.to_bits(), y.reward.to_bits());
        }
    }
    // A log that does not fit is an error.
    let mut bad = venv.logs().to_vec();
    bad.pop();
    assert!(VecEnv::restore(
        tools(),
        PAPER_STACK,
        bad,
        corvid_env::task::K_W_M,
        Default::default(),
        corvid_env::ObsMode::Pixels,
    )
    .is_err());
}

#[test]
fn an_action_repeat_of_n_is_n_single_steps_of_the_same_action() {
    let (repeat, decisions) = (3u32, 200usize); // 600 env steps: the episode truncates once
    let action = |t: usize| {
        let x = ((t * 13) % 41) as f32 / 20.0 - 1.0;
        [
            x,
            0.5 - x,
            -0.5 * x,
            if (t / 7) % 2 == 0 { 1.0 } else { -1.0 },
        ]
    };
    for kind in [ToolKind::T, ToolKind::I] {
        let tools = || vec![ToolChoice::Fixed(kind)];
        let mut held = VecEnv::new(tools(), PAPER_STACK);
        held.set_action_repeat(repeat).unwrap();
        held.set_obs_mode(corvid_env::ObsMode::State);
        let mut single = VecEnv::new(tools(), PAPER_STACK);
        single.set_obs_mode(corvid_env::ObsMode::State);
        held.reset(3).unwrap();
        single.reset(3).unwrap();
        let mut ends = 0;
        for t in 0..decisions {
            let h = held.step(&[action(t)]).unwrap().swap_remove(0);
            // The same action, one env step at a time, for as many steps as it was held.
            let (mut reward, mut paper, mut grasped, mut last) = (0.0f32, 0.0f32, false, None);
            for _ in 0..h.env_steps {
                let s = single.step(&[action(t)]).unwrap().swap_remove(0);
                reward += s.reward;
                paper += corvid_env::task::reward(&s.info.points, &s.info.req, s.info.step).reward;
                grasped |= s.info.req.grasp_tool;
                last = Some(s);
            }
            let s = last.unwrap();
            assert!(
                h.env_steps == repeat || h.terminated || h.truncated,
                "decision {t}: {} env steps without an episode's end",
                h.env_steps
            );
            assert_eq!(h.obs, s.obs, "decision {t}");
            assert_eq!(h.info, s.info, "decision {t}");
            assert_eq!((h.terminated, h.truncated), (s.terminated, s.truncated));
            assert!((h.reward - reward).abs() <= 1e-4 * reward.abs().max(1.0));
            assert!((h.paper_reward - paper).abs() <= 1e-4 * paper.abs().max(1.0));
            assert_eq!(h.grasped_tool, grasped);
            ends += usize::from(h.truncated || h.terminated);
        }
        assert!(ends >= 1, "{kind:?}: the episode should end once");
        // Every env step is logged: the logs rebuild the env where it is.
        assert_eq!(held.logs(), single.logs());
        let (rebuilt, current) = VecEnv::restore(
            tools(),
            PAPER_STACK,
            held.logs().to_vec(),
            corvid_env::task::K_W_M,
            Default::default(),
            corvid_env::ObsMode::State,
        )
        .unwrap();
        assert_eq!(held.envs()[0].info().unwrap(), &current[0].1);
        drop(rebuilt);
    }
    let mut venv = VecEnv::new(vec![ToolChoice::Random], PAPER_STACK);
    assert!(venv.set_action_repeat(0).is_err());
    assert!(venv
        .set_action_repeat(corvid_env::vec_env::MAX_ACTION_REPEAT + 1)
        .is_err());
}

#[test]
fn success_anchored_starts_begin_k_steps_before_the_experts_success() {
    use corvid_env::vec_env::StartAnchor;
    let tools = || {
        [ToolKind::T, ToolKind::LLeft, ToolKind::LRight, ToolKind::I]
            .map(ToolChoice::Fixed)
            .to_vec()
    };
    let k = 7;
    let starts = ExpertStarts {
        probability: 1.0,
        max_rewind_steps: k,
        min_rewind_steps: k,
        anchor: StartAnchor::Success,
        ..ExpertStarts::default()
    };
    let mut venv = VecEnv::new(tools(), PAPER_STACK);
    assert!(venv
        .set_expert_starts(ExpertStarts {
            min_rewind_steps: k + 1,
            ..starts
        })
        .is_err());
    venv.set_expert_starts(starts).unwrap();
    let first = venv.reset(5).unwrap();
    let mut started = 0;
    for (i, ((_, info), log)) in first.iter().zip(venv.logs()).enumerate() {
        // The expert's own episode from the same reset.
        let mut env = Env::new(tools()[i].clone());
        env.set_rng(log.rng_at_reset.clone());
        let (_, reset_info) = env.reset(None, None).unwrap();
        match corvid_env::expert::solve_actions(&mut env, reset_info).unwrap() {
            Some(solved) => {
                started += 1;
                assert_eq!(
                    log.expert_steps as usize,
                    solved.len() - k as usize,
                    "env {i}"
                );
                assert_eq!(&log.actions[..], &solved[..solved.len() - k as usize]);
                assert_eq!(info.step, log.expert_steps);
                assert!(!info.req.object_reach_target, "not yet a success");
            }
            None => assert_eq!(log.expert_steps, 0, "a failed expert episode is no start"),
        }
        // Drawn as an expert start, whether or not the expert got there.
        assert!(!log.drawn_from_reset, "env {i}");
    }
    assert!(started >= 3, "only {started} of 4 experts succeeded");
    let mut plain = VecEnv::new(tools(), PAPER_STACK);
    plain.reset(5).unwrap();
    assert!(plain.logs().iter().all(|l| l.drawn_from_reset));
    // Replaying the expert's last k actions from the handover succeeds.
    let mut replay = VecEnv::new(tools(), PAPER_STACK);
    replay.set_expert_starts(starts).unwrap();
    replay.reset(5).unwrap();
    for i in 0..4 {
        let mut env = Env::new(tools()[i].clone());
        env.set_rng(venv.logs()[i].rng_at_reset.clone());
        let (_, reset_info) = env.reset(None, None).unwrap();
        if let Some(solved) = corvid_env::expert::solve_actions(&mut env, reset_info).unwrap() {
            let tail = &solved[solved.len() - k as usize..];
            let mut ended = false;
            for a in tail {
                let mut acts = [[0.0, 0.0, 0.0, -1.0]; 4];
                acts[i] = *a;
                let out = replay.step(&acts).unwrap();
                ended = out[i].terminated;
                if ended {
                    break;
                }
            }
            assert!(
                ended,
                "env {i}: the expert's last {k} actions succeed from the start"
            );
            break;
        }
    }
}

#[test]
fn a_grasp_share_hands_some_success_anchored_starts_over_before_the_grasp() {
    use corvid_env::vec_env::StartAnchor;
    let tools = || {
        [ToolKind::T, ToolKind::LLeft, ToolKind::LRight, ToolKind::I]
            .map(ToolChoice::Fixed)
            .to_vec()
    };
    let success = ExpertStarts {
        probability: 1.0,
        max_rewind_steps: 30,
        min_rewind_steps: 1,
        anchor: StartAnchor::Success,
        ..ExpertStarts::default()
    };
    // Every start grasp-anchored, 0 to 5 steps before the expert's closing step.
    let grasp = ExpertStarts {
        grasp_share: 1.0,
        grasp_max_rewind_steps: 5,
        ..success
    };
    let mut venv = VecEnv::new(tools(), PAPER_STACK);
    venv.set_expert_starts(grasp).unwrap();
    venv.reset(11).unwrap();
    let mut anchored = 0;
    for (i, log) in venv.logs().iter().enumerate() {
        let mut env = Env::new(tools()[i].clone());
        env.set_rng(log.rng_at_reset.clone());
        let (_, reset_info) = env.reset(None, None).unwrap();
        match corvid_env::expert::approach_actions(&mut env, reset_info).unwrap() {
            Some(approach) => {
                anchored += 1;
                assert!(log.grasp_anchored, "env {i}");
                let before = approach.len() - log.expert_steps as usize;
                assert!(before <= 5, "env {i}: {before} steps before the grasp");
                assert_eq!(&log.actions[..], &approach[..log.expert_steps as usize]);
            }
            None => assert!(!log.grasp_anchored && log.expert_steps == 0),
        }
    }
    assert!(
        anchored >= 3,
        "only {anchored} of 4 approaches reached the handle"
    );
    // A share of 0 leaves the success-anchored starts as they were, and a share is refused
    // with a grasp anchor.
    let mut plain = VecEnv::new(tools(), PAPER_STACK);
    plain.set_expert_starts(success).unwrap();
    plain.reset(11).unwrap();
    let mut zero = VecEnv::new(tools(), PAPER_STACK);
    zero.set_expert_starts(ExpertStarts {
        grasp_share: 0.0,
        grasp_max_rewind_steps: 5,
        ..success
    })
    .unwrap();
    zero.reset(11).unwrap();
    assert_eq!(plain.logs(), zero.logs());
    assert!(plain.logs().iter().all(|l| !l.grasp_anchored));
    assert!(plain
        .set_expert_starts(ExpertStarts {
            anchor: StartAnchor::Grasp,
            ..grasp
        })
        .is_err());
}

#[test]
fn expert_starts_hand_over_at_the_handle_deterministically() {
    let tools = || {
        [ToolKind::T, ToolKind::LLeft, ToolKind::LRight, ToolKind::I]
            .map(ToolChoice::Fixed)
            .to_vec()
    };
    let all = ExpertStarts {
        probability: 1.0,
        max_rewind_steps: 0,
        ..ExpertStarts::default()
    };
    let mut venv = VecEnv::new(tools(), PAPER_STACK);
    assert!(venv
        .set_expert_starts(ExpertStarts {
            probability: 1.5,
            ..all
        })
        .is_err());
    venv.set_expert_starts(all).unwrap();
    let first = venv.reset(3).unwrap();
    let mut plain = VecEnv::new(tools(), PAPER_STACK);
    let plain_first = plain.reset(3).unwrap();
    let handovers = venv.logs().iter().filter(|l| l.expert_steps > 0).count();
    assert!(handovers >= 3, "only {handovers} of 4 expert starts");
    for (i, ((stacked, info), log)) in first.iter().zip(venv.logs()).enumerate() {
        assert_eq!(log.actions.len(), log.expert_steps as usize);
        assert_eq!(info.step, log.expert_steps);
        // The same placement, and the same stream of placements after it, as without the aid.
        assert_eq!(info.points.object, plain_first[i].1.points.object);
        assert_eq!(venv.envs()[i].rng(), plain.envs()[i].rng());
        if log.expert_steps > 0 {
            // Handed over with the rewind 0: the gripper at the handle, claws still open.
            assert!(info.req.reach_tool && !info.req.grasp_tool, "env {i}");
            assert_ne!(stacked, &plain_first[i].0);
        }
    }
    // Deterministic, and rebuilt from the logs like any episode.
    let mut again = VecEnv::new(tools(), PAPER_STACK);
    again.set_expert_starts(all).unwrap();
    again.reset(3).unwrap();
    assert_eq!(again.logs(), venv.logs());
    let (mut rebuilt, _) = VecEnv::restore(
        tools(),
        PAPER_STACK,
        venv.logs().to_vec(),
        corvid_env::task::K_W_M,
        Default::default(),
        corvid_env::ObsMode::Pixels,
    )
    .unwrap();
    rebuilt.set_expert_starts(all).unwrap();
    // Holding still for the rest of the episode crosses the autoreset into a new expert start.
    for t in 0..500 {
        let a = venv.step(&[[0.0, 0.0, 0.0, -1.0]; 4]).unwrap();
        let b = rebuilt.step(&[[0.0, 0.0, 0.0, -1.0]; 4]).unwrap();
        for (x, y) in a.iter().zip(&b) {
            assert_eq!(x.obs, y.obs, "step {t}");
            assert_eq!(x.info, y.info, "step {t}");
        }
    }
    assert_eq!(rebuilt.logs(), venv.logs());
    assert!(venv.logs().iter().any(|l| l.expert_steps > 0));
}
