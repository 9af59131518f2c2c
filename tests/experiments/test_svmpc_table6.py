"""svmpc-table6 settings and the episode-cost lower bound (Lambert et al. 2020)."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vimpc.experiments.svmpc_table6 import (
    PAPER_TABLE6,
    add_rate_tests,
    episode_cost_lower_bound,
    first_arrival,
    table6_configs,
    trial_stats,
)
from vimpc.tasks import make_task
from vimpc.tuning import tuned_settings


def _pd_episode_cost(task, kp, kd):
    """Cost of a clipped PD controller to the goal over one noiseless episode."""
    goal = jnp.asarray(task.goal)

    def body(state, _):
        accel = kp * (goal - state[:2]) - kd * state[2:]
        action = jnp.clip(accel / task.max_accel, -1.0, 1.0)
        nxt = task.dynamics(jax.random.key(0), state, action)
        return nxt, task.cost(state, action, nxt)

    _, costs = jax.lax.scan(body, task.initial_state(None), None, task.episode_length)
    return float(costs.sum())


def test_lower_bound_is_below_every_controller_and_nearly_tight():
    task = make_task("planar_nav", obstacles=(), noise_var=0.0)
    bound = episode_cost_lower_bound(task)
    costs = [
        _pd_episode_cost(task, kp, kd)
        for kp in (1.0, 2.0, 4.0, 8.0)
        for kd in (1.0, 2.0, 3.0, 5.0)
    ]
    assert min(costs) >= bound * (1 - 1e-4)
    # The obstacle-free LQR optimum is a PD law: the best grid point is close.
    assert min(costs) <= 1.2 * bound


def test_lower_bound_grows_with_the_episode_and_ignores_obstacles():
    task = make_task("planar_nav")
    bounds = [
        episode_cost_lower_bound(dataclasses.replace(task, episode_length=t))
        for t in (10, 50, 300)
    ]
    assert bounds[0] < bounds[1] < bounds[2]
    assert episode_cost_lower_bound(task) == episode_cost_lower_bound(
        make_task("planar_nav", obstacles=())
    )
    # Above every SV-MPC cost of table 6: the paper's costs are a different measure.
    assert bounds[2] > max(
        row["mean_cost"] for row in PAPER_TABLE6.values() if row["mean_cost"]
    )


def test_table6_rows_use_table3_sample_counts():
    task = make_task("planar_nav")
    configs = table6_configs(False)
    rows = {label: (name, extra) for label, name, extra in configs}
    assert len(rows) == len(configs) and set(rows) <= set(PAPER_TABLE6)
    assert {"svmpc-32", "svmpc-12", "svmpc-6", "mppi", "cem"} <= set(rows)
    # The baselines run their tuned settings untouched (table 3).
    # Table 3's MPPI keeps sigma fixed (the pytorch_mppi-style preset).
    assert rows["mppi"] == ("mppi_fixed_cov", {}) and rows["cem"] == ("cem", {})
    assert rows["svmpc-32-tf"][1]["kernel"] == "time_factorised"
    for m in (32, 12, 6):
        name, extra = rows[f"svmpc-{m}"]
        assert name == "svmpc" and extra["num_particles"] == m
    sv = tuned_settings(task, "svmpc")
    assert (
        sv["samples_per_particle"],
        sv["warmstart_iterations"],
        sv["num_iterations"],
    ) == (
        8,
        30,
        1,
    )
    for name in ("mppi_fixed_cov", "cem"):
        defaults = tuned_settings(task, name)
        assert defaults["num_samples"] == 32 and defaults["num_iterations"] == 1
        np.testing.assert_allclose((defaults["init_std"] * task.max_accel) ** 2, 100.0)
    assert task.horizon == 64


def test_first_arrival_needs_the_goal_at_rest_before_a_crash():
    task = make_task("planar_nav")
    goal = np.asarray(task.goal)
    steps = 6
    states = np.zeros((4, steps, 4), np.float32)
    states[..., :2] = [-9.0, -9.0]  # far from the goal, free
    # 0: at the goal at rest from step 3 on.
    states[0, 3:, :2] = goal
    # 1: passes the goal at speed 5: never "at rest".
    states[1, 3:, :2] = goal
    states[1, 3:, 2] = 5.0
    # 2: crashes at step 1 (inside the square at (-6, -6)), "at the goal" later.
    states[2, 1:3, :2] = [-6.0, -6.0]
    states[2, 3:, :2] = goal
    # 3: within 1 of the goal counting the velocity: 0.6^2 + 0.6^2 + 0.5^2 < 1.
    states[3, 2:, :2] = goal + 0.6
    states[3, 2:, 2] = 0.5
    np.testing.assert_array_equal(first_arrival(task, states), [3, -1, -1, 2])


def _batch_lqr_value(task, num_steps):
    """Least ``sum_{t < T} c`` of the noiseless double integrator, by least squares.

    Written apart from the library's Riccati recursion: per axis, stack the
    trajectory as ``p = p0 + P u`` and ``v = V u`` (linear in the controls from rest)
    and minimise ``w_pos |p|^2 + w_vel |v|^2 + w_ctrl |u|^2`` over ``u`` in closed form.
    """
    dt, steps = task.dt, num_steps
    # x_t for t < T: v_t = dt * sum_{s < t} u_s, p_t = p0 + dt * sum_{s < t} v_s.
    vel = np.zeros((steps, steps))
    pos = np.zeros((steps, steps))
    for t in range(steps):
        vel[t, :t] = dt
        for s in range(t):
            pos[t, :s] += dt * dt
    total = 0.0
    for start, goal in zip(task.start, task.goal, strict=True):
        p0 = np.full(steps, start - goal)
        hess = (
            task.w_pos * pos.T @ pos
            + task.w_vel * vel.T @ vel
            + task.w_ctrl * np.eye(steps)
        )
        grad = task.w_pos * pos.T @ p0
        u = np.linalg.solve(hess, -grad)
        p, v = p0 + pos @ u, vel @ u
        total += task.w_pos * p @ p + task.w_vel * v @ v + task.w_ctrl * u @ u
    return float(total)


@pytest.mark.parametrize("num_steps", [1, 2, 3, 10, 60])
def test_lower_bound_equals_a_batch_least_squares_optimum(num_steps):
    task = dataclasses.replace(make_task("planar_nav"), episode_length=num_steps)
    bound = episode_cost_lower_bound(task)
    # Float64 on both sides; the batch solve loses a few digits to conditioning.
    assert bound == pytest.approx(_batch_lqr_value(task, num_steps), rel=1e-8)
    if num_steps <= 2:
        # No control can move the position before step 2: w_pos * |p0 - g|^2 per
        # step, with p0 - g = (-18, -18).
        assert bound == pytest.approx(num_steps * 0.5 * 2 * 18.0**2, rel=1e-12)


def test_trial_stats_on_a_hand_made_table():
    # Four trials of five steps: 0 succeeds and arrives at step 2, 1 crashes,
    # 2 succeeds and starts at the goal (arrival 0), 3 arrives at step 4 and then
    # drifts off (no success).
    costs = np.arange(20.0).reshape(4, 5)
    stats = trial_stats(
        success=np.array([True, False, True, False]),
        crashed=np.array([False, True, False, False]),
        costs=costs,
        arrival=np.array([2, -1, 0, 4]),
        final_dist=np.array([0.1, 5.0, 0.2, 3.0]),
    )
    sums = costs.sum(axis=1)  # 10, 35, 60, 85
    expected = {
        "success_rate": 0.5,
        "mean_cost": (sums[0] + sums[2]) / 2,
        "crash_rate": 0.25,
        "mean_cost_all": sums.mean(),
        "median_final_dist": (0.2 + 3.0) / 2,
        "reach_rate": 0.75,
        # Costs of the steps before the arrival: 0 + 1, nothing, 15 + 16 + 17 + 18.
        "mean_cost_to_goal": (1.0 + 0.0 + 66.0) / 3,
        "mean_steps_to_goal": (2 + 0 + 4) / 3,
    }
    interval = stats.pop("success_ci95")
    assert stats.pop("successes") == 2
    assert stats == pytest.approx(expected, rel=1e-12)
    # Wilson's interval of 2 / 4: the roots of (p - 1/2)^2 = z^2 p (1 - p) / 4.
    z2 = 1.959963984540054**2
    roots = np.roots([1 + z2 / 4, -(1 + z2 / 4), 0.25])
    np.testing.assert_allclose(interval, sorted(roots), rtol=1e-9)


def test_trial_stats_without_successes_or_arrivals_gives_none():
    stats = trial_stats(
        success=np.zeros(3, bool),
        crashed=np.ones(3, bool),
        costs=np.ones((3, 4)),
        arrival=np.full(3, -1),
        final_dist=np.array([1.0, 2.0, 9.0]),
    )
    assert stats["success_rate"] == 0.0 and stats["mean_cost"] is None
    assert stats["reach_rate"] == 0.0 and stats["mean_cost_to_goal"] is None
    assert stats["mean_steps_to_goal"] is None
    assert stats["crash_rate"] == 1.0 and stats["mean_cost_all"] == 4.0
    assert stats["median_final_dist"] == 2.0


def test_svmpc_rows_get_two_proportion_p_values_against_the_baselines():
    rows = [
        {"label": "svmpc-32", "successes": 24, "trials": 25},
        {"label": "mppi", "successes": 16, "trials": 25},
        {"label": "cem", "successes": 24, "trials": 25},
    ]
    add_rate_tests(rows)
    p = rows[0]["p_value_vs"]
    # z = (0.96 - 0.64) / sqrt(0.8 * 0.2 * 2 / 25); equal rates give z = 0.
    z = 0.32 / math.sqrt(0.8 * 0.2 * 2 / 25)
    assert p["mppi"] == pytest.approx(2 * (1 - 0.5 * (1 + math.erf(z / math.sqrt(2)))))
    assert p["cem"] == pytest.approx(1.0)
    assert "p_value_vs" not in rows[1] and "p_value_vs" not in rows[2]


@pytest.mark.slow
def test_pooled_seeds_are_the_runs_of_each_seed_side_by_side(tmp_path):
    # Two seeds of one trial each, 3 steps of the CEM row: the pooled trials are the
    # single-seed runs in order, and the map's fields reach the task.
    from vimpc.experiments.svmpc_table6 import run_table6

    fields = {"episode_length": 3, "wall": 10.8}
    pooled = run_table6(
        num_trials=1,
        seeds=(0, 1),
        only=("cem",),
        task_fields=fields,
        out_dir=tmp_path / "pooled",
        save_trials=True,
    )
    row = pooled["rows"][0]
    assert (row["trials"], row["seeds"], pooled["task_fields"]) == (2, [0, 1], fields)
    saved = np.load(tmp_path / "pooled" / "trials_cem.npz")
    assert saved["states"].shape == (2, 4, 4)
    np.testing.assert_array_equal(saved["seed"], [0, 1])
    assert saved["heaviest"].shape == (2, 3)
    for index, seed in enumerate((0, 1)):
        alone = run_table6(
            num_trials=1,
            seed=seed,
            only=("cem",),
            task_fields=fields,
            out_dir=tmp_path / f"s{seed}",
            save_trials=True,
        )
        assert alone["rows"][0]["trials"] == 1
        one = np.load(tmp_path / f"s{seed}" / "trials_cem.npz")
        np.testing.assert_array_equal(one["states"][0], saved["states"][index])
