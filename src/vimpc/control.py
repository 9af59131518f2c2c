"""Closed-loop MPC: the controller (plan, act, shift) and the episode runner.

``make_controller`` turns a planner and a task (optionally with a learned model) into a
pure ``act(key, ctrl_state, observation, model) -> (action, ctrl_state, info)``; the
model is an argument, so new parameters do not retrace a jitted ``act``. The episode
runner scans ``act`` and the true dynamics over an episode and vmaps independent
trials for JAX tasks; simulator tasks run a host loop with only the planner jitted.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from vimpc.tasks.base import Task
from vimpc.types import Array, Key, PlanInfo, Planner


class ControllerState(NamedTuple):
    """State of a closed-loop controller.

    Attributes:
        planner: the planner's state.
        step: ``[]`` int32, MPC steps taken.
    """

    planner: Any
    step: Array


class StepInfo(NamedTuple):
    """Scalar diagnostics of one MPC step (kept per step by the runner).

    Attributes:
        best_cost: ``[]`` best planned cost.
        mean_cost: ``[]`` mean planned cost.
        ess: ``[]`` effective sample size of the last iteration.
        num_finite: ``[]`` samples with a finite cost (0: the update was skipped).
    """

    best_cost: Array
    mean_cost: Array
    ess: Array
    num_finite: Array


class Controller(NamedTuple):
    """A closed-loop controller.

    Attributes:
        init: ``(key) -> ControllerState``.
        act: ``(key, state, observation, model) -> (action[nu], state, PlanInfo)``.
        planner: the planner it drives.
        task: the task it controls.
    """

    init: Callable[[Key], ControllerState]
    act: Callable[..., tuple[Array, ControllerState, PlanInfo]]
    planner: Planner
    task: Task


def make_controller(
    planner: Planner, task: Task, *, num_particles: int = 1, shift_steps: int = 1
) -> Controller:
    """A receding-horizon controller: plan, execute the first action, shift.

    Args:
        planner: any planner of the registry.
        task: the task; its cost and terminal cost define the problem.
        num_particles: P, trajectory samples per sequence (for stochastic models).
        shift_steps: how far the plan is shifted after each action.

    Returns:
        The controller.
    """
    if planner.action_dim != task.action_dim:
        raise ValueError(
            f"planner action_dim {planner.action_dim} != task {task.name!r} action_dim "
            f"{task.action_dim}"
        )

    def init(key: Key) -> ControllerState:
        return ControllerState(planner.init(key), jnp.zeros((), jnp.int32))

    def act(key: Key, state: ControllerState, observation: Array, model: Any = None):
        problem = task.problem(observation, model=model, num_particles=num_particles)
        controls, planner_state, info = planner.plan(key, state.planner, problem)
        planner_state = planner.shift(planner_state, shift_steps)
        return controls[0], ControllerState(planner_state, state.step + 1), info

    return Controller(init=init, act=act, planner=planner, task=task)


class EpisodeResult(NamedTuple):
    """Trajectories of independent episodes (leading axis: episode).

    Attributes:
        states: ``[E, T + 1, nx]``.
        actions: ``[E, T, nu]`` normalised.
        costs: ``[E, T]`` true per-step costs.
        success: ``[E]`` bool, or None for a task without a success criterion
            (``task.has_success`` false).
        info: :class:`StepInfo` with ``[E, T]`` fields.
    """

    states: Array
    actions: Array
    costs: Array
    success: Array | None
    info: StepInfo


def _episode(
    controller: Controller, key: Key, model: Any, length: int
) -> EpisodeResult:
    task = controller.task
    key_init, key_reset, key_loop = jax.random.split(key, 3)
    state0 = task.initial_state(key_reset)

    def body(carry, key_t):
        ctrl_state, state = carry
        key_plan, key_env = jax.random.split(key_t)
        action, ctrl_state, info = controller.act(key_plan, ctrl_state, state, model)
        next_state = task.dynamics(key_env, state, action)
        cost = task.cost(state, action, next_state)
        step = StepInfo(info.best_cost, info.mean_cost, info.ess, info.num_finite)
        return (ctrl_state, next_state), (next_state, action, cost, step)

    _, (states, actions, costs, infos) = jax.lax.scan(
        body, (controller.init(key_init), state0), jax.random.split(key_loop, length)
    )
    states = jnp.concatenate([state0[None], states], axis=0)
    success = task.success(states) if task.has_success else None
    return EpisodeResult(states, actions, costs, success, infos)


def run_episodes(
    key: Key,
    controller: Controller,
    *,
    num_episodes: int = 1,
    model: Any = None,
    episode_length: int | None = None,
) -> EpisodeResult:
    """Run independent closed-loop episodes of a JAX task, vmapped and jitted.

    Args:
        key: one key; each episode gets its own split.
        controller: from :func:`make_controller`.
        num_episodes: E >= 1.
        model: the planner's model (None: the task's oracle model).
        episode_length: T (default: the task's).

    Returns:
        The stacked episodes.
    """
    if num_episodes < 1:
        raise ValueError(f"num_episodes must be >= 1, got {num_episodes}")
    task = controller.task
    if not task.is_jax:
        raise ValueError(
            f"task {task.name!r} runs on a host simulator; use its host runner"
        )
    length = task.episode_length if episode_length is None else episode_length
    run = eqx.filter_jit(
        jax.vmap(lambda k, m: _episode(controller, k, m, length), in_axes=(0, None))
    )
    return run(jax.random.split(key, num_episodes), model)


class StepTiming(NamedTuple):
    """Latency of one MPC step.

    Attributes:
        compile_s: seconds to lower and compile ``act``.
        ms_per_step: per-call wall time in milliseconds (after the first call).
    """

    compile_s: float
    ms_per_step: np.ndarray


def time_steps(
    key: Key, controller: Controller, *, num_steps: int = 20, model: Any = None
) -> StepTiming:
    """Time jitted ``act`` calls one by one from the task's start state.

    Args:
        key: randomness.
        controller: the controller.
        num_steps: timed calls (the compile call is not counted).
        model: the planner's model (None: oracle).

    Returns:
        Compile time and per-step milliseconds.
    """
    task = controller.task
    key_init, key_state, key_run = jax.random.split(key, 3)
    observation = task.initial_state(key_state)
    state = controller.init(key_init)
    act = eqx.filter_jit(controller.act)
    start = time.perf_counter()
    compiled = act.lower(key_run, state, observation, model).compile()
    compile_s = time.perf_counter() - start
    jax.block_until_ready(compiled(key_run, state, observation, model))
    times = []
    for key_t in jax.random.split(key_run, num_steps):
        start = time.perf_counter()
        action, state, _ = compiled(key_t, state, observation, model)
        jax.block_until_ready(action)
        times.append((time.perf_counter() - start) * 1e3)
    return StepTiming(compile_s, np.asarray(times))
