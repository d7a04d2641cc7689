"""Steps per second of corvid/ReachDrag-v0 from Python: a single env and the vector env.

    python python/bench.py [--seconds 3] [--trials 5] [--envs 12]

Prints JSON with the median over trials. A step is a full env step (physics and the 55x48
render) plus the Python wrapper (info dict, numpy arrays).
"""

import argparse
import json
import statistics
import time

import numpy as np

import corvid


def single(seconds: float) -> float:
    env = corvid.ReachDragEnv(tool="random")
    env.reset(seed=0)
    acts = np.random.default_rng(0).uniform(-1, 1, size=(1000, 4)).astype(np.float32)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        _, _, term, trunc, _ = env.step(acts[n % 1000])
        n += 1
        if term or trunc:
            env.reset()
    return n / (time.perf_counter() - t0)


def vector(seconds: float, envs: int) -> float:
    venv = corvid.ReachDragVectorEnv(envs, tool="random")
    venv.reset(seed=0)
    acts = np.random.default_rng(0).uniform(-1, 1, size=(100, envs, 4)).astype(np.float32)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        venv.step(acts[n % 100])
        n += 1
    return n * envs / (time.perf_counter() - t0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--seconds", type=float, default=3.0)
    p.add_argument("--trials", type=int, default=5)
    p.add_argument("--envs", type=int, default=12)
    a = p.parse_args()
    s = [single(a.seconds) for _ in range(a.trials)]
    v = [vector(a.seconds, a.envs) for _ in range(a.trials)]
    print(json.dumps({"single_env_steps_per_s": statistics.median(s), "vector_env_steps_per_s": statistics.median(v), "num_envs": a.envs, "trials": a.trials}))


if __name__ == "__main__":
    main()
