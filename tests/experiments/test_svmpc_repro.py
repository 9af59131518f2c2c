"""svmpc-table6 settings and the episode-cost lower bound (Lambert et al. 2020)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from vimpc.experiments.svmpc_repro import (
    PAPER_TABLE6,
    episode_cost_lower_bound,
    table6_configs,
)
from vimpc.tasks import make_task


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
    # The baselines run their task defaults untouched (table 3).
    assert rows["mppi"] == ("mppi", {}) and rows["cem"] == ("cem", {})
    assert rows["svmpc-32-tf"][1]["kernel"] == "time_factorised"
    for m in (32, 12, 6):
        name, extra = rows[f"svmpc-{m}"]
        assert name == "svmpc" and extra["num_particles"] == m
    sv = task.planner_defaults("svmpc")
    assert (sv["num_samples"], sv["warmstart_iterations"], sv["num_iterations"]) == (
        8,
        30,
        1,
    )
    for name in ("mppi", "cem"):
        defaults = task.planner_defaults(name)
        assert defaults["num_samples"] == 32 and defaults["num_iterations"] == 1
        np.testing.assert_allclose((defaults["init_std"] * task.max_accel) ** 2, 100.0)
    assert task.horizon == 64


def test_first_arrival_needs_the_goal_at_rest_before_a_crash():
    from vimpc.experiments.svmpc_repro import first_arrival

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
