"""Analytic dynamics written in JAX for one transition, batched here.

An :class:`AnalyticModel` wraps ``dynamics_fn(key, state[nx], action[nu]) ->
next_state[nx]`` (action in normalised units) into the batched model protocol of
:class:`vimpc.types.Model`. The key lets a stochastic task draw its process noise; a
deterministic one ignores it.
"""

from __future__ import annotations

from collections.abc import Callable

import equinox as eqx
import jax

from vimpc import noise
from vimpc.types import Array, Key

DynamicsFn = Callable[[Key, Array, Array], Array]


class AnalyticModel(eqx.Module):
    """Batched wrapper of a per-example JAX dynamics function.

    Attributes:
        dynamics_fn: static ``(key, state[nx], action[nu]) -> next_state[nx]``.
    """

    dynamics_fn: DynamicsFn = eqx.field(static=True)

    def init_rollout(self, key: Key, num_rows: int) -> None:
        """Analytic models keep nothing fixed along a rollout."""
        del key, num_rows
        return None

    # Nothing per row either, for sequential steps.
    init_step = init_rollout

    def step(
        self, key: Key, rollout_state: None, states: Array, actions: Array
    ) -> Array:
        """Next states ``[R, nx]`` of ``states[R, nx]`` under ``actions[R, nu]``."""
        del rollout_state
        keys = noise.split(key, states.shape[0])  # jax.random.split's keys, fused
        return jax.vmap(self.dynamics_fn)(keys, states, actions)
