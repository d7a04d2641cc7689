"""A Ray Tune sweep of Corvid runs: seeds × the reverse curriculum's advance threshold, ASHA on
the success rate.

    python python/examples/tune_sweep.py --updates 2000 --seeds 1 2 --thresholds 0.3 0.5
    python python/examples/tune_sweep.py --address ray://HEAD:10001   # an existing Ray cluster

Each trial is one `corvid.train` run of configs/curriculum.toml in its trial folder (its
metrics.csv, TensorBoard events and checkpoints are there); Corvid's checkpoints are Tune's, so a
failed or pre-empted trial continues exactly where its last checkpoint was. The swept settings
are the seed and `curriculum_advance_threshold` (any config field can be swept the same way:
add it to `param_space`). ASHA stops the trials whose success rate (the mean over each update's
finished episodes; NaN on updates where none finished) lags.
"""

import argparse
import pathlib

import ray
from ray import tune
from ray.tune.schedulers import ASHAScheduler

import corvid.tune

ROOT = pathlib.Path(__file__).resolve().parents[2]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--address", default=None, help="a Ray cluster's address (default: a local Ray)")
    ap.add_argument("--updates", type=int, default=2000)
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--thresholds", type=float, nargs="+", default=[0.3, 0.5])
    ap.add_argument("--cpus-per-trial", type=float, default=2)
    ap.add_argument("--storage", default=str(ROOT / "runs" / "tune"))
    args = ap.parse_args()
    ray.init(address=args.address)
    tuner = tune.Tuner(
        tune.with_resources(corvid.tune.trainable, {"cpu": args.cpus_per_trial}),
        param_space={
            "corvid": str(ROOT / "configs" / "curriculum.toml"),
            "updates": args.updates,
            "checkpoint_every": 100,
            "seed": tune.grid_search(args.seeds),
            "curriculum_advance_threshold": tune.grid_search(args.thresholds),
        },
        tune_config=tune.TuneConfig(
            metric="success_rate",
            mode="max",
            scheduler=ASHAScheduler(time_attr="update", max_t=args.updates, grace_period=min(500, args.updates)),
        ),
        run_config=tune.RunConfig(
            storage_path=args.storage,
            name="corvid_sweep",
            failure_config=tune.FailureConfig(max_failures=3),
        ),
    )
    results = tuner.fit()
    best = results.get_best_result()
    print("best trial:", best.config, "success_rate", best.metrics.get("success_rate"), "in", best.path)


if __name__ == "__main__":
    main()
