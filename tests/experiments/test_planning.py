"""The metrics of ``vimpc plan`` and ``vimpc run`` (experiments/planning.py)."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

from vimpc.experiments.planning import (
    cost_summary,
    open_loop,
    restart_in_place,
    routes_to_goal,
)
from vimpc.types import PlanInfo, Planner


def _side(path, centre):
    """ "L" if the summed turns of ``path - centre`` are clockwise, else "R"."""
    rel = np.asarray(path, np.float64)[:, :2] - np.asarray(centre, np.float64)
    a, b = rel[:-1], rel[1:]
    turns = np.arctan2(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0], np.sum(a * b, axis=1))
    return "L" if turns.sum() < 0 else "R"


@pytest.mark.parametrize(
    "costs, mean, half_width",
    [
        # std (ddof=1) of 1, 2, 3 is 1.
        ([1.0, 2.0, 3.0], 2.0, 1.96 / math.sqrt(3.0)),
        # std of (10, 14) is sqrt(8).
        ([10.0, 14.0], 12.0, 1.96 * math.sqrt(8.0) / math.sqrt(2.0)),
        ([5.0, 5.0, 5.0, 5.0], 5.0, 0.0),
        ([7.5], 7.5, 0.0),  # one episode: no spread to estimate
    ],
)
def test_cost_summary_is_the_normal_95_interval(costs, mean, half_width):
    got_mean, got_ci = cost_summary(np.array(costs))
    assert got_mean == pytest.approx(mean, rel=1e-12)
    assert got_ci == pytest.approx(half_width, rel=1e-12, abs=1e-12)


def test_paets_mode_mass_is_the_pi_mass_of_each_components_route():
    # PaETS on the three-obstacle toy (Okada & Taniguchi 2019, fig. 1): the reported
    # mass is the mixture weight pi summed over the components whose mean path takes
    # each route, labelled here by summed turns instead of unwrapped angles.
    # More elites and fewer iterations than the tuned table-4 budget, whose first
    # plan has already put every elite on one route on seed 0 (docs/rules.md).
    wide = {"num_samples": 1000, "num_iterations": 2, "elite_fraction": 0.3}
    out = open_loop(
        "pointmass_obstacles", "paets", seed=0, num_posterior=16, overrides=wide
    )
    task = out["task"]
    states, pi = out["component_states"], out["component_weights"]
    assert states.shape[0] == pi.shape[0] == 5
    expected: dict[str, float] = {}
    for path, weight in zip(states, pi / pi.sum(), strict=True):
        label = "".join(_side(path, c) for c in task.route_points())
        expected[label] = expected.get(label, 0.0) + float(weight)
    assert out["mode_mass"] == pytest.approx(expected, abs=1e-9)
    assert out["modes"] == sum(m >= 0.1 for m in expected.values())
    # With these settings the mixture keeps several routes in its first plan; a
    # collapsed update would leave one.
    assert out["modes"] >= 2


def _draws_only_planner(horizon, action_dim):
    """A stub planner without components whose posterior is two weighted draws.

    Draw 0 (weight 0.7) steers right and up, draw 1 (weight 0.3) right and down;
    the plan itself is zero and evaluates nothing.
    """
    up = jnp.tile(jnp.asarray([1.0, 0.6], jnp.float32), (horizon, 1))
    draws = jnp.stack([up, up * jnp.asarray([[1.0, -1.0]], jnp.float32)])

    def plan(key, state, problem):
        del key, problem
        zero = jnp.zeros((), jnp.float32)
        one = jnp.ones((1,), jnp.float32)
        info = PlanInfo(
            one, zero[None], zero + 1, zero, zero, jnp.ones((), jnp.int32), one, one
        )
        return jnp.zeros((horizon, action_dim), jnp.float32), state, info

    def posterior(key, state, num):
        del key, state
        index = jnp.arange(num) % 2
        weights = jnp.asarray([0.7, 0.3], jnp.float32)[index] / (num // 2)
        return draws[index], jnp.log(weights)

    return Planner(
        init=lambda key, nominal=None: jnp.zeros((), jnp.int32),
        plan=plan,
        shift=lambda state, num_steps: state,
        posterior=posterior,
        horizon=horizon,
        action_dim=action_dim,
    )


def test_without_components_the_modes_are_those_of_the_posterior_draws(monkeypatch):
    # A planner whose Planner.components is None (the NamedTuple's default): the
    # route mass is that of its weighted posterior draws. (With components, a
    # Gaussian's mass is its plan's: test_cli.py; a mixture's: the test above.)
    from vimpc.experiments import planning

    make = planning.make

    def stub_make(task_name, planner_name, overrides=None):
        task, _ = make(task_name, "cem", overrides)
        return task, _draws_only_planner(task.horizon, task.action_dim)

    monkeypatch.setattr(planning, "make", stub_make)
    out = open_loop("pointmass_wall", "stub", seed=0, num_posterior=8)
    assert "component_states" not in out
    assert out["modes"] == 2
    assert out["mode_mass"] == pytest.approx({"above": 0.7, "below": 0.3}, abs=1e-6)


@pytest.mark.parametrize(
    "labels, weights, reached, expected",
    [
        # Two heavy components on opposite sides, both at the goal: two routes.
        (["LR", "RR"], [0.6, 0.4], [True, True], 2),
        # The same route twice is one class.
        (["LR", "LR", "RR"], [0.5, 0.3, 0.2], [True, True, False], 1),
        # A component under 10 % of the mass does not count, wherever it goes.
        (["LR", "RR"], [0.95, 0.05], [True, True], 1),
        # Unnormalised weights are normalised first: 9 / 10 and 1 / 10.
        (["L", "R"], [9.0, 1.0], [True, True], 2),
        # Nothing reaches the goal.
        (["L", "R"], [0.5, 0.5], [False, False], 0),
    ],
)
def test_routes_to_goal_counts_heavy_successful_route_classes(
    labels, weights, reached, expected
):
    got = routes_to_goal(labels, np.array(weights), np.array(reached))
    assert got == expected


def test_warm_start_is_that_many_plans_at_the_start_state_before_the_read():
    import equinox as eqx
    import jax

    from vimpc.experiments.planning import make

    settings = {"num_samples": 16, "num_iterations": 1}
    out = open_loop(
        "pointmass_obstacles", "cem", seed=3, overrides=settings, warm_start=2
    )
    # The same chain by hand: three plans on the start state, no shift between,
    # the spread back at its initial value after each (alg. 2, l. 12).
    task, planner = make("pointmass_obstacles", "cem", settings)
    key_init, key_reset, key_plan, _, _ = jax.random.split(jax.random.key(3), 5)
    problem = task.problem(task.initial_state(key_reset))
    state = planner.init(key_init)
    init_std = state.dist.std
    plan = eqx.filter_jit(planner.plan)
    for key in jax.random.split(key_plan, 3)[:-1]:
        _, state, _ = plan(key, state, problem)
        assert not np.allclose(state.dist.std, init_std)
        state = state._replace(dist=state.dist._replace(std=init_std))
    controls, state, _ = plan(key_plan, state, problem)
    np.testing.assert_array_equal(out["controls"], np.asarray(controls))
    cold = open_loop("pointmass_obstacles", "cem", seed=3, overrides=settings)
    assert not np.array_equal(cold["controls"], out["controls"])
    assert (out["warm_start"], cold["warm_start"]) == (2, 0)
    with pytest.raises(ValueError, match="warm_start must be >= 0, got -1"):
        open_loop("pointmass_obstacles", "cem", overrides=settings, warm_start=-1)


def test_restart_in_place_resets_sigma_and_pi_and_keeps_the_means():
    import jax

    from vimpc.experiments.planning import make

    task, planner = make(
        "pointmass_obstacles", "paets", {"num_samples": 50, "num_iterations": 2}
    )
    problem = task.problem(task.initial_state(jax.random.key(0)))
    fresh = planner.init(jax.random.key(1))
    _, state, _ = planner.plan(jax.random.key(2), fresh, problem)
    restarted = restart_in_place(planner, state)
    np.testing.assert_array_equal(restarted.dist.means, state.dist.means)
    np.testing.assert_array_equal(restarted.dist.stds, fresh.dist.stds)
    np.testing.assert_allclose(np.exp(restarted.dist.log_pi), 0.2, rtol=1e-6)
    assert not np.allclose(state.dist.stds, fresh.dist.stds)
    assert int(restarted.step) == int(state.step)
    # SV-MPC's particles have no Sigma to reset: the state comes back as it was.
    _, svmpc = make("pointmass_obstacles", "svmpc", {"num_particles": 2})
    sv_state = svmpc.init(jax.random.key(1))
    assert restart_in_place(svmpc, sv_state) is sv_state
