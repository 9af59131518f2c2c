"""SV-TrajOpt: Stein variational trajectory optimisation with differentiable costs.

Lambert et al., *Stein Variational Model Predictive Control*, CoRL 2020,
https://arxiv.org/abs/2011.07641, sec. 5 ("Trajectory optimization"), alg. 2, app. H.

For deterministic dynamics the log-likelihood gradient is ``-alpha grad C(theta)``
(eq. 91), computed here by ``jax.grad`` of the summed ``problem.evaluate``. The prior
``p_0`` is a smoothness prior over the control (velocity) sequence: a zero-mean
Gaussian per action dimension whose precision is tri-diagonal,
``Q = I / prior_std^2 + D^T D / smoothness_std^2`` with ``D`` the first-difference
matrix, so low-acceleration sequences are favoured. ``plan`` runs SVGD (eq. 15) until
``max_i ||epsilon phi_i||_inf < tolerance`` or ``num_iterations``, then refines a copy
of the particles by ``refine_iterations`` gradient steps on ``log p`` without the
kernel, and returns the refined particle of highest posterior as the plan.

The state keeps the SVGD particles (the refinement works on a copy), so that two
chained plans equal one plan with twice the iterations.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from vimpc import kernels
from vimpc import noise as base_noise
from vimpc import optimality as opt
from vimpc.particles import (
    ascent_step,
    check_fill,
    check_nominal,
    init_opt_state,
    particle_components,
    particle_posterior,
    shift_sequences,
    uniform_log_weights,
)
from vimpc.planners._info import plan_info
from vimpc.planners.sampling import check_costs
from vimpc.types import CONTROL_HIGH, CONTROL_LOW, Array, Key, PlanInfo, Planner


class SVTrajOptState(NamedTuple):
    """State of SV-TrajOpt.

    Attributes:
        particles: ``[m, H, nu]`` SVGD particles.
        refined: ``[m, H, nu]`` the particles after SGD refinement (last plan).
        log_weights: ``[m]`` normalised log posterior of the refined particles.
        opt_state: optax state of the SVGD steps (``()`` without an optimiser).
        step: ``[]`` int32, plans so far.
    """

    particles: Array
    refined: Array
    log_weights: Array
    opt_state: Any
    step: Array


def smoothness_precision(
    horizon: int, prior_std: float, smoothness_std: float
) -> np.ndarray:
    """Tri-diagonal precision ``I / s_u^2 + D^T D / s_a^2`` of one action dimension.

    Args:
        horizon: H.
        prior_std: ``s_u``, marginal scale of each control.
        smoothness_std: ``s_a``, scale of the step-to-step change.

    Returns:
        ``[H, H]`` symmetric positive-definite precision (float64).
    """
    diff = np.diff(np.eye(horizon), axis=0)  # [H - 1, H]
    return np.eye(horizon) / prior_std**2 + diff.T @ diff / smoothness_std**2


def svtrajopt(
    *,
    horizon: int,
    action_dim: int,
    num_particles: int = 16,
    step_size: float = 0.01,
    temperature: float = 1.0,
    num_iterations: int = 100,
    tolerance: float = 0.0,
    refine_iterations: int = 50,
    refine_step_size: float | None = None,
    prior_std: float = 0.5,
    smoothness_std: float = 0.1,
    kernel: str = "rbf",
    optimizer: Any = None,
    init_mean: float = 0.0,
    fill: str = "last",
) -> Planner:
    """SV-TrajOpt (alg. 2 of Lambert et al. 2020).

    Args:
        horizon: H.
        action_dim: nu.
        num_particles: m >= 1.
        step_size: epsilon > 0 of the SVGD step.
        temperature: ``1 / alpha`` > 0, the likelihood is ``exp(-C / temperature)``.
        num_iterations: the most SVGD iterations of one plan.
        tolerance: stop SVGD once every particle moves less than this (0: never).
        refine_iterations: SGD steps without the kernel after SVGD (0: none).
        refine_step_size: epsilon_r (default ``step_size``).
        prior_std: marginal scale of the smoothness prior (normalised units).
        smoothness_std: scale of step-to-step control changes under the prior.
        kernel: ``"rbf"`` or ``"time_factorised"``.
        optimizer: optax transformation for the SVGD steps instead of plain steps.
        init_mean: the constant control of ``init`` when it gets no nominal (the
            mean of the initial particles), and what ``fill="init"`` appends
            (default 0, the mean of the smoothness prior).
        fill: shift fill, ``"last"`` repeats the last control, ``"init"`` appends
            ``init_mean``.

    Returns:
        The planner.
    """
    if num_particles < 1:
        raise ValueError(f"num_particles must be >= 1, got {num_particles}")
    if not step_size > 0:
        raise ValueError(f"step_size (epsilon) must be > 0, got {step_size}")
    if not temperature > 0:
        raise ValueError(f"temperature must be > 0, got {temperature}")
    if num_iterations < 1:
        raise ValueError(f"num_iterations must be >= 1, got {num_iterations}")
    if refine_iterations < 0:
        raise ValueError(f"refine_iterations must be >= 0, got {refine_iterations}")
    if not (prior_std > 0 and smoothness_std > 0):
        raise ValueError(
            "prior_std and smoothness_std must be > 0, "
            f"got {prior_std}, {smoothness_std}"
        )
    if tolerance < 0:
        raise ValueError(f"tolerance must be >= 0, got {tolerance}")
    kernels.check_kernel(kernel)
    check_fill(fill)
    refine_step_size = step_size if refine_step_size is None else refine_step_size
    if not refine_step_size > 0:
        raise ValueError(f"refine_step_size must be > 0, got {refine_step_size}")
    shape = (num_particles, horizon, action_dim)
    precision = smoothness_precision(horizon, prior_std, smoothness_std)
    chol_cov = np.linalg.cholesky(np.linalg.inv(precision))
    _, log_det = np.linalg.slogdet(precision)
    log_norm = action_dim * (0.5 * log_det - 0.5 * horizon * math.log(2 * math.pi))

    def log_prior(theta: Array) -> Array:
        """``log p_0(theta[H, nu])`` under the smoothness prior."""
        Q = jnp.asarray(precision, theta.dtype)
        return -0.5 * jnp.sum(theta * (Q @ theta)) + log_norm

    def init(key: Key, nominal: Array | None = None) -> SVTrajOptState:
        check_nominal(nominal, horizon, action_dim)
        if nominal is None:
            mean = jnp.full(shape[1:], init_mean, jnp.float32)
        else:
            mean = nominal
        L = jnp.asarray(chol_cov, mean.dtype)
        noise = base_noise.normal(key, shape, mean.dtype)
        # theta^i ~ N(nominal, Q^-1) per action dimension (app. K, "Motion Planning").
        particles = jnp.clip(
            mean[None] + jnp.einsum("ht,mtu->mhu", L, noise), CONTROL_LOW, CONTROL_HIGH
        )
        return SVTrajOptState(
            particles=particles,
            refined=particles,
            log_weights=uniform_log_weights(num_particles, mean.dtype),
            opt_state=init_opt_state(optimizer, particles),
            step=jnp.zeros((), jnp.int32),
        )

    def log_posterior(key: Key, theta: Array, problem) -> tuple[Array, Array]:
        """``(sum_i log p(theta^i | O), costs[m])``, ``log p = -C / T + log p_0``."""
        costs = problem.evaluate(key, theta)
        check_costs(costs, num_particles)
        costs = costs.mean(axis=1)
        value = -costs / temperature + jax.vmap(log_prior)(theta)
        return jnp.sum(value), costs

    def scores(key: Key, theta: Array, problem) -> tuple[Array, Array]:
        grad, costs = jax.grad(log_posterior, argnums=1, has_aux=True)(
            key, theta, problem
        )
        return jnp.where(jnp.isfinite(grad), grad, 0.0), costs

    def plan(
        key: Key, state: SVTrajOptState, problem
    ) -> tuple[Array, SVTrajOptState, PlanInfo]:
        def cond(carry):
            j, _, _, _, moved = carry
            return (j < num_iterations) & (moved >= tolerance)

        def body(carry):
            j, particles, opt_state, key_chain, _ = carry
            key_next, key_iter = jax.random.split(key_chain)
            grad, _ = scores(key_iter, particles, problem)
            phi = kernels.svgd_direction(particles, grad, kernel=kernel)
            new, opt_state = ascent_step(
                particles, phi, opt_state, optimizer=optimizer, step_size=step_size
            )
            moved = jnp.max(jnp.abs(new - particles))
            return j + 1, new, opt_state, key_next, moved

        if tolerance > 0:
            carry = (
                jnp.zeros((), jnp.int32),
                state.particles,
                state.opt_state,
                key,
                jnp.asarray(jnp.inf, state.particles.dtype),
            )
            _, particles, opt_state, key_last, _ = jax.lax.while_loop(cond, body, carry)
        else:
            # A fixed count: a scan, so that chained plans equal one longer plan.
            def scan_body(carry, _):
                j, particles, opt_state, key_chain = carry
                out = body((j, particles, opt_state, key_chain, None))
                return out[:4], None

            carry = (jnp.zeros((), jnp.int32), state.particles, state.opt_state, key)
            (_, particles, opt_state, key_last), _ = jax.lax.scan(
                scan_body, carry, None, length=num_iterations
            )

        def refine(_, theta):
            # Alg. 2, optional SGD refinement: posterior gradient, no kernel.
            grad, _ = scores(key_last, theta, problem)
            return jnp.clip(theta + refine_step_size * grad, CONTROL_LOW, CONTROL_HIGH)

        refined = jax.lax.fori_loop(0, refine_iterations, refine, particles)
        costs = problem.evaluate(key_last, refined)
        check_costs(costs, num_particles)
        costs = opt.sanitize(costs).mean(axis=1)
        log_post = -costs / temperature + jax.vmap(log_prior)(refined)
        log_weights = opt.normalize(log_post)
        index = jnp.argmax(log_weights)
        info = plan_info(
            costs,
            log_weights,
            component_weights=jnp.exp(log_weights),
            ess_per_depth=opt.effective_sample_size(log_weights)[None],
        )
        new_state = SVTrajOptState(
            particles=particles,
            refined=refined,
            log_weights=log_weights,
            opt_state=opt_state,
            step=state.step + 1,
        )
        return jnp.clip(refined[index], CONTROL_LOW, CONTROL_HIGH), new_state, info

    def shift(state: SVTrajOptState, num_steps: int) -> SVTrajOptState:
        particles, refined, opt_state = shift_sequences(
            (state.particles, state.refined, state.opt_state),
            num_steps,
            fill,
            shape=shape,
            init_value=init_mean,
        )
        return state._replace(particles=particles, refined=refined, opt_state=opt_state)

    def posterior(key: Key, state: SVTrajOptState, num: int) -> tuple[Array, Array]:
        # The refined particles in turn, no policy noise: the plan is deterministic.
        return particle_posterior(key, state.refined, state.log_weights, num)

    def components(state: SVTrajOptState) -> tuple[Array, Array]:
        # The refined particles with their posterior weights, as ``posterior``.
        return particle_components(state.refined, state.log_weights)

    return Planner(init, plan, shift, posterior, horizon, action_dim, components)
