"""Closed-form and limit tests of the VI-MPC planners (STYLE.md section 7)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vimpc.models.analytic import AnalyticModel
from vimpc.noise import normal as base_normal
from vimpc.planners import presets
from vimpc.rollout import ModelProblem

H, NU = 5, 2


def linear(key, x, u):
    del key
    return x + 0.1 * u


def quad_cost(x, u, nx):
    del x
    return jnp.sum((nx - 1.0) ** 2) + 0.01 * jnp.sum(u**2)


def problem():
    """The linear problem (built on call: no JAX array exists at import)."""
    return ModelProblem(
        model=AnalyticModel(linear),
        state=jnp.zeros(2, jnp.float32),
        cost_fn=quad_cost,
        action_dim=NU,
    )


def first_iteration_samples(key, mean, std, num):
    """The samples ``plan`` draws in its first iteration (the documented key path)."""
    _, key_iter = jax.random.split(key)
    key_sample, _, key_eval, _ = jax.random.split(key_iter, 4)
    noise = base_normal(key_sample, (num, H, NU), jnp.float32)
    controls = jnp.clip(mean[None] + std * noise, -1.0, 1.0)
    return controls, problem().evaluate(key_eval, controls)[:, 0]


def one_plan(planner, key):
    state = planner.init(jax.random.key(1))
    return jax.jit(planner.plan)(key, state, problem()), state


def test_mppi_one_sample_gives_that_sample(key):
    planner = presets.mppi(
        horizon=H, action_dim=NU, num_samples=1, num_iterations=1, init_std=0.5
    )
    (controls, _, _), state = one_plan(planner, key)
    sample, _ = first_iteration_samples(key, state.dist.mean, 0.5, 1)
    np.testing.assert_allclose(controls, sample[0], atol=1e-6)


def test_mppi_temperature_limits(key):
    n = 64
    hot = presets.mppi(
        horizon=H, action_dim=NU, num_samples=n, num_iterations=1, temperature=1e8
    )
    (controls, _, _), state = one_plan(hot, key)
    samples, costs = first_iteration_samples(key, state.dist.mean, 0.5, n)
    # lambda -> inf: the plain sample mean (float32 sums of 64 terms).
    np.testing.assert_allclose(controls, samples.mean(0), atol=1e-5)
    cold = presets.mppi(
        horizon=H, action_dim=NU, num_samples=n, num_iterations=1, temperature=1e-8
    )
    (controls, _, info), _ = one_plan(cold, key)
    # lambda -> 0: the best sample (predictive sampling).
    np.testing.assert_allclose(controls, samples[int(jnp.argmin(costs))], atol=1e-6)
    np.testing.assert_allclose(info.costs, costs, rtol=1e-5)


def test_cem_all_elites_gives_sample_moments(key):
    n = 32
    planner = presets.cem(
        horizon=H,
        action_dim=NU,
        num_samples=n,
        num_elites=n,
        smoothing=0.0,
        num_iterations=1,
        std_min=0.0,
    )
    (controls, new_state, _), state = one_plan(planner, key)
    samples, _ = first_iteration_samples(key, state.dist.mean, 0.5, n)
    np.testing.assert_allclose(controls, samples.mean(0), atol=1e-5)
    np.testing.assert_allclose(new_state.dist.std, samples.std(0), atol=1e-5)
    frozen = presets.cem(
        horizon=H, action_dim=NU, num_samples=n, smoothing=1.0, num_iterations=1
    )
    (_, frozen_state, _), state = one_plan(frozen, key)
    np.testing.assert_allclose(frozen_state.dist.mean, state.dist.mean)
    np.testing.assert_allclose(frozen_state.dist.std, state.dist.std)


def test_pets_equals_gmm1_and_one_component_mixture_equals_gaussian(key):
    kwargs = dict(
        horizon=H, action_dim=NU, num_samples=40, num_iterations=3, smoothing=0.1
    )
    gauss = presets.vimpc("CEM", "Gaussian", False, **kwargs)
    gmm1 = presets.vimpc("CEM", "GMM(M=1)", False, **kwargs)
    (cg, sg, ig), _ = one_plan(gauss, key)
    (cm, sm, im), _ = one_plan(gmm1, key)
    np.testing.assert_allclose(cg, cm, atol=1e-6)
    np.testing.assert_allclose(sg.dist.std, sm.dist.stds[0], atol=1e-6)
    np.testing.assert_allclose(ig.log_weights, im.log_weights, atol=1e-6)
    (cp, _, _), _ = one_plan(presets.pets(**kwargs), key)
    np.testing.assert_allclose(cp, cm, atol=1e-6)


def test_lqr_oracle(key):
    # A linear-quadratic tracking problem: p' = p + 0.1 u on each axis, cost
    # sum_t ||p_t - r_t||^2 + 0.01 ||u_t||^2 with the ramp r_t = 0.06 t, so that the
    # optimum needs a control of about 0.6 at every step (the time index rides in the
    # state). The optimum, a least-squares problem in U, is computed in closed form.
    a = np.tril(np.ones((H, H))) * 0.1  # p_t = A u for one axis
    ramp = 0.06 * np.arange(1, H + 1)
    hess = a.T @ a + 0.01 * np.eye(H)
    u_star = np.linalg.solve(hess, a.T @ ramp)
    u_star = np.stack([u_star, u_star], axis=1)

    def dynamics(key, x, u):
        del key
        return jnp.concatenate([x[:2] + 0.1 * u, x[2:] + 1.0])

    def cost(x, u, nx):
        del x
        return jnp.sum((nx[:2] - 0.06 * nx[2]) ** 2) + 0.01 * jnp.sum(u**2)

    problem = ModelProblem(
        model=AnalyticModel(dynamics),
        state=jnp.zeros(3, jnp.float32),
        cost_fn=cost,
        action_dim=NU,
    )
    planner = presets.mppi(
        horizon=H,
        action_dim=NU,
        num_samples=4000,
        num_iterations=20,
        temperature=0.01,
        init_std=0.3,
    )
    state = planner.init(jax.random.key(1))
    controls, _, _ = jax.jit(planner.plan)(key, state, problem)
    assert np.all(np.abs(u_star) <= 1.0)
    # Every step of the optimum is far from 0 (and from the start mean), so a planner
    # that leaves any step at its initial value fails the tolerance below.
    assert np.all(np.abs(u_star) > 0.35)
    # Tolerance: Monte-Carlo error of 4000 samples over 20 iterations (measured
    # max error 0.022-0.046 over keys 0-5); 0.08 is under a quarter of the smallest |u*|.
    np.testing.assert_allclose(controls, u_star, atol=0.08)


def test_nonfinite_costs(key):
    def broken_cost(x, u, nx):
        # NaN for every sequence whose first action has a positive x-component.
        return jnp.where(u[0] > 0, jnp.nan, quad_cost(x, u, nx))

    partly = ModelProblem(
        model=problem().model, state=problem().state, cost_fn=broken_cost, action_dim=NU
    )
    planner = presets.cem(horizon=H, action_dim=NU, num_samples=32, num_iterations=1)
    state = planner.init(jax.random.key(1))
    controls, _, info = jax.jit(planner.plan)(key, state, partly)
    w = np.exp(np.asarray(info.log_weights))
    assert np.all(np.isfinite(np.asarray(controls)))
    assert np.all(w[~np.isfinite(np.asarray(info.costs))] == 0.0)

    def all_nan(x, u, nx):
        return jnp.nan * jnp.sum(u)

    broken = ModelProblem(
        model=problem().model, state=problem().state, cost_fn=all_nan, action_dim=NU
    )
    controls, new_state, info = jax.jit(planner.plan)(key, state, broken)
    assert int(info.num_finite) == 0
    np.testing.assert_allclose(new_state.dist.mean, state.dist.mean)  # kept, not NaN
    assert np.all(np.isfinite(np.asarray(controls)))


def test_bad_shapes_and_settings():
    planner = presets.cem(horizon=H, action_dim=NU, num_samples=8)
    with pytest.raises(ValueError, match=r"shape \(3, 2\)"):
        planner.init(jax.random.key(0), jnp.zeros((3, 2)))
    with pytest.raises(ValueError, match=r"got shape \(4, 5\)"):
        problem().evaluate(jax.random.key(0), jnp.zeros((4, 5)))
    with pytest.raises(ValueError, match="unknown distribution"):
        presets.vimpc("CEM", "GMM(K=2)", horizon=H, action_dim=NU)
    with pytest.raises(ValueError, match="unknown optimality"):
        presets.vimpc("PI2", "Gaussian", horizon=H, action_dim=NU)
    with pytest.raises(ValueError, match="num_samples"):
        presets.mppi(horizon=H, action_dim=NU, num_samples=0)


def test_best_component_selection_executes_the_best_mean(key):
    planner = presets.vimpc(
        "CEM",
        "GMM(M=3)",
        False,
        horizon=H,
        action_dim=NU,
        num_samples=30,
        num_iterations=1,
        smoothing=1.0,
        selection="best",
    )
    state = planner.init(jax.random.key(1))
    controls, new_state, info = jax.jit(planner.plan)(key, state, problem())
    means = jnp.clip(state.dist.means, -1.0, 1.0)
    # The means were evaluated as samples 0..2 (smoothing = 1 keeps them unchanged).
    want = problem().evaluate(key, means)[:, 0]
    np.testing.assert_allclose(info.costs[:3], want, rtol=1e-5)
    np.testing.assert_allclose(controls, means[int(jnp.argmin(want))], atol=1e-6)
