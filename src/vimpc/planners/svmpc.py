"""Stein variational MPC (SV-MPC).

Lambert, Fishman, Fox, Boots & Ramos, *Stein Variational Model Predictive Control*,
CoRL 2020, https://arxiv.org/abs/2011.07641, sec. 5, alg. 1, app. C, F, G, H.

The posterior over control sequences is approximated by m weighted particles
``theta^i[H, nu]``, each the mean of a Gaussian policy with fixed covariance
``sigma^2 I``. One SVGD iteration:

1. draws ``samples_per_particle`` sequences per particle,
   ``u = clip(theta^i + sigma eps)`` (one batch of ``N = m * samples_per_particle``
   rows, ``row = i * samples_per_particle + s``, from
   standard-normal base noise drawn first from ``key_sample``, exactly as the
   sampling planners do, so the same key gives the same noise);
2. evaluates them with ``problem.evaluate`` and maps the costs to log cost-likelihoods,
   EU ``log L = -C / temperature`` (``alpha = 1 / temperature``, eq. 18) or PLC
   ``log L = log 1[C <= C_max]`` with ``C_max`` set by the elite fraction over the
   whole batch (eq. 19);
3. forms the score-function gradient of eq. (20) in log space,
   ``grad log E[L] = sum_s softmax_s(log L) (u_s - theta) / sigma^2``, adds the
   gradient of the log-prior (the mixture of the shifted particles of the previous
   step, app. C, eq. 27, or uniform) and of an optional control-cost prior;
4. moves the particles along the SVGD direction of eq. (15), by ``step_size`` or by an
   optax optimiser, and clips them to the control box.

The particle weights of eq. (22) are ``p(O | theta^i) q(theta^i)`` with the
likelihood estimated from the same samples (their mean ``L``), so no extra rollout is
spent. The plan is the MAP particle (eq. 24) or a particle drawn from the weights.
The first plan after ``init`` runs ``warmstart_iterations``. ``shift`` rolls every
particle (eq. 28-30) and makes the weighted shifted particles the next prior.

With ``gradient="autodiff"`` the likelihood gradient is taken through the model by
``jax.grad`` of the summed ``problem.evaluate`` (the non-parametric SV-MPC of app. G,
eq. 91 for deterministic dynamics: ``-alpha grad C``); only EU is differentiable.

With one particle, ``step_size = noise_std**2`` and a uniform prior, the EU update is
MPPI's mean update (app. F, eq. 83) and the PLC update is CEM's (eq. 86).
"""

from __future__ import annotations

import functools
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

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

LIKELIHOODS = ("eu", "plc")
ACTIONS = ("map", "sample")
PRIORS = ("mixture", "uniform")
GRADIENTS = ("score", "autodiff")


class SVMPCState(NamedTuple):
    """State of SV-MPC.

    Attributes:
        particles: ``[m, H, nu]`` the particles (policy means), normalised units.
        log_weights: ``[m]`` normalised log particle weights (eq. 22).
        prior_means: ``[m, H, nu]`` component means of the mixture prior (eq. 27).
        prior_log_weights: ``[m]`` its normalised log mixture weights.
        opt_state: the optax state (``()`` without an optimiser).
        step: ``[]`` int32, MPC steps planned so far (0 triggers the warm start).
    """

    particles: Array
    log_weights: Array
    prior_means: Array
    prior_log_weights: Array
    opt_state: Any
    step: Array


def mixture_log_prob(
    theta: Array, means: Array, log_weights: Array, std: float
) -> Array:
    """Log-density of ``theta[H, nu]`` under ``sum_k w_k N(mu_k, std^2 I)`` (eq. 27).

    Args:
        theta: one sequence ``[H, nu]``.
        means: ``[K, H, nu]`` component means.
        log_weights: ``[K]`` normalised log mixture weights.
        std: the isotropic standard deviation of every component.

    Returns:
        ``[]`` log q(theta), normalising constant included.
    """
    dim = theta.size
    sq = jnp.sum((theta[None] - means) ** 2, axis=(-2, -1))
    log_norm = -0.5 * dim * math.log(2 * math.pi * std**2)
    return jax.nn.logsumexp(log_weights - 0.5 * sq / std**2) + log_norm


def _check(name: str, value: str, valid: tuple[str, ...]) -> None:
    if value not in valid:
        raise ValueError(f"{name} must be one of {valid}, got {value!r}")


def svmpc(
    *,
    horizon: int,
    action_dim: int,
    num_particles: int = 8,
    samples_per_particle: int = 32,
    noise_std: float = 0.2,
    step_size: float | None = None,
    temperature: float = 1.0,
    likelihood: str = "eu",
    elite_fraction: float = 0.1,
    num_elites: int | None = None,
    num_iterations: int = 1,
    warmstart_iterations: int | None = None,
    kernel: str = "rbf",
    kernel_normalisation: str = "mean",
    prior: str = "mixture",
    prior_std: float | None = None,
    init_std: float | None = None,
    init_mean: float = 0.0,
    control_cost: float = 0.0,
    action: str = "map",
    gradient: str = "score",
    optimizer: Any = None,
    fill: str = "last",
) -> Planner:
    """SV-MPC (alg. 1 of Lambert et al. 2020).

    Args:
        horizon: H.
        action_dim: nu.
        num_particles: m >= 1, Stein particles.
        samples_per_particle: control sequences sampled per particle (N = m *
            samples_per_particle in all).
        noise_std: sigma > 0 of each particle's Gaussian policy (normalised units).
        step_size: epsilon > 0 of eq. (15); default ``noise_std**2``, the MPPI limit.
        temperature: EU temperature on raw costs, ``log L = -C / temperature``;
            eq. (18)'s inverse temperature alpha is ``1 / temperature``.
        likelihood: ``"eu"`` (eq. 18) or ``"plc"`` (eq. 19).
        elite_fraction: PLC's elite fraction that sets ``C_max``.
        num_elites: PLC's elite count over the batch (overrides the fraction).
        num_iterations: SVGD iterations per MPC step.
        warmstart_iterations: iterations of the first plan after ``init`` (default:
            ``num_iterations``).
        kernel: ``"rbf"`` or ``"time_factorised"`` (eq. 21).
        kernel_normalisation: ``"mean"`` (1 / m, eq. 15) or ``"kernel_sum"`` (see
            :func:`vimpc.kernels.svgd_direction`).
        prior: ``"mixture"`` (shifted particles, app. C) or ``"uniform"``.
        prior_std: std of the mixture components (default ``noise_std``).
        init_std: spread of the initial particles around the nominal (default
            ``prior_std``; 0 puts every particle on the nominal).
        init_mean: the nominal when ``init`` gets none.
        control_cost: weight c >= 0 of the control prior ``log p = -c ||theta||^2``.
        action: ``"map"`` (eq. 24) or ``"sample"`` (a particle drawn from eq. 22).
        gradient: ``"score"`` (eq. 20) or ``"autodiff"`` (app. G-H, EU only).
        optimizer: an optax ``GradientTransformation`` applied to ``-phi`` instead of
            the plain step ``theta += step_size * phi``.
        fill: shift fill, ``"last"`` repeats the last control, ``"init"`` uses
            ``init_mean``.

    Returns:
        The planner.

    Raises:
        ValueError: for m < 1, a non-positive step size or noise, an unknown
            likelihood, kernel, prior, action, gradient or fill name.
    """
    if num_particles < 1:
        raise ValueError(f"num_particles must be >= 1, got {num_particles}")
    if samples_per_particle < 1:
        raise ValueError(
            f"samples_per_particle must be >= 1, got {samples_per_particle}"
        )
    if horizon < 1 or action_dim < 1:
        raise ValueError(
            f"horizon and action_dim must be >= 1, got {horizon}, {action_dim}"
        )
    if not noise_std > 0:
        raise ValueError(f"noise_std (sigma) must be > 0, got {noise_std}")
    if step_size is None:
        step_size = noise_std**2
    if not step_size > 0:
        raise ValueError(f"step_size (epsilon) must be > 0, got {step_size}")
    if not temperature > 0:
        raise ValueError(f"temperature must be > 0, got {temperature}")
    _check("likelihood", likelihood, LIKELIHOODS)
    kernels.check_kernel(kernel)
    _check("kernel_normalisation", kernel_normalisation, kernels.NORMALISATIONS)
    _check("prior", prior, PRIORS)
    _check("action", action, ACTIONS)
    _check("gradient", gradient, GRADIENTS)
    check_fill(fill)
    if gradient == "autodiff" and likelihood != "eu":
        raise ValueError(
            f"gradient='autodiff' needs likelihood='eu', got {likelihood!r}"
        )
    if num_iterations < 1:
        raise ValueError(f"num_iterations must be >= 1, got {num_iterations}")
    if warmstart_iterations is not None and warmstart_iterations < 1:
        raise ValueError(
            f"warmstart_iterations must be >= 1, got {warmstart_iterations}"
        )
    prior_std = noise_std if prior_std is None else prior_std
    if not prior_std > 0:
        raise ValueError(f"prior_std must be > 0, got {prior_std}")
    init_std = prior_std if init_std is None else init_std
    if init_std < 0:
        raise ValueError(f"init_std must be >= 0, got {init_std}")
    if control_cost < 0:
        raise ValueError(f"control_cost must be >= 0, got {control_cost}")

    num_rows = (
        num_particles * samples_per_particle if gradient == "score" else num_particles
    )
    shape = (num_particles, horizon, action_dim)
    if likelihood == "eu":
        transform = opt.exponential(temperature=temperature, normalize=False)
    else:
        transform = opt.elites(num_elites=num_elites, elite_fraction=elite_fraction)
        opt._num_from_fraction(num_rows, num_elites, elite_fraction)
    warm = num_iterations if warmstart_iterations is None else warmstart_iterations

    def init(key: Key, nominal: Array | None = None) -> SVMPCState:
        check_nominal(nominal, horizon, action_dim)
        mean = (
            jnp.full(shape[1:], init_mean, jnp.float32) if nominal is None else nominal
        )
        noise = base_noise.normal(key, shape, mean.dtype)
        particles = jnp.clip(mean[None] + init_std * noise, CONTROL_LOW, CONTROL_HIGH)
        uniform = uniform_log_weights(num_particles, mean.dtype)
        return SVMPCState(
            particles=particles,
            log_weights=uniform,
            # q_0 = p_0: every component sits on the nominal (alg. 1, first line).
            prior_means=jnp.broadcast_to(mean, shape),
            prior_log_weights=uniform,
            opt_state=init_opt_state(optimizer, particles),
            step=jnp.zeros((), jnp.int32),
        )

    def log_prior(particles: Array, state: SVMPCState) -> Array:
        """``[m]`` log prior of each particle (mixture or uniform, + control cost)."""
        value = jnp.zeros((num_particles,), particles.dtype)
        if prior == "mixture":
            value = value + jax.vmap(
                lambda th: mixture_log_prob(
                    th, state.prior_means, state.prior_log_weights, prior_std
                )
            )(particles)
        if control_cost > 0:
            value = value - control_cost * jnp.sum(particles**2, axis=(-2, -1))
        return value

    def score_likelihood(key: Key, particles: Array, problem) -> tuple:
        """Eq. (20): the score-function gradient of ``log E[L]`` and its pieces."""
        key_sample, key_assign, key_eval, key_mean = jax.random.split(key, 4)
        del key_assign, key_mean  # kept so the key path equals the sampling planners'
        noise = base_noise.normal(key_sample, (num_rows,) + shape[1:], particles.dtype)
        means = jnp.repeat(particles, samples_per_particle, axis=0)
        samples = jnp.clip(means + noise_std * noise, CONTROL_LOW, CONTROL_HIGH)
        costs = problem.evaluate(key_eval, samples)
        check_costs(costs, num_rows)
        costs = opt.sanitize(costs)
        log_lik = opt.log_likelihood(costs, transform).reshape(
            num_particles, samples_per_particle
        )
        log_evidence = jax.nn.logsumexp(log_lik, axis=1)  # [m], up to a constant
        has_finite = jnp.isfinite(log_evidence)
        within = jax.vmap(opt.normalize)(log_lik)  # [m, S], softmax per particle
        w = jnp.exp(within)[..., None, None]
        # The score of N(theta, sigma^2) at the (clipped) sample that was evaluated.
        u = samples.reshape((num_particles, samples_per_particle) + shape[1:])
        grad = jnp.sum(w * (u - particles[:, None]), axis=1) / noise_std**2
        grad = jnp.where(has_finite[:, None, None], grad, 0.0)
        log_evidence = log_evidence - math.log(samples_per_particle)
        return grad, log_evidence, costs.mean(axis=1), within

    def autodiff_likelihood(key: Key, particles: Array, problem) -> tuple:
        """App. G-H: ``grad log L`` by autodiff through the model, ``-alpha grad C``."""
        key_sample, key_assign, key_eval, key_mean = jax.random.split(key, 4)
        del key_sample, key_assign, key_mean

        def total(theta):
            costs = problem.evaluate(key_eval, theta)
            check_costs(costs, num_rows)
            return -jnp.sum(costs.mean(axis=1)) / temperature, costs

        grad, costs = jax.grad(total, has_aux=True)(particles)
        costs = opt.sanitize(costs)
        log_evidence = opt.log_likelihood(costs, transform)
        grad = jnp.where(jnp.isfinite(grad), grad, 0.0)
        grad = jnp.where(jnp.isfinite(log_evidence)[:, None, None], grad, 0.0)
        within = jnp.zeros((num_particles, 1), particles.dtype)
        return grad, log_evidence, costs.mean(axis=1), within

    likelihood_fn = score_likelihood if gradient == "score" else autodiff_likelihood

    def iteration(key: Key, carry: tuple, state: SVMPCState, problem) -> tuple:
        particles, opt_state = carry
        grad_lik, log_evidence, mean_costs, within = likelihood_fn(
            key, particles, problem
        )
        if prior == "uniform" and control_cost == 0:
            log_q = jnp.zeros((num_particles,), particles.dtype)
            grad_prior = jnp.zeros_like(particles)
        else:
            log_q = log_prior(particles, state)
            grad_prior = jax.grad(lambda th: jnp.sum(log_prior(th, state)))(particles)
        scores = grad_lik + grad_prior  # eq. (16)-(17)
        phi = kernels.svgd_direction(
            particles, scores, kernel=kernel, normalisation=kernel_normalisation
        )
        new, opt_state = ascent_step(
            particles, phi, opt_state, optimizer=optimizer, step_size=step_size
        )
        log_weights = opt.normalize(log_evidence + log_q)  # eq. (22)
        sample_log_w = opt.normalize((log_weights[:, None] + within).reshape(-1))
        info = plan_info(
            mean_costs,
            sample_log_w,
            component_weights=jnp.exp(log_weights),
            ess_per_depth=jnp.zeros((num_iterations,), mean_costs.dtype),
        )
        return (new, opt_state), log_weights, info

    def plan(
        key: Key, state: SVMPCState, problem
    ) -> tuple[Array, SVMPCState, PlanInfo]:
        if warm == num_iterations:
            count = num_iterations
        else:
            count = jnp.where(state.step == 0, warm, num_iterations)

        def record(ess, j, value):
            # ess_per_depth keeps the ESS of the last num_iterations iterations.
            slot = j - (count - num_iterations)
            safe = jnp.clip(slot, 0, num_iterations - 1)
            return jnp.where(slot >= 0, ess.at[safe].set(value), ess)

        def one(j, carry):
            inner, _, _, key_chain, ess = carry
            # Iteration j uses split(key_j)[1] and passes key_{j+1} = split(key_j)[0],
            # as the sampling planners do.
            key_next, key_iter = jax.random.split(key_chain)
            inner, log_weights, info = iteration(key_iter, inner, state, problem)
            return inner, log_weights, info, key_next, record(ess, j, info.ess)

        # The first iteration runs outside the loop, so that the carry has an info.
        key_next, key_iter = jax.random.split(key)
        inner, log_weights, info = iteration(
            key_iter, (state.particles, state.opt_state), state, problem
        )
        ess = record(jnp.zeros((num_iterations,), info.ess.dtype), 0, info.ess)
        carry = (inner, log_weights, info, key_next, ess)
        if not isinstance(count, int) or count > 1:
            carry = jax.lax.fori_loop(1, count, one, carry)
        (particles, opt_state), log_weights, info, key_last, ess = carry
        if action == "map":
            index = jnp.argmax(log_weights)  # eq. (24)
        else:
            index = jax.random.categorical(key_last, log_weights)
        controls = jnp.clip(particles[index], CONTROL_LOW, CONTROL_HIGH)
        new_state = state._replace(
            particles=particles,
            log_weights=log_weights,
            opt_state=opt_state,
            step=state.step + 1,
        )
        return controls, new_state, info._replace(ess_per_depth=ess)

    def shift(state: SVMPCState, num_steps: int) -> SVMPCState:
        if num_steps == 0:
            return state
        # Eq. (28)-(30); the optimiser's moments move with the particles.
        particles, opt_state = shift_sequences(
            (state.particles, state.opt_state),
            num_steps,
            fill,
            shape=shape,
            init_value=init_mean,
        )
        # App. C: the weighted shifted particles become the next prior (eq. 27).
        return state._replace(
            particles=particles,
            prior_means=particles,
            prior_log_weights=state.log_weights,
            opt_state=opt_state,
        )

    def posterior(key: Key, state: SVMPCState, num: int) -> tuple[Array, Array]:
        # Rows past the m particles are samples of their policies, particle by
        # particle, and share the particle's mass.
        return particle_posterior(
            key, state.particles, state.log_weights, num, noise_std=noise_std
        )

    def components(state: SVMPCState) -> tuple[Array, Array]:
        # The particles (policy means) with their weights (eq. 22).
        return particle_components(state.particles, state.log_weights)

    return Planner(init, plan, shift, posterior, horizon, action_dim, components)


svmpc_plc = functools.partial(svmpc, likelihood="plc")
svmpc_plc.__doc__ = """SV-MPC with the probability-of-low-cost likelihood (eq. 19).

:func:`svmpc` with ``likelihood="plc"`` as the default. ``inspect.signature`` reads
the partial's keyword as that default; the other settings and their meanings are
``svmpc``'s.
"""
