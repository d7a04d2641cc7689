"""corvid.train: the Rust trainer through its run-folder library, from Python."""

import csv
import pathlib
import subprocess

import pytest

import corvid

ROOT = pathlib.Path(__file__).resolve().parents[2]
CLI = ROOT / "target" / "release" / "corvid"
# A small config: two workers, two steps an update (the trainer is the paper's otherwise).
SMALL = {"workers": ["T", "I"], "num_steps": 2, "updates": 3, "seed": 5}


def small_config():
    text = (ROOT / "configs" / "fast.toml").read_text()
    import tomllib

    cfg = tomllib.loads(text)
    cfg.update(SMALL)
    return cfg


def rows(run_dir):
    with open(pathlib.Path(run_dir) / "metrics.csv") as f:
        out = list(csv.DictReader(f))
    for r in out:
        r.pop("env_steps_per_s")  # wall clock
    return out


def test_train_from_a_dict_calls_back_every_update_and_resumes(tmp_path):
    seen = []
    done = corvid.train(small_config(), tmp_path / "run", on_update=seen.append, checkpoint_every=2)
    assert done == 3 and [r["update"] for r in seen] == [1.0, 2.0, 3.0]
    assert set(seen[0]) >= {"mean_episode_reward", "entropy", "kl", "kl_predicted"}
    assert len(rows(tmp_path / "run")) == 3
    # Resume extends the run: the rows continue.
    assert corvid.train(None, tmp_path / "run", updates=5, resume=True) == 5
    assert [r["update"] for r in rows(tmp_path / "run")] == ["1", "2", "3", "4", "5"]
    with pytest.raises(ValueError, match="already holds a run"):
        corvid.train(small_config(), tmp_path / "run")


def test_a_bad_config_is_a_value_error_naming_the_field(tmp_path):
    bad = small_config()
    bad["kfac_lr"] = -0.25
    with pytest.raises(ValueError, match="kfac_lr"):
        corvid.train(bad, tmp_path / "bad")
    with pytest.raises(ValueError, match="no_such_field"):
        corvid.train({**small_config(), "no_such_field": 1}, tmp_path / "bad2")
    with pytest.raises(FileNotFoundError, match="nothing to resume"):
        corvid.train(None, tmp_path / "none", resume=True)


@pytest.mark.skipif(not CLI.exists(), reason="needs the CLI built by `cargo test --release` (scripts/test does)")
def test_the_same_config_gives_the_clis_metrics(tmp_path):
    import tomllib  # noqa: F401  (Python ≥ 3.11)

    cfg_path = tmp_path / "small.toml"
    cfg_path.write_text(corvid._config_text(small_config()))
    corvid.train(cfg_path, tmp_path / "py")
    subprocess.run(
        [str(CLI), "train", "--config", str(cfg_path), "--run-dir", str(tmp_path / "cli")],
        check=True,
        capture_output=True,
    )
    assert rows(tmp_path / "py") == rows(tmp_path / "cli")
    assert (tmp_path / "py" / "config.toml").read_text() == (tmp_path / "cli" / "config.toml").read_text()
