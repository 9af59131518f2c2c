"""Rows of the MBRL reproductions and the cache of their runs (experiments/_mbrl.py)."""

import json
import types
from pathlib import Path

import numpy as np
import pytest

from vimpc.experiments import _mbrl
from vimpc.experiments.provenance import code_version, source_hash


def _run(seed, returns, oracle, ms=1.0, random_return=-1.0):
    return {
        "seed": seed,
        "returns": list(returns),
        "random_return": random_return,
        "oracle_return": oracle,
        "ms_per_step_median": ms,
    }


def test_summarize_counts_episodes_to_90_percent_of_the_oracle():
    results = [
        _run(0, [10.0, 50.0, 95.0, 100.0], 100.0, ms=2.0),  # third episode
        _run(1, [95.0, 96.0, 97.0, 98.0], 100.0, ms=4.0),  # the first already
        _run(2, [10.0, 20.0, 30.0, 89.9], 100.0, ms=None),  # never
        _run(3, [0.0, 90.0, 80.0, 91.0], 100.0, ms=9.0),  # exactly 90 counts
    ]
    row = _mbrl.summarize(results, "pets")
    assert row["label"] == "pets" and row["seeds"] == [0, 1, 2, 3]
    assert row["oracle_return"] == 100.0
    assert row["episodes_to_90pct_oracle"] == [3, 1, None, 2]
    assert row["all_seeds_reach_90pct"] is False
    assert row["mean_return"] == pytest.approx((100.0 + 98.0 + 89.9 + 91.0) / 4)
    assert row["best_return"] == [100.0, 98.0, 89.9, 91.0]
    assert row["ms_per_step_median"] == 4.0  # median of 2, 4, 9 (None skipped)
    assert row["returns_by_episode"][2] == [10.0, 20.0, 30.0, 89.9]
    # Without the seed that never gets there, every seed does.
    row = _mbrl.summarize([results[0], results[1], results[3]], "pets")
    assert row["all_seeds_reach_90pct"] is True


def test_summarize_compares_every_seed_with_the_mean_oracle():
    # Oracles 80 and 120: the target is 90 for both seeds, so 85 (above 90 % of
    # its own oracle, 72) does not count.
    results = [_run(0, [85.0, 91.0], 80.0), _run(1, [85.0, 110.0], 120.0)]
    row = _mbrl.summarize(results, "mppi")
    assert row["oracle_return"] == 100.0 and row["oracle_returns"] == [80.0, 120.0]
    assert row["episodes_to_90pct_oracle"] == [2, 2]


def test_summarize_with_a_negative_oracle_stays_below_it():
    # Oracle -100: 90 % of it means within 10 (10 % of |oracle|) below it, -110;
    # 0.9 * oracle = -90 would ask for more than the oracle itself.
    results = [
        _run(0, [-150.0, -111.0, -109.0, -95.0], -100.0),
        _run(1, [-100.0, -50.0], -100.0),
    ]
    row = _mbrl.summarize(results, "paets")
    assert row["episodes_to_90pct_oracle"] == [3, 1]
    # An oracle of 0 asks for a return of at least 0.
    row = _mbrl.summarize([_run(0, [-1.0, 0.0], 0.0)], "paets")
    assert row["episodes_to_90pct_oracle"] == [2]


def test_summarize_without_an_oracle_has_no_episode_count():
    row = _mbrl.summarize([_run(0, [1.0, 2.0], None, ms=None)], "pets")
    assert row["oracle_return"] is None and row["oracle_returns"] == []
    assert "episodes_to_90pct_oracle" not in row
    assert row["ms_per_step_median"] is None and row["mean_return"] == 2.0


def test_source_hash_changes_with_any_source_file(tmp_path):
    (tmp_path / "a.py").write_text("x = 1\n")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "b.py").write_text("y = 2\n")
    (tmp_path / "notes.txt").write_text("not source")
    first = source_hash(tmp_path)
    assert len(first) == 16 and int(first, 16) >= 0
    (tmp_path / "notes.txt").write_text("still not source")
    assert source_hash(tmp_path) == first
    (tmp_path / "sub" / "b.py").write_text("y = 3\n")
    edited = source_hash(tmp_path)
    assert edited != first
    (tmp_path / "sub" / "c.py").write_text("")
    assert source_hash(tmp_path) not in (first, edited)
    # A file moved to another folder is other code.
    (tmp_path / "sub" / "c.py").unlink()
    (tmp_path / "sub" / "b.py").rename(tmp_path / "b.py")
    assert source_hash(tmp_path) != edited


def test_code_version_names_the_package_and_its_source():
    from vimpc import routes
    from vimpc.experiments.provenance import PACKAGE_ROOT, package_version

    # routes.py sits at the package's top level.
    assert (PACKAGE_ROOT / "routes.py").resolve() == Path(routes.__file__).resolve()
    assert code_version() == f"{package_version()}+{source_hash(PACKAGE_ROOT)}"


SETTINGS = ("episodes=2", "task.episode_length=4")


class _FakeTrain:
    """Stands in for ``train``: records its calls and returns fixed metrics."""

    def __init__(self):
        self.calls = []

    def __call__(self, key, config, *, out_dir, resume, progress_fn, extra_config):
        del key, progress_fn
        self.calls.append({"resume": resume, "extra": extra_config})
        (out_dir / "config.json").write_text(
            json.dumps({"config": config.to_dict(), **extra_config})
        )
        metrics = {
            "kind": np.array(["random", "mpc", "mpc"]),
            "return": np.array([-5.0, 7.0, 9.0]),
            "ms_per_step_median": np.array([np.nan, 3.0, 5.0]),
        }
        return None, metrics


@pytest.fixture
def fake_train(monkeypatch):
    fake = _FakeTrain()
    monkeypatch.setattr(_mbrl, "train", fake)
    monkeypatch.setattr(
        _mbrl,
        "oracle_episodes",
        lambda key, config, num_episodes: [types.SimpleNamespace(total_return=11.0)],
    )
    return fake


def _run_one(out_dir):
    return _mbrl.run_one(
        task="cartpole_swingup",
        planner="pets",
        seed=0,
        settings=SETTINGS,
        out_dir=out_dir,
    )


def _cache(out_dir, version):
    config = _mbrl.apply_overrides(
        _mbrl.LoopConfig(task="cartpole_swingup", planner="pets"), SETTINGS
    ).to_dict()
    cached = {"config": config, "returns": [1.0], "marker": "cached"}
    if version is not None:
        cached["code_version"] = version
    (out_dir / "result.json").write_text(json.dumps(cached))


def test_cached_result_of_the_same_code_is_reused(tmp_path, fake_train):
    _cache(tmp_path, code_version())
    assert _run_one(tmp_path)["marker"] == "cached"
    assert fake_train.calls == []


@pytest.mark.parametrize("version", ["0.0.1+0123456789abcdef", None])
def test_cached_result_of_other_code_is_recomputed(tmp_path, fake_train, version):
    _cache(tmp_path, version)
    out = _run_one(tmp_path)
    assert len(fake_train.calls) == 1 and "marker" not in out
    assert out["code_version"] == code_version()
    assert out["returns"] == [7.0, 9.0] and out["oracle_return"] == 11.0
    assert out["random_return"] == -5.0 and out["ms_per_step_median"] == 4.0
    assert fake_train.calls[0]["extra"]["code_version"] == code_version()
    # The new result replaces the stale one, and the next call reuses it.
    assert json.loads((tmp_path / "result.json").read_text()) == out
    assert _run_one(tmp_path) == out and len(fake_train.calls) == 1


def test_a_cached_result_of_another_config_is_recomputed(tmp_path, fake_train):
    _cache(tmp_path, code_version())
    cached = json.loads((tmp_path / "result.json").read_text())
    cached["config"]["episodes"] = 5
    (tmp_path / "result.json").write_text(json.dumps(cached))
    assert "marker" not in _run_one(tmp_path) and len(fake_train.calls) == 1


@pytest.mark.parametrize("name", ["checkpoint.json", "checkpoint.pkl"])
@pytest.mark.parametrize("same", [True, False])
def test_checkpoint_is_resumed_only_for_the_same_code(tmp_path, fake_train, same, name):
    # checkpoint.json is the manifest of the current format, checkpoint.pkl format 1.
    (tmp_path / name).write_bytes(b"episodes of some code")
    (tmp_path / "checkpoint-0123456789abcdef.npz").write_bytes(b"their data")
    stored = code_version() if same else "0.0.1+0123456789abcdef"
    (tmp_path / "config.json").write_text(json.dumps({"code_version": stored}))
    _run_one(tmp_path)
    assert fake_train.calls[0]["resume"] is same
    # A stale checkpoint is removed, so that a killed run cannot resume it later.
    assert (tmp_path / name).is_file() is same
    assert (tmp_path / "checkpoint-0123456789abcdef.npz").is_file() is same
