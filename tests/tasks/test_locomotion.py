"""MuJoCo locomotion: state layout, table-3 rewards, widened torques, oracle."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("gymnasium")

from vimpc.tasks import make_task  # noqa: E402
from vimpc.tasks.locomotion import phi_height, psi_angle  # noqa: E402

NAMES = ("halfcheetah", "ant", "hopper", "walker2d")


@pytest.mark.parametrize("name", NAMES)
def test_state_dim_and_widened_range(name, key):
    task = make_task(name)
    env = task.make_env()
    state = env.reset(key)
    assert state.shape == (task.state_dim,) and state.dtype == np.float32
    np.testing.assert_allclose(
        env.env.model.actuator_ctrlrange, [[-5.0, 5.0]] * task.action_dim
    )
    nxt = env.step(key, np.ones(task.action_dim, np.float32))
    assert nxt.shape == state.shape and np.all(np.isfinite(nxt))


def test_penalties_closed_form():
    np.testing.assert_allclose(phi_height(jnp.float32(1.2), 1.2), 1.0)
    np.testing.assert_allclose(
        phi_height(jnp.float32(2.2), 1.2), math.exp(-1.0), rtol=1e-6
    )
    np.testing.assert_allclose(psi_angle(jnp.float32(0.0)), 1.0)
    np.testing.assert_allclose(psi_angle(jnp.float32(math.pi / 2)), 0.0, atol=1e-7)


def test_rewards_from_state():
    cheetah = make_task("halfcheetah")
    s = jnp.zeros(17, jnp.float32)
    nxt = s.at[8].set(2.0)  # v_x = qvel[0]
    a = jnp.full((6,), 0.2, jnp.float32)  # torque 1.0 per joint
    np.testing.assert_allclose(cheetah.reward(s, a, nxt), 2.0 - 0.1 * 6.0, rtol=1e-6)
    flipped = nxt.at[1].set(math.pi)  # upside down: no velocity reward
    np.testing.assert_allclose(cheetah.reward(s, a, flipped), -0.6, rtol=1e-6)
    hopper = make_task("hopper")
    h = jnp.zeros(11, jnp.float32).at[0].set(1.2).at[5].set(1.5)
    np.testing.assert_allclose(hopper.reward(h, jnp.zeros(3), h), 1.5, rtol=1e-6)
    ant = make_task("ant")
    s_ant = jnp.zeros(27, jnp.float32).at[0].set(0.75).at[13].set(-1.0)
    np.testing.assert_allclose(
        ant.reward(s_ant, jnp.ones(8), s_ant), -1.0 - 1e-3 * 8 * 25.0, rtol=1e-6
    )
    np.testing.assert_allclose(cheetah.cost(s, a, nxt), -cheetah.reward(s, a, nxt))


def test_action_scale_option_and_no_jax_dynamics(key):
    task = make_task("halfcheetah", action_scale=1.0)
    assert not task.is_jax
    env = task.make_env()
    np.testing.assert_allclose(env.env.model.actuator_ctrlrange[:, 1], 1.0)
    with pytest.raises(ValueError, match="MuJoCo"):
        task.dynamics(key, jnp.zeros(17), jnp.zeros(6))


def test_oracle_model_matches_env(key):
    task = make_task("hopper")
    env = task.make_env()
    state = env.reset(key)
    action = np.array([0.5, -0.3, 0.8], np.float32)
    expected = env.step(key, action)
    model = task.oracle_model()
    out = jax.jit(lambda s, a: model.step(key, None, s, a))(
        jnp.asarray(state)[None].repeat(2, 0), jnp.asarray(action)[None].repeat(2, 0)
    )
    # Same simulator, same start (the dropped root x does not enter the dynamics).
    np.testing.assert_allclose(np.asarray(out)[0], expected, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.asarray(out)[1], expected, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("name", ["halfcheetah", "ant"])
def test_batched_simulator_matches_env_row_by_row(name, key):
    # mujoco.rollout over many different rows (several threads) gives, row by row,
    # the next state of the host env started from that row's state.
    from vimpc.models.mujoco import simulate_batch

    task = make_task(name)
    env = task.make_env()
    rng = np.random.default_rng(0)
    states, actions, expected = [], [], []
    state = env.reset(key)
    for _ in range(6):
        action = rng.uniform(-1, 1, task.action_dim).astype(np.float32)
        nxt = env.step(key, action)
        states.append(state)
        actions.append(action)
        expected.append(nxt)
        state = nxt
    for threads in (1, 3):
        out = simulate_batch(
            task.env_id,
            task.action_scale,
            task.qpos_drop,
            np.stack(states),
            np.stack(actions),
            num_threads=threads,
        )
        assert out.shape == (6, task.state_dim) and out.dtype == np.float32
        np.testing.assert_allclose(out, np.stack(expected), rtol=1e-4, atol=1e-4)


def test_batched_simulator_bad_shapes():
    from vimpc.models.mujoco import simulate_batch

    task = make_task("hopper")
    with pytest.raises(ValueError, match=r"states must have shape \[R, 11\]"):
        simulate_batch(task.env_id, 5.0, 1, np.zeros((2, 12)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"actions must have shape \[2, 3\]"):
        simulate_batch(task.env_id, 5.0, 1, np.zeros((2, 11)), np.zeros((2, 4)))
    assert simulate_batch(
        task.env_id, 5.0, 1, np.zeros((0, 11)), np.zeros((0, 3))
    ).shape == (0, 11)
