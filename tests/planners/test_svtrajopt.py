"""SV-TrajOpt (Lambert et al. 2020, alg. 2, app. H): closed forms, prior, chaining."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vimpc.planners.svtrajopt import smoothness_precision, svtrajopt

H, NU = 6, 2


class QuadProblem(eqx.Module):
    """Deterministic costs ``||U - target||^2``."""

    target: jax.Array

    def evaluate(self, key, controls):
        del key
        return jnp.sum((controls - self.target[None]) ** 2, axis=(1, 2))[:, None]


TARGET = jnp.linspace(-0.4, 0.4, H * NU).reshape(H, NU)


def test_precision_is_tridiagonal_and_positive_definite():
    Q = smoothness_precision(H, 0.5, 0.1)
    assert np.allclose(Q, Q.T)
    assert np.all(np.linalg.eigvalsh(Q) > 0)
    assert np.allclose(np.triu(Q, 2), 0) and np.allclose(np.tril(Q, -2), 0)


def test_prior_samples_have_the_prior_covariance():
    planner = svtrajopt(
        horizon=H, action_dim=1, num_particles=4000, prior_std=0.3, smoothness_std=0.5
    )
    samples = np.asarray(planner.init(jax.random.key(0)).particles)[..., 0]
    cov = np.cov(samples.T)
    want = np.linalg.inv(smoothness_precision(H, 0.3, 0.5))
    # 4000 samples: entries within ~4 standard errors (0.1 * max variance).
    np.testing.assert_allclose(cov, want, atol=0.1 * want.max())


def test_one_particle_step_is_minus_alpha_grad_cost_plus_prior():
    eps, temp = 0.01, 2.0
    planner = svtrajopt(
        horizon=H,
        action_dim=NU,
        num_particles=1,
        step_size=eps,
        temperature=temp,
        num_iterations=1,
        refine_iterations=0,
    )
    state = planner.init(jax.random.key(1))
    theta = np.asarray(state.particles[0], np.float64)
    _, new, _ = jax.jit(planner.plan)(jax.random.key(2), state, QuadProblem(TARGET))
    Q = smoothness_precision(H, 0.5, 0.1)
    grad = -2 * (theta - np.asarray(TARGET)) / temp - Q @ theta  # eq. (91) + prior
    np.testing.assert_allclose(
        new.particles[0], np.clip(theta + eps * grad, -1, 1), atol=1e-5
    )


def test_chained_plans_equal_one_longer_plan():
    kwargs = dict(
        horizon=H, action_dim=NU, num_particles=4, step_size=0.005, refine_iterations=3
    )
    problem = QuadProblem(TARGET)
    state0 = svtrajopt(**kwargs).init(jax.random.key(3))
    long = svtrajopt(num_iterations=4, **kwargs)
    short = svtrajopt(num_iterations=2, **kwargs)
    key = jax.random.key(4)
    c4, s4, _ = jax.jit(long.plan)(key, state0, problem)
    _, s2, _ = jax.jit(short.plan)(key, state0, problem)
    c22, s22, _ = jax.jit(short.plan)(key, s2, problem)
    np.testing.assert_allclose(s22.particles, s4.particles, atol=1e-6)
    np.testing.assert_allclose(c22, c4, atol=1e-6)


def test_tolerance_stops_svgd_early():
    kwargs = dict(
        horizon=H, action_dim=NU, num_particles=3, step_size=0.005, refine_iterations=0
    )
    problem, key = QuadProblem(TARGET), jax.random.key(5)
    state0 = svtrajopt(**kwargs).init(jax.random.key(6))
    _, stopped, _ = jax.jit(
        svtrajopt(num_iterations=50, tolerance=10.0, **kwargs).plan
    )(key, state0, problem)
    _, once, _ = jax.jit(svtrajopt(num_iterations=1, **kwargs).plan)(
        key, state0, problem
    )
    np.testing.assert_allclose(stopped.particles, once.particles, atol=1e-6)


def test_refinement_and_best_particle():
    planner = svtrajopt(
        horizon=H,
        action_dim=NU,
        num_particles=5,
        step_size=0.005,
        num_iterations=20,
        refine_iterations=30,
        refine_step_size=0.005,
        temperature=0.5,
    )
    problem = QuadProblem(TARGET)
    controls, state, info = jax.jit(planner.plan)(
        jax.random.key(7), planner.init(jax.random.key(8)), problem
    )
    # The refinement ascends the log posterior -cost / T - theta' Q theta / 2 (per
    # action dimension), concave here, with small steps: it rises for every
    # particle (the cost alone need not fall, the prior pulls towards 0).
    Q = smoothness_precision(H, 0.5, 0.1)

    def log_post(particles):
        theta = np.asarray(particles, np.float64)
        cost = np.sum((theta - np.asarray(TARGET)) ** 2, axis=(1, 2))
        prior = -0.5 * np.einsum("mhd,hk,mkd->m", theta, Q, theta)
        return -cost / 0.5 + prior

    np.testing.assert_allclose(
        np.asarray(info.costs),
        np.asarray(problem.evaluate(None, state.refined))[:, 0],
        rtol=1e-6,
    )
    assert np.all(log_post(state.refined) >= log_post(state.particles) - 1e-5)
    best = int(np.argmax(np.asarray(state.log_weights)))
    np.testing.assert_array_equal(controls, state.refined[best])
    assert info.component_weights.shape == (5,)
    posterior, log_w = planner.posterior(jax.random.key(0), state, 5)
    np.testing.assert_array_equal(posterior, state.refined)
    np.testing.assert_allclose(np.exp(np.asarray(log_w)).sum(), 1.0, rtol=1e-6)


@pytest.mark.parametrize(
    ("kwargs", "bad"),
    [
        ({"num_particles": 0}, "0"),
        ({"step_size": 0.0}, "0.0"),
        ({"kernel": "cosine"}, "'cosine'"),
    ],
)
def test_bad_settings_raise(kwargs, bad):
    with pytest.raises(ValueError, match=bad):
        svtrajopt(horizon=H, action_dim=NU, **kwargs)


@pytest.mark.slow
def test_fig5_two_routes_and_feasible_best(tmp_path):
    from vimpc.experiments.svtrajopt_fig5 import run_fig5

    row = run_fig5(quick=True, out_dir=tmp_path, seed=0)["rows"][0]
    assert row["routes"] >= 2
    assert row["best_collision_free"] and row["best_final_dist"] < 1.0


def test_init_mean_is_the_nominal_of_init_and_the_fill_of_init():
    # init_mean plays the role it has in svmpc and the distributions: the constant
    # control of init without a nominal, and what fill="init" appends. The shifted
    # tail is set, not sampled, so it is checked exactly.
    sv = svtrajopt(
        horizon=H, action_dim=NU, num_particles=3, init_mean=0.25, fill="init"
    )
    state = sv.init(jax.random.key(0))
    shifted = sv.shift(state, 2)
    np.testing.assert_array_equal(shifted.particles[:, -2:], 0.25)
    np.testing.assert_array_equal(shifted.refined[:, -2:], 0.25)
    np.testing.assert_array_equal(shifted.particles[:, :-2], state.particles[:, 2:])
    # The default 0 keeps the old zeros.
    zero = svtrajopt(horizon=H, action_dim=NU, num_particles=3, fill="init")
    np.testing.assert_array_equal(
        zero.shift(zero.init(jax.random.key(0)), 2).particles[:, -2:], 0.0
    )
    # The initial particles are N(init_mean, Q^-1): the same draw moved by 0.25
    # where neither is clipped (float32 addition: 1e-6).
    base = zero.init(jax.random.key(0)).particles
    moved = state.particles
    inside = (jnp.abs(base + 0.25) < 1.0) & (jnp.abs(base) < 1.0)
    np.testing.assert_allclose(
        np.where(inside, moved, 0.0), np.where(inside, base + 0.25, 0.0), atol=1e-6
    )
