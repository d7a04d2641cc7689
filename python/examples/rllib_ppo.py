"""RLlib PPO on corvid/ReachDrag-v0 with the privileged state observations.

    python python/examples/rllib_ppo.py --iterations 50          # local Ray, 2 env runners
    python python/examples/rllib_ppo.py --address ray://HEAD:10001 --env-runners 32

RLlib's env-runner workers build the environments themselves, with the creator
`corvid.rllib.make_env` (in the installed package, so each worker can import it). The observation is `obs_mode="state"` (27 named entries, `corvid.STATE_NAMES`):
RLlib's default MLP encoder reads it as it is; the pixel observation (a Dict of an image and the
proprioception) needs a custom RLModule and is not wired here. Prints each iteration's mean
episode return and the env steps per second RLlib sampled.
"""

import argparse
import time

import ray
from ray.rllib.algorithms.ppo import PPOConfig

import corvid.rllib


def build(env_runners: int, batch: int, minibatch: int, epochs: int, seed: int):
    """A PPO algorithm on ReachDrag's state observations."""
    config = (
        PPOConfig()
        .environment(corvid.rllib.register(), env_config={"tool": "random", "obs_mode": "state"})
        .env_runners(num_env_runners=env_runners, num_envs_per_env_runner=1, rollout_fragment_length="auto")
        .training(train_batch_size_per_learner=batch, minibatch_size=minibatch, num_epochs=epochs)
        .debugging(seed=seed)
    )
    return config.build_algo()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--address", default=None, help="a Ray cluster's address (default: a local Ray)")
    ap.add_argument("--iterations", type=int, default=20)
    ap.add_argument("--env-runners", type=int, default=2)
    ap.add_argument("--batch", type=int, default=4000)
    ap.add_argument("--minibatch", type=int, default=256)
    ap.add_argument("--epochs", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    ray.init(address=args.address, include_dashboard=False)
    algo = build(args.env_runners, args.batch, args.minibatch, args.epochs, args.seed)
    try:
        for it in range(args.iterations):
            t = time.perf_counter()
            r = algo.train()
            runners = r.get("env_runners", {})
            steps = runners.get("num_env_steps_sampled", float("nan"))
            print(
                f"iteration {it + 1}: return {runners.get('episode_return_mean', float('nan')):.1f}, "
                f"{steps / (time.perf_counter() - t):.0f} env steps/s (sampling + learning)"
            )
    finally:
        algo.stop()
        ray.shutdown()


if __name__ == "__main__":
    main()
