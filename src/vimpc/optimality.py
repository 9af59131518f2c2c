"""Optimality transforms: costs to log-weights (VI-MPC, table 1 of Okada & Taniguchi).

Okada & Taniguchi, *Variational Inference MPC for Bayesian Model-based Reinforcement
Learning*, CoRL 2019, https://arxiv.org/abs/1907.04202.

MPPI, CEM, Prop-CEM and CMA-ES are one moment-matching update with different maps
``f`` from a trajectory's return ``r = -cost`` to its optimality likelihood
``p(O | tau) = f(r)`` (table 1). Here each ``f`` is a :data:`Transform`, a pure
function from costs (any shape, ranked jointly) to ``log f``; everything stays in log
space so that any finite costs give finite log-weights. Non-finite costs are mapped to
``+inf`` first and always get ``log f = -inf``.

:func:`log_likelihood` combines the P trajectory samples of each sequence, either as
``W' = f(E[r])`` (the default, used by PETS and by the paper, sec. 2.2) or as
``W = E[f(r)]`` (app. B). :func:`entropy_bonus` is the normalised entropy term of
eq. (35)-(36), and :func:`normalize` turns log-likelihoods into log-weights (eq. 8).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import jax
import jax.numpy as jnp

from vimpc.types import Array

Transform = Callable[[Array], Array]
"""``costs[...] -> log_f[...]``, the entries ranked or normalised jointly."""

AGGREGATIONS = ("mean_cost", "mean_likelihood")


def sanitize(costs: Array) -> Array:
    """Map NaN and -inf costs to +inf, so that a broken rollout is never preferred.

    Args:
        costs: any shape, float.

    Returns:
        The same array with every non-finite entry replaced by ``+inf``.
    """
    return jnp.where(jnp.isfinite(costs), costs, jnp.inf)


def _finite_range(costs: Array) -> tuple[Array, Array, Array]:
    finite = jnp.isfinite(costs)
    c_min = jnp.min(jnp.where(finite, costs, jnp.inf))
    c_max = jnp.max(jnp.where(finite, costs, -jnp.inf))
    # With no finite cost both are infinite; keep them finite so no NaN appears.
    c_min = jnp.where(jnp.isfinite(c_min), c_min, 0.0)
    c_max = jnp.where(jnp.isfinite(c_max), c_max, 0.0)
    return finite, c_min, c_max


def exponential(
    *, temperature: float | Array = 1.0, normalize: bool = True
) -> Transform:
    """MPPI: ``f(r) ∝ exp(r / λ)``, optionally with the min-max normalisation (eq. 34).

    Args:
        temperature: λ > 0. With ``normalize`` it acts on costs scaled to ``[0, 1]``
            (the paper uses 0.1); without it, on raw costs (pytorch_mppi's ``lambda_``).
        normalize: divide ``cost - min`` by ``max - min`` over the finite costs.

    Returns:
        The transform.

    References:
        Okada & Taniguchi 2019, table 1 and eq. (34); Williams et al. 2017.
    """
    if isinstance(temperature, int | float) and not temperature > 0:
        raise ValueError(f"temperature must be > 0, got {temperature}")

    def transform(costs: Array) -> Array:
        finite, c_min, c_max = _finite_range(costs)
        scale = jnp.where(c_max > c_min, c_max - c_min, 1.0) if normalize else 1.0
        shifted = jnp.where(finite, costs - c_min, 0.0)
        return jnp.where(finite, -shifted / (scale * temperature), -jnp.inf)

    return transform


def _num_from_fraction(size: int, num: int | None, fraction: float) -> int:
    if num is None:
        if not 0.0 < fraction <= 1.0:
            raise ValueError(f"elite_fraction must be in (0, 1], got {fraction}")
        num = max(1, int(round(fraction * size)))
    if not 1 <= num <= size:
        raise ValueError(f"num_elites must be in [1, {size}], got {num}")
    return num


def elites(*, num_elites: int | None = None, elite_fraction: float = 0.1) -> Transform:
    """CEM: ``f(r) = 1[r > r_thd]`` with the threshold set by the top e % (app. G).

    Exactly ``num_elites`` entries (or ``round(elite_fraction * size)``, at least 1) get
    ``log f = 0``, the others ``-inf``; ties are broken by index.

    Args:
        num_elites: number of elites; overrides ``elite_fraction``.
        elite_fraction: e, the share of samples kept (default 10 %).

    Returns:
        The transform.
    """
    if num_elites is None:
        _num_from_fraction(10**9, None, elite_fraction)

    def transform(costs: Array) -> Array:
        flat = costs.reshape(-1)
        k = _num_from_fraction(flat.size, num_elites, elite_fraction)
        _, idx = jax.lax.top_k(-flat, k)
        log_f = jnp.full(flat.shape, -jnp.inf, flat.dtype).at[idx].set(0.0)
        log_f = jnp.where(jnp.isfinite(flat), log_f, -jnp.inf)
        return log_f.reshape(costs.shape)

    return transform


def proportional() -> Transform:
    """Prop-CEM: ``f(r) = (r - r_min) / (r_max - r_min)`` (table 1, Goschin et al. 2013).

    The worst sample gets weight 0; with all costs equal every weight is 1.

    Returns:
        The transform.
    """

    def transform(costs: Array) -> Array:
        finite, c_min, c_max = _finite_range(costs)
        span = c_max - c_min
        ratio = jnp.where(
            span > 0, (c_max - costs) / jnp.where(span > 0, span, 1.0), 1.0
        )
        with jax.numpy_dtype_promotion("standard"):
            log_f = jnp.log(jnp.where(finite, ratio, 0.0))
        return jnp.where(finite, log_f, -jnp.inf)

    return transform


def cmaes_weights(size: int, num_parents: int | None = None) -> Array:
    """Positive CMA-ES recombination weights ``ln((λ+1)/2) - ln(i)``, normalised.

    Args:
        size: λ, the population size.
        num_parents: μ, how many get a positive weight (default ``size // 2``).

    Returns:
        ``[size]`` weights by rank (index 0 = best), zero past μ, summing to 1.

    References:
        Hansen, *The CMA Evolution Strategy: A Tutorial*, 2016, eq. (49)-(53).
    """
    mu = size // 2 if num_parents is None else num_parents
    if not 1 <= mu <= size:
        raise ValueError(f"num_parents must be in [1, {size}], got {mu}")
    ranks = jnp.arange(1, size + 1, dtype=jnp.float32)
    raw = math.log((size + 1) / 2) - jnp.log(ranks)
    # With μ > λ/2 the raw weight of the last parents would be <= 0; keep them tiny.
    raw = jnp.where(ranks <= mu, jnp.maximum(raw, 1e-12), 0.0)
    return raw / raw.sum()


def rank_weights(*, num_parents: int | None = None) -> Transform:
    """CMA-ES: ``f(r) ∝ log g(r) · 1[r > r_thd]`` with g a rank transform (table 1).

    Args:
        num_parents: μ, the number of ranked samples kept (default half).

    Returns:
        The transform.
    """

    def transform(costs: Array) -> Array:
        flat = costs.reshape(-1)
        order = jnp.argsort(flat)  # ascending cost: rank 1 first
        weights = cmaes_weights(flat.size, num_parents).astype(flat.dtype)
        w = jnp.zeros_like(flat).at[order].set(weights)
        with jax.numpy_dtype_promotion("standard"):
            log_f = jnp.where(w > 0, jnp.log(jnp.where(w > 0, w, 1.0)), -jnp.inf)
        log_f = jnp.where(jnp.isfinite(flat), log_f, -jnp.inf)
        return log_f.reshape(costs.shape)

    return transform


def log_likelihood(
    costs: Array, transform: Transform, *, aggregation: str = "mean_cost"
) -> Array:
    """Log optimality likelihood of each sequence from its P trajectory costs.

    Args:
        costs: ``[N, P]`` sanitised costs.
        transform: the optimality transform.
        aggregation: ``"mean_cost"`` for ``W' = f(E[r])`` (default), or
            ``"mean_likelihood"`` for ``W = E[f(r)]`` (Okada & Taniguchi, sec. 2.2).

    Returns:
        ``[N]`` log W' or log W.
    """
    if aggregation == "mean_cost":
        return transform(costs.mean(axis=1))
    if aggregation == "mean_likelihood":
        return jax.nn.logsumexp(transform(costs), axis=1) - math.log(costs.shape[1])
    raise ValueError(f"aggregation must be one of {AGGREGATIONS}, got {aggregation!r}")


def minmax(values: Array) -> Array:
    """Scale values to ``[0, 1]`` by their min and max (0 everywhere if all equal)."""
    lo, hi = values.min(), values.max()
    span = hi - lo
    return jnp.where(span > 0, (values - lo) / jnp.where(span > 0, span, 1.0), 0.0)


def entropy_bonus(neg_log_q: Array, kappa: float | Array) -> Array:
    """Log of the normalised entropy bonus of eq. (35)-(36), in ``[0, κ]``.

    The bonus itself, ``exp`` of this, lies in ``[1, e^κ]``: the least probable of the
    K samples under ``q`` gets ``e^κ``, the most probable 1.

    Args:
        neg_log_q: ``[N]`` ``-log q(a_k)`` under the distribution that drew the samples.
        kappa: κ >= 0, the weight of the entropy regulariser.

    Returns:
        ``[N]`` log-bonus to add to the log-likelihoods.
    """
    return kappa * minmax(neg_log_q)


def normalize(log_likelihoods: Array) -> Array:
    """Normalised log-weights (eq. 8); uniform if no entry is finite (never NaN).

    Args:
        log_likelihoods: ``[N]``, entries may be ``-inf``.

    Returns:
        ``[N]`` log-weights whose exponentials sum to 1.
    """
    total = jax.nn.logsumexp(log_likelihoods)
    uniform = jnp.full_like(log_likelihoods, -math.log(log_likelihoods.shape[0]))
    return jnp.where(jnp.isfinite(total), log_likelihoods - total, uniform)


def effective_sample_size(log_weights: Array) -> Array:
    """ESS ``1 / sum(w^2)`` of normalised log-weights ``[N]``."""
    return jnp.exp(-jax.nn.logsumexp(2.0 * log_weights))
