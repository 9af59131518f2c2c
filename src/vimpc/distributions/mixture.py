"""Gaussian mixture over control sequences, updated by weighted EM (PaETS).

Okada & Taniguchi 2019, sec. 4 and app. D (https://arxiv.org/abs/1907.04202):
``q(a) = sum_m pi_m N(a; mu_m, Sigma_m)`` with diagonal ``Sigma_m`` over the whole
sequence. Given sample weights ``w_k`` (eq. 8), one EM step is eq. (29)-(33):
responsibilities ``eta_m(a_k)``, component weights ``omega_{m,k} = eta_m w_k / N_m``,
then ``mu_m``, ``Sigma_m`` as weighted moments and ``pi_m = N_m / sum N_m``.

Following Alg. 2, the means are initialised independently at random once (by default
white noise of std ``init_std`` around the nominal; ``random_init="heading"`` gives each
component one random constant control instead), and after each MPC step the means are
shifted while ``Sigma`` and ``pi`` are reset to their initial values (l. 12), which
keeps the mixture from collapsing onto one mode.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from vimpc.distributions.base import Distribution, check_common
from vimpc.distributions.gaussian import diag_log_prob
from vimpc.particles import resample, shift_sequences, uniform_log_weights
from vimpc.types import CONTROL_HIGH, CONTROL_LOW, Array, Key

SELECTIONS = ("heaviest", "weighted", "sample", "best")
COMPONENT_SAMPLINGS = ("systematic", "categorical", "stratified")


def stratified_components(num_samples: int, num_components: int) -> Array:
    """Component of each sample under the ``"stratified"`` allotment: equal blocks.

    Sample ``k`` belongs to component ``k * M // N`` whatever the weights, so every
    component draws ``N / M`` samples (the sampling planner's ``per_component``
    weighting reads the same blocks).
    """
    return (jnp.arange(num_samples) * num_components) // num_samples


class MixtureParams(NamedTuple):
    """Parameters of a diagonal Gaussian mixture.

    Attributes:
        log_pi: ``[M]`` float, log mixture weights (``-inf`` for a dead component).
        means: ``[M, H, nu]`` float.
        stds: ``[M, H, nu]`` float.
    """

    log_pi: Array
    means: Array
    stds: Array


def component_log_probs(params: MixtureParams, controls: Array) -> Array:
    """``log pi_m + log N(a_k; mu_m, Sigma_m)``, shape ``[M, N]``."""
    per = jax.vmap(diag_log_prob, in_axes=(0, 0, None))(
        params.means, params.stds, controls
    )
    return params.log_pi[:, None] + per


def em_step(
    params: MixtureParams,
    controls: Array,
    log_weights: Array,
    *,
    min_weight: float = 0.0,
) -> tuple[Array, Array, Array]:
    """One weighted EM step, eq. (29)-(33), without smoothing or floors.

    Args:
        params: the mixture that drew the samples.
        controls: ``[N, H, nu]`` samples.
        log_weights: ``[N]`` normalised log-weights ``log w_k``.
        min_weight: a component whose new weight ``pi_m = N_m / sum N`` is below
            this counts as empty (``N_m = 0``).

    Returns:
        ``(log_pi[M], means[M, H, nu], vars[M, H, nu])``; an empty component
        (``N_m = 0``, or ``pi_m < min_weight``) gets ``log_pi = -inf`` and keeps its
        old mean and variance (eq. 31-32 are 0 / 0 for it).
    """
    joint = component_log_probs(params, controls)  # [M, N]
    log_eta = joint - jax.nn.logsumexp(joint, axis=0, keepdims=True)  # eq. (29)
    log_eta = jnp.where(jnp.isfinite(log_eta), log_eta, -jnp.inf)
    log_unnorm = log_eta + log_weights[None]
    log_n = jax.nn.logsumexp(log_unnorm, axis=1)  # log N_m, eq. (30)
    log_pi = log_n - jax.nn.logsumexp(log_n)  # eq. (33)
    alive = jnp.isfinite(log_n)
    if min_weight > 0:
        alive = alive & (log_pi >= math.log(min_weight))
    omega = jnp.exp(log_unnorm - jnp.where(alive, log_n, 0.0)[:, None])
    omega = jnp.where(alive[:, None], omega, 0.0)
    means = jnp.einsum("mk,khu->mhu", omega, controls)  # eq. (31)
    var = jnp.einsum("mk,mkhu->mhu", omega, (controls[None] - means[:, None]) ** 2)
    means = jnp.where(alive[:, None, None], means, params.means)
    var = jnp.where(alive[:, None, None], var, params.stds**2)
    log_pi = jnp.where(alive, log_pi, -jnp.inf)
    if min_weight > 0:
        # Renormalise over the components left (none left: all -inf, as before).
        total = jax.nn.logsumexp(log_pi)
        log_pi = jnp.where(jnp.isfinite(total), log_pi - total, log_pi)
    return log_pi, means, var


def mixture(
    *,
    horizon: int,
    action_dim: int,
    num_components: int = 5,
    init_std: float = 0.5,
    std_min: float = 1e-3,
    smoothing: float = 0.0,
    fill: str = "last",
    init_mean: float = 0.0,
    random_init: bool | str | None = None,
    selection: str = "heaviest",
    component_sampling: str = "systematic",
    min_weight: float = 0.0,
) -> Distribution:
    """A Gaussian mixture with M components (VIMPC(*, 'GMM(M=*)', *)).

    Args:
        horizon: H.
        action_dim: nu.
        num_components: M >= 1.
        init_std: standard deviation at init and after every shift (Alg. 2, l. 12).
        std_min: floor of the updated standard deviations.
        smoothing: share of the old means and variances kept, as in :func:`gaussian`.
        fill: ``"last"`` or ``"init"`` for the steps filled by ``shift``.
        init_mean: the mean at init (M = 1) and the fill value for ``"init"``.
        random_init: draw each component's mean at random (default: when M > 1).
        selection: the sequence to execute: ``"heaviest"`` component's mean (the
            default), the ``"weighted"`` average of the means, or a component drawn
            by weight (``"sample"``); ``"best"`` is handled by the sampling planner
            (the component whose mean had the lowest cost) and falls back to
            ``"heaviest"`` here.
        component_sampling: how samples are allotted to components:
            ``"systematic"`` (counts proportional to pi, one random offset; default),
            ``"categorical"`` (independent draws from pi, as in the paper's text) or
            ``"stratified"`` (``N / M`` samples per component whatever pi, in equal
            blocks: :func:`stratified_components`; not the paper's rule, used with
            the sampling planner's ``per_component`` weighting).
        min_weight: an updated component weight below this empties the component
            (:func:`em_step`): its weight becomes 0 and it keeps its mean and
            spread until the reset of pi at the next MPC step.

    Returns:
        The distribution.
    """
    check_common(horizon, action_dim, init_std, std_min, smoothing, fill)
    if num_components < 1:
        raise ValueError(f"num_components must be >= 1, got {num_components}")
    if component_sampling not in COMPONENT_SAMPLINGS:
        raise ValueError(
            f"component_sampling must be one of {COMPONENT_SAMPLINGS}, "
            f"got {component_sampling!r}"
        )
    if selection not in SELECTIONS:
        raise ValueError(f"selection must be one of {SELECTIONS}, got {selection!r}")
    num = num_components
    random_init = num > 1 if random_init is None else random_init
    shape = (horizon, action_dim)
    uniform_log_pi = uniform_log_weights(num, jnp.float32)

    def init(key: Key, nominal: Array | None = None) -> MixtureParams:
        base = jnp.full(shape, init_mean, jnp.float32) if nominal is None else nominal
        means = jnp.broadcast_to(base, (num,) + shape)
        if random_init == "heading":
            headings = jax.random.uniform(
                key, (num, 1, action_dim), base.dtype, CONTROL_LOW, CONTROL_HIGH
            )
            means = jnp.broadcast_to(headings, (num,) + shape)
        elif random_init:
            noise = init_std * jax.random.normal(key, (num,) + shape, base.dtype)
            means = jnp.clip(base[None] + noise, CONTROL_LOW, CONTROL_HIGH)
        stds = jnp.full((num,) + shape, init_std, base.dtype)
        return MixtureParams(uniform_log_pi.astype(base.dtype), means, stds)

    def sample(key: Key, params: MixtureParams, noise: Array) -> Array:
        num_samples = noise.shape[0]
        if component_sampling == "systematic":
            # Counts proportional to pi with one shared uniform offset: the same
            # marginal as drawing components from pi, with far less variance in the
            # number of samples a component gets (so no component dies of bad luck).
            comp = resample(key, params.log_pi, "systematic", num_samples)
        elif component_sampling == "stratified":
            comp = stratified_components(num_samples, num)
        else:
            comp = jax.random.categorical(key, params.log_pi, shape=(num_samples,))
        controls = params.means[comp] + params.stds[comp] * noise
        return jnp.clip(controls, CONTROL_LOW, CONTROL_HIGH)

    def log_prob(params: MixtureParams, controls: Array) -> Array:
        return jax.nn.logsumexp(component_log_probs(params, controls), axis=0)

    def update(
        params: MixtureParams, controls: Array, log_weights: Array
    ) -> MixtureParams:
        log_pi, means, var = em_step(
            params, controls, log_weights, min_weight=min_weight
        )
        means = smoothing * params.means + (1 - smoothing) * means
        var = smoothing * params.stds**2 + (1 - smoothing) * var
        return MixtureParams(log_pi, means, jnp.maximum(jnp.sqrt(var), std_min))

    def mean_fn(key: Key, params: MixtureParams) -> Array:
        if selection == "weighted":
            return jnp.einsum("m,mhu->hu", jnp.exp(params.log_pi), params.means)
        if selection == "sample":
            return params.means[jax.random.categorical(key, params.log_pi)]
        return params.means[jnp.argmax(params.log_pi)]

    def shift(params: MixtureParams, num_steps: int) -> MixtureParams:
        if num_steps == 0:
            return params
        means = shift_sequences(
            params.means, num_steps, fill, shape=(num,) + shape, init_value=init_mean
        )
        stds = jnp.full_like(params.stds, init_std)
        return MixtureParams(uniform_log_pi.astype(means.dtype), means, stds)

    def component_weights(params: MixtureParams) -> Array:
        return jnp.exp(params.log_pi)

    return Distribution(
        init=init,
        sample=sample,
        log_prob=log_prob,
        update=update,
        mean=mean_fn,
        shift=shift,
        component_weights=component_weights,
        component_means=lambda params: params.means,
        horizon=horizon,
        action_dim=action_dim,
        num_components=num,
    )
