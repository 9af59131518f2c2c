"""Reproduction ``svmpc-table6``: table 6 of Lambert et al. 2020 (planar navigation).

Lambert et al., *Stein Variational Model Predictive Control*, CoRL 2020,
https://arxiv.org/abs/2011.07641, sec. 6.1 and app. F.

25 closed-loop trials of ``planar_nav`` (300 steps) for SV-MPC with 32, 12 and 6
particles (8 samples each), MPPI (32 samples) and CEM (32 samples) at the settings of
table 3 (horizon 64, 30 warm-start iterations at the first step, 1 iteration per
step, sigma^2 = 100, alpha = 1e-3, CEM elites 10 %). SV-MPC steps by epsilon =
sigma^2 with the kernel-sum normalisation, the one documented deviation
(``TUNING["planar_nav"]`` in :mod:`vimpc.tuning`); two more SV-MPC 32 rows:
``svmpc-32-eq15`` (table 3's epsilon = 10 with eq. 15's 1 / m, taken literally) and
``svmpc-32-tf`` (the time-factorised kernel of eq. 21). Rows carry the success rate
and the mean episode cost of the successful trials beside the paper's numbers, the
rate of reaching the goal at rest before any crash and the cost up to then (the
reference code's stopping test), and the least possible episode cost
(:func:`episode_cost_lower_bound`), which is above the paper's costs. Every trial runs
through :func:`vimpc.control.run_episodes`: each planner is compiled once and its
trials are vmapped. SV-MPC warm-starts inside the planner (``warmstart_iterations``);
MPPI and CEM plan their first step with a 30-iteration copy of themselves
(``warm_planner`` of :func:`vimpc.control.make_controller`).
"""

from __future__ import annotations

import pathlib
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from vimpc import control, progress, stats
from vimpc.experiments._lambert import (
    first_step_planner,
    scalar_settings,
    tuned_planner,
)
from vimpc.io import write_json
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
        ``success_rate`` with ``successes`` and its 95 % Wilson interval
        ``success_ci95``, ``mean_cost`` (of the successful trials, None if none),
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
        "successes": int(success.sum()),
        "success_ci95": list(stats.wilson_interval(int(success.sum()), success.size)),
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
        f"{'row':<14} {'success':>8} {'95% CI':>12} {'paper':>6} {'cost(succ)':>11} "
        f"{'paper':>8} {'crash':>6} {'reach':>6} {'cost(reach)':>11}"
    ]
    for row in rows:
        paper = row["paper"]
        cost = row["mean_cost"]
        pcost = paper.get("mean_cost")
        lines.append(
            f"{row['label']:<14} {row['success_rate']:>8.2f} "
            f"{'{:.2f}-{:.2f}'.format(*row['success_ci95']):>12} "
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
) -> control.EpisodeResult:
    """Closed-loop trials of one row through :func:`vimpc.control.run_episodes`.

    Args:
        key: one key; each trial gets its own split.
        task: a JAX task (the model is its oracle).
        planner: the planner of every step after the first.
        warm_planner: the planner of step 0 (None: ``planner``).
        num_trials: E.
        episode_length: T.
        action_noise_std: execute ``u ~ N(plan_0, std^2)`` clipped to the control
            box instead of the plan's first control (alg. 1, "sample control").

    Returns:
        The episodes (``states[E, T + 1, nx]``, ``costs[E, T]``, ...).
    """
    controller = control.make_controller(
        planner, task, warm_planner=warm_planner, action_noise_std=action_noise_std
    )
    return control.run_episodes(
        key, controller, num_episodes=num_trials, episode_length=episode_length
    )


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
    rows += [("mppi", "mppi_fixed_cov", {}), ("cem", "cem", {})]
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
    seeds: tuple[int, ...] | None = None,
    task_fields: dict[str, Any] | None = None,
    save_trials: bool = False,
) -> dict[str, Any]:
    """``vimpc reproduce svmpc-table6``: table 6 of Lambert et al. (25 trials).

    Args:
        quick: 4 trials instead of 25 (same settings otherwise).
        out_dir: where ``results.json`` is written.
        seed: PRNG seed.
        overrides: extra SV-MPC settings (e.g. ``{"kernel": "time_factorised"}``).
        num_trials: override the trial count (per seed with ``seeds``).
        only: run just these row labels (the others are left out).
        action_noise_std: sample the executed control around the plan (alg. 1).
        seeds: run ``num_trials`` trials under each of these seeds and pool them
            (``(0, 1, 2, 3)`` with 25 trials: 100 per row); overrides ``seed``.
        task_fields: ``planar_nav`` fields, e.g. ``{"wall": 10.8}`` for the walled
            map.
        save_trials: also write ``trials_<label>.npz`` per row: the states, the
            success and crash of every trial, its seed, and per step the index
            and weight of the heaviest particle (the executed one under MAP).

    Returns:
        ``{"rows": [...], "figures": [...]}``.
    """
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    task = make_task("planar_nav", **(task_fields or {}))
    trials = num_trials or (4 if quick else 25)
    seed_list = tuple(seeds) if seeds is not None else (seed,)
    bound = episode_cost_lower_bound(task)
    rows = []
    total_start = time.perf_counter()
    configs = [c for c in table6_configs(quick) if only is None or c[0] in only]
    progress.set_total(len(configs))
    for label, name, extra in configs:
        defaults = tuned_settings(task, name)
        settings = {**(overrides or {}), **extra} if name == "svmpc" else dict(extra)
        planner = tuned_planner(task, name, settings)
        # SV-MPC warm-starts inside the planner (warmstart_iterations); its first
        # step is planned apart all the same, so that step 0 of every row is
        # compiled on its own.
        warm = first_step_planner(task, name, planner, settings)
        start = time.perf_counter()
        # Every row sees the same trial keys (common random numbers).
        runs = [
            closed_loop(
                jax.random.key(s),
                task,
                planner,
                warm,
                trials,
                task.episode_length,
                action_noise_std,
            )
            for s in seed_list
        ]
        episodes = jax.tree.map(lambda *a: np.concatenate(a, axis=0), *runs)
        states, costs = np.asarray(episodes.states), np.asarray(episodes.costs)
        wall = time.perf_counter() - start
        crashed = np.asarray(jax.vmap(task.crashed)(jnp.asarray(states)))
        if save_trials:
            np.savez_compressed(
                out_dir / f"trials_{label}.npz",
                states=states,
                success=np.asarray(episodes.success),
                crashed=crashed,
                seed=np.repeat(np.asarray(seed_list), trials),
                heaviest=np.asarray(episodes.info.heaviest),
                heaviest_weight=np.asarray(episodes.info.heaviest_weight),
            )
        final_dist = np.linalg.norm(
            states[:, -1, :2] - np.asarray(task.goal)[None], axis=1
        )
        row = {
            "label": label,
            **trial_stats(
                success=np.asarray(episodes.success),
                crashed=crashed,
                costs=costs,
                arrival=first_arrival(task, states),
                final_dist=final_dist,
            ),
            "cost_lower_bound": bound,
            "trials": int(trials * len(seed_list)),
            "seeds": list(seed_list),
            "wall_s": wall,
            "settings": scalar_settings({**defaults, **settings}),
            "paper": PAPER_TABLE6[label],
        }
        rows.append(row)
        progress.advance()
        progress.log(
            f"{label}: success {row['success_rate']:.2f} crash {row['crash_rate']:.2f} "
            f"cost(succ) {row['mean_cost']} ({wall:.0f} s)"
        )
    add_rate_tests(rows)
    total_wall = time.perf_counter() - total_start
    result = {
        "name": "svmpc-table6",
        "quick": quick,
        "task_fields": dict(task_fields or {}),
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
    # Progress and the table go to stderr: stdout is for the CLI's result.
    for line in _rows_to_console(rows).splitlines():
        progress.log(line)
    progress.log(
        f"least possible episode cost of eq. 92 (obstacle-free LQR): {bound:.0f}; "
        f"total {total_wall:.0f} s"
    )
    return result


#: The rows each SV-MPC row is tested against (two-proportion z-test).
BASELINES = ("mppi", "cem")


def add_rate_tests(rows: list[dict[str, Any]]) -> None:
    """Give each SV-MPC row ``p_value_vs``: baseline label -> two-sided p-value.

    The pooled two-proportion z-test of the row's success count against each
    baseline row present (:data:`BASELINES`), in place.
    """
    by_label = {row["label"]: row for row in rows}
    for row in rows:
        if not row["label"].startswith("svmpc"):
            continue
        row["p_value_vs"] = {
            base: stats.two_proportion_test(
                row["successes"], row["trials"], other["successes"], other["trials"]
            )
            for base, other in by_label.items()
            if base in BASELINES
        }


def _num(value: float | None) -> str:
    return "-" if value is None else f"{value:.0f}"
