"""RLlib PPO smoke test: one training iteration on the state observations, 2 env runners."""

import pathlib
import sys

import pytest

ray = pytest.importorskip("ray", reason="RLlib is installed by pip install ./python[test]")
pytest.importorskip("ray.rllib")
pytest.importorskip("torch")

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "examples"))
import rllib_ppo  # noqa: E402


def test_one_ppo_iteration_samples_the_env():
    ray.init(num_cpus=2, include_dashboard=False, configure_logging=False, log_to_driver=False)
    try:
        algo = rllib_ppo.build(env_runners=2, batch=128, minibatch=64, epochs=1, seed=0)
        try:
            r = algo.train()
            assert r["env_runners"]["num_env_steps_sampled_lifetime"] >= 128
        finally:
            algo.stop()
    finally:
        ray.shutdown()
