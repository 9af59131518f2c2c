"""Host-side environments for the episodes of :func:`vimpc.control.run_host_episode`.

The MBRL loop acts in the true environment one step at a time (Okada & Taniguchi
2019, https://arxiv.org/abs/1907.04202, alg. 1): the planner call is jitted, the
environment step is whatever the task provides. A JAX task is wrapped by
:class:`JaxEnv` (its true dynamics, jitted); a simulator task (``is_jax = False``)
provides ``make_env()`` (MuJoCo behind :mod:`vimpc.models.mujoco`, gymnasium behind
:mod:`vimpc.tasks.gym_env`). Every env exposes ``reset(key) -> state`` and
``step(key, action) -> next_state`` on NumPy arrays; the per-step reward is the
task's JAX cost, evaluated once per episode (STYLE.md 10), unless the env reports its
own (``reward`` and ``done`` attributes, see :func:`vimpc.control.run_host_episode`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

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
