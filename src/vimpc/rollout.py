"""Batched sequence evaluation: ``controls[N, H, nu] -> costs[N, P]``.

A :class:`ModelProblem` joins a batched dynamics model (see :class:`vimpc.types.Model`)
with a task's per-transition cost and terminal cost, both written for one example
and vmapped here. Each of the N sequences is rolled out P times (trajectory samples,
P = 1 for a deterministic model); the rows are laid out sequence-major, ``row = n * P +
p``, so that a model sees the whole ``N * P`` batch in every call, as an ensemble
routing rows to members in blocks must. A model with the whole-horizon hook
(``simulate``, :mod:`vimpc.models.horizon`: a host simulator) is simulated over all
H steps in one call; any other is stepped in a ``lax.scan``.
"""

from __future__ import annotations

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp

from vimpc import noise
from vimpc.models.horizon import offers_simulate
from vimpc.types import CONTROL_HIGH, CONTROL_LOW, Array, Key, PyTree

CostFn = Callable[[Array, Array, Array], Array]
TerminalFn = Callable[[Array], Array]


def _zero_terminal(state: Array) -> Array:
    return jnp.zeros((), state.dtype)


def check_controls(controls: Array, horizon: int | None, action_dim: int) -> None:
    """Raise a ValueError naming the shape unless controls are ``[N, H, nu]``.

    Args:
        controls: the array to check.
        horizon: expected H, or None to accept any.
        action_dim: expected nu.
    """
    shape = tuple(controls.shape)
    if (
        len(shape) != 3
        or shape[2] != action_dim
        or (horizon is not None and shape[1] != horizon)
    ):
        want = f"[N, {horizon if horizon is not None else 'H'}, {action_dim}]"
        raise ValueError(f"controls must have shape {want}, got shape {shape}")


class ModelProblem(eqx.Module):
    """A planning problem: a model, a task cost and the current state.

    Attributes:
        model: batched dynamics (:class:`vimpc.types.Model`).
        state: ``[nx]`` current state; a new state does not retrace a jitted planner.
        cost_fn: static ``(state[nx], action[nu], next_state[nx]) -> cost`` of one
            transition, action in normalised units.
        terminal_fn: static ``(state[nx]) -> cost`` of the final state.
        rollouts_per_sample: static P, trajectory samples per sequence.
        action_dim: static nu.
    """

    model: eqx.Module
    state: Array
    cost_fn: CostFn = eqx.field(static=True)
    terminal_fn: TerminalFn = eqx.field(static=True, default=_zero_terminal)
    rollouts_per_sample: int = eqx.field(static=True, default=1)
    action_dim: int = eqx.field(static=True, default=1)

    def __check_init__(self):
        if self.rollouts_per_sample < 1:
            raise ValueError(
                f"rollouts_per_sample must be >= 1, got {self.rollouts_per_sample}"
            )

    def rollout(self, key: Key, controls: Array) -> tuple[Array, Array]:
        """Roll out every sequence P times.

        Args:
            key: randomness of the model (noise, member assignment).
            controls: ``[N, H, nu]`` normalised controls; clipped to ``[-1, 1]``.

        Returns:
            ``(states[N, P, H + 1, nx], costs[N, P])``.
        """
        check_controls(controls, None, self.action_dim)
        num, horizon, _ = controls.shape
        rows = num * self.rollouts_per_sample
        controls = jnp.clip(controls, CONTROL_LOW, CONTROL_HIGH)
        actions = jnp.repeat(controls, self.rollouts_per_sample, axis=0)  # [R, H, nu]
        key_init, key_steps = noise.split(key)
        rollout_state = self.model.init_rollout(key_init, rows)
        states0 = jnp.broadcast_to(self.state, (rows,) + self.state.shape)

        keys = noise.split(key_steps, horizon)
        if horizon > 0 and offers_simulate(self.model):
            # The whole horizon in one call (a host simulator's one host call),
            # with the keys the steps below would get; then the costs, step by
            # step as below, so that they are the per-step path's to the bit.
            simulated = self.model.simulate(keys, rollout_state, states0, actions)
            traj = jnp.swapaxes(simulated, 0, 1)  # [H, R, nx]
            before = jnp.concatenate([states0[None], traj[:-1]], axis=0)

            def cost_body(carry, inputs):
                return carry, jax.vmap(self.cost_fn)(*inputs)

            _, step_costs = jax.lax.scan(
                cost_body, None, (before, jnp.swapaxes(actions, 0, 1), traj)
            )
            final = traj[-1]
        else:

            def body(states, inputs):
                key_t, action_t = inputs
                next_states = self.model.step(key_t, rollout_state, states, action_t)
                cost_t = jax.vmap(self.cost_fn)(states, action_t, next_states)
                return next_states, (next_states, cost_t)

            final, (traj, step_costs) = jax.lax.scan(
                body, states0, (keys, jnp.swapaxes(actions, 0, 1))
            )
        costs = step_costs.sum(axis=0) + jax.vmap(self.terminal_fn)(final)
        traj = jnp.concatenate([states0[None], traj], axis=0)  # [H + 1, R, nx]
        traj = jnp.swapaxes(traj, 0, 1).reshape(
            (num, self.rollouts_per_sample, horizon + 1) + self.state.shape
        )
        return traj, costs.reshape(num, self.rollouts_per_sample)

    def evaluate(self, key: Key, controls: Array) -> Array:
        """Costs ``[N, P]`` of ``controls[N, H, nu]`` (DESIGN.md section 3)."""
        return self.rollout(key, controls)[1]

    def init_step(self, key: Key, num_rows: int) -> PyTree:
        """The model's per-row rollout state for :meth:`step` (DESIGN.md section 3).

        Args:
            key: randomness of what stays fixed (a TS-infinity member per row).
            num_rows: N, the rows that will be stepped.

        Returns:
            ``model.init_step(key, num_rows)``: None, or leaves with the rows on their
            leading axis, which a planner resamples along with the states.
        """
        return self.model.init_step(key, num_rows)

    def step(
        self, key: Key, step_state: PyTree, states: Array, actions: Array
    ) -> tuple[Array, Array]:
        """One batched transition: ``(next_states[N, nx], costs[N])``.

        Args:
            key: randomness of the model (noise, TS1 assignment).
            step_state: from :meth:`init_step`, with the rows of ``states``.
            states: ``[N, nx]``.
            actions: ``[N, nu]`` normalised; clipped to ``[-1, 1]``.

        Returns:
            ``(next_states[N, nx], costs[N])``.
        """
        actions = jnp.clip(actions, CONTROL_LOW, CONTROL_HIGH)
        # The model steps with the second half, so that a fixed key gives the same
        # transitions as when the first half drew a rollout state here.
        key_unused, key_step = noise.split(key)
        del key_unused
        next_states = self.model.step(key_step, step_state, states, actions)
        return next_states, jax.vmap(self.cost_fn)(states, actions, next_states)

    def with_state(self, state: Array) -> ModelProblem:
        """The same problem from another current state."""
        return eqx.tree_at(lambda p: p.state, self, state)
