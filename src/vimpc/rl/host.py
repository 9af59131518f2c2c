"""Host-side episodes: an environment adapter and a runner that jits only the planner.

The MBRL loop acts in the true environment one step at a time (Okada & Taniguchi
2019, https://arxiv.org/abs/1907.04202, alg. 1): the planner call is jitted, the
environment step is whatever the task provides. A JAX task is wrapped by
:class:`JaxEnv` (its true dynamics, jitted); a simulator task (``is_jax = False``)
provides ``make_env()`` (MuJoCo behind :mod:`vimpc.models.mujoco`, gymnasium behind
:mod:`vimpc.tasks.gym_env`). Every env exposes ``reset(key) -> state`` and
``step(key, action) -> next_state`` on NumPy arrays; the per-step reward is the
task's JAX cost, evaluated once per episode (STYLE.md 10), unless the env reports
its own: an env whose ``reward`` attribute is not None after a step gives the
rewards, and one whose ``done`` attribute is true after a step ends the episode
there (gymnasium's ``terminated or truncated``).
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

from vimpc.control import Controller
from vimpc.tasks.base import Task
from vimpc.types import Key


class JaxEnv:
    """A JAX task's true dynamics as a host environment (jitted step)."""

    def __init__(self, task: Task):
        self.task = task
        self._step = jax.jit(task.dynamics)
        self._reset = jax.jit(task.initial_state)

        self._state = None

    def reset(self, key: Key) -> np.ndarray:
        """Initial state ``[nx]``."""
        self._state = self._reset(key)
        return np.asarray(self._state, np.float32)

    def step(self, key: Key, action: np.ndarray) -> np.ndarray:
        """Next state ``[nx]`` under the normalised ``action[nu]`` (host-side state)."""
        if self._state is None:
            raise ValueError("call reset() before step()")
        self._state = self._step(key, self._state, jnp.asarray(action, jnp.float32))
        return np.asarray(self._state, np.float32)


def make_env(task: Task):
    """The host environment of a task (JAX dynamics or its simulator)."""
    if task.is_jax:
        return JaxEnv(task)
    maker = getattr(task, "make_env", None)
    if maker is None:
        raise ValueError(f"task {task.name!r} is not a JAX task and has no make_env()")
    return maker()


class Episode(NamedTuple):
    """One episode in the true environment.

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


def run_episode(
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
    """One closed-loop episode on the host.

    Args:
        key: randomness of the reset, the planner and the environment.
        task: the task (its cost gives the rewards).
        env: from :func:`make_env`.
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
        ctrl_state = controller.init(key_ctrl)
    for t, key_t in enumerate(jax.random.split(key_loop, length)):
        key_plan, key_env = jax.random.split(key_t)
        start = time.perf_counter()
        if controller is None:
            action = np.asarray(
                jax.random.uniform(key_plan, (task.action_dim,), jnp.float32, -1.0, 1.0)
            )
        else:
            action, ctrl_state, info = act(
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
