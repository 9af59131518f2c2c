"""Open-loop plans and closed-loop runs of a named planner on a named task.

These are the engines behind ``vimpc plan`` and ``vimpc run``: they build the
planner from the registry with its settings tuned for the task (:mod:`vimpc.tuning`)
and the user's overrides, jit the planner (experiments may), and return plain
Python/NumPy results for the CLI.
"""

from __future__ import annotations

import functools
import math
import time
import warnings
from collections.abc import Callable, Mapping
from typing import Any

import equinox as eqx
import jax
import numpy as np

from vimpc import control, routes
from vimpc.planners import build_planner
from vimpc.tasks import make_task
from vimpc.tasks.base import Planar, Task
from vimpc.tuning import tuned_settings
from vimpc.types import Planner

POSTERIOR_SAMPLES = 256


class NonFiniteCostWarning(RuntimeWarning):
    """A run in which the task's cost was NaN or infinite at some steps."""


def flag_nonfinite(costs: np.ndarray, task_name: str) -> int:
    """The number of non-finite step costs of a run, warned about once if any.

    Args:
        costs: the true step costs of every episode (any shape).
        task_name: named in the warning.

    Returns:
        How many entries of ``costs`` are NaN or infinite.

    Warns:
        NonFiniteCostWarning: one warning for the run when the count is not 0.
    """
    costs = np.asarray(costs, np.float64)
    count = int(np.sum(~np.isfinite(costs)))
    if count:
        warnings.warn(
            f"{count} of {costs.size} step costs of task {task_name!r} are not finite "
            "(NaN or inf); the cost summaries of the run are then null",
            NonFiniteCostWarning,
            stacklevel=3,
        )
    return count


def split_settings(
    settings: Mapping[str, Any] | None,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Split ``--set`` settings into task fields (``task.<field>``) and planner ones."""
    task_fields, planner = {}, {}
    for key, value in (settings or {}).items():
        if key.startswith("task."):
            task_fields[key[len("task.") :]] = value
        else:
            planner[key] = value
    return task_fields, planner


def make(
    task_name: str, planner_name: str, overrides: Mapping[str, Any] | None = None
) -> tuple[Task, Planner]:
    """The task and the planner with its tuned settings and ``overrides``.

    Args:
        task_name: a registry name or a ``MODULE:NAME`` reference.
        planner_name: a planner of the registry.
        overrides: planner settings, and task fields as ``task.<field>``.

    Returns:
        ``(task, planner)``.

    Raises:
        KeyError: an unknown task or planner name.
        ValueError: a bad reference, task field or planner setting.
    """
    task_fields, overrides = split_settings(overrides)
    try:
        task = make_task(task_name, **task_fields)
    except TypeError as err:
        raise ValueError(f"bad task setting for {task_name!r}: {err}") from None
    # A user's horizon is an override like any other (it beats a tuned one).
    planner = build_planner(
        planner_name,
        horizon=task.horizon,
        action_dim=task.action_dim,
        defaults=tuned_settings(task, planner_name),
        overrides=overrides,
    )
    _check_planner_value(planner, task)
    return task, planner


def _check_planner_value(planner: Planner, task: Task) -> None:
    """A planner that keeps a value (SMC) must give one per state: check the shape.

    JAX tasks only (their planning state is known without an environment); for the
    others the planner's own check raises the same error at the first plan.

    Raises:
        ValueError: naming the value and its shape, before any episode runs.
    """
    from vimpc.planners.proposals import Value
    from vimpc.planners.smc import check_value

    value = getattr(planner.init(jax.random.key(0)), "value", None)
    if not isinstance(value, Value) or not task.is_jax:
        return  # a host task's planning state is known only once its env is made
    state = task.problem(task.initial_state(jax.random.key(0))).state
    check_value(value, jax.ShapeDtypeStruct((2,) + state.shape, state.dtype))


#: The fields of a distribution's parameters that hold its means (not shifted by
#: :func:`restart_in_place`).
_MEAN_FIELDS = ("mean", "means")


def restart_in_place(planner: Planner, state: Any) -> Any:
    """The planner's state as the next MPC step would start it, at the same time.

    A sampling planner's ``shift(state, 1)`` resets what alg. 2, l. 12 resets (a
    mixture's Sigma and pi, a Gaussian's Sigma where the planner resets it) and
    shifts the means by one step; this keeps the reset and undoes the shift, so
    that repeated plans at one state run as the closed loop does (a Sigma the
    planner carries instead, ``reset_std=False``, comes back shifted). Other
    planners' states (SV-MPC's particles, SMC's) are returned as they are.
    """
    dist = getattr(state, "dist", None)
    fields = getattr(dist, "_fields", ())
    if not any(name in fields for name in _MEAN_FIELDS):
        return state
    shifted = planner.shift(state, 1).dist
    kept = {name: getattr(dist, name) for name in _MEAN_FIELDS if name in fields}
    return state._replace(dist=shifted._replace(**kept))


def open_loop(
    task_name: str,
    planner_name: str,
    *,
    seed: int = 0,
    overrides: Mapping[str, Any] | None = None,
    num_posterior: int = POSTERIOR_SAMPLES,
    warm_start: int = 0,
) -> dict[str, Any]:
    """One plan from the start state, its posterior samples and their routes.

    Args:
        task_name: a task of the registry or ``MODULE:NAME`` (2-D for routes).
        planner_name: a planner of the registry.
        seed: PRNG seed.
        overrides: planner settings (task fields as ``task.<field>``).
        num_posterior: samples drawn from the posterior to measure route mass.
        warm_start: calls of ``plan`` at the start state before the one that is
            read (each runs the planner's own iterations), so that the posterior
            has converged when it is drawn. Between them the planner's state is
            restarted as at an MPC step without moving in time
            (:func:`restart_in_place`: alg. 2, l. 12's reset of Sigma and pi, the
            means not shifted).

    Returns:
        A dict with ``task``, ``planner_name``, ``controls[H, nu]``,
        ``plan_states[H + 1, nx]``, ``sample_states[S, H + 1, nx]``,
        ``sample_weights[S]`` (the posterior draws), ``component_states[K, H + 1,
        nx]`` and ``component_weights[K]`` (for a planner with
        :attr:`~vimpc.types.Planner.components`), ``best_cost``, ``ess``,
        ``num_finite``, ``compile_s``, ``warm_start`` and, for a 2-D task,
        ``modes`` and ``mode_mass`` (counted on the components, else on the
        draws) and, for a 2-D task with a success criterion, ``routes_to_goal``
        (:func:`routes_to_goal`).

    Raises:
        ValueError: a negative ``warm_start``.
    """
    if warm_start < 0:
        raise ValueError(f"warm_start must be >= 0, got {warm_start}")
    task, planner = make(task_name, planner_name, overrides)
    key = jax.random.key(seed)
    key_init, key_reset, key_plan, key_post, key_roll = jax.random.split(key, 5)
    state0 = task.initial_state(key_reset)
    problem = task.problem(state0)
    planner_state = planner.init(key_init)
    start = time.perf_counter()
    plan = (
        eqx.filter_jit(planner.plan).lower(key_plan, planner_state, problem).compile()
    )
    compile_s = time.perf_counter() - start
    restart = eqx.filter_jit(functools.partial(restart_in_place, planner))
    for key_warm in jax.random.split(key_plan, warm_start + 1)[:-1]:
        _, planner_state, _ = plan(key_warm, planner_state, problem)
        planner_state = restart(planner_state)
    controls, planner_state, info = plan(key_plan, planner_state, problem)
    samples, log_w = eqx.filter_jit(planner.posterior)(
        key_post, planner_state, num_posterior
    )
    rollout = eqx.filter_jit(problem.rollout)
    plan_states, _ = rollout(key_roll, controls[None])
    sample_states, _ = rollout(key_roll, samples)
    out: dict[str, Any] = {
        "task": task,
        "planner_name": planner_name,
        "controls": np.asarray(controls),
        "plan_states": np.asarray(plan_states[0, 0]),
        "sample_states": np.asarray(sample_states[:, 0]),
        "sample_weights": np.exp(np.asarray(log_w, np.float64)),
        "best_cost": float(info.best_cost),
        "ess": float(info.ess),
        "num_finite": int(info.num_finite),
        "compile_s": compile_s,
        "warm_start": warm_start,
    }
    # The posterior's modes: the planner's components (a mixture's components
    # weighted by pi, a Gaussian's mean, weighted particles), else its draws.
    mode_states, mode_weights = out["sample_states"], out["sample_weights"]
    if planner.components is not None:
        means, weights = eqx.filter_jit(planner.components)(planner_state)
        comp_states, _ = rollout(key_roll, means)
        out["component_states"] = np.asarray(comp_states[:, 0])
        out["component_weights"] = np.asarray(weights, np.float64)
        mode_states, mode_weights = out["component_states"], out["component_weights"]
    if isinstance(task, Planar):
        positions = np.asarray(task.positions(mode_states))
        labels = routes.route_labels(positions, task.route_points())
        modes, mass = routes.mode_mass(labels, mode_weights)
        names = task.route_names() if hasattr(task, "route_names") else {}
        out["modes"] = modes
        out["mode_mass"] = {names.get(k, k): v for k, v in mass.items()}
        if task.has_success:
            reached = np.asarray(eqx.filter_vmap(task.success)(mode_states))
            out["routes_to_goal"] = routes_to_goal(labels, mode_weights, reached)
    return out


def routes_to_goal(
    labels: list[str],
    weights: np.ndarray,
    reached: np.ndarray,
    *,
    threshold: float = 0.1,
) -> int:
    """Distinct routes among the heavy components whose mean reaches the goal.

    A component counts if it carries at least ``threshold`` of the (normalised)
    mass and its mean trajectory succeeds (ends within the goal radius without a
    collision); the answer is the number of distinct route labels among those.

    Args:
        labels: one route label per component.
        weights: ``[K]`` non-negative component weights.
        reached: ``[K]`` bool, whether each component's mean trajectory succeeds.
        threshold: the least mass of a counted component.

    Returns:
        The number of route classes.
    """
    w = np.asarray(weights, np.float64)
    w = w / w.sum() if w.sum() > 0 else np.full(len(labels), 1.0 / len(labels))
    heavy = (w >= threshold - 1e-9) & np.asarray(reached, bool)
    return len({label for label, keep in zip(labels, heavy, strict=True) if keep})


def cost_summary(episode_costs: np.ndarray) -> tuple[float, float]:
    """Mean episode cost and the half-width of its normal 95 % interval.

    Args:
        episode_costs: ``[E]`` total cost of each episode.

    Returns:
        ``(mean, 1.96 * std / sqrt(E))`` with the sample std (``ddof=1``); the
        half-width is 0 for a single episode.
    """
    costs = np.asarray(episode_costs, np.float64).reshape(-1)
    num = costs.shape[0]
    ci = 1.96 * costs.std(ddof=1) / math.sqrt(num) if num > 1 else 0.0
    return float(costs.mean()), float(ci)


def closed_loop(
    task_name: str,
    planner_name: str,
    *,
    episodes: int = 10,
    seed: int = 0,
    overrides: Mapping[str, Any] | None = None,
    timing_steps: int = 20,
    progress_fn: Callable[[int], None] | None = None,
) -> dict[str, Any]:
    """Closed-loop episodes and the summary fields of ``vimpc run --json``.

    Args:
        task_name: a JAX task of the registry or ``MODULE:NAME``.
        planner_name: a planner of the registry.
        episodes: independent episodes (vmapped).
        seed: PRNG seed.
        overrides: planner settings (task fields as ``task.<field>``).
        timing_steps: jitted single steps timed for ``ms_per_step_median``.
        progress_fn: called with the steps begun (``1 .. T``, all episodes run
            together), see :func:`vimpc.control.run_episodes`.

    Returns:
        The JSON fields of DESIGN.md section 5 plus ``nonfinite_costs`` (the step
        costs, over all episodes, that are NaN or infinite), ``num_costs`` (all
        step costs) and ``result`` (the EpisodeResult); ``task`` is the task's own
        name and ``success_rate`` is None for a task without a success criterion.

    Warns:
        NonFiniteCostWarning: once, when some step cost is not finite.
    """
    task, planner = make(task_name, planner_name, overrides)
    controller = control.make_controller(planner, task)
    key_time, key_run = jax.random.split(jax.random.key(seed))
    timing = control.time_steps(key_time, controller, num_steps=timing_steps)
    result = control.run_episodes(
        key_run, controller, num_episodes=episodes, progress_fn=progress_fn
    )
    step_costs = np.asarray(result.costs, np.float64)
    nonfinite = flag_nonfinite(step_costs, task.name)
    costs = step_costs.sum(axis=1)
    nonfinite_steps = int(np.sum(np.asarray(result.info.num_finite) == 0))
    mean_cost, ci = cost_summary(costs)
    return {
        "task": task.name,
        "planner": planner_name,
        "episodes": episodes,
        "seed": seed,
        "success_rate": None
        if result.success is None
        else float(np.mean(np.asarray(result.success))),
        "mean_cost": mean_cost,
        "cost_ci95": ci,
        "mean_return": -mean_cost,
        "ms_per_step_median": float(np.median(timing.ms_per_step)),
        "compile_s": float(timing.compile_s),
        "steps_without_finite_cost": nonfinite_steps,
        "nonfinite_costs": nonfinite,
        "num_costs": int(step_costs.size),
        "result": result,
    }


def host_closed_loop(
    task_name: str,
    planner_name: str,
    *,
    episodes: int = 10,
    seed: int = 0,
    overrides: Mapping[str, Any] | None = None,
    progress_fn: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Closed-loop episodes of a host task (a simulator or gymnasium env).

    The planner plans with the task's own model (``task.oracle_model()``); every
    episode runs through :func:`vimpc.control.run_host_episode` with one jitted ``act``,
    one after another, and ends early when the env terminates.

    Args:
        task_name: a host task (``gym:ID``, a MuJoCo task) or ``MODULE:NAME``.
        planner_name: a planner of the registry.
        episodes: episodes, run one after another.
        seed: PRNG seed (each episode's env reset is seeded from it).
        overrides: planner settings (task fields as ``task.<field>``).
        progress_fn: called with ``(episode, steps done)`` after every step.

    Returns:
        The fields of :func:`closed_loop` (``ms_per_step_median`` over every step
        of every episode, ``success_rate`` None) plus ``returns``, ``steps`` and
        ``terminated`` per episode; ``result`` is the list of episodes.

    Warns:
        NonFiniteCostWarning: once, when some step's reward is not finite.
    """
    from vimpc.rl.host import make_env

    task, planner = make(task_name, planner_name, overrides)
    controller = control.make_controller(planner, task)
    key_init, key_state, key_run = jax.random.split(jax.random.key(seed), 3)
    model = task.oracle_model()
    act = eqx.filter_jit(controller.act)
    state0 = controller.init(key_init)
    observation = task.initial_state(key_state)
    start = time.perf_counter()
    compiled = act.lower(key_init, state0, observation, model).compile()
    compile_s = time.perf_counter() - start
    env = make_env(task)
    runs = []
    for index, key in enumerate(jax.random.split(key_run, episodes)):

        def step_fn(t, _, index=index):
            if progress_fn is not None:
                progress_fn(index, t + 1)

        runs.append(
            control.run_host_episode(
                key,
                task,
                env,
                length=task.episode_length,
                controller=controller,
                act_fn=compiled,
                model=model,
                step_fn=step_fn,
            )
        )
    returns = np.asarray([run.total_return for run in runs])
    rewards = np.concatenate([run.rewards for run in runs])
    nonfinite = flag_nonfinite(rewards, task.name)
    mean_cost, ci = cost_summary(-returns)
    return {
        "task": task.name,
        "planner": planner_name,
        "episodes": episodes,
        "seed": seed,
        "success_rate": None,
        "mean_cost": mean_cost,
        "cost_ci95": ci,
        "mean_return": -mean_cost,
        "ms_per_step_median": float(
            np.median(np.concatenate([run.ms_per_step for run in runs]))
        ),
        "compile_s": compile_s,
        "steps_without_finite_cost": int(
            sum(np.sum(run.num_finite == 0) for run in runs)
        ),
        "nonfinite_costs": nonfinite,
        "num_costs": int(rewards.size),
        "returns": returns.tolist(),
        "steps": [int(run.actions.shape[0]) for run in runs],
        "terminated": [bool(run.terminated) for run in runs],
        "result": runs,
    }
