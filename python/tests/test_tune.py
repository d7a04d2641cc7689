"""corvid.tune on a local Ray: two trials, one killed and restored from its checkpoint."""

import csv
import pathlib

import pytest

ray = pytest.importorskip("ray", reason="Ray Tune is installed by pip install ./python[test]")

import corvid.tune  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[2]


def rows(path):
    with open(path) as f:
        out = list(csv.DictReader(f))
    for r in out:
        r.pop("env_steps_per_s")  # wall clock
    return out


def test_a_failed_trial_restores_to_the_rows_of_an_unbroken_one(tmp_path):
    from ray import tune

    ray.init(num_cpus=2, include_dashboard=False, configure_logging=False, log_to_driver=False)
    try:
        base = {
            "corvid": str(ROOT / "configs" / "fast.toml"),
            "workers": ["T", "I"],
            "num_steps": 2,
            "updates": 7,
            "seed": 5,
            "checkpoint_every": 3,
            "fail_marker": str(tmp_path / "failed"),
        }
        tuner = tune.Tuner(
            corvid.tune.trainable,
            param_space={**base, "fail_once_at_update": tune.grid_search([None, 5])},
            run_config=tune.RunConfig(
                storage_path=str(tmp_path / "ray"),
                name="restore",
                failure_config=tune.FailureConfig(max_failures=2),
                verbose=0,
            ),
        )
        results = tuner.fit()
        assert not results.errors, results.errors
        assert (tmp_path / "failed").exists(), "the failure was injected"
        csvs = sorted(pathlib.Path(tmp_path / "ray").rglob("corvid_run/metrics.csv"))
        assert len(csvs) == 2, csvs
        a, b = rows(csvs[0]), rows(csvs[1])
        assert [r["update"] for r in a] == [str(u) for u in range(1, 8)]
        assert a == b
        for r in results:
            assert r.metrics["update"] == 7.0 and r.checkpoint is not None
        # Tune saw the failed trial's updates 4 and 5 twice: it failed after 5 and went on from
        # the checkpoint of update 3 (not from scratch, not from 5).
        seen = sorted(list(r.metrics_dataframe["update"]) for r in results)
        assert seen == [[1, 2, 3, 4, 5, 4, 5, 6, 7], [1, 2, 3, 4, 5, 6, 7]], seen
    finally:
        ray.shutdown()
