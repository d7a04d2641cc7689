"""Ray Tune for Corvid: each trial is one Corvid training run, in its trial folder.

    from ray import tune
    import corvid.tune

    tuner = tune.Tuner(
        corvid.tune.trainable,
        param_space={"corvid": "configs/fast.toml", "seed": tune.grid_search([1, 2]), "updates": 100},
        tune_config=tune.TuneConfig(metric="success_rate", mode="max"),
    )
    tuner.fit()

The trial's ``config`` is a Corvid training config: ``"corvid"`` names the base (a TOML path or a
dict of fields) and every other key overrides one of its fields (``seed``, ``entropy_coef``,
...), except ``checkpoint_every`` (Corvid's checkpoints, which are also Tune's; default 10).
Every update's ``metrics.csv`` row is reported to Tune. At each Corvid checkpoint the trial
reports a Tune checkpoint holding the run folder's state (``metrics.csv``, ``config.toml``, the
checkpoint); a failed or pre-empted trial restarts from it with ``resume=True`` semantics, so its
``metrics.csv`` is row for row what an unbroken trial writes (but the wall-clock column).

Point it at a cluster with ``ray.init(address="ray://HEAD:10001")`` (or ``address="auto"`` on a
node of the cluster) before ``Tuner.fit()``; every node needs ``pip install ./python``.
"""

from __future__ import annotations

import os
import pathlib
import shutil
import tempfile
import tomllib
from typing import Any

import corvid

#: Keys of a trial's config that are not Corvid config fields.
RESERVED = ("corvid", "checkpoint_every", "fail_once_at_update", "fail_marker")

_RUN_FILES = ("metrics.csv", "config.toml", "config_changes.txt")


def _base_config(base: Any) -> dict:
    if isinstance(base, dict):
        return dict(base)
    path = pathlib.Path(os.fspath(base))
    if not path.is_absolute():
        # Tune runs trials in their own folders: resolve against the driver's working directory.
        path = pathlib.Path(os.environ.get("TUNE_ORIG_WORKING_DIR", os.getcwd())) / path
    with open(path, "rb") as f:
        return tomllib.load(f)


def corvid_config(trial_config: dict) -> dict:
    """The Corvid config of a trial: the base with the trial's overrides."""
    if "corvid" not in trial_config:
        raise ValueError('a Corvid trial config needs "corvid": a base config path or dict')
    cfg = _base_config(trial_config["corvid"])
    cfg.update({k: v for k, v in trial_config.items() if k not in RESERVED})
    return cfg


def _snapshot(run_dir: pathlib.Path) -> str:
    """A copy of what resuming the run needs: its rows, config and latest checkpoint."""
    out = pathlib.Path(tempfile.mkdtemp(prefix="corvid-tune-"))
    for name in _RUN_FILES:
        if (run_dir / name).exists():
            shutil.copy2(run_dir / name, out / name)
    latest = (run_dir / "checkpoints" / "latest").read_text().strip()
    (out / "checkpoints").mkdir()
    shutil.copy2(run_dir / "checkpoints" / "latest", out / "checkpoints" / "latest")
    shutil.copytree(run_dir / "checkpoints" / latest, out / "checkpoints" / latest)
    return str(out)


def trainable(config: dict) -> None:
    """A Ray Tune function trainable running one Corvid training run (see the module)."""
    from ray import tune

    every = int(config.get("checkpoint_every", 10))
    cfg = corvid_config(config)
    total = int(cfg.get("updates", 19000))
    run_dir = pathlib.Path(tune.get_context().get_trial_dir()) / "corvid_run"
    restored = tune.get_checkpoint()
    if restored is not None:
        if run_dir.exists():
            shutil.rmtree(run_dir)
        with restored.as_directory() as d:
            shutil.copytree(d, run_dir)
    fail_at = config.get("fail_once_at_update")
    marker = config.get("fail_marker")

    def on_update(row: dict) -> None:
        update = int(row["update"])
        if update % every == 0 or update == total:
            # Corvid has just written this update's checkpoint (and flushed its rows).
            snap = _snapshot(run_dir)
            tune.report(row, checkpoint=tune.Checkpoint.from_directory(snap))
        else:
            tune.report(row)
        # Test hook: fail once, after this update's report, as a pre-empted trial would.
        if fail_at is not None and update == int(fail_at) and marker and not os.path.exists(marker):
            pathlib.Path(marker).write_text("failed once\n")
            raise RuntimeError(f"injected failure after update {update}")

    corvid.train(
        None if restored is not None else cfg,
        run_dir,
        resume=restored is not None,
        on_update=on_update,
        checkpoint_every=every,
    )
