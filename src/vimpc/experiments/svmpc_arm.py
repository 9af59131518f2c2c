"""Reproduction ``svmpc-arm``: fig. 3 of Lambert et al. 2020 (7-DOF reaching trap).

Lambert et al., *Stein Variational Model Predictive Control*, CoRL 2020,
https://arxiv.org/abs/2011.07641, sec. 6 ("Manipulation"), fig. 3, app. K.

Closed-loop trials of ``arm7_reach`` (150 steps of 0.067 s, MuJoCo) for SV-MPC
(4 particles x 32 samples, EU; epsilon = sigma^2 as on ``planar_nav``, and table
3's epsilon = 0.1 as a second row) against MPPI (fixed covariance, the Lambert baseline
``mppi_fixed_cov``) and CEM (fixed spread), both with 128 samples: the same number
of sampled sequences per step. Every planner has table 3's settings
(``TUNING["arm7_reach"]`` in :mod:`vimpc.tuning`): H = 64, one iteration per step
and 25 at the first (SV-MPC through ``warmstart_iterations``, MPPI and CEM through
a 25-iteration copy of themselves, ``warm_planner`` of
:func:`vimpc.control.make_controller`). Every planner plans with the simulator
itself (:class:`vimpc.models.mujoco.MjcfModel`), every trial runs through
:func:`vimpc.control.run_host_episode`, and the rows share their trial keys.

Rows ``svmpc``, ``svmpc-eps0.1``, ``mppi``, ``cem`` carry the success rate (final end effector
within ``goal_radius`` of the goal) with its 95 % Wilson interval, the mean terminal
cost ``C_T(x_T)`` of eq. (95) over the trials with a normal 95 % interval (fig. 3's
statistic), and, on the SV-MPC row, two-sided p-values against each baseline (the
two-proportion z-test on the successes, Welch's t-test on the terminal costs). The
paper gives its terminal costs only in the figure, so the rows' ``paper`` entries
are empty; its claim is that MPPI and CEM get stuck in the trap while SV-MPC reaches
the goal.
"""

from __future__ import annotations

import math
import pathlib
import time
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from vimpc import control, progress, stats
from vimpc.experiments._lambert import (
    TrialCache,
    first_step_planner,
    row_cache,
    scalar_settings,
    trial_fields,
    trial_progress,
    tuned_planner,
)
from vimpc.experiments.provenance import file_digest
from vimpc.io import write_json, write_npz
from vimpc.tasks import make_task
from vimpc.tuning import tuned_settings

#: ``(label, planner, settings)`` of fig. 3's rows. ``svmpc`` steps by epsilon =
#: sigma^2 (``TUNING["arm7_reach"]``); ``svmpc-eps0.1`` is table 3's epsilon = 0.1
#: taken literally (the same kernel-sum normalisation).
ROWS = (
    ("svmpc", "svmpc", {}),
    ("svmpc-eps0.1", "svmpc", {"step_size": 0.1}),
    ("mppi", "mppi_fixed_cov", {}),
    ("cem", "cem", {}),
)
#: Table 2: 24 trials of 150 steps.
FULL_TRIALS, FULL_LENGTH = 24, 150
#: ``--quick``: fewer trials (same settings and episodes otherwise).
QUICK_TRIALS, QUICK_LENGTH = 4, 150
PAPER_NOTE = (
    "fig. 3: MPPI and CEM get stuck in the trap, SV-MPC (m = 4) reaches the goal; "
    "the terminal costs are given in the figure only"
)


def normal_interval(values: np.ndarray) -> list[float]:
    """The normal 95 % interval ``mean -/+ 1.96 s / sqrt(n)`` of ``values`` (n >= 1).

    With one value the interval is that value.
    """
    values = np.asarray(values, np.float64)
    mean = float(values.mean())
    half = (
        stats.Z95 * float(values.std(ddof=1)) / math.sqrt(values.size)
        if values.size > 1
        else 0.0
    )
    return [mean - half, mean + half]


def row_stats(
    task, states: np.ndarray, rewards: np.ndarray
) -> dict[str, float | int | list[float]]:
    """The statistics of one row from ``E`` trials.

    Args:
        task: the :class:`vimpc.tasks.arm.Arm7Reach` task.
        states: ``[E, T + 1, nx]`` trajectories.
        rewards: ``[E, T]`` per-step rewards (``-cost``).

    Returns:
        ``success_rate``, ``successes``, ``success_ci95`` (Wilson),
        ``terminal_cost`` (mean of eq. 95 at the final state), ``terminal_cost_ci95``,
        ``terminal_costs`` (per trial), ``final_distance_median`` (m),
        ``final_distances``, ``mean_cost`` (mean episode cost, eq. 94 summed) and
        ``escapes``, ``escape_rate``, ``escape_ci95`` (Wilson): the trials whose
        final end effector got past the obstacles (``task.past_obstacles``), out of
        the trap whether or not within ``goal_radius``.
    """
    states = jnp.asarray(states, jnp.float32)
    final = states[:, -1]
    terminal = np.asarray(jax.vmap(task.terminal_cost)(final), np.float64)
    distance = np.asarray(task.goal_distance(final), np.float64)
    success = np.asarray(jax.vmap(task.success)(states), bool)
    escaped = np.asarray(jax.vmap(task.past_obstacles)(states), bool)
    return {
        "success_rate": float(success.mean()),
        "successes": int(success.sum()),
        "success_ci95": list(stats.wilson_interval(int(success.sum()), success.size)),
        "terminal_cost": float(terminal.mean()),
        "terminal_cost_ci95": normal_interval(terminal),
        "terminal_costs": terminal.tolist(),
        "final_distance_median": float(np.median(distance)),
        "final_distances": distance.tolist(),
        "mean_cost": float(-np.asarray(rewards, np.float64).sum(axis=1).mean()),
        "escapes": int(escaped.sum()),
        "escape_rate": float(escaped.mean()),
        "escape_ci95": list(stats.wilson_interval(int(escaped.sum()), escaped.size)),
    }


def add_tests(rows: list[dict[str, Any]], baselines: tuple[str, ...]) -> None:
    """Give the SV-MPC rows p-values against each baseline row present, in place.

    ``p_value_vs``: the pooled two-proportion z-test on the successes;
    ``escape_p_value_vs``: the same test on the escapes;
    ``terminal_cost_p_value_vs``: Welch's t-test on the terminal costs (None when a
    row has fewer than 2 trials).
    """
    by_label = {row["label"]: row for row in rows}
    for row in rows:
        if not row["label"].startswith("svmpc"):
            continue
        row["p_value_vs"], row["terminal_cost_p_value_vs"] = {}, {}
        row["escape_p_value_vs"] = {}
        for base in baselines:
            other = by_label.get(base)
            if other is None:
                continue
            row["p_value_vs"][base] = stats.two_proportion_test(
                row["successes"], row["trials"], other["successes"], other["trials"]
            )
            row["escape_p_value_vs"][base] = stats.two_proportion_test(
                row["escapes"], row["trials"], other["escapes"], other["trials"]
            )
            welch = None
            if row["trials"] > 1 and other["trials"] > 1:
                welch = stats.welch_test(
                    row["terminal_costs"], other["terminal_costs"]
                )["p_value"]
            row["terminal_cost_p_value_vs"][base] = welch


def run_trials(
    key,
    task,
    planner,
    warm_planner,
    num_trials: int,
    episode_length: int,
    step_fn=None,
    cache: TrialCache | None = None,
) -> list[control.Episode]:
    """Closed-loop trials of one row, one after another on the host.

    Args:
        key: one key; trial ``i`` gets ``split(key, num_trials)[i]``.
        task: a host task with ``make_env`` and ``oracle_model``.
        planner: the planner of every step after the first.
        warm_planner: the planner of step 0.
        num_trials: E.
        episode_length: T.
        step_fn: called with ``(trial, step)`` after every step (for a trial loaded
            from ``cache``, once with ``step = episode_length``).
        cache: where each finished trial is kept, and from where a rerun with the
            same manifest loads it instead of running it again; None: nothing kept.

    Returns:
        The episodes.
    """
    controller = control.make_controller(planner, task, warm_planner=warm_planner)
    model = task.oracle_model()
    env = task.make_env()
    act = eqx.filter_jit(controller.act)
    if cache is not None:
        cache.prepare()
    episodes = []
    for trial, key_trial in enumerate(jax.random.split(key, num_trials)):
        stored = None if cache is None else cache.load(trial)
        if stored is not None:
            episodes.append(stored)
            if step_fn is not None:
                step_fn(trial, episode_length)
            continue

        def each(t, _, trial=trial):
            if step_fn is not None:
                step_fn(trial, t + 1)

        episodes.append(
            control.run_host_episode(
                key_trial,
                task,
                env,
                length=episode_length,
                controller=controller,
                act_fn=act,
                model=model,
                step_fn=each,
            )
        )
        if cache is not None:
            cache.save(trial, episodes[-1])
    return episodes


def run_arm(
    *,
    quick: bool = False,
    out_dir: pathlib.Path | str = "runs/reproduce/svmpc-arm",
    seed: int = 0,
    num_trials: int | None = None,
    episode_length: int | None = None,
    only: tuple[str, ...] | None = None,
    task_fields: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """``vimpc reproduce svmpc-arm``: fig. 3 of Lambert et al. (24 trials).

    Args:
        quick: 4 trials instead of 24 (same planners and episode length).
        out_dir: where ``results.json`` and the figure are written.
        seed: PRNG seed.
        num_trials: override the trial count.
        episode_length: override the episode length.
        only: run just these row labels.
        task_fields: ``arm7_reach`` fields, e.g. ``{"model_file": PATH}`` for
            another obstacle layout or ``{"goal": (x, y, z)}``.

    Returns:
        ``{"rows": [...], "figures": [...]}``.
    """
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    trials = num_trials or (QUICK_TRIALS if quick else FULL_TRIALS)
    length = episode_length or (QUICK_LENGTH if quick else FULL_LENGTH)
    task = make_task("arm7_reach", episode_length=length, **(task_fields or {}))
    key = jax.random.key(seed)
    rows, trajectories = [], {}
    total_start = time.perf_counter()
    selected = [row for row in ROWS if only is None or row[0] in only]
    # The command's bar counts trials (rows x trials in all).
    progress.set_total(len(selected) * trials)
    for label, name, extra in selected:
        planner = tuned_planner(task, name, extra)
        warm = first_step_planner(task, name, planner, extra)
        start = time.perf_counter()
        step_fn = trial_progress(label, trials, length)
        settings = scalar_settings({**tuned_settings(task, name), **extra})
        cache = row_cache(
            out_dir,
            "svmpc-arm",
            label,
            planner=name,
            settings=settings,
            task_fields=dict(task_fields or {}),
            model_digest=file_digest(task.model_path),
            seed=seed,
            trials=trials,
            episode_length=length,
        )
        # Every row sees the same trial keys (common random numbers).
        episodes = run_trials(
            key, task, planner, warm, trials, length, step_fn, cache=cache
        )
        wall = time.perf_counter() - start
        states = np.stack([ep.states for ep in episodes])
        rewards = np.stack([ep.rewards for ep in episodes])
        trajectories[label] = states
        row = {
            "label": label,
            "planner": name,
            **row_stats(task, states, rewards),
            **trial_fields(episodes, trials, length, wall),
            "settings": settings,
            "paper": {},
        }
        rows.append(row)
        progress.log(
            f"{label}: success {row['successes']}/{trials}, terminal cost "
            f"{row['terminal_cost']:.1f} ({wall:.0f} s)"
        )
    add_tests(rows, ("mppi", "cem"))
    figures = _figures(task, trajectories, out_dir)
    total_wall = time.perf_counter() - total_start
    result = {
        "name": "svmpc-arm",
        "quick": quick,
        "task_fields": dict(task_fields or {}),
        "rows": rows,
        "figures": figures,
        "paper_note": PAPER_NOTE,
        "wall_s": total_wall,
    }
    write_json(out_dir / "results.json", result)
    write_npz(out_dir / "trajectories.npz", trajectories)
    for line in _console(rows).splitlines():
        progress.log(line)
    progress.log(f"total {total_wall:.0f} s")
    return result


def _figures(task, trajectories: dict[str, np.ndarray], out_dir: pathlib.Path):
    if not trajectories:
        return []
    try:
        from vimpc.plotting.reach import reach_figure
    except ImportError:
        return []
    fk = jax.vmap(lambda s: task.end_effector(s)[0])
    ee = {
        label: np.asarray(
            fk(jnp.asarray(states.reshape(-1, states.shape[-1]), jnp.float32))
        ).reshape(states.shape[:2] + (3,))
        for label, states in trajectories.items()
    }
    path = reach_figure(
        ee,
        np.asarray(task.goal),
        task.obstacle_footprints(),
        out_dir / "fig3_trajectories.png",
        dt=task.dt,
    )
    return [str(path)]


def _console(rows: list[dict[str, Any]]) -> str:
    lines = [
        f"{'row':<8} {'success':>8} {'95% CI':>12} {'C_T(x_T)':>10} "
        f"{'95% CI':>17} {'final d (m)':>11} {'past':>7}"
    ]
    for row in rows:
        low, high = row["terminal_cost_ci95"]
        lines.append(
            f"{row['label']:<8} {row['successes']:>4}/{row['trials']:<3} "
            f"{'{:.2f}-{:.2f}'.format(*row['success_ci95']):>12} "
            f"{row['terminal_cost']:>10.1f} {f'{low:.1f}-{high:.1f}':>17} "
            f"{row['final_distance_median']:>11.3f} "
            f"{row['escapes']:>3}/{row['trials']:<3}"
        )
    return "\n".join(lines)
