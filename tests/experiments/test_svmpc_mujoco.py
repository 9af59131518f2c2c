"""The statistics of svmpc-arm and svmpc-halfcheetah, against closed forms and
vimpc.stats; the end-to-end runs are slow."""

import dataclasses
import importlib.metadata
import json
import math

import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("mujoco")

from vimpc import control, stats  # noqa: E402
from vimpc.experiments import svmpc_arm, svmpc_halfcheetah  # noqa: E402
from vimpc.experiments._lambert import TrialCache, row_cache  # noqa: E402
from vimpc.experiments.provenance import code_version, file_digest  # noqa: E402
from vimpc.tasks import make_task  # noqa: E402


def test_normal_interval_closed_form():
    low, high = svmpc_arm.normal_interval(np.array([1.0, 2.0, 3.0]))
    half = stats.Z95 * 1.0 / math.sqrt(3.0)
    np.testing.assert_allclose([low, high], [2.0 - half, 2.0 + half])
    assert svmpc_arm.normal_interval(np.array([4.0])) == [4.0, 4.0]


def test_row_stats_of_trials_that_stay_at_the_start():
    task = make_task("arm7_reach")
    start = np.asarray(task.initial_state(None))
    states = np.repeat(start[None, None], 3, axis=1).repeat(2, axis=0)  # [2, 3, 14]
    rewards = -np.ones((2, 2))
    row = svmpc_arm.row_stats(task, states, rewards)
    distance = float(task.goal_distance(jnp.asarray(start)))
    # At rest: C_T = 5000 d^2 (eq. 95, no velocity term); no success.
    np.testing.assert_allclose(row["terminal_cost"], 5000.0 * distance**2, rtol=1e-5)
    assert row["successes"] == 0 and row["success_ci95"] == list(
        stats.wilson_interval(0, 2)
    )
    np.testing.assert_allclose(row["final_distance_median"], distance, rtol=1e-6)
    assert row["mean_cost"] == 2.0
    # A goal at the start's end effector: success, zero terminal cost.
    at_goal = dataclasses.replace(
        task, goal=tuple(float(v) for v in task.end_effector(jnp.asarray(start))[0])
    )
    row = svmpc_arm.row_stats(at_goal, states, rewards)
    assert row["success_rate"] == 1.0
    np.testing.assert_allclose(row["terminal_cost"], 0.0, atol=1e-6)


def test_past_obstacles_is_the_goal_side_of_the_wall_plane():
    task = make_task("arm7_reach")
    start = np.asarray(task.initial_state(None))
    states = np.repeat(start[None, None], 3, axis=1).repeat(2, axis=0)  # [2, 3, 14]
    rewards = -np.ones((2, 2))
    # The start's end effector is at y = +0.3, the goal at y = -0.3, the wall at 0.
    e_y = float(task.end_effector(jnp.asarray(start))[0][1])
    assert e_y > task.wall_y > task.goal[1]
    row = svmpc_arm.row_stats(task, states, rewards)
    assert (row["escapes"], row["escape_rate"]) == (0, 0.0)
    assert row["escape_ci95"] == list(stats.wilson_interval(0, 2))
    # The plane moved past the start: the start is on the goal's side of it.
    moved = dataclasses.replace(task, wall_y=e_y + 0.1)
    assert svmpc_arm.row_stats(moved, states, rewards)["escapes"] == 2
    assert not bool(task.past_obstacles(jnp.asarray(states[0])))


def test_rate_and_cost_tests_are_those_of_stats():
    rows = [
        {
            "label": "svmpc",
            "successes": 9,
            "trials": 10,
            "terminal_costs": [1, 2, 3],
            "escapes": 10,
        },
        {
            "label": "mppi",
            "successes": 2,
            "trials": 10,
            "terminal_costs": [5, 7, 9],
            "escapes": 4,
        },
    ]
    svmpc_arm.add_tests(rows, ("mppi", "cem"))
    assert rows[0]["p_value_vs"] == {"mppi": stats.two_proportion_test(9, 10, 2, 10)}
    assert rows[0]["escape_p_value_vs"] == {
        "mppi": stats.two_proportion_test(10, 10, 4, 10)
    }
    assert rows[0]["terminal_cost_p_value_vs"]["mppi"] == pytest.approx(
        stats.welch_test([1, 2, 3], [5, 7, 9])["p_value"]
    )
    assert "p_value_vs" not in rows[1]


def test_return_stats_and_welch_tests():
    row = svmpc_halfcheetah.return_stats(np.array([1.0, 2.0, 6.0]))
    assert row["mean_return"] == 3.0
    np.testing.assert_allclose(row["std_return"], np.std([1, 2, 6], ddof=1))
    rows = [
        {"label": "svmpc-eu", "returns": [10.0, 11.0, 12.0]},
        {"label": "mppi", "returns": [1.0, 2.0, 4.0]},
        {"label": "cem", "returns": [5.0]},
    ]
    svmpc_halfcheetah.add_welch_tests(rows)
    assert rows[0]["p_value_vs"] == {
        "mppi": stats.welch_test([10, 11, 12], [1, 2, 4])["p_value"],
        "cem": None,
    }


@pytest.mark.slow
def test_svmpc_arm_end_to_end(tmp_path):
    goal = (0.6, -0.45, 0.15)

    def run(only, length=2):
        return svmpc_arm.run_arm(
            out_dir=tmp_path,
            num_trials=2,
            episode_length=length,
            only=only,
            task_fields={"goal": goal},
        )

    result = run(("svmpc", "mppi"))
    assert [row["label"] for row in result["rows"]] == ["svmpc", "mppi"]
    assert result["task_fields"] == {"goal": goal}
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["rows"][0]["trials"] == 2 and "mppi" in saved["rows"][0]["p_value_vs"]
    assert all(np.isfinite(row["terminal_cost"]) for row in saved["rows"])
    # Each finished trial was kept; a rerun of a row loads them (the same states,
    # no MPC step run), and other settings run it again.
    assert len(list((tmp_path / "trials" / "mppi").glob("trial_*.npz"))) == 2
    before = np.load(tmp_path / "trajectories.npz")["mppi"]
    (again,) = run(("mppi",))["rows"]
    np.testing.assert_array_equal(
        np.load(tmp_path / "trajectories.npz")["mppi"], before
    )
    assert again["terminal_cost"] == result["rows"][1]["terminal_cost"]
    # Loaded, not run again: the stored step times come back exactly.
    assert again["ms_per_step_median"] == result["rows"][1]["ms_per_step_median"]
    (longer,) = run(("mppi",), length=3)["rows"]
    assert np.load(tmp_path / "trajectories.npz")["mppi"].shape[1] == 4
    assert longer["episode_length"] == 3


@pytest.mark.slow
def test_svmpc_halfcheetah_end_to_end(tmp_path):
    result = svmpc_halfcheetah.run_halfcheetah(
        quick=True, out_dir=tmp_path, num_trials=2, episode_length=2, only=("mppi",)
    )
    (row,) = result["rows"]
    assert row["label"] == "mppi" and len(row["returns"]) == 2
    assert (tmp_path / "fig4_returns.png").exists()


def _episode(rng, length=3, num_finite=True):
    return control.Episode(
        states=rng.normal(size=(length + 1, 4)).astype(np.float32),
        actions=rng.uniform(-1, 1, (length, 2)).astype(np.float32),
        rewards=rng.normal(size=length),
        ms_per_step=rng.uniform(1, 2, length),
        terminated=True,
        num_finite=np.arange(length) if num_finite else None,
    )


def test_trial_cache_round_trip_and_other_settings(tmp_path):
    rng = np.random.default_rng(0)
    cache = TrialCache(tmp_path / "row", {"planner": "svmpc", "seed": 0})
    cache.prepare()
    assert cache.load(0) is None
    first, second = _episode(rng), _episode(rng, num_finite=False)
    cache.save(0, first)
    cache.save(1, second)
    # A new cache with the same manifest (a rerun) finds both trials, to the bit.
    again = TrialCache(tmp_path / "row", {"seed": 0, "planner": "svmpc"})
    again.prepare()
    for stored, want in ((again.load(0), first), (again.load(1), second)):
        for field in ("states", "actions", "rewards", "ms_per_step"):
            np.testing.assert_array_equal(getattr(stored, field), getattr(want, field))
            assert getattr(stored, field).dtype == getattr(want, field).dtype
        assert stored.terminated is True
    np.testing.assert_array_equal(again.load(0).num_finite, first.num_finite)
    assert again.load(1).num_finite is None
    assert again.load(2) is None
    # Other settings: the stored trials are removed, not mixed in.
    other = TrialCache(tmp_path / "row", {"planner": "svmpc", "seed": 1})
    other.prepare()
    assert other.load(0) is None and not list((tmp_path / "row").glob("trial_*"))
    manifest = json.loads((tmp_path / "row" / "manifest.json").read_text())
    assert manifest == {"planner": "svmpc", "seed": 1}


def test_trial_cache_skips_an_unreadable_trial(tmp_path):
    cache = TrialCache(tmp_path, {"seed": 0})
    cache.prepare()
    (tmp_path / "trial_000.npz").write_bytes(b"not an npz")
    assert cache.load(0) is None


def test_row_cache_names_the_row_and_the_code(tmp_path):
    cache = row_cache(tmp_path, "svmpc-arm", "mppi", planner="mppi_fixed_cov", seed=3)
    assert cache.folder == tmp_path / "trials" / "mppi"
    assert cache.manifest == {
        "reproduction": "svmpc-arm",
        "row": "mppi",
        "planner": "mppi_fixed_cov",
        "seed": 3,
        "code_version": code_version(),
        "mujoco_version": importlib.metadata.version("mujoco"),
    }


def test_file_digest_changes_with_the_bytes(tmp_path):
    path = tmp_path / "arm.xml"
    path.write_text("<mujoco/>")
    first = file_digest(path)
    assert first == file_digest(path) and len(first) == 16
    path.write_text("<mujoco model='b'/>")
    assert file_digest(path) != first
