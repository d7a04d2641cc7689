"""Train Stable-Baselines3 PPO on corvid/ReachDrag-v0 for a few thousand steps.

    python python/examples/sb3_ppo.py --steps 4096 --tool T

PPO on raw pixels needs millions of steps for this task; this script shows the wiring.
"""

import argparse

import gymnasium
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env

import corvid  # noqa: F401  (registers corvid/ReachDrag-v0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--steps", type=int, default=4096)
    p.add_argument("--tool", default="random", choices=corvid.TOOLS)
    p.add_argument("--envs", type=int, default=4)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    venv = make_vec_env("corvid/ReachDrag-v0", n_envs=args.envs, seed=args.seed, env_kwargs={"tool": args.tool})
    model = PPO("MultiInputPolicy", venv, n_steps=256, batch_size=256, seed=args.seed, device="cpu", verbose=1)
    model.learn(total_timesteps=args.steps)
    env = gymnasium.make("corvid/ReachDrag-v0", tool=args.tool)
    obs, _ = env.reset(seed=args.seed)
    total, done = 0.0, False
    while not done:
        action, _ = model.predict(obs, deterministic=True)
        obs, r, term, trunc, info = env.step(action)
        total += r
        done = term or trunc
    print(f"evaluation episode: reward {total:.1f}, steps {info['step']}, success {info['success']}")


if __name__ == "__main__":
    main()
