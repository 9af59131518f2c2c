"""Closed-loop MPC: the controller (plan, act, shift) and the episode runners.

``make_controller`` turns a planner and a task (optionally with a learned model) into a
pure ``act(key, ctrl_state, observation, model) -> (action, ctrl_state, info)``; the
model is an argument, so new parameters do not retrace a jitted ``act``. Options cover
what the reproductions need: a warm start (another planner, e.g. the same one with
more iterations, plans the first step) and executed-action noise (the executed control
is sampled around the plan, alg. 1 of Lambert et al. 2020,
https://arxiv.org/abs/2011.07641).

Every episode runs here: :func:`run_episodes` scans ``act`` and the true dynamics over
an episode and vmaps independent trials for JAX tasks; :func:`run_host_episode` runs a
host loop with only the planner jitted, for simulator tasks and the MBRL loop.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from vimpc.tasks.base import Task
from vimpc.types import CONTROL_HIGH, CONTROL_LOW, Array, Key, PlanInfo, Planner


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
        heaviest: ``[]`` int32, the index of the heaviest component of the plan
            (``argmax`` of ``PlanInfo.component_weights``: a mixture's component,
            SV-MPC's particle, the executed one under its MAP action of eq. 24).
        heaviest_weight: ``[]`` its weight.
    """

    best_cost: Array
    mean_cost: Array
    ess: Array
    num_finite: Array
    heaviest: Array
    heaviest_weight: Array


class Controller(NamedTuple):
    """A closed-loop controller.

    Attributes:
        init: ``(key) -> ControllerState``.
        act: ``(key, state, observation, model) -> (action[nu], state, PlanInfo)``.
        planner: the planner it drives.
        task: the task it controls.
        first_act: ``act`` of the first MPC step when it differs (a warm start),
            else None. The episode runners call it at step 0.
    """

    init: Callable[[Key], ControllerState]
    act: Callable[..., tuple[Array, ControllerState, PlanInfo]]
    planner: Planner
    task: Task
    first_act: Callable[..., tuple[Array, ControllerState, PlanInfo]] | None = None


def make_controller(
    planner: Planner,
    task: Task,
    *,
    rollouts_per_sample: int = 1,
    shift_steps: int = 1,
    warm_planner: Planner | None = None,
    action_noise_std: float = 0.0,
) -> Controller:
    """A receding-horizon controller: plan, execute the first action, shift.

    Args:
        planner: any planner of the registry.
        task: the task; its cost and terminal cost define the problem.
        rollouts_per_sample: P, trajectory samples per sequence (for stochastic models).
        shift_steps: how far the plan is shifted after each action.
        warm_planner: plans the first MPC step instead of ``planner`` (a warm
            start: the same factory with more iterations); its state must have the
            structure of ``planner``'s. None plans every step with ``planner``.
        action_noise_std: a Python float; when positive the executed action is
            ``clip(u_0 + action_noise_std * eps, -1, 1)`` with ``eps ~ N(0, I)``
            around the plan's first control ``u_0`` (alg. 1 of Lambert et al.
            2020, "sample control"), in normalised units; 0 executes ``u_0``.

    Returns:
        The controller.
    """
    for each in (planner, warm_planner):
        if each is not None and each.action_dim != task.action_dim:
            raise ValueError(
                f"planner action_dim {each.action_dim} != task {task.name!r} "
                f"action_dim {task.action_dim}"
            )
    if action_noise_std < 0:
        raise ValueError(f"action_noise_std must be >= 0, got {action_noise_std}")

    def init(key: Key) -> ControllerState:
        return ControllerState(planner.init(key), jnp.zeros((), jnp.int32))

    def make_act(plan_with: Planner):
        def act(key: Key, state: ControllerState, observation: Array, model=None):
            key_plan, key_noise = key, None
            if action_noise_std:
                key_plan, key_noise = jax.random.split(key)
            problem = task.problem(
                observation, model=model, rollouts_per_sample=rollouts_per_sample
            )
            controls, planner_state, info = plan_with.plan(
                key_plan, state.planner, problem
            )
            planner_state = plan_with.shift(planner_state, shift_steps)
            action = controls[0]
            if action_noise_std:
                noise = jax.random.normal(key_noise, action.shape, action.dtype)
                action = jnp.clip(
                    action + action_noise_std * noise, CONTROL_LOW, CONTROL_HIGH
                )
            return action, ControllerState(planner_state, state.step + 1), info

        return act

    return Controller(
        init=init,
        act=make_act(planner),
        planner=planner,
        task=task,
        first_act=None if warm_planner is None else make_act(warm_planner),
    )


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


def _step_info(info: Any) -> StepInfo:
    """A step's :class:`StepInfo`; NaN for what a controller that plans nothing lacks.

    A policy (``vimpc.rl.sac.policy_controller``) reports only ``num_finite``.
    """
    nan = jnp.full((), jnp.nan, jnp.float32)
    weights = getattr(info, "component_weights", None)
    if weights is None:
        heaviest, heaviest_weight = jnp.zeros((), jnp.int32), nan
    else:
        heaviest = jnp.argmax(weights).astype(jnp.int32)
        heaviest_weight = weights[heaviest]
    return StepInfo(
        getattr(info, "best_cost", nan),
        getattr(info, "mean_cost", nan),
        getattr(info, "ess", nan),
        info.num_finite,
        heaviest,
        heaviest_weight,
    )


def _episode(
    controller: Controller,
    key: Key,
    model: Any,
    length: int,
    progress_fn: Callable[[int], None] | None = None,
) -> EpisodeResult:
    task = controller.task
    key_init, key_reset, key_loop = jax.random.split(key, 3)
    state0 = task.initial_state(key_reset)
    keys = jax.random.split(key_loop, length)
    # The step index is the same in every episode (not batched under vmap), so the
    # host callback runs once per step for all episodes together.
    steps = jnp.arange(1, length + 1)

    # The scan carries the arrays of the controller state; its other leaves (the
    # functions of a network proposal or value in an SMC state) stay fixed.
    carry, static = eqx.partition(
        (controller.init(key_init), state0), eqx.is_array_like
    )

    def body(act, carry, xs):
        key_t, step_t = xs
        if progress_fn is not None:
            jax.debug.callback(lambda done: progress_fn(int(done)), step_t)
        ctrl_state, state = eqx.combine(carry, static)
        key_plan, key_env = jax.random.split(key_t)
        action, ctrl_state, info = act(key_plan, ctrl_state, state, model)
        next_state = task.dynamics(key_env, state, action)
        cost = task.cost(state, action, next_state)
        step = _step_info(info)
        carry = eqx.filter((ctrl_state, next_state), eqx.is_array_like)
        return carry, (next_state, action, cost, step)

    if controller.first_act is None:
        _, outputs = jax.lax.scan(
            functools.partial(body, controller.act), carry, (keys, steps)
        )
    else:
        # The first step apart: under vmap a lax.cond on the step would run the
        # warm start's iterations at every step.
        carry, first = body(controller.first_act, carry, (keys[0], steps[0]))
        _, rest = jax.lax.scan(
            functools.partial(body, controller.act), carry, (keys[1:], steps[1:])
        )
        outputs = jax.tree.map(
            lambda a, b: jnp.concatenate([a[None], b], axis=0), first, rest
        )
    states, actions, costs, infos = outputs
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
    progress_fn: Callable[[int], None] | None = None,
) -> EpisodeResult:
    """Run independent closed-loop episodes of a JAX task, vmapped and jitted.

    Episode ``e`` splits ``split(key, E)[e]`` into ``(key_init, key_reset,
    key_loop)``: the controller's init, the initial state, and one key per step,
    split into ``(key_plan, key_env)`` for ``act`` and the true dynamics. Step 0
    runs ``controller.first_act`` when the controller has one.

    Args:
        key: one key; each episode gets its own split.
        controller: from :func:`make_controller`.
        num_episodes: E >= 1.
        model: the planner's model (None: the task's oracle model).
        episode_length: T (default: the task's).
        progress_fn: called on the host with the number of steps begun, ``1 ..
            T``, once per step of all episodes together (``jax.debug.callback``).

    Returns:
        The stacked episodes.
    """
    if num_episodes < 1:
        raise ValueError(f"num_episodes must be >= 1, got {num_episodes}")
    task = controller.task
    if not task.is_jax:
        raise ValueError(
            f"task {task.name!r} runs on a host simulator; use run_host_episode"
        )
    length = task.episode_length if episode_length is None else episode_length

    run = eqx.filter_jit(
        jax.vmap(
            lambda k, m: _episode(controller, k, m, length, progress_fn),
            in_axes=(0, None),
        )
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


class Episode(NamedTuple):
    """One episode in the true environment (host loop).

    Attributes:
        states: ``[T + 1, nx]``.
        actions: ``[T, nu]`` normalised.
        rewards: ``[T]`` (``-cost``, or the env's own rewards).
        ms_per_step: ``[T]`` wall time of each action choice.
        terminated: whether the env reported a termination (gymnasium's
            ``terminated``, not a truncation) at the last step.
        num_finite: ``[T]`` int, samples with a finite cost at each MPC step
            (None for random actions).
    """

    states: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    ms_per_step: np.ndarray
    terminated: bool = False
    num_finite: np.ndarray | None = None

    @property
    def total_return(self) -> float:
        """Sum of rewards."""
        return float(np.sum(self.rewards))


@functools.lru_cache(maxsize=32)
def _batched_cost(task: Task) -> Callable:
    # One jitted function per task, so that later episodes hit the compile cache.
    return jax.jit(jax.vmap(task.cost))


def episode_rewards(task: Task, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """Rewards ``[T]`` = ``-cost(s_t, a_t, s_{t+1})`` of the task's JAX cost."""
    cost = _batched_cost(task)
    s = jnp.asarray(states, jnp.float32)
    costs = cost(s[:-1], jnp.asarray(actions, jnp.float32), s[1:])
    return -np.asarray(costs, np.float64)


def run_host_episode(
    key: Key,
    task: Task,
    env: Any,
    *,
    length: int,
    controller: Controller | None = None,
    act_fn: Callable | None = None,
    model: Any = None,
    step_fn: Callable[[int, np.ndarray], None] | None = None,
) -> Episode:
    """One closed-loop episode on the host: only the planner call is jitted.

    The key is split into ``(key_reset, key_ctrl, key_loop)`` and each step's key
    into ``(key_plan, key_env)``. Step 0 runs ``controller.first_act`` when the
    controller has one. The rewards are the task's JAX cost, unless the env reports
    its own: an env whose ``reward`` attribute is not None after a step gives the
    rewards, and one whose ``done`` attribute is true after a step ends the episode
    there (gymnasium's ``terminated or truncated``, :mod:`vimpc.tasks.gym_env`).

    Args:
        key: randomness of the reset, the planner and the environment.
        task: the task (its cost gives the rewards).
        env: ``reset(key) -> state`` and ``step(key, action) -> state`` on NumPy
            arrays (:func:`vimpc.rl.host.make_env`).
        length: T, steps.
        controller: the MPC controller; None runs uniformly random actions.
        act_fn: the jitted ``controller.act`` (built once by the caller).
        model: the planner's model (None: the task's oracle model).
        step_fn: called after every step with ``(t, state)`` (progress, interrupts).

    Returns:
        The episode; shorter than ``length`` when the env reports ``done``.
    """
    key_reset, key_ctrl, key_loop = jax.random.split(key, 3)
    state = env.reset(key_reset)
    states, actions, times, env_rewards, num_finite = [state], [], [], [], []
    if controller is not None:
        act = act_fn if act_fn is not None else eqx.filter_jit(controller.act)
        first = (
            act
            if controller.first_act is None
            else eqx.filter_jit(controller.first_act)
        )
        ctrl_state = controller.init(key_ctrl)
    for t, key_t in enumerate(jax.random.split(key_loop, length)):
        key_plan, key_env = jax.random.split(key_t)
        start = time.perf_counter()
        if controller is None:
            action = np.asarray(
                jax.random.uniform(key_plan, (task.action_dim,), jnp.float32, -1.0, 1.0)
            )
        else:
            step_act = first if t == 0 else act
            action, ctrl_state, info = step_act(
                key_plan, ctrl_state, jnp.asarray(state), model
            )
            action = np.asarray(action, np.float32)
            num_finite.append(int(info.num_finite))
        times.append((time.perf_counter() - start) * 1e3)
        state = env.step(key_env, action)
        states.append(state)
        actions.append(action)
        reward = getattr(env, "reward", None)
        if reward is not None:
            env_rewards.append(reward)
        if step_fn is not None:
            step_fn(t, state)
        if getattr(env, "done", False):
            break
    states_arr = np.stack(states).astype(np.float32)
    actions_arr = np.stack(actions).astype(np.float32)
    if len(env_rewards) == len(actions):
        rewards = np.asarray(env_rewards, np.float64)
    else:
        rewards = episode_rewards(task, states_arr, actions_arr)
    return Episode(
        states_arr,
        actions_arr,
        rewards,
        np.asarray(times),
        terminated=bool(getattr(env, "terminated", False)),
        num_finite=np.asarray(num_finite, np.int64) if controller is not None else None,
    )
