"""The generic VI-MPC iteration: sample, evaluate, weight, moment-match.

Okada & Taniguchi, *Variational Inference MPC for Bayesian Model-based Reinforcement
Learning*, CoRL 2019, https://arxiv.org/abs/1907.04202, eq. (5) and Alg. 1.

One iteration draws N control sequences from ``q`` (from base normal noise, so that
planners given the same key see the same noise), evaluates their costs ``[N, P]``,
maps non-finite costs to ``+inf``, turns them into log-weights with an optimality
transform (table 1), adds the normalised entropy bonus ``kappa`` (eq. 35-36),
normalises (eq. 8) and updates ``q`` by moment matching or EM (eq. 4, 9-10). A batch
without a single finite cost leaves ``q`` unchanged and is flagged by
``PlanInfo.num_finite == 0``; it never produces NaN controls.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from vimpc import noise as base_noise
from vimpc import optimality as opt
from vimpc.distributions.base import Distribution
from vimpc.particles import check_nominal, uniform_log_weights
from vimpc.planners._info import plan_info
from vimpc.types import CONTROL_HIGH, CONTROL_LOW, Array, Key, PlanInfo, Planner


class SamplingState(NamedTuple):
    """State of a sampling planner.

    Attributes:
        dist: the distribution's parameters.
        step: ``[]`` int32, MPC steps planned so far.
    """

    dist: tuple
    step: Array


def check_costs(costs: Array, num_samples: int) -> None:
    """Raise a ValueError naming the shape unless costs are ``[N, P]``."""
    if costs.ndim != 2 or costs.shape[0] != num_samples:
        raise ValueError(
            f"evaluate must return costs of shape [N={num_samples}, P], got shape "
            f"{tuple(costs.shape)}"
        )


def sampling_planner(
    *,
    distribution: Distribution,
    transform: opt.Transform,
    num_samples: int,
    num_iterations: int = 1,
    kappa: float = 0.0,
    aggregation: str = "mean_cost",
    include_nominal: bool = False,
    select_best_component: bool = False,
    per_component: bool = False,
    noise_generator: str | None = None,
    sample_sharding: jax.sharding.Sharding | None = None,
) -> Planner:
    """A VI-MPC planner from a distribution and an optimality transform.

    Args:
        distribution: the variational family ``q`` (Gaussian, mixture, uniform).
        transform: the optimality transform ``costs -> log f`` (table 1).
        num_samples: N (K in the paper), sequences per iteration.
        num_iterations: U, optimisation iterations per MPC step.
        kappa: κ >= 0, weight of the normalised entropy bonus (eq. 35-36).
        aggregation: ``"mean_cost"`` (W', default) or ``"mean_likelihood"`` (W).
        include_nominal: replace sample 0 by the current mean (MJPC).
        select_best_component: evaluate every component's mean as one of the
            samples and execute the (updated) mean of the component whose mean
            had the lowest cost in the last iteration. With near-tied routes this
            keeps a mixture from switching between them from one MPC step to the
            next, which selecting by weight does after each reset of pi.
        per_component: apply the transform within each component's block of
            samples (sample ``k`` of component ``k * M // N``, the mixture's
            ``component_sampling="stratified"``), so that each component is moved
            by its own elites and none is starved by a better route elsewhere; not
            the paper's rule (table 1 weights all K samples together). Needs N a
            multiple of M.
        noise_generator: the base-noise generator, ``"fast"``, ``"threefry"`` or
            ``"philox"`` (:mod:`vimpc.noise`); None: the process default when
            ``plan`` is traced.
        sample_sharding: a sharding of the ``[N, H, nu]`` samples (e.g.
            :func:`vimpc.sharding.sample_sharding`, the sample axis split over
            devices); the rollouts and the weighting follow it. None: unconstrained.

    Returns:
        The planner.
    """
    if num_samples < 1:
        raise ValueError(f"num_samples must be >= 1, got {num_samples}")
    if num_iterations < 1:
        raise ValueError(f"num_iterations must be >= 1, got {num_iterations}")
    if isinstance(kappa, int | float) and kappa < 0:
        raise ValueError(f"kappa must be >= 0, got {kappa}")
    if select_best_component and distribution.num_components > num_samples:
        raise ValueError(
            f"select_best_component needs num_samples >= {distribution.num_components}, "
            f"got {num_samples}"
        )
    num_components = distribution.num_components
    if per_component and num_samples % num_components:
        raise ValueError(
            f"per_component needs num_samples a multiple of the {num_components} "
            f"components, got {num_samples}"
        )
    # Where the component means go among the samples: one per block when the
    # samples come in per-component blocks, else the first M.
    block = num_samples // num_components if per_component else 1
    mean_slots = np.arange(num_components) * block
    if aggregation not in opt.AGGREGATIONS:
        raise ValueError(
            f"aggregation must be one of {opt.AGGREGATIONS}, got {aggregation!r}"
        )
    if noise_generator is not None:
        base_noise.check_generator(noise_generator)
    dist_fns = distribution
    shape = (num_samples, dist_fns.horizon, dist_fns.action_dim)

    def init(key: Key, nominal: Array | None = None) -> SamplingState:
        check_nominal(nominal, dist_fns.horizon, dist_fns.action_dim)
        return SamplingState(
            dist=dist_fns.init(key, nominal), step=jnp.zeros((), jnp.int32)
        )

    def iteration(key: Key, params, problem) -> tuple[tuple, PlanInfo]:
        key_sample, key_assign, key_eval, key_mean = base_noise.split(key, 4)
        noise = base_noise.normal(
            key_sample, shape, dist_fns_dtype(params), generator=noise_generator
        )
        if sample_sharding is not None:
            noise = jax.lax.with_sharding_constraint(noise, sample_sharding)
        controls = dist_fns.sample(key_assign, params, noise)
        if include_nominal:
            nominal = jnp.clip(
                dist_fns.mean(key_mean, params), CONTROL_LOW, CONTROL_HIGH
            )
            controls = controls.at[0].set(nominal)
        if select_best_component:
            means = jnp.clip(
                dist_fns.component_means(params), CONTROL_LOW, CONTROL_HIGH
            )
            controls = controls.at[mean_slots].set(means)
        if sample_sharding is not None:
            controls = jax.lax.with_sharding_constraint(controls, sample_sharding)
        costs = problem.evaluate(key_eval, controls)
        check_costs(costs, num_samples)
        costs = opt.sanitize(costs)
        if per_component:
            blocks = costs.reshape(num_components, block, costs.shape[-1])
            log_lik = jax.vmap(
                lambda c: opt.log_likelihood(c, transform, aggregation=aggregation)
            )(blocks).reshape(num_samples)
        else:
            log_lik = opt.log_likelihood(costs, transform, aggregation=aggregation)
        if not (isinstance(kappa, int | float) and kappa == 0):
            log_lik = log_lik + opt.entropy_bonus(
                -dist_fns.log_prob(params, controls), kappa
            )
        log_weights = opt.normalize(log_lik)
        mean_costs = costs.mean(axis=1)
        finite = jnp.isfinite(mean_costs)
        num_finite = finite.sum().astype(jnp.int32)
        new = dist_fns.update(params, controls, log_weights)
        # No finite cost: keep q as it was instead of matching moments of nothing.
        params = jax.tree.map(lambda a, b: jnp.where(num_finite > 0, a, b), new, params)
        info = plan_info(
            mean_costs,
            log_weights,
            component_weights=dist_fns.component_weights(params),
            ess_per_depth=jnp.zeros((1,), mean_costs.dtype),
            num_finite=num_finite,
        )
        return params, info

    def plan(
        key: Key, state: SamplingState, problem
    ) -> tuple[Array, SamplingState, PlanInfo]:
        def body(carry, _):
            params, key_chain = carry
            # Iteration j uses split(key_j)[1] and passes key_{j+1} = split(key_j)[0],
            # so two chained one-iteration plans equal one two-iteration plan.
            key_next, key_iter = base_noise.split(key_chain)
            params, info = iteration(key_iter, params, problem)
            return (params, key_next), info

        (params, key_last), infos = jax.lax.scan(
            body, (state.dist, key), None, length=num_iterations
        )
        info = jax.tree.map(lambda x: x[-1], infos)
        info = info._replace(ess_per_depth=infos.ess)
        if select_best_component:
            best = jnp.argmin(info.costs[mean_slots])
            controls = dist_fns.component_means(params)[best]
        else:
            controls = dist_fns.mean(key_last, params)
        controls = jnp.clip(controls, CONTROL_LOW, CONTROL_HIGH)
        return controls, SamplingState(dist=params, step=state.step + 1), info

    def shift(state: SamplingState, num_steps: int) -> SamplingState:
        return SamplingState(
            dist=dist_fns.shift(state.dist, num_steps), step=state.step
        )

    def posterior(key: Key, state: SamplingState, num: int) -> tuple[Array, Array]:
        key_sample, key_assign = base_noise.split(key)
        noise = base_noise.normal(
            key_sample,
            (num,) + shape[1:],
            dist_fns_dtype(state.dist),
            generator=noise_generator,
        )
        controls = dist_fns.sample(key_assign, state.dist, noise)
        return controls, uniform_log_weights(num, controls.dtype)

    def components(state: SamplingState) -> tuple[Array, Array]:
        # The component means of q and their weights (a Gaussian: its mean, 1).
        means = dist_fns.component_means(state.dist)
        weights = dist_fns.component_weights(state.dist)
        return jnp.clip(means, CONTROL_LOW, CONTROL_HIGH), weights

    return Planner(
        init, plan, shift, posterior, dist_fns.horizon, dist_fns.action_dim, components
    )


def dist_fns_dtype(params) -> jnp.dtype:
    """The float dtype of a distribution's parameters."""
    return jax.tree.leaves(params)[-1].dtype
