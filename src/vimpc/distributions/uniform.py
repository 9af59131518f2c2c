"""Uniform box over control sequences: random shooting.

Samples are uniform on ``[-1, 1]^(H x nu)`` whatever the state (the base normal noise
is mapped through its CDF, so the planners' common random numbers still apply); the
"mean" is the best sample of the last update. With the ``elites(num_elites=1)``
transform this is random shooting (Nagabandi et al. 2018).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from vimpc.distributions.base import Distribution
from vimpc.distributions.gaussian import GaussianParams
from vimpc.particles import shift_sequences
from vimpc.types import Array, Key


def uniform(*, horizon: int, action_dim: int) -> Distribution:
    """Uniform samples on the control box; the state keeps the best sequence.

    Args:
        horizon: H.
        action_dim: nu.

    Returns:
        The distribution (its ``std`` field is unused and kept at 1).
    """
    if horizon < 1 or action_dim < 1:
        raise ValueError(
            f"horizon and action_dim must be >= 1, got {horizon}, {action_dim}"
        )
    shape = (horizon, action_dim)
    log_density = -horizon * action_dim * math.log(2.0)

    def init(key: Key, nominal: Array | None = None) -> GaussianParams:
        del key
        mean = jnp.zeros(shape, jnp.float32) if nominal is None else nominal
        return GaussianParams(mean=mean, std=jnp.ones_like(mean))

    def sample(key: Key, params: GaussianParams, noise: Array) -> Array:
        del key, params
        return jax.scipy.special.erf(noise / math.sqrt(2.0))

    def log_prob(params: GaussianParams, controls: Array) -> Array:
        del params
        return jnp.full(controls.shape[:1], log_density, controls.dtype)

    def update(
        params: GaussianParams, controls: Array, log_weights: Array
    ) -> GaussianParams:
        return GaussianParams(mean=controls[jnp.argmax(log_weights)], std=params.std)

    def mean_fn(key: Key, params: GaussianParams) -> Array:
        del key
        return params.mean

    def shift(params: GaussianParams, num_steps: int) -> GaussianParams:
        mean = shift_sequences(params.mean, num_steps, "last", shape=shape)
        return GaussianParams(mean=mean, std=params.std)

    def component_weights(params: GaussianParams) -> Array:
        return jnp.ones((1,), params.mean.dtype)

    return Distribution(
        init,
        sample,
        log_prob,
        update,
        mean_fn,
        shift,
        component_weights,
        lambda params: params.mean[None],
        horizon,
        action_dim,
        1,
    )
