"""stochastic_halfcheetah: eq. (96), table 2's parameters and the control noise."""

import dataclasses
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("gymnasium")

from vimpc.models.analytic import AnalyticModel  # noqa: E402
from vimpc.models.noise import ControlNoise, noisy_controls  # noqa: E402
from vimpc.tasks import make_task  # noqa: E402


@pytest.fixture(scope="module")
def task():
    return make_task("stochastic_halfcheetah")


def test_table2_parameters(task):
    assert (task.episode_length, task.horizon, task.action_dim) == (300, 30, 6)
    env = task.make_env()
    # dt = 0.05 s: 5 physics steps of 0.01 s; torques in [-1, 1].
    np.testing.assert_allclose(env.model.opt.timestep * env.frame_skip, 0.05)
    np.testing.assert_allclose(env.model.actuator_ctrlrange, [[-1.0, 1.0]] * 6)
    np.testing.assert_allclose(task.control_noise_std**2, 0.25)


def test_cost_is_eq96(task):
    state = jnp.zeros(17, jnp.float32)
    u = jnp.asarray([0.5, -0.2, 0.1, 0.0, 0.3, -1.0], jnp.float32)
    forward = state.at[8].set(2.0)  # v = qvel[0], body angle 0
    expected = 0.1 * float(u @ u) - 2.0
    np.testing.assert_allclose(task.cost(state, u, forward), expected, rtol=1e-6)
    # Facing backwards (cos beta < 0): the velocity does not count.
    flipped = forward.at[1].set(math.pi * 0.75)
    np.testing.assert_allclose(
        task.cost(state, u, flipped), 0.1 * float(u @ u), rtol=1e-6
    )
    # u beyond [-1, 1] is clipped first, as the simulator clips it.
    np.testing.assert_allclose(
        task.cost(state, jnp.full((6,), 3.0), state), 0.1 * 6.0, rtol=1e-6
    )


def test_env_applies_the_noisy_control(task, key):
    env = task.make_env()
    plain = dataclasses.replace(task, control_noise_std=0.0).make_env()
    state = env.reset(key)
    np.testing.assert_array_equal(state, plain.reset(key))
    action = np.full(6, 0.3, np.float32)
    key_noise, key_env = jax.random.split(key)
    noisy = np.asarray(noisy_controls(key_noise, jnp.asarray(action), 0.5))
    assert np.abs(noisy - action).max() > 1e-3
    np.testing.assert_allclose(
        env.step(key, action), plain.step(key_env, noisy), atol=1e-6
    )


def test_control_noise_model_has_the_stated_spread(key):
    # Around x' = x + u from u = 0: the next states are the noise itself, so their
    # std is sigma (0.1, where clipping at +-1 is 10 sigma away); 20000 rows give
    # an MC error of about 0.1 / sqrt(2 * 20000) = 5e-4.
    model = ControlNoise(AnalyticModel(lambda k, s, a: s + a), 0.1)
    rows = jnp.zeros((20000, 2))
    out = model.step(key, None, rows, rows)
    np.testing.assert_allclose(np.asarray(out).std(), 0.1, rtol=0.02)
    np.testing.assert_allclose(np.asarray(out).mean(), 0.0, atol=3e-3)
    quiet = ControlNoise(AnalyticModel(lambda k, s, a: s + a), 0.0)
    np.testing.assert_array_equal(
        np.asarray(quiet.step(key, None, rows[:3], jnp.full((3, 2), 2.0))), 1.0
    )
    with pytest.raises(ValueError, match="noise_std must be >= 0"):
        ControlNoise(AnalyticModel(lambda k, s, a: s), -1.0)


def test_without_noise_two_evaluations_are_identical(task, key):
    quiet = dataclasses.replace(task, control_noise_std=0.0)
    problem = quiet.problem(quiet.initial_state(key))
    controls = jax.random.uniform(key, (4, 3, 6), jnp.float32, -1.0, 1.0)
    evaluate = eqx.filter_jit(problem.evaluate)
    first = evaluate(jax.random.key(1), controls)
    np.testing.assert_array_equal(
        np.asarray(first), np.asarray(evaluate(jax.random.key(2), controls))
    )
    # With the task's noise the same batch is evaluated under other noise.
    noisy = task.problem(quiet.initial_state(key))
    costs = eqx.filter_jit(noisy.evaluate)(jax.random.key(1), controls)
    assert not np.allclose(np.asarray(costs), np.asarray(first))


def test_bad_noise_is_refused():
    with pytest.raises(ValueError, match="control_noise_std must be >= 0"):
        make_task("stochastic_halfcheetah", control_noise_std=-0.1)
