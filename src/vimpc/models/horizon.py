"""Whole-horizon simulation: the optional ``simulate`` hook of a batched model.

Every model steps its rows one control step at a time, ``step(key, rollout_state,
states[R, nx], actions[R, nu])``, and :class:`vimpc.rollout.ModelProblem` scans
that step over the horizon. A model that simulates on the host pays one host call
per step that way (``jax.pure_callback``, and for MuJoCo one ``mujoco.rollout``
call with its set-up each time), so such a model may also offer

    ``simulate(keys[H], rollout_state, states[R, nx], actions[R, H, nu])
    -> next_states[R, H, nx]``

the states after each of the H steps of every row, in one call. ``keys[t]`` is the
key that the per-step path gives to step ``t``, so a stochastic model (or a
wrapper that draws noise) uses the same randomness on both paths. A model without
the hook, or whose ``simulate`` attribute is None (a wrapper around a model without
one), is stepped; :func:`simulate` hides the difference.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from vimpc.types import Array, Key, PyTree


def offers_simulate(model) -> bool:
    """Whether ``model`` simulates a whole horizon in one call (its ``simulate``)."""
    return getattr(model, "simulate", None) is not None


def step_through(
    model, keys: Array, rollout_state: PyTree, states: Array, actions: Array
) -> Array:
    """``next_states[R, H, nx]`` by scanning ``model.step`` over the H steps."""

    def body(current, inputs):
        key_t, action_t = inputs
        following = model.step(key_t, rollout_state, current, action_t)
        return following, following

    _, traj = jax.lax.scan(body, states, (keys, jnp.swapaxes(actions, 0, 1)))
    return jnp.swapaxes(traj, 0, 1)


def simulate(
    model, keys: Array, rollout_state: PyTree, states: Array, actions: Array
) -> Array:
    """The states after each step of every row, ``[R, H, nx]``.

    Args:
        model: a batched model (:class:`vimpc.types.Model`).
        keys: ``[H]`` one key per step, as the per-step path splits them.
        rollout_state: from ``model.init_rollout``.
        states: ``[R, nx]`` the rows' start states.
        actions: ``[R, H, nu]`` the rows' actions.

    Returns:
        ``model.simulate(...)`` where the model offers it, else
        :func:`step_through`: the same transitions either way.
    """
    if offers_simulate(model):
        return model.simulate(keys, rollout_state, states, actions)
    return step_through(model, keys, rollout_state, states, actions)


class StepOnly(eqx.Module):
    """``model`` without its ``simulate`` hook: planners step it one step at a time.

    For comparing the two paths (tests, ``benchmarks/mujoco_overhead.py``) and for
    a caller that wants the per-step path of a host model.

    Attributes:
        model: the wrapped batched model.
    """

    model: eqx.Module

    def init_rollout(self, key: Key, num_rows: int) -> PyTree:
        """The wrapped model's rollout state."""
        return self.model.init_rollout(key, num_rows)

    def init_step(self, key: Key, num_rows: int) -> PyTree:
        """The wrapped model's per-row state."""
        return self.model.init_step(key, num_rows)

    def step(
        self, key: Key, rollout_state: PyTree, states: Array, actions: Array
    ) -> Array:
        """The wrapped model's step."""
        return self.model.step(key, rollout_state, states, actions)
