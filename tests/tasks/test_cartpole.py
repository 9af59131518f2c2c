"""Cart-pole swing-up: dynamics against a NumPy reference, reward limits, registry."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vimpc.tasks import make_task


def numpy_step(state, u, mc=1.0, mp=0.1, length=0.6, fmax=10.0, g=9.8, dt=0.05, sub=5):
    x, th, xd, thd = [float(v) for v in state]
    force = fmax * float(np.clip(u, -1, 1))
    half = 0.5 * length
    h = dt / sub
    for _ in range(sub):
        s, c = math.sin(th), math.cos(th)
        temp = (force + mp * half * thd**2 * s) / (mc + mp)
        thacc = (g * s - c * temp) / (half * (4.0 / 3.0 - mp * c**2 / (mc + mp)))
        xacc = temp - mp * half * thacc * c / (mc + mp)
        xd, thd = xd + h * xacc, thd + h * thacc
        x, th = x + h * xd, th + h * thd
    return np.array([x, th, xd, thd])


def test_dynamics_match_numpy_reference(key):
    task = make_task("cartpole_swingup")
    step = jax.jit(task.dynamics)
    state = np.array([0.1, 2.5, -0.3, 1.0], np.float32)
    for u in (-1.0, 0.3, 2.0):  # 2.0 is clipped to 1
        out = step(key, jnp.asarray(state), jnp.asarray([u], jnp.float32))
        # float32 against float64 over 5 sub-steps.
        np.testing.assert_allclose(out, numpy_step(state, u), rtol=1e-5, atol=1e-5)


def test_reward_limits_and_initial_state(key):
    task = make_task("cartpole_swingup")
    up = jnp.zeros(4, jnp.float32)
    down = jnp.asarray([0.0, math.pi, 0.0, 0.0], jnp.float32)
    zero = jnp.zeros(1, jnp.float32)
    np.testing.assert_allclose(task.reward(down, zero, up), 1.0, rtol=1e-6)
    np.testing.assert_allclose(task.reward(up, zero, down), math.exp(-4.0), rtol=1e-5)
    np.testing.assert_allclose(task.cost(up, jnp.ones(1), up), -(1.0 - 0.01), rtol=1e-6)
    s0 = task.initial_state(key)
    assert s0.shape == (4,) and s0.dtype == jnp.float32
    assert abs(float(s0[1]) - math.pi) < 0.1
    feats = task.model_features(s0)
    np.testing.assert_allclose(feats[1] ** 2 + feats[2] ** 2, 1.0, rtol=1e-6)
    assert bool(task.success(jnp.zeros((8, 4), jnp.float32)))
    assert not bool(task.success(jnp.tile(down[None], (8, 1))))


def test_hanging_rest_is_an_equilibrium(key):
    task = make_task("cartpole_swingup")
    down = jnp.asarray([0.0, math.pi, 0.0, 0.0], jnp.float32)
    out = task.dynamics(key, down, jnp.zeros(1, jnp.float32))
    np.testing.assert_allclose(out, down, atol=1e-5)


@pytest.mark.slow
def test_oracle_pets_swings_up(key):
    from vimpc.control import make_controller, run_episodes
    from vimpc.planners import build_planner
    from vimpc.tuning import tuned_settings

    task = make_task("cartpole_swingup", episode_length=150)
    planner = build_planner(
        "pets",
        horizon=task.horizon,
        action_dim=1,
        defaults=tuned_settings(task, "pets"),
    )
    result = run_episodes(key, make_controller(planner, task), num_episodes=2)
    assert bool(jnp.all(result.success))
