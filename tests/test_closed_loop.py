"""Closed loop to success: each planner family reaches the goal of a 2-D point mass.

STYLE.md section 7, quality tests. Every case runs ``run_episodes`` (plan, act the
first control, shift) on the true dynamics with the planners' tuned settings and a
fixed key, then checks three things:

* the task's own success (final position within ``goal_radius``, no collision) in
  at least ``min_success`` of the episodes;
* the mean episode cost beats random shooting measured in the same test on the same
  task, horizon and episode length, with as many sequences evaluated per MPC step as
  the planner evaluates (its budget), under the same key;
* on ``pointmass_obstacles``, no episode costs less than the straight-line lower
  bound (a broken cost or dynamics that let the point move faster would).

The default suite keeps one short case per family (VI-MPC: CEM; SV-MPC; SMC), about
40 s on two CPU cores; the tuned settings of all six planners (CEM, MPPI, PETS, PaETS,
SV-MPC, SMC-SIR) with ten episodes each are ``slow``.

Thresholds come from runs over seeds 0-1 (some 0-3) on CPU (issue 9; the numbers are
in the comments of ``CASES``); a fixed key makes each case deterministic on one
platform, and the margins leave room for another platform's different random streams.
"""

import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vimpc import control
from vimpc.planners import build_planner
from vimpc.tasks import make_task
from vimpc.tasks.base import Task
from vimpc.tuning import tuned_settings

SEED = 0


class Case(NamedTuple):
    """One closed-loop check.

    Attributes:
        planner: a name of ``PLANNERS``.
        task: a task name.
        overrides: planner settings on top of the tuned settings (vimpc.tuning).
        num_episodes: E.
        episode_length: T (None: the task's).
        min_success: episodes that must succeed.
    """

    planner: str
    task: str
    overrides: dict[str, Any]
    num_episodes: int
    episode_length: int | None
    min_success: int


CASES = {
    # --- default suite: short, one per family -----------------------------------
    # CEM with 200 x 3 samples (defaults: 500 x 5) arrives at steps 29-35, so 40
    # steps suffice: 20/20 over seeds 0-2. All must succeed.
    "cem-short": Case(
        "cem",
        "pointmass_obstacles",
        {"num_samples": 200, "num_iterations": 3},
        4,
        40,
        4,
    ),
    # SV-MPC, the tuned settings untouched, arrives only at steps 46-69 (with the 1/m
    # of eq. 15 and nearly orthogonal particles each one takes about 1/8 of an MPPI
    # step; one particle of 64 samples arrives at 40-47), so 3/10 episodes of the
    # default 60 steps end before arriving. 100 steps: 57/60 over seeds 0-3 (the
    # failures hover 0.10-0.13 from the goal, just outside goal_radius). One of 4 may
    # fail.
    "svmpc-short": Case("svmpc", "pointmass_obstacles", {}, 4, 100, 3),
    # SMC (SIR) on the wall, where its settings are tuned (horizon 50, mixture
    # proposal), with 1000 particles (defaults 1500): 16/16 over seeds 0-3. One of 4
    # may fail: at 1500 particles 18/20 over seeds 0-1 (stalls at the wall), at 750
    # 14/16.
    "smc_sir-short": Case(
        "smc_sir", "pointmass_wall", {"num_samples": 1000}, 4, None, 3
    ),
    # --- slow: the tuned settings of all six planners, 10 episodes --------------
    # CEM, MPPI, PETS: 20/20 over seeds 0-1 each. All must succeed.
    "cem": Case("cem", "pointmass_obstacles", {}, 10, None, 10),
    "mppi": Case("mppi", "pointmass_obstacles", {}, 10, None, 10),
    "pets": Case("pets", "pointmass_obstacles", {}, 10, None, 10),
    # PaETS: 19/20 over seeds 0-1 (a route switch stalls one); 8 of 10.
    "paets": Case("paets", "pointmass_obstacles", {}, 10, None, 8),
    # SV-MPC: 100 steps as above (57/60 over seeds 0-3); 8 of 10.
    "svmpc": Case("svmpc", "pointmass_obstacles", {}, 10, 100, 8),
    # SMC (SIR): 18/20 over seeds 0-1 (stalls at the wall); 8 of 10.
    "smc_sir": Case("smc_sir", "pointmass_wall", {}, 10, None, 8),
}
SHORT = [name for name in CASES if name.endswith("-short")]
FULL = [name for name in CASES if not name.endswith("-short")]


def _budget(name: str, settings: dict[str, Any]) -> int:
    """Control sequences one MPC step evaluates (random shooting gets as many)."""
    if name == "smc_sir":
        # N particles, each rolled through the horizon once.
        return settings["num_samples"]
    if name == "svmpc":
        # m particles x samples per particle, per SVGD iteration (factory default 1).
        return (
            settings["num_particles"]
            * settings["samples_per_particle"]
            * settings.get("num_iterations", 1)
        )
    return settings["num_samples"] * settings["num_iterations"]


def _run(task: Task, name: str, overrides, num_episodes: int, length: int):
    planner = build_planner(
        name,
        horizon=task.horizon,
        action_dim=task.action_dim,
        defaults=tuned_settings(task, name),
        overrides=overrides,
    )
    result = control.run_episodes(
        jax.random.key(SEED),
        control.make_controller(planner, task),
        num_episodes=num_episodes,
        episode_length=length,
    )
    costs = np.asarray(result.costs, np.float64).sum(axis=1)
    return planner, costs, np.asarray(result.success)


@functools.cache
def _random_shooting(task: Task, horizon: int, budget: int, episodes: int, length: int):
    """Mean episode cost and success count of random shooting (cached per setting)."""
    overrides = {"num_samples": budget, "num_iterations": 1, "horizon": horizon}
    _, costs, success = _run(task, "random_shooting", overrides, episodes, length)
    return float(costs.mean()), int(success.sum())


def _straight_line_bound(task: Task, length: int) -> float:
    """Lower bound on a ``pointmass_obstacles`` episode's cost.

    The cost of a step is at least the squared distance to the goal, and a step moves
    at most ``max_step``, so after t steps the distance is at least
    ``d0 - t * max_step``.
    """
    d0 = float(np.hypot(*np.subtract(task.goal, task.start)))
    steps = np.arange(1, length + 1)
    return float(np.sum(np.maximum(0.0, d0 - task.max_step * steps) ** 2))


def _check(case_name: str):
    case = CASES[case_name]
    task = make_task(case.task)
    length = case.episode_length or task.episode_length
    planner, costs, success = _run(
        task, case.planner, case.overrides, case.num_episodes, length
    )
    settings = {**tuned_settings(task, case.planner), **case.overrides}
    baseline, baseline_success = _random_shooting(
        task,
        planner.horizon,
        _budget(case.planner, settings),
        case.num_episodes,
        length,
    )
    summary = (
        f"{case_name}: success {int(success.sum())}/{case.num_episodes}, mean cost "
        f"{costs.mean():.3f} (episodes {np.round(costs, 2).tolist()}); random "
        f"shooting {baseline:.3f} ({baseline_success}/{case.num_episodes} succeeded)"
    )
    print(summary)  # shown by pytest -rP: the measured numbers behind the thresholds
    assert int(success.sum()) >= case.min_success, summary
    # Measured margins (key 0; SV-MPC also seeds 1-3): random shooting costs 46.2
    # against CEM 19.5, PETS 19.7, MPPI 25.8 and PaETS 34.9 (43.8 at PaETS's budget);
    # in SV-MPC's 100 steps it does arrive (steps 53-93) and costs 47.9-52.0 against
    # 37.4-41.2 (4 episodes); on the wall it stalls: -0.6 against SMC's -5.6. A plain
    # "less than" is at least 6 cost units (several standard errors) from the noise.
    assert costs.mean() < baseline, summary
    if case.task == "pointmass_obstacles":
        # A bound, not a tolerance: float32 sums of ~60 terms err by < 1e-4.
        bound = _straight_line_bound(task, length)
        assert np.all(costs >= bound - 1e-3), f"{summary}; lower bound {bound:.3f}"


@pytest.mark.parametrize("case_name", SHORT)
def test_closed_loop_reaches_goal_short(case_name):
    _check(case_name)


@pytest.mark.slow
@pytest.mark.parametrize("case_name", FULL)
def test_closed_loop_reaches_goal(case_name):
    _check(case_name)


def test_straight_line_bound_is_tight_without_obstacles():
    # The bound is the cost of heading straight at the goal at full speed, which the
    # point mass can do when nothing is in the way: equal up to float32 rounding.
    task = make_task("pointmass_obstacles", obstacles=())
    goal = jnp.asarray(task.goal, jnp.float32)

    def body(state, _):
        to_goal = goal - state[:2]
        dist = jnp.sqrt(jnp.sum(to_goal**2))
        # Full speed (a normalised action of norm 1), the last step just reaching it.
        action = to_goal / jnp.maximum(dist, task.max_step)
        nxt = task.dynamics(None, state, action)
        return nxt, task.cost(state, action, nxt)

    length = task.episode_length
    _, costs = jax.lax.scan(body, task.initial_state(None), None, length)
    np.testing.assert_allclose(
        float(costs.sum()), _straight_line_bound(task, length), rtol=1e-4
    )
