"""Diagonal Gaussian over control sequences, updated by weighted moment matching.

Okada & Taniguchi 2019, eq. (4) and the variance update after eq. (3)
(https://arxiv.org/abs/1907.04202): ``mu <- sum_k w_k a_k``,
``Sigma <- sum_k w_k (a_k - mu)^2``, optionally smoothed, ``new = smoothing * old +
(1 - smoothing) * matched`` (the CEM smoothing of PETS), and floored at ``std_min``.
At each MPC step (``shift``) the mean is shifted and ``Sigma`` is reset to its initial
value, as alg. 2, l. 12 does for the mixture; ``reset_std=False`` keeps the matched
spread of the steps that remain (only the filled steps get the initial spread back).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp

from vimpc.distributions.base import Distribution, check_common
from vimpc.particles import shift_sequences
from vimpc.types import CONTROL_HIGH, CONTROL_LOW, Array, Key


class GaussianParams(NamedTuple):
    """Parameters of a diagonal Gaussian.

    Attributes:
        mean: ``[H, nu]`` float.
        std: ``[H, nu]`` float.
    """

    mean: Array
    std: Array


def diag_log_prob(mean: Array, std: Array, controls: Array) -> Array:
    """Log-density of ``controls[N, H, nu]`` under ``N(mean[H, nu], std^2)``."""
    z = (controls - mean[None]) / std[None]
    log_det = jnp.sum(jnp.log(std))
    dim = mean.size
    return (
        -0.5 * jnp.sum(z**2, axis=(-2, -1))
        - log_det
        - 0.5 * dim * math.log(2 * math.pi)
    )


def gaussian(
    *,
    horizon: int,
    action_dim: int,
    init_std: float = 0.5,
    std_min: float = 1e-3,
    smoothing: float = 0.0,
    update_std: bool = True,
    fill: str = "last",
    init_mean: float = 0.0,
    reset_std: bool = True,
) -> Distribution:
    """A diagonal Gaussian per time step (VIMPC(*, 'Gaussian', *)).

    Args:
        horizon: H.
        action_dim: nu.
        init_std: standard deviation at init and of the steps filled by ``shift``.
        std_min: floor of the updated standard deviation.
        smoothing: share of the old parameters kept, ``new = smoothing * old +
            (1 - smoothing) * matched``; 0 is plain moment matching, 1 leaves the
            distribution unchanged.
        update_std: match the variance too (False keeps it fixed, as classic MPPI).
        fill: ``"last"`` repeats the last mean when shifting, ``"init"`` uses
            ``init_mean``.
        init_mean: the mean at init when no nominal is given.
        reset_std: reset the standard deviation to ``init_std`` at every shift (alg.
            2, l. 12); False resets only the filled steps and carries the matched
            spread of the others into the next MPC step.

    Returns:
        The distribution.
    """
    check_common(horizon, action_dim, init_std, std_min, smoothing, fill)
    shape = (horizon, action_dim)

    def init(key: Key, nominal: Array | None = None) -> GaussianParams:
        del key
        mean = jnp.full(shape, init_mean, jnp.float32) if nominal is None else nominal
        return GaussianParams(mean=mean, std=jnp.full(shape, init_std, mean.dtype))

    def sample(key: Key, params: GaussianParams, noise: Array) -> Array:
        del key
        return jnp.clip(
            params.mean[None] + params.std[None] * noise, CONTROL_LOW, CONTROL_HIGH
        )

    def log_prob(params: GaussianParams, controls: Array) -> Array:
        return diag_log_prob(params.mean, params.std, controls)

    def update(
        params: GaussianParams, controls: Array, log_weights: Array
    ) -> GaussianParams:
        # Weighted sums over the samples as contractions (a matrix-vector product):
        # XLA CPU's reduce over the leading axis of [N, H, nu] is many times slower
        # (docs/speed.md).
        w = jnp.exp(log_weights)
        mean = jnp.einsum("k,khu->hu", w, controls)
        var = jnp.einsum("k,khu->hu", w, (controls - mean[None]) ** 2)
        mean = smoothing * params.mean + (1 - smoothing) * mean
        if not update_std:
            return GaussianParams(mean=mean, std=params.std)
        var = smoothing * params.std**2 + (1 - smoothing) * var
        return GaussianParams(mean=mean, std=jnp.maximum(jnp.sqrt(var), std_min))

    def mean_fn(key: Key, params: GaussianParams) -> Array:
        del key
        return params.mean

    def shift(params: GaussianParams, num_steps: int) -> GaussianParams:
        mean = shift_sequences(
            params.mean, num_steps, fill, shape=shape, init_value=init_mean
        )
        if num_steps == 0:
            return params
        if reset_std:
            return GaussianParams(mean=mean, std=jnp.full_like(params.std, init_std))
        # The filled steps get the initial spread back; the others keep theirs.
        std = shift_sequences(
            params.std, num_steps, "init", shape=shape, init_value=init_std
        )
        return GaussianParams(mean=mean, std=std)

    def component_weights(params: GaussianParams) -> Array:
        return jnp.ones((1,), params.mean.dtype)

    return Distribution(
        init=init,
        sample=sample,
        log_prob=log_prob,
        update=update,
        mean=mean_fn,
        shift=shift,
        component_weights=component_weights,
        component_means=lambda params: params.mean[None],
        horizon=horizon,
        action_dim=action_dim,
        num_components=1,
    )
