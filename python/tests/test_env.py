"""The Gymnasium contract of corvid/ReachDrag-v0 and its vector env."""

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import corvid


def actions(n, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(-1, 1, size=(n, 4)).astype(np.float32)


def test_registered_and_spaces():
    env = gymnasium.make("corvid/ReachDrag-v0", tool="T", render_mode="rgb_array")
    obs, info = env.reset(seed=0)
    assert obs["pixels"].shape == (55, 48, 3) and obs["pixels"].dtype == np.uint8
    assert obs["proprio"].shape == (8,) and obs["proprio"].dtype == np.float32
    assert env.observation_space.contains(obs)
    assert env.action_space == gymnasium.spaces.Box(-1, 1, (4,), np.float32)
    frame = env.render()
    assert frame.shape == (440, 384, 3) and frame.dtype == np.uint8
    for key in ("req1_reach_tool", "req4_object_reach_target", "r_c1", "p_G", "p_T", "grasping", "start_half"):
        assert key in info
    assert isinstance(info["p_O"], tuple) and isinstance(info["grasping"], bool)


@pytest.mark.parametrize("tool", ["T", "L_left", "L_right", "I", "random"])
def test_gymnasium_env_checker_passes_without_warnings(tool):
    env = gymnasium.make("corvid/ReachDrag-v0", tool=tool, render_mode="rgb_array").unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env, skip_render_check=False)


@pytest.mark.parametrize("obs_mode", ["state", "pixels_state"])
def test_state_observations_pass_the_checker_and_follow_the_same_episode(obs_mode):
    env = gymnasium.make("corvid/ReachDrag-v0", tool="L_left", obs_mode=obs_mode).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env, skip_render_check=True)
    pixels = corvid.ReachDragEnv(tool="L_left")
    other = corvid.ReachDragEnv(tool="L_left", obs_mode=obs_mode)
    po, _ = pixels.reset(seed=3)
    so, info = other.reset(seed=3)
    state = so if obs_mode == "state" else so["state"]
    names = corvid.STATE_NAMES
    assert state.shape == (len(names),) and state.dtype == np.float32
    assert other.observation_space.contains(so)
    assert np.array_equal(state[:8], po["proprio"])  # joints and claw first, as in proprio
    assert state[names.index("tool_is_L_left")] == 1.0
    assert tuple(state[[names.index("object_x_m"), names.index("object_y_m")]]) == pytest.approx(info["p_O"])
    for a in actions(30, seed=3):
        po, pr, _, _, _ = pixels.step(a)
        so, sr, _, _, sinfo = other.step(a)
        state = so if obs_mode == "state" else so["state"]
        assert pr == sr and np.array_equal(state[:8], po["proprio"])
        assert tuple(state[[names.index("pinch_x_m"), names.index("pinch_y_m")]]) == pytest.approx(sinfo["p_G"])
    if obs_mode == "pixels_state":
        assert np.array_equal(so["pixels"], po["pixels"])
    with pytest.raises(ValueError, match="obs_mode"):
        corvid.ReachDragEnv(obs_mode="depth")


def test_vector_env_state_mode():
    venv = corvid.ReachDragVectorEnv(3, tool="T", obs_mode="state")
    obs, _ = venv.reset(seed=5)
    assert obs.shape == (3, len(corvid.STATE_NAMES)) and venv.observation_space.contains(obs)
    single = corvid.ReachDragEnv(tool="T", obs_mode="state")
    first, _ = single.reset(seed=6)
    assert np.array_equal(obs[1], first)
    obs, rewards, _, _, _ = venv.step(actions(3))
    assert obs.shape == (3, len(corvid.STATE_NAMES)) and rewards.shape == (3,)


@pytest.mark.parametrize("obs_mode", ["pixels", "state"])
def test_pickle_and_deepcopy_rebuild_the_env_exactly(obs_mode):
    import copy
    import pickle

    env = gymnasium.make("corvid/ReachDrag-v0", tool="random", obs_mode=obs_mode, reward_shaping_scale=0.2)
    env.reset(seed=11)
    env.reset()  # an unseeded episode: the stream continues, the copy must continue it too
    for a in actions(37, seed=1):
        env.step(a)
    copies = [pickle.loads(pickle.dumps(env)), copy.deepcopy(env)]
    for a in actions(50, seed=2):
        want = env.step(a)
        for c in copies:
            got = c.step(a)
            if obs_mode == "pixels":
                assert np.array_equal(got[0]["pixels"], want[0]["pixels"])
                assert np.array_equal(got[0]["proprio"], want[0]["proprio"])
            else:
                assert np.array_equal(got[0], want[0])
            assert got[1:4] == want[1:4] and got[4] == want[4]
    # A fresh, never reset env pickles too, and its first episode is the original's.
    fresh = corvid.ReachDragEnv(tool="I")
    twin = pickle.loads(pickle.dumps(fresh))
    assert np.array_equal(fresh.reset(seed=4)[0]["pixels"], twin.reset(seed=4)[0]["pixels"])
    with pytest.raises(ValueError, match="pickled"):
        fresh._env.__setstate__("{not json")


def test_start_settings_change_the_starts_pickle_and_reject_bad_input():
    v0 = corvid.ReachDragEnv(tool="T", obs_mode="state")
    aligned = corvid.ReachDragEnv(tool="T", obs_mode="state", start={"arm_behind_handle_m": 0.14})
    radial = corvid.ReachDragEnv(
        tool="T", obs_mode="state", start={"tool_angle_spread_rad": 0.3, "handle_radius_m": (0.2, 0.3)}
    )
    s0, s1, s2 = (e.reset(seed=5)[0] for e in (v0, aligned, radial))
    assert not np.array_equal(s0, s1) and not np.array_equal(s0, s2)
    # The default start is v0's.
    assert np.array_equal(s0, corvid.ReachDragEnv(tool="T", obs_mode="state", start={}).reset(seed=5)[0])
    # A pickled variant env continues as the original.
    import pickle

    aligned.step(np.zeros(4, np.float32))
    twin = pickle.loads(pickle.dumps(aligned))
    for a in actions(20, seed=3):
        assert np.array_equal(aligned.step(a)[0], twin.step(a)[0])
    with pytest.raises(ValueError, match="unknown start settings"):
        corvid.ReachDragEnv(start={"claw_length": 0.1})
    with pytest.raises(ValueError, match="handle_radius_m"):
        corvid.ReachDragEnv(start={"handle_radius_m": (0.3, 0.2)})
    with pytest.raises(ValueError, match="arm_behind_handle_m"):
        corvid.ReachDragEnv(start={"arm_behind_handle_m": 0.01})
    # The aligned pose blended halfway to upright is a third start; a blend needs the aligned one.
    half = corvid.ReachDragEnv(
        tool="T", obs_mode="state", start={"arm_behind_handle_m": 0.14, "arm_upright_blend": 0.5}
    )
    s3 = half.reset(seed=5)[0]
    assert not np.array_equal(s3, s1) and not np.array_equal(s3, s0)
    with pytest.raises(ValueError, match="arm_upright_blend"):
        corvid.ReachDragEnv(start={"arm_upright_blend": 0.5})
    with pytest.raises(ValueError, match="arm_upright_blend"):
        corvid.ReachDragEnv(start={"arm_behind_handle_m": 0.14, "arm_upright_blend": 1.5})


def test_a_gripper_variant_draws_its_claws_and_rejects_bad_geometry():
    wide = {"claw_length_m": 0.09, "claw_max_opening_m": 0.06}
    v0 = corvid.ReachDragEnv(tool="I", render_mode="rgb_array")
    var = corvid.ReachDragEnv(tool="I", render_mode="rgb_array", start=wide)
    v0.reset(seed=2)
    var.reset(seed=2)
    # The claws are drawn longer and wider apart, and the episode is the variant's.
    assert not np.array_equal(v0.render(), var.render())
    for a in actions(30, seed=1):
        var.step(a)
    import pickle

    twin = pickle.loads(pickle.dumps(var))
    for a in actions(20, seed=4):
        assert np.array_equal(var.step(a)[0]["pixels"], twin.step(a)[0]["pixels"])
    with pytest.raises(ValueError, match="claw_length_m"):
        corvid.ReachDragEnv(start={"claw_length_m": 0.2})
    with pytest.raises(ValueError, match="claw_max_opening_m"):
        corvid.ReachDragEnv(start={"claw_max_opening_m": 0.01})


def test_a_narrower_handle_is_drawn_narrower_and_survives_pickling():
    narrow = {"handle_width_m": 0.017}
    v0 = corvid.ReachDragEnv(tool="T", render_mode="rgb_array")
    var = corvid.ReachDragEnv(tool="T", render_mode="rgb_array", start=narrow)
    v0.reset(seed=3)
    var.reset(seed=3)
    assert not np.array_equal(v0.render(), var.render())
    for a in actions(20, seed=2):
        var.step(a)
    import pickle

    twin = pickle.loads(pickle.dumps(var))
    for a in actions(20, seed=5):
        assert np.array_equal(var.step(a)[0]["pixels"], twin.step(a)[0]["pixels"])
    with pytest.raises(ValueError, match="handle_width_m"):
        corvid.ReachDragEnv(start={"handle_width_m": 0.01})


def test_a_finer_arena_is_drawn_larger_keeps_its_size_and_survives_pickling():
    finer = {"arena_metres_per_pixel": 0.02}
    v0 = corvid.ReachDragEnv(tool="T", render_mode="rgb_array")
    var = corvid.ReachDragEnv(tool="T", render_mode="rgb_array", start=finer)
    o0, _ = v0.reset(seed=3)
    o1, _ = var.reset(seed=3)
    assert o0["pixels"].shape == o1["pixels"].shape
    assert not np.array_equal(o0["pixels"], o1["pixels"])
    for a in actions(20, seed=2):
        var.step(a)
    import pickle

    twin = pickle.loads(pickle.dumps(var))
    for a in actions(20, seed=5):
        assert np.array_equal(var.step(a)[0]["pixels"], twin.step(a)[0]["pixels"])
    for bad in (0.01, 0.03):
        with pytest.raises(ValueError, match="arena_metres_per_pixel"):
            corvid.ReachDragEnv(start={"arena_metres_per_pixel": bad})


def rollout(env, seed, n=120):
    obs, _ = env.reset(seed=seed)
    out = [obs["pixels"].copy()]
    rewards = []
    for a in actions(n, seed=seed):
        obs, r, term, trunc, _ = env.step(a)
        out.append(obs["pixels"].copy())
        rewards.append(r)
        if term or trunc:
            break
    return np.stack(out), np.array(rewards)


def test_seeded_determinism():
    a = rollout(corvid.ReachDragEnv(tool="random"), 7)
    b = rollout(corvid.ReachDragEnv(tool="random"), 7)
    c = rollout(corvid.ReachDragEnv(tool="random"), 8)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.array_equal(a[0][0], c[0][0])
    # Without a seed the stream continues: the next episode differs.
    env = corvid.ReachDragEnv(tool="I")
    first, _ = env.reset(seed=1)
    second, _ = env.reset()
    assert not np.array_equal(first["proprio"], second["proprio"]) or not np.array_equal(first["pixels"], second["pixels"])


def test_bad_input_raises_clear_errors():
    env = corvid.ReachDragEnv(tool="T")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([0, np.nan, 0, 0], dtype=np.float32))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3, dtype=np.float32))
    with pytest.raises(TypeError, match="dtype"):
        env.step(np.array(["a", "b", "c", "d"]))
    with pytest.raises(ValueError, match="tool"):
        corvid.ReachDragEnv(tool="hammer")
    with pytest.raises(ValueError, match="render_mode"):
        corvid.ReachDragEnv(render_mode="human")
    venv = corvid.ReachDragVectorEnv(2, tool="T")
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros((3, 4), dtype=np.float32))
    with pytest.raises(ValueError, match="num_envs"):
        corvid.ReachDragVectorEnv(0)
    with pytest.raises(ValueError, match="shaping scale"):
        corvid.ReachDragEnv(tool="T", reward_shaping_scale=-1.0)


def test_reward_shaping_scale_changes_the_reward_only():
    paper = corvid.ReachDragEnv(tool="T")
    short = corvid.ReachDragEnv(tool="T", reward_shaping_scale=0.2)
    paper.reset(seed=4)
    short.reset(seed=4)
    action = np.array([0.3, -0.2, 0.1, -1.0], dtype=np.float32)
    for _ in range(5):
        oa, ra, *_ = paper.step(action)
        ob, rb, *_ = short.step(action)
        assert np.array_equal(oa["proprio"], ob["proprio"])
        assert rb < ra


def test_vector_env_matches_single_envs_with_next_step_autoreset():
    tools = ["T", "I", "L_left"]
    venv = corvid.ReachDragVectorEnv(len(tools), tool=tools)
    singles = [corvid.ReachDragEnv(tool=t) for t in tools]
    vobs, _ = venv.reset(seed=[10, 11, 12])
    sobs = [e.reset(seed=10 + i)[0] for i, e in enumerate(singles)]
    for i in range(len(tools)):
        assert np.array_equal(vobs["pixels"][i], sobs[i]["pixels"])
    done = [False] * len(tools)
    resets_seen = 0
    # 505 steps: every env is truncated at 500 and autoreset on the next step.
    for t, a in enumerate(actions(505, seed=3)):
        batch = np.repeat(a[None], len(tools), axis=0)
        vobs, vrew, vterm, vtrunc, _ = venv.step(batch)
        for i, e in enumerate(singles):
            if done[i]:
                obs, _ = e.reset()
                r, term, trunc = 0.0, False, False
                done[i] = False
                resets_seen += 1
            else:
                obs, r, term, trunc, _ = e.step(a)
                done[i] = term or trunc
            assert np.array_equal(vobs["pixels"][i], obs["pixels"]), (t, i)
            assert np.array_equal(vobs["proprio"][i], obs["proprio"])
            assert vrew[i] == pytest.approx(r) and vterm[i] == term and vtrunc[i] == trunc
    assert resets_seen >= len(tools)


def test_vector_env_spaces_and_infos():
    venv = corvid.ReachDragVectorEnv(4, tool="random")
    obs, infos = venv.reset(seed=0)
    assert venv.observation_space.contains(obs)
    assert obs["pixels"].shape == (4, 55, 48, 3)
    assert infos["grasping"].shape == (4,) and infos["_grasping"].all()
    assert infos["p_O"].shape == (4, 2) and len(infos["tool"]) == 4
    single = corvid.ReachDragEnv(tool="random")
    _, info0 = single.reset(seed=0)
    assert tuple(infos["p_O"][0]) == pytest.approx(info0["p_O"])
    obs, r, term, trunc, infos = venv.step(venv.action_space.sample())
    assert r.shape == (4,) and term.dtype == bool


def test_stable_baselines3_ppo_runs():
    sb3 = pytest.importorskip("stable_baselines3")
    env = gymnasium.make("corvid/ReachDrag-v0", tool="T")
    model = sb3.PPO("MultiInputPolicy", env, n_steps=64, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=256)
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(action.astype(np.float32))
