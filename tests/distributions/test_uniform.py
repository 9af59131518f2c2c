"""Uniform box distribution and random shooting against NumPy references."""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vimpc.distributions import uniform
from vimpc.distributions.gaussian import GaussianParams
from vimpc.planners import presets

H, NU = 4, 3


def test_samples_are_the_normal_cdf_of_the_noise():
    dist = uniform(horizon=H, action_dim=NU)
    noise = np.asarray(jax.random.normal(jax.random.key(0), (4000, H, NU)), np.float64)
    params = dist.init(jax.random.key(1))
    out = np.asarray(
        dist.sample(jax.random.key(2), params, jnp.asarray(noise, jnp.float32))
    )
    # 2 Phi(z) - 1, written with math.erf element by element on a slice.
    ref = np.vectorize(lambda z: math.erf(z / math.sqrt(2.0)))(noise[:50])
    np.testing.assert_allclose(out[:50], ref, atol=1e-6)
    # Uniform on [-1, 1]: mean 0 and variance 1/3 (4000 x 12 draws: 5 standard errors).
    assert np.all(np.abs(out) <= 1.0)
    assert abs(out.mean()) < 5 * math.sqrt(1 / 3 / out.size)
    assert abs(out.var() - 1 / 3) < 0.01


def test_density_update_shift_and_weights():
    dist = uniform(horizon=H, action_dim=NU)
    nominal = jnp.arange(H * NU, dtype=jnp.float32).reshape(H, NU) / 20.0
    params = dist.init(jax.random.key(0), nominal)
    np.testing.assert_array_equal(params.mean, nominal)
    np.testing.assert_array_equal(params.std, np.ones((H, NU), np.float32))
    np.testing.assert_array_equal(dist.init(jax.random.key(0)).mean, np.zeros((H, NU)))
    controls = jax.random.uniform(
        jax.random.key(3), (5, H, NU), minval=-1.0, maxval=1.0
    )
    np.testing.assert_allclose(
        dist.log_prob(params, controls), np.full(5, -H * NU * math.log(2.0)), rtol=1e-6
    )
    log_w = jnp.log(jnp.array([0.1, 0.2, 0.4, 0.2, 0.1]))
    new = dist.update(params, controls, log_w)
    np.testing.assert_array_equal(new.mean, controls[2])
    np.testing.assert_array_equal(new.std, params.std)
    shifted = dist.shift(new, 1)
    expected = np.concatenate(
        [np.asarray(controls[2])[1:], np.asarray(controls[2])[-1:]]
    )
    np.testing.assert_array_equal(shifted.mean, expected)
    # The shift keeps the parameters' structure (a closed loop scans over them).
    assert jax.tree.structure(shifted) == jax.tree.structure(params)
    np.testing.assert_array_equal(shifted.std, params.std)
    np.testing.assert_array_equal(dist.component_weights(new), np.ones(1))
    np.testing.assert_array_equal(
        dist.component_means(new), np.asarray(controls[2])[None]
    )
    np.testing.assert_array_equal(dist.mean(jax.random.key(0), new), controls[2])
    assert dist.num_components == 1 and dist.horizon == H and dist.action_dim == NU


class Quad(eqx.Module):
    def evaluate(self, key, controls):
        del key
        return jnp.sum((controls - 0.3) ** 2, axis=(1, 2))[:, None]


def test_random_shooting_executes_the_best_sample():
    num = 64
    planner = presets.random_shooting(horizon=H, action_dim=NU, num_samples=num)
    key = jax.random.key(5)
    controls, state, info = jax.jit(planner.plan)(key, planner.init(None), Quad())
    _, key_iter = jax.random.split(key)
    noise = np.asarray(
        jax.random.normal(jax.random.split(key_iter, 4)[0], (num, H, NU))
    )
    samples = np.vectorize(lambda z: math.erf(z / math.sqrt(2.0)))(
        noise.astype(np.float64)
    )
    costs = np.sum((samples - 0.3) ** 2, axis=(1, 2))
    best = int(np.argmin(costs))
    np.testing.assert_allclose(controls, samples[best], atol=1e-6)
    np.testing.assert_allclose(info.costs, costs, rtol=1e-5)
    np.testing.assert_allclose(info.best_cost, costs[best], rtol=1e-5)
    assert isinstance(state.dist, GaussianParams)


@pytest.mark.parametrize("horizon, action_dim", [(0, 2), (3, 0)])
def test_bad_shape_arguments(horizon, action_dim):
    with pytest.raises(ValueError, match="horizon and action_dim must be >= 1"):
        uniform(horizon=horizon, action_dim=action_dim)


def test_one_step_one_dimension_is_a_valid_shape():
    dist = uniform(horizon=1, action_dim=1)
    params = dist.init(jax.random.key(0))
    noise = jax.random.normal(jax.random.key(1), (5, 1, 1))
    samples = dist.sample(jax.random.key(2), params, noise)
    assert samples.shape == (5, 1, 1)
    assert np.all(np.abs(np.asarray(samples)) <= 1.0)
