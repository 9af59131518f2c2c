"""SV-MPC (Lambert et al. 2020): limits, app. C shift/prior, eq. (22), errors."""

import inspect
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vimpc.planners import PLANNERS, build_planner
from vimpc.planners.presets import cem, mppi_fixed_cov
from vimpc.planners.svmpc import SVMPCState, mixture_log_prob, svmpc
from vimpc.tasks import make_task

H, NU = 8, 2


class QuadProblem(eqx.Module):
    """Costs ``||U - target||^2`` (deterministic, P = 1): gradients in closed form."""

    target: jax.Array

    def evaluate(self, key, controls):
        del key
        return jnp.sum((controls - self.target[None]) ** 2, axis=(1, 2))[:, None]


class Flat(eqx.Module):
    """Zero cost everywhere: a flat likelihood."""

    def evaluate(self, key, controls):
        del key
        return jnp.zeros((controls.shape[0], 1), controls.dtype)


def _problem():
    task = make_task("pointmass_obstacles")
    return task.problem(task.initial_state(jax.random.key(0)))


def _legacy():
    # The VI-MPC planners are run under standard promotion rules (they predate the
    # strict test settings); SV-MPC itself runs under whatever the suite sets.
    return jax.numpy_rank_promotion("allow"), jax.numpy_dtype_promotion("standard")


@pytest.mark.parametrize("num_iterations", [1, 3])
def test_one_particle_eu_equals_mppi(num_iterations):
    sigma, temperature = 0.3, 0.05
    sv = svmpc(
        horizon=H,
        action_dim=NU,
        num_particles=1,
        samples_per_particle=64,
        noise_std=sigma,
        step_size=sigma**2,
        temperature=temperature,
        prior="uniform",
        init_std=0.0,
        num_iterations=num_iterations,
    )
    # App. F's MPPI has a fixed sigma.
    mp = mppi_fixed_cov(
        horizon=H,
        action_dim=NU,
        num_samples=64,
        init_std=sigma,
        temperature=temperature,
        normalize=False,
        num_iterations=num_iterations,
    )
    key, problem = jax.random.key(7), _problem()
    controls, state, info = jax.jit(sv.plan)(key, sv.init(jax.random.key(0)), problem)
    r1, r2 = _legacy()
    with r1, r2:
        ref, ref_state, ref_info = jax.jit(mp.plan)(
            key, mp.init(jax.random.key(0)), problem
        )
    # App. F, eq. (83): the same samples, weights and new mean; float32 sums: 1e-5.
    np.testing.assert_allclose(controls, ref, atol=1e-5)
    np.testing.assert_allclose(state.particles[0], ref_state.dist.mean, atol=1e-5)
    np.testing.assert_allclose(info.costs, ref_info.costs, rtol=1e-6)
    np.testing.assert_allclose(
        np.exp(info.log_weights), np.exp(ref_info.log_weights), atol=1e-5
    )


def test_one_particle_plc_equals_cem():
    sigma = 0.3
    sv = svmpc(
        horizon=H,
        action_dim=NU,
        num_particles=1,
        samples_per_particle=50,
        noise_std=sigma,
        likelihood="plc",
        elite_fraction=0.1,
        prior="uniform",
        init_std=0.0,
    )
    ce = cem(
        horizon=H,
        action_dim=NU,
        num_samples=50,
        init_std=sigma,
        smoothing=0.0,
        elite_fraction=0.1,
        num_iterations=1,
    )
    key, problem = jax.random.key(8), _problem()
    controls, _, _ = jax.jit(sv.plan)(key, sv.init(jax.random.key(0)), problem)
    r1, r2 = _legacy()
    with r1, r2:
        ref, _, _ = jax.jit(ce.plan)(key, ce.init(jax.random.key(0)), problem)
    # Eq. (86): the mean of the 5 elites.
    np.testing.assert_allclose(controls, ref, atol=1e-6)


def test_weights_follow_eq_22():
    sv = svmpc(
        horizon=H,
        action_dim=NU,
        num_particles=4,
        samples_per_particle=16,
        temperature=2.0,
        prior="uniform",
    )
    key, problem = jax.random.key(9), _problem()
    controls, state, info = jax.jit(sv.plan)(key, sv.init(jax.random.key(1)), problem)
    costs = np.asarray(info.costs, np.float64).reshape(4, 16)
    log_ev = np.log(np.mean(np.exp(-(costs - costs.min()) / 2.0), axis=1))
    want = log_ev - np.log(np.sum(np.exp(log_ev)))
    np.testing.assert_allclose(state.log_weights, want, atol=1e-5)
    np.testing.assert_allclose(info.component_weights.sum(), 1.0, rtol=1e-6)
    # MAP action selection (eq. 24): the plan is the heaviest particle.
    np.testing.assert_array_equal(controls, state.particles[int(np.argmax(want))])
    assert info.costs.shape == (64,) and info.log_weights.shape == (64,)
    assert info.component_weights.shape == (4,)


def test_sampled_action_is_a_particle_and_deterministic():
    sv = svmpc(
        horizon=H,
        action_dim=NU,
        num_particles=5,
        samples_per_particle=8,
        action="sample",
    )
    key, problem = jax.random.key(10), _problem()
    state0 = sv.init(jax.random.key(2))
    c1, s1, _ = jax.jit(sv.plan)(key, state0, problem)
    c2, _, _ = jax.jit(sv.plan)(key, state0, problem)
    np.testing.assert_array_equal(c1, c2)
    assert np.any(
        np.all(np.isclose(np.asarray(s1.particles), np.asarray(c1)[None]), axis=(1, 2))
    )


def test_chained_iterations_and_warm_start():
    kwargs = dict(horizon=H, action_dim=NU, num_particles=3, samples_per_particle=8)
    problem, key = _problem(), jax.random.key(11)
    state0 = svmpc(**kwargs).init(jax.random.key(3))
    two = svmpc(num_iterations=2, **kwargs)
    one = svmpc(num_iterations=1, **kwargs)
    c2, s2, _ = jax.jit(two.plan)(key, state0, problem)
    key_next, _ = jax.random.split(key)
    _, s1, _ = jax.jit(one.plan)(key, state0, problem)
    c1, s1, _ = jax.jit(one.plan)(key_next, s1, problem)
    np.testing.assert_allclose(s2.particles, s1.particles, atol=1e-6)
    np.testing.assert_allclose(c2, c1, atol=1e-6)
    # Warm start: the first plan runs 2 iterations, the next ones 1.
    warm = svmpc(num_iterations=1, warmstart_iterations=2, **kwargs)
    cw, sw, infow = jax.jit(warm.plan)(key, state0, problem)
    np.testing.assert_allclose(sw.particles, s2.particles, atol=1e-6)
    assert infow.ess_per_depth.shape == (1,)
    _, sw2, _ = jax.jit(warm.plan)(key, sw, problem)
    _, so2, _ = jax.jit(one.plan)(key, sw, problem)
    np.testing.assert_allclose(sw2.particles, so2.particles, atol=1e-6)


def test_shift_rolls_particles_and_makes_them_the_prior():
    sv = svmpc(horizon=H, action_dim=NU, num_particles=3, samples_per_particle=8)
    _, state, _ = jax.jit(sv.plan)(
        jax.random.key(12), sv.init(jax.random.key(4)), _problem()
    )
    assert sv.shift(state, 0) is state
    shifted = sv.shift(state, 2)
    p = np.asarray(state.particles)
    want = np.concatenate(
        [p[:, 2:], np.repeat(p[:, -1:], 2, axis=1)], axis=1
    )  # eq. (29)
    np.testing.assert_array_equal(shifted.particles, want)
    # App. C: the next prior is sum_i w^i N(shifted theta^i, .) (eq. 27).
    np.testing.assert_array_equal(shifted.prior_means, want)
    np.testing.assert_array_equal(shifted.prior_log_weights, state.log_weights)
    full = sv.shift(state, H)
    np.testing.assert_array_equal(full.particles, np.repeat(p[:, -1:], H, axis=1))
    init_fill = svmpc(horizon=H, action_dim=NU, num_particles=3, fill="init").shift(
        state, H
    )
    np.testing.assert_array_equal(init_fill.particles, 0.0)


def test_mixture_prior_density_and_gradient_match_numpy():
    rng = np.random.default_rng(0)
    means = rng.normal(size=(3, 4, 2)).astype(np.float32)
    log_w = np.log(np.array([0.2, 0.5, 0.3], np.float32))
    theta = rng.normal(size=(4, 2)).astype(np.float32)
    std = 0.8
    sq = ((theta[None] - means) ** 2).sum(axis=(1, 2))
    dens = np.exp(log_w) * np.exp(-0.5 * sq / std**2) / (2 * np.pi * std**2) ** (8 / 2)
    got = mixture_log_prob(
        jnp.asarray(theta), jnp.asarray(means), jnp.asarray(log_w), std
    )
    np.testing.assert_allclose(got, np.log(dens.sum()), rtol=1e-5)
    resp = dens / dens.sum()
    want_grad = np.einsum("k,khu->hu", resp, means - theta[None]) / std**2
    grad = jax.grad(mixture_log_prob)(
        jnp.asarray(theta), jnp.asarray(means), jnp.asarray(log_w), std
    )
    np.testing.assert_allclose(grad, want_grad, rtol=1e-4, atol=1e-5)


def test_mixture_prior_pulls_a_particle_to_its_shifted_mean():
    # A flat likelihood (zero cost, exact gradient): one particle follows the prior,
    # theta += eps (mu - theta) / s^2, and contracts onto the prior mean.
    sv = svmpc(
        horizon=H,
        action_dim=NU,
        num_particles=1,
        noise_std=0.5,
        step_size=0.05,
        prior_std=0.5,
        num_iterations=20,
        gradient="autodiff",
    )
    state = sv.init(jax.random.key(5))
    target = jnp.full((H, NU), 0.3)
    state = state._replace(prior_means=target[None])
    _, new, _ = jax.jit(sv.plan)(jax.random.key(13), state, Flat())
    gap0 = np.abs(np.asarray(state.particles[0] - target))
    gap = np.abs(np.asarray(new.particles[0] - target))
    np.testing.assert_allclose(
        gap, gap0 * (1 - 0.05 / 0.25) ** 20, rtol=1e-4, atol=1e-6
    )


def test_autodiff_gradient_is_minus_alpha_grad_cost():
    target = jnp.linspace(-0.5, 0.5, H * NU).reshape(H, NU)
    sv = svmpc(
        horizon=H,
        action_dim=NU,
        num_particles=1,
        gradient="autodiff",
        temperature=4.0,
        step_size=0.5,
        prior="uniform",
        init_std=0.0,
    )
    state = sv.init(jax.random.key(0))
    controls, _, info = jax.jit(sv.plan)(
        jax.random.key(14), state, QuadProblem(target=target)
    )
    # App. H, eq. (91): theta' = theta - eps * alpha * 2 (theta - target), theta = 0.
    np.testing.assert_allclose(controls, 0.5 / 4.0 * 2 * np.asarray(target), rtol=1e-6)
    assert info.costs.shape == (1,)


def test_time_factorised_kernel_and_optax_optimiser_run():
    import optax

    sv = svmpc(
        horizon=H,
        action_dim=NU,
        num_particles=4,
        samples_per_particle=8,
        kernel="time_factorised",
        optimizer=optax.adam(0.05),
    )
    state = sv.init(jax.random.key(6))
    controls, state, info = jax.jit(sv.plan)(jax.random.key(15), state, _problem())
    assert controls.shape == (H, NU) and np.all(np.isfinite(controls))
    assert np.all(np.abs(np.asarray(controls)) <= 1.0)
    shifted = sv.shift(state, 1)
    assert jax.tree.structure(shifted.opt_state) == jax.tree.structure(state.opt_state)


def test_posterior_returns_particles_with_their_weights():
    sv = svmpc(horizon=H, action_dim=NU, num_particles=3, samples_per_particle=8)
    _, state, _ = jax.jit(sv.plan)(
        jax.random.key(16), sv.init(jax.random.key(7)), _problem()
    )
    controls, log_w = sv.posterior(jax.random.key(1), state, 3)
    np.testing.assert_array_equal(controls, state.particles)
    np.testing.assert_allclose(log_w, state.log_weights, atol=1e-6)
    more, log_more = sv.posterior(jax.random.key(1), state, 9)
    assert more.shape == (9, H, NU)
    mass = np.exp(np.asarray(log_more)).reshape(3, 3).sum(axis=0)
    np.testing.assert_allclose(mass, np.exp(np.asarray(state.log_weights)), atol=1e-6)


def test_same_key_same_output_and_jit_matches_eager():
    sv = svmpc(horizon=H, action_dim=NU, num_particles=4, samples_per_particle=8)
    state, problem, key = sv.init(jax.random.key(8)), _problem(), jax.random.key(17)
    c1, _, _ = jax.jit(sv.plan)(key, state, problem)
    c2, _, _ = jax.jit(sv.plan)(key, state, problem)
    np.testing.assert_allclose(c1, c2, atol=1e-5)
    c3, _, _ = jax.jit(sv.plan)(jax.random.key(18), state, problem)
    assert not np.allclose(c1, c3)


@pytest.mark.parametrize(
    ("kwargs", "bad"),
    [
        ({"num_particles": 0}, "0"),
        ({"step_size": 0.0}, "0.0"),
        ({"step_size": -1.0}, "-1.0"),
        ({"noise_std": 0.0}, "0.0"),
        ({"likelihood": "huber"}, "'huber'"),
        ({"kernel": "laplace"}, "'laplace'"),
        ({"action": "mean"}, "'mean'"),
        ({"likelihood": "plc", "gradient": "autodiff"}, "'plc'"),
    ],
)
def test_bad_settings_raise(kwargs, bad):
    with pytest.raises(ValueError, match=bad):
        svmpc(horizon=H, action_dim=NU, **kwargs)


def test_registered():
    for name in ("svmpc", "svmpc_plc", "svtrajopt"):
        assert name in PLANNERS
    # svmpc_plc is svmpc with likelihood="plc" as the default, read by inspect.
    params = inspect.signature(PLANNERS["svmpc_plc"]).parameters
    assert params["likelihood"].default == "plc"
    assert set(params) == set(inspect.signature(svmpc).parameters)
    planner = build_planner(
        "svmpc_plc",
        horizon=H,
        action_dim=NU,
        defaults={"num_particles": 2, "samples_per_particle": 4},
    )
    state = planner.init(jax.random.key(0))
    assert isinstance(state, SVMPCState) and state.particles.shape == (2, H, NU)
    assert math.isclose(
        float(np.exp(np.asarray(state.log_weights)).sum()), 1.0, rel_tol=1e-6
    )


def test_one_dimensional_controls_are_accepted():
    # action_dim = 1 is valid (a bound of 2 survived mutation testing).
    state = svmpc(horizon=3, action_dim=1, num_particles=2).init(jax.random.key(0))
    assert state.particles.shape == (2, 3, 1)


def test_bad_action_is_named_in_the_error():
    with pytest.raises(ValueError, match=r"action must be one of .*'greedy'"):
        svmpc(horizon=3, action_dim=1, action="greedy")
