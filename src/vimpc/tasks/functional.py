"""Tasks from plain JAX functions: the public way to define a new control problem.

:func:`task_from_functions` wraps a user's one-transition dynamics and cost, written
with actions in physical units (newtons, torques, velocities), into a :class:`Task`.
Planners work in normalised controls ``[-1, 1]`` per axis (STYLE.md section 3); the
task maps them affinely onto ``[action_low, action_high]`` before calling the user's
functions, so ``-1`` is ``action_low`` and ``+1`` is ``action_high``, as brax and MJPC
scale controls to actuator ranges.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from vimpc.tasks.base import Task, to_normalised, to_physical
from vimpc.types import Array, Key

DynamicsFn = Callable[[Array, Array], Array]
CostFn = Callable[[Array, Array, Array], Array]
TerminalFn = Callable[[Array], Array]
SuccessFn = Callable[[Array], Array]


def _first_line(err: Exception) -> str:
    text = str(err).strip()
    first = text.splitlines()[0] if text else ""
    return f"{type(err).__name__}: {first}" if first else type(err).__name__


@dataclasses.dataclass(frozen=True)
class FunctionTask(Task):
    """A task made of user functions (built by :func:`task_from_functions`).

    The fields are immutable and hashable (tuples and callables), so the bound
    methods can be static fields of jitted pytrees, like every other task.

    Attributes:
        name: the task's name (reported by ``vimpc run --json``).
        dynamics_fn: ``(state[nx], action[nu]) -> next_state[nx]``, physical action.
        cost_fn: ``(state[nx], action[nu], next_state[nx]) -> []``, physical action.
        initial: the start state, as a tuple of ``nx`` floats.
        action_low: ``nu`` lower bounds in physical units.
        action_high: ``nu`` upper bounds in physical units.
        horizon: default planning horizon H.
        episode_length: closed-loop steps T of one episode.
        terminal_fn: ``(state[nx]) -> []``, or None for no terminal cost.
        success_fn: ``(states[T + 1, nx]) -> bool``, or None for no criterion.
        dt: control period in seconds, or None if unknown (informational).
        state_dim: nx, from ``initial``.
        action_dim: nu, from the bounds.
    """

    name: str = "task"
    dynamics_fn: DynamicsFn | None = None
    cost_fn: CostFn | None = None
    initial: tuple[float, ...] = ()
    action_low: tuple[float, ...] = ()
    action_high: tuple[float, ...] = ()
    horizon: int = 30
    episode_length: int = 100
    terminal_fn: TerminalFn | None = None
    success_fn: SuccessFn | None = None
    dt: float | None = None
    state_dim: int = dataclasses.field(init=False, default=0)
    action_dim: int = dataclasses.field(init=False, default=0)

    def __post_init__(self):
        _validate(self)

    @property
    def has_success(self) -> bool:
        """Whether a success criterion was given."""
        return self.success_fn is not None

    def physical_action(self, action: Array) -> Array:
        """Map a normalised ``action[nu]`` (clipped to ``[-1, 1]``) to physical units.

        The interpolation ``low (1 - t) + high t`` with ``t = (action + 1) / 2`` hits
        both bounds exactly at ``t = 0`` and ``t = 1``.
        """
        return to_physical(action, self.action_low, self.action_high)

    def normalised_action(self, action: Array) -> Array:
        """Map a physical ``action[nu]`` to normalised units (inverse, not clipped)."""
        return to_normalised(action, self.action_low, self.action_high)

    def initial_state(self, key: Key) -> Array:
        """The given start state ``[nx]`` (deterministic)."""
        del key
        return jnp.asarray(self.initial, jnp.result_type(float))

    def dynamics(self, key: Key, state: Array, action: Array) -> Array:
        """The user's dynamics at the physical action; ``action[nu]`` normalised."""
        del key
        return self.dynamics_fn(state, self.physical_action(action))

    def cost(self, state: Array, action: Array, next_state: Array) -> Array:
        """The user's cost at the physical action; ``action[nu]`` normalised."""
        return jnp.reshape(
            self.cost_fn(state, self.physical_action(action), next_state), ()
        )

    def terminal_cost(self, state: Array) -> Array:
        """The user's terminal cost, or 0 without one."""
        if self.terminal_fn is None:
            return jnp.zeros((), state.dtype)
        return jnp.reshape(self.terminal_fn(state), ())

    def success(self, states: Array) -> Array:
        """The user's success of one episode ``states[T + 1, nx]`` (bool scalar).

        Raises:
            ValueError: the task has no success criterion (see :attr:`has_success`).
        """
        if self.success_fn is None:
            raise ValueError(f"task {self.name!r} has no success criterion")
        return jnp.reshape(self.success_fn(states), ()).astype(bool)


def _bounds(name: str, low, high) -> tuple[tuple[float, ...], tuple[float, ...]]:
    try:
        low_arr = np.asarray(low, np.float64)
        high_arr = np.asarray(high, np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(
            f"task {name!r}: action bounds must be numeric: {_first_line(err)}"
        ) from None
    for label, arr in (("action_low", low_arr), ("action_high", high_arr)):
        if arr.ndim != 1 or arr.shape[0] == 0:
            raise ValueError(
                f"task {name!r}: {label} must be 1-D [nu] with nu >= 1, got shape "
                f"{arr.shape}"
            )
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"task {name!r}: {label} must be finite, got {arr}")
    if low_arr.shape != high_arr.shape:
        raise ValueError(
            f"task {name!r}: action_low shape {low_arr.shape} != action_high shape "
            f"{high_arr.shape}"
        )
    bad = np.flatnonzero(low_arr >= high_arr)
    if bad.size:
        i = int(bad[0])
        raise ValueError(
            f"task {name!r}: action_low must be < action_high in every axis; axis "
            f"{i} has low {low_arr[i]:g} >= high {high_arr[i]:g}"
        )
    return tuple(low_arr.tolist()), tuple(high_arr.tolist())


def _shape_of(
    task: FunctionTask, label: str, fn: Callable, *args
) -> jax.ShapeDtypeStruct:
    # Trace once, abstractly: catches shape errors without running the user's code.
    try:
        out = jax.eval_shape(fn, *args)
    except Exception as err:
        raise ValueError(
            f"task {task.name!r}: calling {label} on the initial state failed: "
            f"{_first_line(err)}"
        ) from err
    if not isinstance(out, jax.ShapeDtypeStruct):
        raise ValueError(
            f"task {task.name!r}: {label} must return one array, got "
            f"{type(out).__name__}"
        )
    return out


def _validate(task: FunctionTask) -> None:
    """Check every field and the shapes the user's functions return (once, abstractly)."""
    if not isinstance(task.name, str) or not task.name or ":" in task.name:
        raise ValueError(
            f"task name must be a non-empty string without ':', got {task.name!r}"
        )
    for label, fn, optional in (
        ("dynamics", task.dynamics_fn, False),
        ("cost", task.cost_fn, False),
        ("terminal_cost", task.terminal_fn, True),
        ("success", task.success_fn, True),
    ):
        if not (callable(fn) or (optional and fn is None)):
            raise ValueError(
                f"task {task.name!r}: {label} must be a function, got "
                f"{type(fn).__name__}"
            )
    for label in ("horizon", "episode_length"):
        value = getattr(task, label)
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(
                f"task {task.name!r}: {label} must be an int >= 1, got {value!r}"
            )
    if task.dt is not None and not task.dt > 0:
        raise ValueError(f"task {task.name!r}: dt must be > 0, got {task.dt!r}")
    try:
        initial = np.asarray(task.initial, np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(
            f"task {task.name!r}: initial_state must be numeric: {_first_line(err)}"
        ) from None
    if initial.ndim != 1 or initial.shape[0] == 0:
        raise ValueError(
            f"task {task.name!r}: initial_state must be 1-D [nx] with nx >= 1, got "
            f"shape {initial.shape}"
        )
    low, high = _bounds(task.name, task.action_low, task.action_high)
    object.__setattr__(task, "initial", tuple(initial.tolist()))
    object.__setattr__(task, "action_low", low)
    object.__setattr__(task, "action_high", high)
    object.__setattr__(task, "state_dim", len(task.initial))
    object.__setattr__(task, "action_dim", len(low))

    state = task.initial_state(None)
    action = jnp.zeros((task.action_dim,), state.dtype)
    expected = jax.ShapeDtypeStruct(state.shape, state.dtype)
    next_state = _shape_of(task, "dynamics", task.dynamics, None, state, action)
    if next_state.shape != expected.shape:
        raise ValueError(
            f"task {task.name!r}: dynamics must return next_state of shape "
            f"{expected.shape} (the shape of initial_state), got shape "
            f"{next_state.shape}"
        )
    if next_state.dtype != expected.dtype:
        raise ValueError(
            f"task {task.name!r}: dynamics must return next_state of dtype "
            f"{expected.dtype} (that of the state it is given), got {next_state.dtype}"
        )
    checks = [("cost", task.cost_fn, (state, task.physical_action(action), state))]
    if task.terminal_fn is not None:
        checks.append(("terminal_cost", task.terminal_fn, (state,)))
    if task.success_fn is not None:
        states = jnp.zeros((task.episode_length + 1, task.state_dim), state.dtype)
        checks.append(("success", task.success_fn, (states,)))
    for label, fn, args in checks:
        out = _shape_of(task, label, fn, *args)
        if out.size != 1:
            raise ValueError(
                f"task {task.name!r}: {label} must return a scalar, got shape "
                f"{out.shape}"
            )


def task_from_functions(
    name: str,
    dynamics: DynamicsFn,
    cost: CostFn,
    *,
    initial_state: Array | Sequence[float],
    action_low: Array | Sequence[float],
    action_high: Array | Sequence[float],
    horizon: int,
    episode_length: int,
    terminal_cost: TerminalFn | None = None,
    success: SuccessFn | None = None,
    dt: float | None = None,
) -> FunctionTask:
    """A task from a JAX dynamics function and a JAX cost, in physical units.

    The functions are written for one example (one state, one action) and must be
    JAX-traceable: the library vmaps and jits them. Actions reach them in the user's
    units, in ``[action_low, action_high]``; the planners' normalised action ``-1``
    maps to ``action_low`` and ``+1`` to ``action_high`` (affinely in between), and
    normalised actions are clipped to ``[-1, 1]`` first. Costs are minimised. The
    functions are traced once here, abstractly (``jax.eval_shape``), to check the
    shapes they return.

    Example:
        >>> import jax.numpy as jnp
        >>> from vimpc.tasks import task_from_functions
        >>> task = task_from_functions(
        ...     "integrator",
        ...     lambda x, u: x + 0.1 * u,
        ...     lambda x, u, x_next: jnp.sum(x_next**2) + 0.01 * jnp.sum(u**2),
        ...     initial_state=jnp.ones(2),
        ...     action_low=[-1.0, -1.0],
        ...     action_high=[1.0, 1.0],
        ...     horizon=20,
        ...     episode_length=50,
        ... )

    Args:
        name: the task's name (no ``:``); reported as ``task`` by ``vimpc run``.
        dynamics: ``(state[nx], action[nu]) -> next_state[nx]`` of the same shape and
            dtype as ``state``; ``action`` in physical units.
        cost: ``(state[nx], action[nu], next_state[nx]) -> []`` cost of one
            transition (minimised); ``action`` in physical units.
        initial_state: ``[nx]`` start state of every episode (1-D).
        action_low: ``[nu]`` lower bounds of the action, physical units.
        action_high: ``[nu]`` upper bounds, each strictly above ``action_low``.
        horizon: default planning horizon H (steps), >= 1.
        episode_length: closed-loop steps T of one episode, >= 1.
        terminal_cost: ``(state[nx]) -> []`` cost of the last planned state; None
            for none.
        success: ``(states[T + 1, nx]) -> bool`` over one episode's states; None for
            no criterion (``vimpc run`` then reports ``success_rate`` as null).
        dt: control period in seconds (informational), > 0, or None.

    Returns:
        The task, immutable and hashable.

    Raises:
        ValueError: a bound of the wrong shape, ``action_low >= action_high`` in some
            axis, an ``initial_state`` that is not 1-D, or a function that fails on
            the initial state or returns the wrong shape (the message names the
            expected and the actual shape).
    """
    return FunctionTask(
        name=name,
        dynamics_fn=dynamics,
        cost_fn=cost,
        initial=initial_state,
        action_low=action_low,
        action_high=action_high,
        horizon=horizon,
        episode_length=episode_length,
        terminal_fn=terminal_cost,
        success_fn=success,
        dt=dt,
    )
