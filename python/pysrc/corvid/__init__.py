"""Corvid's ReachDrag-v0 as a Gymnasium environment, running the Rust core.

``import corvid`` registers ``corvid/ReachDrag-v0``::

    env = gymnasium.make("corvid/ReachDrag-v0", tool="T", render_mode="rgb_array")

The observation is a ``Dict`` of ``pixels`` (uint8, 55x48x3) and ``proprio`` (float32, 8: the
angles of j1, j2, j3 and the claw opening, then their rates); the action is ``Box(-1, 1, (4,))``
(three joint torques, and the gripper: > 0 closes).  Frame stacking is left to Gymnasium's own
wrapper.  ``ReachDragVectorEnv`` steps N environments in Rust threads with the GIL released.

``obs_mode="state"`` gives the privileged state instead, a float32 ``Box`` of
``len(STATE_NAMES)`` entries named with their units in ``STATE_NAMES`` (joints, claw, the
gripper's pinch point, the tool's pose, velocity, handle point and kind, the object's position and
velocity; metres, radians, seconds) and renders nothing; ``obs_mode="pixels_state"`` gives a
``Dict`` of all three (for an asymmetric critic).  The state is a training aid: the paper's agent
sees pixels and proprioception only.
"""

from __future__ import annotations

import math
from typing import Any, Optional, Sequence, Union

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import _core

__all__ = ["ReachDragEnv", "ReachDragVectorEnv", "TOOLS", "ENV_ID", "OBS_MODES", "STATE_NAMES", "train"]

#: Tool names accepted by ``tool=``.
TOOLS = ("T", "L_left", "L_right", "I", "random")
#: The Gymnasium id.
ENV_ID = "corvid/ReachDrag-v0"
#: Pixels per observation pixel of ``render()`` frames.
RENDER_SCALE = 8

OBS_HEIGHT, OBS_WIDTH = 55, 48
#: Accepted ``obs_mode=`` values.
OBS_MODES = ("pixels", "state", "pixels_state")
#: The entries of the state observation, in order, each named with its unit.
STATE_NAMES = tuple(_core.STATE_NAMES)

# ReachDrag-v0's range of the handle's distance from the arm's base (m), the default of ``start``.
V0_HANDLE_RADIUS_M = tuple(_core.V0_HANDLE_RADIUS_M)


def _check_obs_mode(obs_mode: str) -> str:
    if not isinstance(obs_mode, str) or obs_mode not in OBS_MODES:
        raise ValueError(f"obs_mode must be one of {OBS_MODES}, got {obs_mode!r}")
    return obs_mode


def _state_space() -> spaces.Box:
    low = np.array(_core.STATE_LOW, dtype=np.float32)
    high = np.array(_core.STATE_HIGH, dtype=np.float32)
    return spaces.Box(low, high, (len(STATE_NAMES),), np.float32)


def _observation_space(obs_mode: str = "pixels") -> spaces.Space:
    if obs_mode == "state":
        return _state_space()
    parts = {
        "pixels": spaces.Box(0, 255, (OBS_HEIGHT, OBS_WIDTH, 3), np.uint8),
        "proprio": spaces.Box(
            np.array(_core.PROPRIO_LOW, dtype=np.float32), np.array(_core.PROPRIO_HIGH, dtype=np.float32), (8,), np.float32
        ),
    }
    if obs_mode == "pixels_state":
        parts["state"] = _state_space()
    return spaces.Dict(parts)


def _observation(obs_mode: str, pixels, proprio, state):
    """The observation of `obs_mode` from the core's arrays (single or batched)."""
    if obs_mode == "state":
        return state
    obs = {"pixels": pixels, "proprio": proprio}
    if obs_mode == "pixels_state":
        obs["state"] = state
    return obs


def _core_mode(obs_mode: str) -> str:
    # The core renders in "pixels"; "pixels_state" needs the image too.
    return "state" if obs_mode == "state" else "pixels"


def _action_space() -> spaces.Box:
    return spaces.Box(-1.0, 1.0, (4,), np.float32)


def _check_tool(tool: str) -> str:
    if not isinstance(tool, str) or tool not in TOOLS:
        raise ValueError(f"tool must be one of {TOOLS}, got {tool!r}")
    return tool


def _as_action(action: Any, shape: tuple) -> np.ndarray:
    """A float32 array of `shape`, or a clear error: wrong dtype, wrong shape, NaN or inf."""
    arr = np.asarray(action)
    if arr.dtype.kind not in "fiu":
        raise TypeError(f"action must be a real numeric array, got dtype {arr.dtype}")
    if arr.shape != shape:
        raise ValueError(f"action must have shape {shape}, got {arr.shape}")
    arr = arr.astype(np.float32, copy=False)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"action must be finite, got {arr.tolist()}")
    return np.ascontiguousarray(arr)


class ReachDragEnv(gymnasium.Env):
    """The ReachDrag task: grasp a tool and drag an out-of-reach object into the target strip.

    Args:
        tool: ``"T"``, ``"L_left"``, ``"L_right"``, ``"I"`` or ``"random"`` (uniform each episode).
        render_mode: ``None`` or ``"rgb_array"`` (``render()`` returns a 440x384x3 frame).
        tool_shape: optional TOML description of a custom tool (see ``crates/env/src/tool.rs``);
            overrides ``tool``.
        obs_mode: ``"pixels"`` (the paper's), ``"state"`` or ``"pixels_state"`` (see the module).
        start: optional start-state variant (``None``: ReachDrag-v0's), a dict with any of
            ``tool_angle_spread_rad`` (the tool's angle around the radial direction; π or more is
            v0's uniform angle), ``handle_radius_m`` ((min, max) distance of the handle from the
            arm's base, within v0's 0.16–0.31 m), ``arm_behind_handle_m`` (start the open
            gripper aligned with the handle this far behind it), ``claw_length_m`` (0.06–0.09 m;
            req1's radius is half of it), ``claw_max_opening_m`` (0.035–0.06 m, each claw's
            inner face from the centre line), ``handle_width_m`` (0.017–0.025 m, the built-in
            tools' bar width) and ``arena_metres_per_pixel`` (0.016–0.025: the arena's scale;
            the arm keeps its size, so a finer scale shrinks the arena around it and draws it
            larger, and the paper's k_w, the arena's width, follows), ``arm_upright_blend``
            (0–1, with ``arm_behind_handle_m``: the start pose that fraction of the way, joint
            by joint, from the aligned pose to v0's upright one). See
            ``docs/ENV_NOTES.md``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 100}

    def __init__(
        self,
        tool: str = "random",
        render_mode: Optional[str] = None,
        tool_shape: Optional[str] = None,
        reward_shaping_scale: Optional[float] = None,
        obs_mode: str = "pixels",
        start: Optional[dict] = None,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.tool = _check_tool(tool) if tool_shape is None else tool
        self.obs_mode = _check_obs_mode(obs_mode)
        self.render_mode = render_mode
        self.observation_space = _observation_space(self.obs_mode)
        self.action_space = _action_space()
        self._env = _core.RustEnv(
            self.tool if tool_shape is None else "T", tool_shape, RENDER_SCALE, _core_mode(self.obs_mode)
        )
        if reward_shaping_scale is not None:
            # k_w of the shaping terms (m); None keeps the paper's (the arena width, 1.15 m).
            self._env.set_shaping_scale(float(reward_shaping_scale))
        if start is not None:
            known = {
                "tool_angle_spread_rad",
                "handle_radius_m",
                "arm_behind_handle_m",
                "claw_length_m",
                "claw_max_opening_m",
                "handle_width_m",
                "arena_metres_per_pixel",
                "arm_upright_blend",
            }
            unknown = set(start) - known
            if unknown:
                raise ValueError(f"unknown start settings {sorted(unknown)} (known: {sorted(known)})")
            radius = start.get("handle_radius_m", V0_HANDLE_RADIUS_M)
            def opt(name):
                value = start.get(name)
                return None if value is None else float(value)

            self._env.set_start_settings(
                float(start.get("tool_angle_spread_rad", math.pi)),
                [float(radius[0]), float(radius[1])],
                opt("arm_behind_handle_m"),
                opt("claw_length_m"),
                opt("claw_max_opening_m"),
                opt("handle_width_m"),
                opt("arena_metres_per_pixel"),
                opt("arm_upright_blend"),
            )
        self._seeded = False

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        if seed is None and not self._seeded:
            # Gymnasium semantics: no seed at first reset means fresh entropy.
            seed = int(self.np_random.integers(0, 2**63 - 1))
        if seed is not None:
            if not isinstance(seed, (int, np.integer)) or seed < 0:
                raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
            self._seeded = True
        tool = None
        if options:
            unknown = set(options) - {"tool"}
            if unknown:
                raise ValueError(f"unknown reset options {sorted(unknown)} (known: 'tool')")
            tool = _check_tool(options.get("tool", self.tool))
        pixels, proprio, state, info = self._env.reset(None if seed is None else int(seed), tool)
        return _observation(self.obs_mode, pixels, proprio, state), info

    def step(self, action):
        act = _as_action(action, (4,))
        pixels, proprio, state, reward, terminated, truncated, info = self._env.step(act.tolist())
        obs = _observation(self.obs_mode, pixels, proprio, state)
        return obs, float(reward), bool(terminated), bool(truncated), info

    def render(self):
        if self.render_mode == "rgb_array":
            return self._env.render()
        return None


class ReachDragVectorEnv(VectorEnv):
    """``num_envs`` ReachDrag environments stepped in Rust threads (the GIL is released).

    Autoreset follows Gymnasium's default (``AutoresetMode.NEXT_STEP``): the step after an
    episode ends resets that sub-environment and returns its first observation, reward 0.
    Infos are in Gymnasium's vector form, built in Rust: each key maps to an array over the
    sub-environments (points ``p_G`` ... ``p_T`` as ``[num_envs, 2]`` arrays) with a ``_key`` mask.

    Args:
        num_envs: number of sub-environments.
        tool: a tool name for all, or a sequence of ``num_envs`` names.
        obs_mode: ``"pixels"``, ``"state"`` or ``"pixels_state"`` (see the module).
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int, tool: Union[str, Sequence[str]] = "random", obs_mode: str = "pixels"):
        if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        tools = [tool] * num_envs if isinstance(tool, str) else list(tool)
        if len(tools) != num_envs:
            raise ValueError(f"expected {num_envs} tools, got {len(tools)}")
        self.tools = [_check_tool(t) for t in tools]
        self.num_envs = int(num_envs)
        self.obs_mode = _check_obs_mode(obs_mode)
        self.single_observation_space = _observation_space(self.obs_mode)
        self.single_action_space = _action_space()
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._envs = _core.RustVecEnv(self.tools, _core_mode(self.obs_mode))
        self._seeded = False

    def reset(self, *, seed: Union[int, Sequence[Optional[int]], None] = None, options: Optional[dict] = None):
        super().reset(seed=seed if isinstance(seed, (int, np.integer)) else None)
        if options:
            raise ValueError("ReachDragVectorEnv.reset takes no options")
        if seed is None:
            if self._seeded:
                seeds = [None] * self.num_envs
            else:
                base = int(self.np_random.integers(0, 2**62))
                seeds = [base + i for i in range(self.num_envs)]
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = [None if s is None else int(s) for s in seed]
            if len(seeds) != self.num_envs:
                raise ValueError(f"expected {self.num_envs} seeds, got {len(seeds)}")
        self._seeded = True
        pixels, proprio, states, infos = self._envs.reset(seeds)
        return _observation(self.obs_mode, pixels, proprio, states), infos

    def step(self, actions):
        acts = _as_action(actions, (self.num_envs, 4))
        pixels, proprio, states, rewards, terminated, truncated, infos = self._envs.step(acts)
        obs = _observation(self.obs_mode, pixels, proprio, states)
        return obs, rewards.astype(np.float64), terminated, truncated, infos


def _toml_value(key: str, v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        if not np.isfinite(v):
            raise ValueError(f"config field {key!r} must be finite, got {v!r}")
        return repr(float(v))
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(key, x) for x in v) + "]"
    raise ValueError(f"config field {key!r} has an unsupported value {v!r} (use numbers, strings, booleans or lists)")


def _config_text(config: dict) -> str:
    """A flat config dict as TOML (the trainer's config has no tables)."""
    lines = []
    for k, v in config.items():
        if not isinstance(k, str):
            raise ValueError(f"config keys must be strings, got {k!r}")
        lines.append(f"{k} = {_toml_value(k, v)}")
    return "\n".join(lines) + "\n"


def train(
    config: Union[str, "os.PathLike[str]", dict, None],
    run_dir: Union[str, "os.PathLike[str]"],
    updates: Optional[int] = None,
    resume: bool = False,
    on_update: Optional[Any] = None,
    checkpoint_every: int = 100,
) -> int:
    """Trains in ``run_dir`` as ``corvid train`` does, through the same Rust run-folder code.

    Args:
        config: a TOML config's path (e.g. ``"configs/fast.toml"``) or a dict of its fields;
            ignored with ``resume=True`` (the run's own config is used).
        run_dir: the run folder (``config.toml``, ``metrics.csv``, ``tb/``, ``checkpoints/``).
        updates: overrides the config's number of updates (on resume: may extend the run).
        resume: continue the run in ``run_dir`` from its latest checkpoint.
        on_update: called after every update with its ``metrics.csv`` row as a dict.
        checkpoint_every: a checkpoint every this many updates, and at the end.

    Returns the number of updates done. The GIL is released while each update runs. A bad config
    raises ``ValueError`` naming the field.
    """
    import os

    if isinstance(config, dict):
        text, is_text = _config_text(config), True
    elif config is None:
        if not resume:
            raise ValueError("config is needed for a fresh run (None is only for resume=True)")
        text, is_text = "", False
    else:
        text, is_text = os.fspath(config), False
    if updates is not None and (not isinstance(updates, (int, np.integer)) or updates < 0):
        raise ValueError(f"updates must be a non-negative integer, got {updates!r}")
    if not isinstance(checkpoint_every, (int, np.integer)) or checkpoint_every < 1:
        raise ValueError(f"checkpoint_every must be a positive integer, got {checkpoint_every!r}")
    return _core.train(
        text,
        os.fspath(run_dir),
        None if updates is None else int(updates),
        bool(resume),
        on_update,
        int(checkpoint_every),
        is_text,
    )


gymnasium.register(id=ENV_ID, entry_point="corvid:ReachDragEnv")
