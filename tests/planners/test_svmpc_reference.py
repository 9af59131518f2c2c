"""SV-MPC with several particles against an independent NumPy float64 reference.

The reference recomputes one whole SVGD iteration of Lambert et al. 2020 (eq. 15-22,
app. C) particle by particle with explicit loops: each particle's samples, the EU or
PLC likelihood, the score-function gradient of eq. (20), the mixture-prior gradient in
closed form (responsibilities, not autodiff), the kernel terms and the step. Only the
base noise comes from JAX (the same key path as the planner), so any mix-up of which
samples belong to which particle, a wrong kernel term or a wrong sign shows.
"""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vimpc.noise import normal as base_normal
from vimpc.planners.svmpc import svmpc

H, NU, M, S = 5, 2, 4, 16


class TargetProblem(eqx.Module):
    """Cost ``sum_t w_t ||u_t - target_t||^2`` (P = 1), a different target per step."""

    target: jax.Array
    scale: jax.Array

    def evaluate(self, key, controls):
        del key
        sq = (controls - self.target[None]) ** 2
        return jnp.sum(self.scale[None, :, None] * sq, axis=(1, 2))[:, None]


def np_cost(u, target, scale):
    return float(np.sum(scale[:, None] * (u - target) ** 2))


def _problem():
    rng = np.random.default_rng(3)
    target = rng.uniform(-0.6, 0.6, (H, NU))
    scale = np.linspace(1.0, 3.0, H)
    return TargetProblem(
        jnp.asarray(target, jnp.float32), jnp.asarray(scale, jnp.float32)
    ), (target, scale)


def _iteration_noise(key):
    """The base noise ``[M * S, H, nu]`` of the first iteration, as ``plan`` draws it."""
    _, key_iter = jax.random.split(key)
    key_sample = jax.random.split(key_iter, 4)[0]
    return np.asarray(base_normal(key_sample, (M * S, H, NU)), np.float64)


def _np_logsumexp(values):
    top = np.max(values)
    if not np.isfinite(top):
        return top
    return top + math.log(np.sum(np.exp(values - top)))


def _np_median_bandwidth_rbf(theta):
    dists = []
    for i in range(M):
        for j in range(i + 1, M):
            dists.append(math.sqrt(np.sum((theta[i] - theta[j]) ** 2)))
    return max(float(np.median(dists)) ** 2 / math.log(M), 1e-12)


def _np_cliques(kernel):
    """The cliques of eq. (21) as tuples of time steps: vertices, then edges."""
    vertices = [(t,) for t in range(H)]
    if kernel == "per_step":
        return vertices
    return vertices + [(t, t + 1) for t in range(H - 1)]


def _np_clique_bandwidths(theta, cliques):
    out = np.zeros(len(cliques))
    for c, steps in enumerate(cliques):
        sub = theta[:, list(steps)]  # [M, |c|, NU]: the particles on the clique
        dists = [
            math.sqrt(np.sum((sub[i] - sub[j]) ** 2))
            for i in range(M)
            for j in range(i + 1, M)
        ]
        out[c] = max(float(np.median(dists)) ** 2 / math.log(M), 1e-12)
    return out


def _np_kernel_and_grad(theta, kernel):
    """``k[j, i]`` and ``dk[j, i] = d k(x_j, x_i) / d x_j`` written per pair."""
    k = np.zeros((M, M))
    dk = np.zeros((M, M, H, NU))
    if kernel == "rbf":
        h = _np_median_bandwidth_rbf(theta)
        for j in range(M):
            for i in range(M):
                d = theta[j] - theta[i]
                k[j, i] = math.exp(-np.sum(d**2) / h)
                dk[j, i] = -2.0 * d / h * k[j, i]
    else:
        cliques = _np_cliques(kernel)
        hs = _np_clique_bandwidths(theta, cliques)
        for j in range(M):
            for i in range(M):
                for c, steps in enumerate(cliques):
                    d = theta[j, list(steps)] - theta[i, list(steps)]
                    kc = math.exp(-np.sum(d**2) / hs[c])
                    k[j, i] += kc / len(cliques)
                    for n, t in enumerate(steps):
                        dk[j, i, t] += -2.0 * d[n] / hs[c] * kc / len(cliques)
    return k, dk


def np_svmpc_iteration(
    theta,
    noise,
    problem_np,
    *,
    sigma,
    temperature,
    step,
    likelihood="eu",
    num_elites=None,
    prior_means=None,
    prior_log_weights=None,
    prior_std=None,
    control_cost=0.0,
    kernel="rbf",
    normalisation="mean",
):
    """One SV-MPC iteration (eq. 15-22) in float64 with explicit loops."""
    target, scale = problem_np
    samples = np.zeros((M, S, H, NU))
    costs = np.zeros((M, S))
    for i in range(M):
        for s in range(S):
            u = np.clip(theta[i] + sigma * noise[i * S + s], -1.0, 1.0)
            samples[i, s] = u
            costs[i, s] = np_cost(u, target, scale)
    if likelihood == "eu":
        log_lik = -costs / temperature  # eq. (18)
    else:
        # Eq. (19): 1[C <= C_max], C_max the num_elites-th lowest cost of the batch.
        c_max = np.sort(costs.reshape(-1))[num_elites - 1]
        log_lik = np.where(costs <= c_max, 0.0, -np.inf)
    grad_lik = np.zeros_like(theta)
    log_evidence = np.zeros(M)
    for i in range(M):
        lse = _np_logsumexp(log_lik[i])
        log_evidence[i] = lse - math.log(S)
        if np.isfinite(lse):
            w = np.exp(log_lik[i] - lse)
            for s in range(S):
                grad_lik[i] += w[s] * (samples[i, s] - theta[i]) / sigma**2  # eq. (20)
    grad_prior = np.zeros_like(theta)
    log_q = np.zeros(M)
    if prior_means is not None:
        dim = H * NU
        for i in range(M):
            comps = np.array(
                [
                    prior_log_weights[k]
                    - 0.5 * np.sum((theta[i] - prior_means[k]) ** 2) / prior_std**2
                    for k in range(M)
                ]
            )
            lse = _np_logsumexp(comps)
            log_q[i] = lse - 0.5 * dim * math.log(2 * math.pi * prior_std**2)
            resp = np.exp(comps - lse)
            for k in range(M):
                grad_prior[i] += resp[k] * (prior_means[k] - theta[i]) / prior_std**2
    if control_cost > 0:
        for i in range(M):
            log_q[i] -= control_cost * np.sum(theta[i] ** 2)
            grad_prior[i] -= 2.0 * control_cost * theta[i]
    scores = grad_lik + grad_prior
    k, dk = _np_kernel_and_grad(theta, kernel)
    phi = np.zeros_like(theta)
    for i in range(M):
        total = np.zeros((H, NU))
        for j in range(M):
            total += k[j, i] * scores[j] + dk[j, i]  # eq. (15)
        phi[i] = total / (M if normalisation == "mean" else np.sum(k[:, i]))
    new = np.clip(theta + step * phi, -1.0, 1.0)
    log_w = log_evidence + log_q  # eq. (22)
    log_w = log_w - _np_logsumexp(log_w)
    return new, log_w, grad_lik, phi


def _start_particles():
    # Spread out particles (not near the clip bounds) so that all kernel terms matter.
    rng = np.random.default_rng(11)
    return rng.uniform(-0.5, 0.5, (M, H, NU))


def _run(planner, theta, key, problem, prior=None):
    state = planner.init(jax.random.key(0))
    state = state._replace(particles=jnp.asarray(theta, jnp.float32))
    if prior is not None:
        means, log_w = prior
        state = state._replace(
            prior_means=jnp.asarray(means, jnp.float32),
            prior_log_weights=jnp.asarray(log_w, jnp.float32),
        )
    controls, new_state, info = jax.jit(planner.plan)(key, state, problem)
    return controls, new_state, info


def _planner(**kwargs):
    """SV-MPC with this file's shapes, sigma 0.3, temperature 0.4 and step 0.02."""
    settings = dict(
        horizon=H,
        action_dim=NU,
        num_particles=M,
        samples_per_particle=S,
        noise_std=0.3,
        step_size=0.02,
        temperature=0.4,
        prior="uniform",
    )
    settings.update(kwargs)
    return svmpc(**settings)


CASES = {
    "eu-rbf-uniform": dict(likelihood="eu", kernel="rbf", prior="uniform"),
    "eu-rbf-mixture-prior": dict(likelihood="eu", kernel="rbf", prior="mixture"),
    "eu-time-factorised": dict(
        likelihood="eu", kernel="time_factorised", prior="uniform"
    ),
    "eu-per-step": dict(likelihood="eu", kernel="per_step", prior="uniform"),
    "eu-kernel-sum": dict(
        likelihood="eu",
        kernel="rbf",
        prior="uniform",
        kernel_normalisation="kernel_sum",
    ),
    "plc-control-cost": dict(
        likelihood="plc", kernel="rbf", prior="uniform", control_cost=0.3
    ),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_one_iteration_with_several_particles_matches_numpy(case):
    cfg = CASES[case]
    sigma, temperature, step, num_elites = 0.3, 0.4, 0.02, 8
    planner = svmpc(
        horizon=H,
        action_dim=NU,
        num_particles=M,
        samples_per_particle=S,
        noise_std=sigma,
        step_size=step,
        temperature=temperature,
        num_elites=num_elites,
        **cfg,
    )
    problem, problem_np = _problem()
    theta = _start_particles()
    key = jax.random.key(5)
    prior = None
    ref_kwargs = {}
    if cfg["prior"] == "mixture":
        rng = np.random.default_rng(2)
        means = theta + rng.normal(0.0, 0.2, theta.shape)
        log_w = np.log(np.array([0.1, 0.2, 0.3, 0.4]))
        prior = (means, log_w)
        ref_kwargs = dict(prior_means=means, prior_log_weights=log_w, prior_std=sigma)
    controls, state, info = _run(planner, theta, key, problem, prior)
    new, log_w, grad_lik, phi = np_svmpc_iteration(
        theta,
        _iteration_noise(key),
        problem_np,
        sigma=sigma,
        temperature=temperature,
        step=step,
        likelihood=cfg["likelihood"],
        num_elites=num_elites,
        control_cost=cfg.get("control_cost", 0.0),
        kernel=cfg["kernel"],
        normalisation=cfg.get("kernel_normalisation", "mean"),
        **ref_kwargs,
    )
    # The step moves every particle by a visible amount, and differently: a test of
    # particles that barely move, or move alike, would not see a mixed-up gradient.
    moves = np.abs(new - theta).reshape(M, -1).max(axis=1)
    assert np.all(moves > 1e-3), moves
    assert np.ptp(phi.reshape(M, -1), axis=0).max() > 0.1
    # float32 against float64: sums of 16 weighted samples, |phi| ~ 10: 2e-5 absolute
    # on the particles (a step of 0.02) and 1e-4 on the log-weights.
    np.testing.assert_allclose(np.asarray(state.particles), new, atol=2e-5, rtol=0)
    np.testing.assert_allclose(np.asarray(state.log_weights), log_w, atol=1e-4)
    best = int(np.argmax(log_w))
    np.testing.assert_allclose(np.asarray(controls), new[best], atol=2e-5)
    np.testing.assert_allclose(info.component_weights, np.exp(log_w), atol=1e-4)


def test_particles_only_see_their_own_samples():
    """Swapping which samples belong to which particle changes the update."""
    sigma, temperature, step = 0.3, 0.4, 0.02
    problem, problem_np = _problem()
    theta = _start_particles()
    key = jax.random.key(5)
    noise = _iteration_noise(key)
    planner = _planner()
    _, state, _ = _run(planner, theta, key, problem)
    # The reference with the noise blocks of the particles rotated by one: a planner
    # that gave each particle its neighbour's samples would match this instead.
    rotated = np.roll(noise.reshape(M, S, H, NU), 1, axis=0).reshape(noise.shape)
    wrong, _, _, _ = np_svmpc_iteration(
        theta,
        rotated,
        problem_np,
        sigma=sigma,
        temperature=temperature,
        step=step,
    )
    right, _, _, _ = np_svmpc_iteration(
        theta, noise, problem_np, sigma=sigma, temperature=temperature, step=step
    )
    assert np.abs(wrong - right).max() > 1e-3
    np.testing.assert_allclose(np.asarray(state.particles), right, atol=2e-5)


def test_two_iterations_chain_the_reference():
    """Two SVGD iterations equal the reference applied twice with the derived keys."""
    sigma, temperature, step = 0.3, 0.4, 0.02
    problem, problem_np = _problem()
    theta = _start_particles()
    key = jax.random.key(9)
    planner = _planner(num_iterations=2)
    _, state, _ = _run(planner, theta, key, problem)
    key_next, _ = jax.random.split(key)
    first, _, _, _ = np_svmpc_iteration(
        theta,
        _iteration_noise(key),
        problem_np,
        sigma=sigma,
        temperature=temperature,
        step=step,
    )
    second, log_w, _, _ = np_svmpc_iteration(
        first,
        _iteration_noise(key_next),
        problem_np,
        sigma=sigma,
        temperature=temperature,
        step=step,
    )
    np.testing.assert_allclose(np.asarray(state.particles), second, atol=5e-5)
    np.testing.assert_allclose(np.asarray(state.log_weights), log_w, atol=2e-4)


@pytest.mark.parametrize("name", ["sgd", "adam"])
def test_optax_optimiser_step_matches_numpy(name):
    """The optimiser is applied to -phi: SGD is the plain step, Adam's first step is
    ``lr * phi / (|phi| + eps)`` (bias-corrected moments of one gradient)."""
    import optax

    sigma, temperature, lr = 0.3, 0.4, 0.02
    optimizer = optax.sgd(lr) if name == "sgd" else optax.adam(lr)
    planner = _planner(optimizer=optimizer)
    problem, problem_np = _problem()
    theta = _start_particles()
    key = jax.random.key(5)
    state = planner.init(jax.random.key(0))
    state = state._replace(
        particles=jnp.asarray(theta, jnp.float32),
        opt_state=optimizer.init(jnp.asarray(theta, jnp.float32)),
    )
    _, new_state, _ = jax.jit(planner.plan)(key, state, problem)
    _, _, _, phi = np_svmpc_iteration(
        theta,
        _iteration_noise(key),
        problem_np,
        sigma=sigma,
        temperature=temperature,
        step=lr,
    )
    if name == "sgd":
        expected = np.clip(theta + lr * phi, -1.0, 1.0)
    else:
        expected = np.clip(theta + lr * phi / (np.abs(phi) + 1e-8), -1.0, 1.0)
    np.testing.assert_allclose(np.asarray(new_state.particles), expected, atol=2e-5)
