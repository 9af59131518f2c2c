"""Reproductions of the SV-MPC paper: table 6 (planar navigation) and fig. 5.

Lambert et al., *Stein Variational Model Predictive Control*, CoRL 2020,
https://arxiv.org/abs/2011.07641.

* ``svmpc-table6``: 25 closed-loop trials of ``planar_nav`` (300 steps) for SV-MPC
  with 32, 12 and 6 particles (8 samples each), MPPI (32 samples) and CEM (32
  samples) at the settings of table 3 (horizon 64, 30 warm-start iterations at the
  first step, 1 iteration per step, sigma^2 = 100, alpha = 1e-3, CEM elites 10 %).
  SV-MPC steps by epsilon = sigma^2 with the kernel-sum normalisation, the one
  documented deviation (``TUNING["planar_nav"]`` in :mod:`vimpc.tuning`);
  two more SV-MPC 32 rows: ``svmpc-32-eq15`` (table 3's epsilon = 10 with eq. 15's
  1 / m, taken literally) and ``svmpc-32-tf`` (the time-factorised kernel of eq.
  21). Rows carry the success rate and the mean episode cost of the successful
  trials beside the paper's numbers, the rate of reaching the goal at rest before
  any crash and the cost up to then (the reference code's stopping test), and the
  least possible episode cost (:func:`episode_cost_lower_bound`), which is above
  the paper's costs. Each planner is compiled once and its trials are vmapped.
* ``svtrajopt-fig5``: SV-TrajOpt on ``motion_planning_2d`` from prior samples; the
  particles after 0, 10 and 100 SVGD iterations and after SGD refinement, the number
  of distinct routes and whether the best particle is collision-free.

Also :func:`plan_figure`, one SV-MPC plan on ``planar_nav`` with every particle's
sampled rollouts in its own colour (fig. 2).
"""

from __future__ import annotations

import json
import pathlib
import time
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from vimpc.io import write_json
from vimpc.planners import build_planner
from vimpc.routes import route_labels
from vimpc.tasks import make_task
from vimpc.tuning import tuned_settings

# Table 6 (success rate in %, cost of the successful trials in 1e3); MPPI's cost is
# not given in the paper.
PAPER_TABLE6 = {
    "svmpc-32": {"success_rate": 0.96, "mean_cost": 20.7e3},
    "svmpc-12": {"success_rate": 0.96, "mean_cost": 21.8e3},
    "svmpc-6": {"success_rate": 0.84, "mean_cost": 25.6e3},
    "svmpc-32-eq15": {"success_rate": 0.96, "mean_cost": 20.7e3},
    "svmpc-32-tf": {"success_rate": 0.96, "mean_cost": 20.7e3},
    "mppi": {"success_rate": 0.64, "mean_cost": None},
    "cem": {"success_rate": 0.64, "mean_cost": 25.4e3},
}


def episode_cost_lower_bound(task) -> float:
    """Least possible episode cost of eq. (92) on ``planar_nav``, obstacles ignored.

    The deterministic, unconstrained, obstacle-free finite-horizon LQR value from
    the start at rest: ``sum_{t < T} c(x_t, u_t)`` over ``T = episode_length`` steps
    of the double integrator, each axis apart (the costs are separable), by the
    backward Riccati recursion with zero terminal weight. Obstacles, the control box
    and a crash can only raise the cost; the dynamics noise raises its expectation.
    So any controller's mean episode cost is at least this (29.0e3 for table 2 and
    eq. 92, above the paper's 20.7e3 for SV-MPC: the paper's cost column cannot be
    the sum of eq. 92 over the 300 executed steps).

    Args:
        task: a :class:`vimpc.tasks.planar_nav.PlanarNav`.

    Returns:
        The bound, in the units of ``task.cost``.
    """
    dt = task.dt
    a = np.array([[1.0, dt], [0.0, 1.0]])
    b = np.array([[0.0], [dt]])
    q = np.diag([task.w_pos, task.w_vel])
    r = np.array([[task.w_ctrl]])  # on the physical acceleration
    value = np.zeros((2, 2))
    for _ in range(task.episode_length):
        gain = np.linalg.solve(r + b.T @ value @ b, b.T @ value @ a)
        value = q + a.T @ value @ (a - b @ gain)
    total = 0.0
    for start, goal in zip(task.start, task.goal, strict=True):
        x0 = np.array([start - goal, 0.0])
        total += float(x0 @ value @ x0)
    return total


def first_arrival(task, states: np.ndarray, tolerance: float = 1.0) -> np.ndarray:
    """Step at which each episode ``states[E, T + 1, nx]`` first reaches the goal.

    The reference code's stopping test: the whole state within ``tolerance`` of the
    goal at rest, ``||(p - g, v)|| <= tolerance``, before any crash (a crashed robot
    never moves again, so a later arrival is impossible). ``-1`` where never.
    """
    states = np.asarray(states)
    goal = np.asarray(task.goal)
    error = np.concatenate([states[..., :2] - goal, states[..., 2:4]], axis=-1)
    near = np.linalg.norm(error, axis=-1) <= tolerance
    hit = np.asarray(task.in_collision(jnp.asarray(states[..., :2])))
    first_hit = np.where(hit.any(axis=1), hit.argmax(axis=1), states.shape[1])
    first_near = np.where(near.any(axis=1), near.argmax(axis=1), states.shape[1])
    return np.where(first_near < first_hit, first_near, -1)


def trial_stats(
    *,
    success: np.ndarray,
    crashed: np.ndarray,
    costs: np.ndarray,
    arrival: np.ndarray,
    final_dist: np.ndarray,
) -> dict[str, float | None]:
    """The statistics of one table-6 row from ``E`` closed-loop trials.

    Args:
        success: ``[E]`` bool, the task's success of each trial.
        crashed: ``[E]`` bool, whether the trial ever entered an obstacle.
        costs: ``[E, T]`` per-step costs.
        arrival: ``[E]`` :func:`first_arrival` steps (``-1``: never).
        final_dist: ``[E]`` final distance to the goal.

    Returns:
        ``success_rate``, ``mean_cost`` (of the successful trials, None if none),
        ``crash_rate``, ``mean_cost_all``, ``median_final_dist``, ``reach_rate``,
        ``mean_cost_to_goal`` (the costs of the steps before the arrival) and
        ``mean_steps_to_goal`` (both None if no trial arrives).
    """
    success = np.asarray(success, bool)
    crashed = np.asarray(crashed, bool)
    costs = np.asarray(costs, np.float64)
    arrival = np.asarray(arrival)
    episode_cost = costs.sum(axis=1)
    reached = arrival >= 0
    cost_to_goal = np.array(
        [costs[i, :a].sum() for i, a in enumerate(arrival) if a >= 0]
    )
    return {
        "success_rate": float(success.mean()),
        "mean_cost": float(episode_cost[success].mean()) if success.any() else None,
        "crash_rate": float(crashed.mean()),
        "mean_cost_all": float(episode_cost.mean()),
        "median_final_dist": float(np.median(final_dist)),
        # The reference code ends an episode at the goal: reached before any
        # crash, and the cost up to then (a second reading of table 6).
        "reach_rate": float(reached.mean()),
        "mean_cost_to_goal": float(cost_to_goal.mean()) if reached.any() else None,
        "mean_steps_to_goal": float(arrival[reached].mean()) if reached.any() else None,
    }


def _rows_to_console(rows: list[dict[str, Any]]) -> str:
    lines = [
        f"{'row':<14} {'success':>8} {'paper':>6} {'cost(succ)':>11} "
        f"{'paper':>8} {'crash':>6} {'reach':>6} {'cost(reach)':>11}"
    ]
    for row in rows:
        paper = row["paper"]
        cost = row["mean_cost"]
        pcost = paper.get("mean_cost")
        lines.append(
            f"{row['label']:<14} {row['success_rate']:>8.2f} "
            f"{paper['success_rate']:>6.2f} "
            f"{(f'{cost:.0f}' if cost is not None else '-'):>11} "
            f"{(f'{pcost:.0f}' if pcost is not None else '-'):>8} "
            f"{row['crash_rate']:>6.2f} {row['reach_rate']:>6.2f} "
            f"{_num(row['mean_cost_to_goal']):>11}"
        )
    return "\n".join(lines)


def closed_loop(
    key,
    task,
    planner,
    warm_planner,
    num_trials: int,
    episode_length: int,
    action_noise_std: float = 0.0,
):
    """Vmapped, jitted closed-loop trials with a warm-start planner for the first step.

    ``warm_planner`` shares ``planner``'s state structure (the same factory with more
    iterations); it plans only the first step. The model is the task's oracle.

    Args:
        key: one key; each trial gets its own split.
        task: a JAX task.
        planner: the planner of steps 1..T-1.
        warm_planner: the planner of step 0.
        num_trials: E.
        episode_length: T.
        action_noise_std: execute ``u ~ N(plan_0, std^2)`` instead of the plan's first
            control (alg. 1, "sample control"); 0 executes the plan.

    Returns:
        ``(states[E, T + 1, nx], costs[E, T])`` as NumPy arrays.
    """

    def act(plan_with, key_t, pstate, state):
        key_plan, key_env = jax.random.split(key_t)
        controls, pstate, _ = plan_with.plan(key_plan, pstate, task.problem(state))
        pstate = plan_with.shift(pstate, 1)
        action = controls[0]
        if action_noise_std:
            key_env, key_act = jax.random.split(key_env)
            noise = jax.random.normal(key_act, action.shape, action.dtype)
            action = jnp.clip(action + action_noise_std * noise, -1.0, 1.0)
        next_state = task.dynamics(key_env, state, action)
        return pstate, next_state, task.cost(state, action, next_state)

    def episode(key_episode):
        key_init, key_loop = jax.random.split(key_episode)
        state0 = task.initial_state(key_init)
        keys = jax.random.split(key_loop, episode_length)
        pstate, state1, cost0 = act(
            warm_planner, keys[0], planner.init(key_init), state0
        )

        def body(carry, key_t):
            pstate, state = carry
            pstate, next_state, cost = act(planner, key_t, pstate, state)
            return (pstate, next_state), (next_state, cost)

        _, (states, costs) = jax.lax.scan(body, (pstate, state1), keys[1:])
        states = jnp.concatenate([state0[None], state1[None], states], axis=0)
        return states, jnp.concatenate([cost0[None], costs], axis=0)

    run = eqx.filter_jit(jax.vmap(episode))
    states, costs = run(jax.random.split(key, num_trials))
    return np.asarray(states), np.asarray(costs)


def table6_configs(quick: bool) -> list[tuple[str, str, dict[str, Any]]]:
    """``(label, planner, overrides)`` of the rows of table 6."""
    counts = (32, 12, 6)
    rows = [(f"svmpc-{m}", "svmpc", {"num_particles": m}) for m in counts]
    # Table 3's epsilon = 10 taken literally, with the 1 / m of eq. (15).
    literal = {
        "num_particles": 32,
        "step_size": 10.0 / 50.0**2,
        "kernel_normalisation": "mean",
    }
    rows += [("svmpc-32-eq15", "svmpc", literal)]
    # The time-factorised kernel of eq. (21); the paper does not say which kernel
    # table 6 used, so the default rows keep the RBF kernel.
    rows += [
        ("svmpc-32-tf", "svmpc", {"num_particles": 32, "kernel": "time_factorised"})
    ]
    rows += [("mppi", "mppi", {}), ("cem", "cem", {})]
    del quick  # the quick run keeps every row and cuts the trials
    return rows


def run_table6(
    *,
    quick: bool = False,
    out_dir: pathlib.Path | str = "runs/reproduce/svmpc-table6",
    seed: int = 0,
    overrides: dict[str, Any] | None = None,
    num_trials: int | None = None,
    only: tuple[str, ...] | None = None,
    action_noise_std: float = 0.0,
) -> dict[str, Any]:
    """``vimpc reproduce svmpc-table6``: table 6 of Lambert et al. (25 trials).

    Args:
        quick: 4 trials instead of 25 (same settings otherwise).
        out_dir: where ``results.json`` is written.
        seed: PRNG seed.
        overrides: extra SV-MPC settings (e.g. ``{"kernel": "time_factorised"}``).
        num_trials: override the trial count.
        only: run just these row labels (the others are left out).
        action_noise_std: sample the executed control around the plan (alg. 1).

    Returns:
        ``{"rows": [...], "figures": [...]}``.
    """
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    task = make_task("planar_nav")
    trials = num_trials or (4 if quick else 25)
    bound = episode_cost_lower_bound(task)
    rows = []
    total_start = time.perf_counter()
    key = jax.random.key(seed)
    for label, name, extra in table6_configs(quick):
        if only is not None and label not in only:
            continue
        defaults = tuned_settings(task, name)
        settings = {**(overrides or {}), **extra} if name == "svmpc" else dict(extra)
        planner = build_planner(
            name,
            horizon=task.horizon,
            action_dim=task.action_dim,
            defaults=defaults,
            overrides=settings,
        )
        if name == "svmpc":
            warm = planner  # warm start inside the planner (warmstart_iterations)
        else:
            warm = build_planner(
                name,
                horizon=task.horizon,
                action_dim=task.action_dim,
                defaults=defaults,
                overrides={**settings, "num_iterations": 30},
            )
        start = time.perf_counter()
        # Every row sees the same trial keys (common random numbers).
        states, costs = closed_loop(
            key, task, planner, warm, trials, task.episode_length, action_noise_std
        )
        wall = time.perf_counter() - start
        final_dist = np.linalg.norm(
            states[:, -1, :2] - np.asarray(task.goal)[None], axis=1
        )
        row = {
            "label": label,
            **trial_stats(
                success=np.asarray(jax.vmap(task.success)(jnp.asarray(states))),
                crashed=np.asarray(jax.vmap(task.crashed)(jnp.asarray(states))),
                costs=costs,
                arrival=first_arrival(task, states),
                final_dist=final_dist,
            ),
            "cost_lower_bound": bound,
            "trials": int(trials),
            "wall_s": wall,
            "settings": {
                k: v for k, v in {**defaults, **settings}.items() if _jsonable(v)
            },
            "paper": PAPER_TABLE6[label],
        }
        rows.append(row)
        print(
            f"{label}: success {row['success_rate']:.2f} crash {row['crash_rate']:.2f} "
            f"cost(succ) {row['mean_cost']} ({wall:.0f} s)",
            flush=True,
        )
    total_wall = time.perf_counter() - total_start
    result = {
        "name": "svmpc-table6",
        "quick": quick,
        "rows": rows,
        "figures": [],
        "cost_lower_bound": bound,
        "wall_s": total_wall,
    }
    write_json(
        out_dir
        / ("results.json" if only is None else f"results_{'_'.join(only)}.json"),
        result,
    )
    print(_rows_to_console(rows), flush=True)
    print(
        f"least possible episode cost of eq. 92 (obstacle-free LQR): {bound:.0f}; "
        f"total {total_wall:.0f} s",
        flush=True,
    )
    return result


def _num(value: float | None) -> str:
    return "-" if value is None else f"{value:.0f}"


def _jsonable(value: Any) -> bool:
    return isinstance(value, int | float | str | bool) or value is None


def feasible_routes(
    positions: np.ndarray,
    points,
    goal,
    collide: np.ndarray,
    *,
    tolerance: float = 1.0,
) -> list[str]:
    """The distinct routes (:func:`vimpc.routes.route_labels`) of the feasible paths.

    A path ``positions[s]`` is feasible if it never collides and ends within
    ``tolerance`` of ``goal``; fig. 5 counts the routes these paths take.

    Args:
        positions: ``[S, T, 2]`` paths.
        points: ``[C, 2]`` route points.
        goal: ``[2]`` goal position.
        collide: ``[S]`` bool, whether each path ever enters an obstacle.
        tolerance: the largest final distance to the goal.

    Returns:
        The sorted distinct labels of the feasible paths.
    """
    positions = np.asarray(positions, np.float64)
    labels = route_labels(positions, points)
    final = np.linalg.norm(positions[:, -1] - np.asarray(goal)[None], axis=1)
    feasible = ~np.asarray(collide, bool) & (final < tolerance)
    return sorted({lab for lab, ok in zip(labels, feasible, strict=True) if ok})


def run_fig5(
    *,
    quick: bool = False,
    out_dir: pathlib.Path | str = "runs/reproduce/svtrajopt-fig5",
    seed: int = 0,
) -> dict[str, Any]:
    """``vimpc reproduce svtrajopt-fig5``: SV-TrajOpt on the Gaussian-mixture map.

    Args:
        quick: the same run (it takes seconds); kept for the registry signature.
        out_dir: where the figure and ``results.json`` go.
        seed: PRNG seed.

    Returns:
        ``{"rows": [...], "figures": [...]}``.
    """
    del quick
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    task = make_task("motion_planning_2d")
    defaults = tuned_settings(task, "svtrajopt")
    problem = task.problem(task.initial_state(None))
    key_init, key_a, key_b = jax.random.split(jax.random.key(seed), 3)
    first = build_planner(
        "svtrajopt",
        horizon=task.horizon,
        action_dim=2,
        defaults=defaults,
        overrides={"num_iterations": 10},
    )
    rest = build_planner(
        "svtrajopt",
        horizon=task.horizon,
        action_dim=2,
        defaults=defaults,
        overrides={"num_iterations": 90},
    )
    rollout = jax.jit(lambda k, c, p: p.rollout(k, c)[0][:, 0])
    state0 = first.init(key_init)
    _, state10, _ = jax.jit(first.plan)(key_a, state0, problem)
    controls, state100, info = jax.jit(rest.plan)(key_b, state10, problem)
    snapshots = [
        ("t=0 (prior samples)", np.asarray(rollout(key_a, state0.particles, problem))),
        ("t=10", np.asarray(rollout(key_a, state10.particles, problem))),
        ("t=100", np.asarray(rollout(key_a, state100.particles, problem))),
        (
            "refined (50 SGD steps)",
            np.asarray(rollout(key_a, state100.refined, problem)),
        ),
    ]
    refined = snapshots[-1][1]
    best = int(np.argmax(np.asarray(info.log_weights)))
    collide = np.asarray(
        jax.vmap(lambda s: jnp.any(task.in_collision(s)))(jnp.asarray(refined))
    )
    final = np.linalg.norm(refined[:, -1] - np.asarray(task.goal)[None], axis=1)
    routes = feasible_routes(refined, task.route_points(), task.goal, collide)
    figures = []
    try:
        from vimpc.plotting.svmpc import plot_fig5

        path = out_dir / "fig5.png"
        plot_fig5(task, snapshots, best, path)
        figures.append(str(path))
    except ImportError:  # matplotlib is an optional extra
        pass
    row = {
        "label": "svtrajopt",
        "routes": len(routes),
        "route_labels": routes,
        "best_collision_free": bool(not collide[best]),
        "best_final_dist": float(final[best]),
        "best_cost": float(np.asarray(info.costs)[best]),
        "collision_free_particles": int((~collide).sum()),
        "particles": int(refined.shape[0]),
        "paper": {"routes": ">= 2 (fig. 5)", "best_collision_free": True},
    }
    result = {
        "name": "svtrajopt-fig5",
        "quick": False,
        "rows": [row],
        "figures": figures,
    }
    write_json(out_dir / "results.json", result)
    print(json.dumps(row), flush=True)
    return result


def plan_figure(
    *,
    seed: int = 0,
    out: pathlib.Path | str = "runs/svmpc_plan.png",
    num_rollouts: int = 8,
    steps: int = 60,
) -> str:
    """SV-MPC on ``planar_nav`` drawn as fig. 2, one colour per particle.

    Runs ``steps`` closed-loop steps from the start, then draws ``num_rollouts``
    sampled rollouts of every particle's policy from the state reached, the
    particles' mean paths (width by weight) and the path executed so far.

    Args:
        seed: PRNG seed.
        out: the PNG path.
        num_rollouts: sampled rollouts drawn per particle.
        steps: closed-loop steps before the drawn plan (0: the first plan).

    Returns:
        The path written.
    """
    from vimpc.plotting.svmpc import plot_particle_rollouts

    task = make_task("planar_nav")
    planner = build_planner(
        "svmpc",
        horizon=task.horizon,
        action_dim=2,
        defaults=tuned_settings(task, "svmpc"),
    )
    key_init, key_loop, key_plan, key_post, key_roll = jax.random.split(
        jax.random.key(seed), 5
    )

    def run(key_loop, key_plan):
        state0 = task.initial_state(None)

        def body(carry, key_t):
            pstate, state = carry
            key_p, key_env = jax.random.split(key_t)
            controls, pstate, _ = planner.plan(key_p, pstate, task.problem(state))
            pstate = planner.shift(pstate, 1)
            return (pstate, task.dynamics(key_env, state, controls[0])), state

        carry = (planner.init(key_init), state0)
        if steps:
            carry, path = jax.lax.scan(body, carry, jax.random.split(key_loop, steps))
        else:
            path = state0[None]
        pstate, state = carry
        _, pstate, _ = planner.plan(key_plan, pstate, task.problem(state))
        return pstate, state, path

    pstate, state, path = jax.jit(run)(key_loop, key_plan)
    problem = task.problem(state)
    m = pstate.particles.shape[0]
    controls, _ = planner.posterior(key_post, pstate, m * num_rollouts)
    positions = jax.jit(lambda k, c: problem.rollout(k, c)[0][:, 0, :, :2])(
        key_roll, controls
    )
    positions = np.asarray(positions).reshape(num_rollouts, m, -1, 2)
    executed = np.concatenate([np.asarray(path)[:, :2], np.asarray(state)[None, :2]])
    return plot_particle_rollouts(
        task,
        positions.transpose(1, 0, 2, 3),
        np.exp(np.asarray(pstate.log_weights)),
        out,
        executed=executed,
        title=f"SV-MPC, {m} particles, step {steps} (fig. 2)",
    )
