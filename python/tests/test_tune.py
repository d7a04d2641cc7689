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
        # The failed trial went on from the checkpoint of update 3 (not from scratch, not from
        # 5): what Tune reported after the restore is updates 4 to 7. Of the first attempt's
        # rows Tune's dataframe keeps a prefix of 1-5: all five normally, but under load Ray
        # 2.61 was once seen to keep only 1-2; so only a prefix is asserted there.
        seen = [list(r.metrics_dataframe["update"]) for r in results]
        unbroken = [1, 2, 3, 4, 5, 6, 7]
        assert seen.count(unbroken) == 1, seen  # a restore from update 5 would match it
        failed = seen[1 - seen.index(unbroken)]
        assert failed[-4:] == [4, 5, 6, 7], seen
        first_attempt = failed[:-4]
        assert len(first_attempt) >= 2 and first_attempt == [1, 2, 3, 4, 5][: len(first_attempt)], seen
    finally:
        ray.shutdown()
