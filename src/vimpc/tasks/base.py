"""The task interface: true dynamics, costs and success of one control problem.

A task is a frozen, hashable description (no arrays in its fields, only tuples), so
that its bound methods can be static fields of jitted pytrees. JAX tasks implement
:meth:`Task.dynamics` for one transition and are run by the vmapped episode runner
of :mod:`vimpc.control`; simulator tasks (MuJoCo) set ``is_jax = False`` and provide
a host-side environment instead.

Conventions (STYLE.md section 10): costs are minimised, ``cost = -reward``; actions
are normalised to ``[-1, 1]`` and scaled to the actuators inside the task; costs are
JAX functions of ``(state, action, next_state)``, kept apart from the simulator.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import jax.numpy as jnp

from vimpc.models.analytic import AnalyticModel
from vimpc.rollout import ModelProblem
from vimpc.types import CONTROL_HIGH, CONTROL_LOW, Array, Key


@dataclasses.dataclass(frozen=True)
class Task:
    """Base class of every task.

    Attributes:
        name: registry name.
        state_dim: nx.
        action_dim: nu.
        episode_length: closed-loop steps of one episode.
        horizon: default planning horizon H.
        is_jax: whether :meth:`dynamics` is a JAX function (else a host simulator).
    """

    name: ClassVar[str] = "task"
    state_dim: ClassVar[int] = 0
    action_dim: ClassVar[int] = 0
    is_jax: ClassVar[bool] = True
    episode_length: int = 100
    horizon: int = 30

    def initial_state(self, key: Key) -> Array:
        """Start state ``[nx]`` of an episode."""
        raise NotImplementedError

    def dynamics(self, key: Key, state: Array, action: Array) -> Array:
        """True transition of one example; ``action[nu]`` normalised."""
        raise NotImplementedError

    def model_dynamics(self, key: Key, state: Array, action: Array) -> Array:
        """The transition the oracle planner assumes (default: the true one)."""
        return self.dynamics(key, state, action)

    def cost(self, state: Array, action: Array, next_state: Array) -> Array:
        """Cost of one transition (minimised)."""
        raise NotImplementedError

    def terminal_cost(self, state: Array) -> Array:
        """Cost of the final planned state (default 0)."""
        return jnp.zeros((), state.dtype)

    def success(self, states: Array) -> Array:
        """Whether an episode ``states[T + 1, nx]`` succeeded (bool scalar)."""
        raise NotImplementedError

    @property
    def has_success(self) -> bool:
        """Whether the task defines :meth:`success` (else success rates are null)."""
        return type(self).success is not Task.success

    def oracle_model(self) -> AnalyticModel:
        """The analytic model of the true dynamics (oracle planner)."""
        return AnalyticModel(self.model_dynamics)

    def problem(
        self, state: Array, *, model: Any = None, rollouts_per_sample: int = 1
    ) -> ModelProblem:
        """A planning problem from ``state`` with ``model`` (default: the oracle)."""
        return ModelProblem(
            model=self.oracle_model() if model is None else model,
            state=state,
            cost_fn=self.cost,
            terminal_fn=self.terminal_cost,
            rollouts_per_sample=rollouts_per_sample,
            action_dim=self.action_dim,
        )


@dataclasses.dataclass(frozen=True)
class Planar(Task):
    """A 2-D task whose state begins with the position ``(x, y)``.

    Attributes:
        start: start position.
        goal: goal position.
        obstacles: ``((cx, cy, radius), ...)`` circles, drawn and used for routes.
        bounds: ``(lo, hi)`` of the drawing box.
    """

    start: tuple[float, float] = (0.0, 0.0)
    goal: tuple[float, float] = (1.0, 1.0)
    obstacles: tuple[tuple[float, float, float], ...] = ()
    bounds: tuple[float, float] = (0.0, 1.0)

    def positions(self, states: Array) -> Array:
        """Positions ``[..., 2]`` of states ``[..., nx]``."""
        return states[..., :2]

    def route_points(self) -> tuple[tuple[float, float], ...]:
        """Points whose winding numbers define a route's homotopy class."""
        return tuple((cx, cy) for cx, cy, _ in self.obstacles)


def to_physical(action: Array, low: Any, high: Any) -> Array:
    """Map a normalised ``action[nu]`` (clipped to ``[-1, 1]``) into ``[low, high]``.

    The interpolation ``low (1 - t) + high t`` with ``t = (action + 1) / 2`` hits
    both bounds exactly at ``t = 0`` and ``t = 1``.
    """
    low = jnp.asarray(low, action.dtype)
    high = jnp.asarray(high, action.dtype)
    fraction = 0.5 * (jnp.clip(action, CONTROL_LOW, CONTROL_HIGH) + 1.0)
    return low * (1.0 - fraction) + high * fraction


def to_normalised(action: Array, low: Any, high: Any) -> Array:
    """Map a physical ``action[nu]`` in ``[low, high]`` to normalised units (not clipped)."""
    low = jnp.asarray(low, action.dtype)
    high = jnp.asarray(high, action.dtype)
    return 2.0 * (action - low) / (high - low) - 1.0
