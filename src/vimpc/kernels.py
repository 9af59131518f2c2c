"""Kernels for Stein variational gradient descent over control sequences.

Lambert, Fishman, Fox, Boots & Ramos, *Stein Variational Model Predictive Control*,
CoRL 2020, https://arxiv.org/abs/2011.07641, sec. 5 ("Kernels for trajectories");
SVGD itself: Liu & Wang, NeurIPS 2016, https://arxiv.org/abs/1608.04471.

* :func:`rbf` is ``k(x, y) = exp(-||x - y||^2 / h)`` with the median heuristic
  ``h = med^2 / log m`` over the m particles (:func:`median_bandwidth`);
* :func:`time_factorised` is the structured kernel of eq. (21) for the Markov chain of
  a control sequence: one RBF kernel per vertex (a time step, ``theta_t``) and one per
  edge (two consecutive steps, ``theta_(t, t+1)``), each with its own median
  bandwidth, summed over the ``2H - 1`` cliques. It is divided by ``2H - 1`` here, a
  constant rescaling that keeps ``k(x, x) = 1`` so that a step size means the same
  for every kernel (the paper's sum is ``2H - 1`` times this);
* ``"per_step"`` keeps only the vertex terms of eq. (21) (what vimpc's
  ``time_factorised`` was before 2026-12-15), divided by H.

:func:`gram` returns the Gram matrix and the summed kernel gradients
``sum_j grad_{x_j} k(x_j, x_i)`` (the repulsive term of eq. 12/15) in closed form;
:func:`svgd_direction` combines them with the particles' scores into eq. (15). The
bandwidths are constants of one SVGD step: no gradient flows through the median.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from vimpc.types import Array

KERNELS = ("rbf", "time_factorised", "per_step")

_MIN_BANDWIDTH = 1e-12


def check_kernel(name: str) -> None:
    """Raise a ValueError naming ``name`` unless it is one of ``KERNELS``."""
    if name not in KERNELS:
        raise ValueError(f"kernel must be one of {KERNELS}, got {name!r}")


def pairwise_sq_dists(points: Array) -> Array:
    """Squared Euclidean distances ``[m, m]`` between ``points[m, d]``."""
    diff = points[:, None, :] - points[None, :, :]
    return jnp.sum(diff**2, axis=-1)


def median_bandwidth(points: Array) -> Array:
    """The median heuristic ``h = med^2 / log m`` (Lambert et al., sec. 5).

    ``med`` is the median of the ``m (m - 1) / 2`` distances between distinct
    particles. With one particle every kernel value is 1 and the repulsive term is 0
    whatever h is, so h = 1 is returned; h is floored at 1e-12 so that coincident
    particles give finite (zero) repulsion.

    Args:
        points: ``[m, d]`` particles, flattened.

    Returns:
        ``[]`` bandwidth h, same dtype as ``points``.
    """
    num = points.shape[0]
    if num < 2:
        return jnp.ones((), points.dtype)
    rows, cols = jnp.triu_indices(num, k=1)
    dists = jnp.sqrt(pairwise_sq_dists(points)[rows, cols])
    med = jnp.median(dists)
    return jnp.maximum(med**2 / math.log(num), _MIN_BANDWIDTH).astype(points.dtype)


def rbf(x: Array, y: Array, bandwidth: Array) -> Array:
    """RBF kernel ``exp(-||x - y||^2 / h)`` of two particles of any (equal) shape.

    Args:
        x: a particle, e.g. ``[H, nu]``.
        y: another particle, same shape.
        bandwidth: ``[]`` h > 0.

    Returns:
        ``[]`` kernel value.
    """
    return jnp.exp(-jnp.sum((x - y) ** 2) / bandwidth)


def _edges(values: Array) -> Array:
    """``values[..., H, d]`` of consecutive steps side by side: ``[..., H - 1, 2d]``."""
    return jnp.concatenate([values[..., :-1, :], values[..., 1:, :]], axis=-1)


def per_step_bandwidths(particles: Array) -> Array:
    """Per-time-step median bandwidths ``[H]`` of ``particles[m, H, nu]``."""
    return jax.vmap(median_bandwidth, in_axes=1)(particles)


def time_factorised_bandwidths(particles: Array) -> Array:
    """Median bandwidths ``[2H - 1]`` of the cliques of eq. (21).

    The first H are the vertices (time steps ``t``), the last ``H - 1`` the edges
    ``(t, t + 1)``, each over the m particles restricted to that clique.
    """
    vertices = per_step_bandwidths(particles)
    if particles.shape[1] < 2:
        return vertices
    edges = jax.vmap(median_bandwidth, in_axes=1)(_edges(particles))
    return jnp.concatenate([vertices, edges])


def _clique_sq_dists(diff: Array, kernel: str) -> Array:
    """Squared distances ``[..., C]`` per clique from ``diff[..., H, nu]``."""
    per_step = jnp.sum(diff**2, axis=-1)  # [..., H]
    if kernel == "per_step" or diff.shape[-2] < 2:
        return per_step
    return jnp.concatenate([per_step, per_step[..., :-1] + per_step[..., 1:]], axis=-1)


def time_factorised(x: Array, y: Array, bandwidths: Array) -> Array:
    """Eq. (21) in full, divided by its ``2H - 1`` cliques.

    Args:
        x: ``[H, nu]`` particle.
        y: ``[H, nu]`` particle.
        bandwidths: ``[2H - 1]`` from :func:`time_factorised_bandwidths` (vertices
            first, then edges).

    Returns:
        ``[]`` kernel value in ``(0, 1]``:
        ``(sum_t k_t(x_t, y_t) + sum_t k_(t,t+1)(x_(t,t+1), y_(t,t+1))) / (2H - 1)``.
    """
    return jnp.mean(jnp.exp(-_clique_sq_dists(x - y, "time_factorised") / bandwidths))


def per_step(x: Array, y: Array, bandwidths: Array) -> Array:
    """The vertex terms of eq. (21) only, divided by H: ``mean_t k_t(x_t, y_t)``.

    Args:
        x: ``[H, nu]`` particle.
        y: ``[H, nu]`` particle.
        bandwidths: ``[H]`` from :func:`per_step_bandwidths`.

    Returns:
        ``[]`` kernel value in ``(0, 1]``.
    """
    return jnp.mean(jnp.exp(-_clique_sq_dists(x - y, "per_step") / bandwidths))


#: The kernel functions ``k(x[H, nu], y[H, nu], bandwidths)`` by name.
KERNEL_FUNCTIONS = {
    "rbf": rbf,
    "time_factorised": time_factorised,
    "per_step": per_step,
}


def bandwidth(particles: Array, kernel: str = "rbf") -> Array:
    """Median-heuristic bandwidths of ``particles[m, H, nu]`` for ``kernel``.

    Returns:
        ``[]`` for ``"rbf"``, ``[2H - 1]`` for ``"time_factorised"`` (``[1]`` when
        H = 1), ``[H]`` for ``"per_step"``.
    """
    check_kernel(kernel)
    if kernel == "rbf":
        return median_bandwidth(particles.reshape(particles.shape[0], -1))
    if kernel == "per_step":
        return per_step_bandwidths(particles)
    return time_factorised_bandwidths(particles)


def gram(
    particles: Array, bandwidths: Array, kernel: str = "rbf"
) -> tuple[Array, Array]:
    """Gram matrix and repulsive term of ``particles[m, H, nu]``.

    Args:
        particles: ``[m, H, nu]``.
        bandwidths: from :func:`bandwidth` (``[]``, ``[2H - 1]`` or ``[H]``).
        kernel: one of ``KERNELS``.

    Returns:
        ``(K[m, m], repulsive[m, H, nu])`` with ``K[j, i] = k(x_j, x_i)`` and
        ``repulsive[i] = sum_j grad_{x_j} k(x_j, x_i)``, which points from the other
        particles towards ``x_i`` (Liu & Wang 2016, eq. 8).
    """
    check_kernel(kernel)
    diff = particles[:, None] - particles[None, :]  # [j, i, H, nu] = x_j - x_i
    if kernel == "rbf":
        sq = jnp.sum(diff**2, axis=(-2, -1))
        K = jnp.exp(-sq / bandwidths)
        # grad_{x_j} exp(-|x_j - x_i|^2 / h) = -2 (x_j - x_i) / h * k_ji
        grads = -2.0 / bandwidths * K[:, :, None, None] * diff
        return K, grads.sum(axis=0)
    horizon = particles.shape[1]
    bw = bandwidths[None, None, :]
    terms = jnp.exp(-_clique_sq_dists(diff, kernel) / bw)  # [j, i, C]
    num_cliques = terms.shape[-1]
    K = jnp.mean(terms, axis=-1)
    # d/dx_j of clique c's term is -2 / h_c * term_c * (x_j - x_i) on the steps of c:
    # step t collects its vertex and the edges (t - 1, t) and (t, t + 1).
    coef = terms / bw  # [j, i, C]
    per_step_coef = coef[..., :horizon]
    if num_cliques > horizon:
        edge = coef[..., horizon:]  # [j, i, H - 1], edge t joins t and t + 1
        pad = jnp.zeros_like(edge[..., :1])
        per_step_coef = (
            per_step_coef
            + jnp.concatenate([edge, pad], axis=-1)
            + jnp.concatenate([pad, edge], axis=-1)
        )
    grads = (-2.0 / num_cliques) * per_step_coef[..., None] * diff
    return K, grads.sum(axis=0)


NORMALISATIONS = ("mean", "kernel_sum")


def svgd_direction(
    particles: Array,
    scores: Array,
    *,
    kernel: str = "rbf",
    bandwidths: Array | None = None,
    normalisation: str = "mean",
) -> Array:
    """The SVGD direction of eq. (15): ``phi_i = mean_j [k_ji s_j + grad_j k_ji]``.

    Args:
        particles: ``[m, H, nu]``.
        scores: ``[m, H, nu]``, ``grad log p`` at each particle.
        kernel: one of ``KERNELS``.
        bandwidths: fixed bandwidth(s); the median heuristic by default.
        normalisation: ``"mean"`` divides by m (eq. 15); ``"kernel_sum"`` divides
            particle i's sum by ``sum_j k_ji`` instead, a per-particle positive
            rescaling (same fixed points) under which a particle far from the others
            takes the step of a single particle, whatever m and the bandwidth are.

    Returns:
        ``[m, H, nu]`` the direction (ascent on ``log p``).
    """
    if normalisation not in NORMALISATIONS:
        raise ValueError(
            f"normalisation must be one of {NORMALISATIONS}, got {normalisation!r}"
        )
    if bandwidths is None:
        bandwidths = bandwidth(jax.lax.stop_gradient(particles), kernel)
    K, repulsive = gram(particles, bandwidths, kernel)
    driving = jnp.einsum("ji,jhu->ihu", K, scores)
    if normalisation == "mean":
        return (driving + repulsive) / particles.shape[0]
    return (driving + repulsive) / K.sum(axis=0)[:, None, None]
