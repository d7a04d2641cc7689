"""RLlib helpers: an env creator that RLlib's env-runner workers import by name.

    import corvid.rllib
    corvid.rllib.register()        # registers "corvid-reachdrag" with Ray Tune's env registry
    PPOConfig().environment(corvid.rllib.ENV_NAME, env_config={"tool": "random", "obs_mode": "state"})

The creator lives in the installed package (not in a script), so each worker can unpickle it:
every node of a cluster needs ``pip install ./python``.
"""

from __future__ import annotations

#: The name the env is registered under.
ENV_NAME = "corvid-reachdrag"


def make_env(env_config):
    """ReachDrag-v0 from an RLlib ``env_config``: ``tool`` (default ``"random"``) and
    ``obs_mode`` (default ``"state"``: RLlib's default MLP encoder reads it as it is)."""
    import corvid

    return corvid.ReachDragEnv(
        tool=env_config.get("tool", "random"),
        obs_mode=env_config.get("obs_mode", "state"),
    )


def register() -> str:
    """Registers :func:`make_env` as :data:`ENV_NAME` with Ray; returns the name."""
    from ray.tune.registry import register_env

    register_env(ENV_NAME, make_env)
    return ENV_NAME
