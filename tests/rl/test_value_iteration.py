"""Fitted soft value iteration: the backup against a direct computation, its limits and
closed form, the fit's properties on planar_nav, the SMC value's shape and sign."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vimpc.planners.smc import check_value
from vimpc.rl import value_iteration as vi
from vimpc.tasks import make_task

GAMMA, HOLD = 0.99, 3


@pytest.fixture(scope="module")
def task():
    # No noise: the reference below is the deterministic double integrator.
    return make_task("planar_nav", noise_var=0.0, collision_cost=2000.0)


def _reference_q(task, state, actions, cost_to_go):
    """Q_m by a NumPy loop over actions and held steps (eq. 92 + collision cost)."""
    goal = np.asarray(task.goal)
    obstacles = np.asarray(task.obstacles)
    out = []
    for action in np.asarray(actions, np.float64):
        p, v = np.array(state[:2], np.float64), np.array(state[2:], np.float64)
        total, weight = 0.0, 1.0
        for _ in range(HOLD):
            inside = np.any(np.all(np.abs(p - obstacles[:, :2]) <= obstacles[:, 2:], 1))
            accel = task.max_accel * action
            cost = 0.5 * np.sum((p - goal) ** 2) + 0.25 * v @ v + 0.2 * accel @ accel
            total += weight * (cost + 2000.0 * inside)
            if not inside:  # a crash freezes the state
                p, v = p + task.dt * v, v + task.dt * accel
            weight *= GAMMA
        out.append(total + weight * cost_to_go(np.concatenate([p, v])))
    return np.asarray(out)


def _backup(task, state, actions, cost_to_go, soft_temperature):
    return float(
        vi.soft_backup(
            jax.random.key(0),
            cost_to_go,
            task,
            jnp.asarray(state, jnp.float32),
            jnp.asarray(actions, jnp.float32),
            discount=GAMMA,
            hold=HOLD,
            soft_temperature=soft_temperature,
        )
    )


def _quadratic(state):
    return (
        3.0 * jnp.sum(state**2)
        if isinstance(state, jax.Array)
        else 3.0 * np.sum(state**2)
    )


@pytest.mark.parametrize("state", [(-9.0, -9.0, 2.0, -1.0), (-7.2, -6.0, 30.0, 0.0)])
def test_soft_backup_is_the_direct_computation(task, state):
    # The second state runs into the obstacle at (-6, -6) within the held steps.
    actions = np.array([[0.0, 0.0], [0.3, -0.2], [-1.0, 1.0], [0.05, 0.5]])
    q = _reference_q(task, state, actions, _quadratic)
    beta = 50.0
    expected = -beta * (np.log(np.mean(np.exp(-(q - q.min()) / beta)))) + q.min()
    got = _backup(task, state, actions, _quadratic, beta)
    # float32 sums of costs of ~1e3: relative 1e-5.
    np.testing.assert_allclose(got, expected, rtol=1e-5)


def test_the_limits_of_the_soft_minimum(task):
    # beta -> 0: the hard minimum over the actions; beta -> infinity: their mean (at
    # beta = 1e6 the soft minimum is the mean less var / (2 beta), about 1e-4 of it,
    # and float32's logsumexp is good to about 1e-7 / (q / beta) relative: 1e-3).
    state = (-9.0, -9.0, 2.0, -1.0)
    actions = np.array([[0.0, 0.0], [0.3, -0.2], [-1.0, 1.0], [0.05, 0.5]])
    q = _reference_q(task, state, actions, _quadratic)
    np.testing.assert_allclose(
        _backup(task, state, actions, _quadratic, 1e-3), q.min(), rtol=1e-5
    )
    np.testing.assert_allclose(
        _backup(task, state, actions, _quadratic, 1e6), q.mean(), rtol=1e-3
    )


def test_a_crashed_state_is_the_geometric_sum(task):
    # In an obstacle the state is frozen: holding 0 costs c0 = 0.5 d^2 + 2000 per
    # step, and J* = c0 / (1 - gamma) is the backup's fixed point.
    state = np.array([-6.0, -6.0, 0.0, 0.0], np.float32)
    c0 = 0.5 * np.sum((state[:2] - np.asarray(task.goal)) ** 2) + 2000.0
    fixed = c0 / (1.0 - GAMMA)
    got = _backup(task, state, np.zeros((1, 2)), lambda s: jnp.float32(fixed), 1.0)
    np.testing.assert_allclose(got, fixed, rtol=1e-5)


def test_sampled_actions(key):
    actions = vi.sample_actions(key, 16, 2, 0.02)
    assert actions.shape == (16, 2)
    np.testing.assert_array_equal(actions[0], 0.0)
    assert bool(jnp.all(jnp.abs(actions) <= 1.0))
    np.testing.assert_array_equal(actions, vi.sample_actions(key, 16, 2, 0.02))
    # Log-uniform spreads in [0.02, 1]: both tiny and large actions appear.
    norms = np.linalg.norm(
        np.asarray(vi.sample_actions(key, 4000, 2, 0.02))[1:], axis=1
    )
    assert norms.min() < 0.01 and norms.max() > 1.0
    # uniform=True: the box's uniform prior, variance 1/3 per coordinate (4000
    # draws: standard error of the variance about 0.003, 5 sigma 0.015).
    uniform = np.asarray(vi.sample_actions(key, 4000, 2, 0.02, uniform=True))
    assert np.all(np.abs(uniform) <= 1.0) and np.any(uniform[0] != 0.0)
    np.testing.assert_allclose(uniform.var(axis=0), 1.0 / 3.0, atol=0.015)


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("discount", 1.0, "discount must be in"),
        ("hold", 0, "hold must be >= 1"),
        ("soft_temperature", 0.0, "soft_temperature must be > 0"),
    ],
)
def test_bad_settings_are_named(field, value, message):
    with pytest.raises(ValueError, match=message):
        vi.ValueIterationConfig(**{field: value})


def _sampler(key, num):
    key_pos, key_vel = jax.random.split(key)
    position = jax.random.uniform(key_pos, (num, 2), minval=-12.0, maxval=12.0)
    velocity = jax.random.uniform(key_vel, (num, 2), minval=-3.0, maxval=3.0)
    return jnp.concatenate([position, velocity], axis=-1)


@pytest.fixture(scope="module")
def fitted(task):
    # A short fit: enough to separate obstacles from free space and goal from start
    # (the full fit of smcp-planar-value is 40 000 steps of a 3 x 256 network).
    config = vi.ValueIterationConfig(
        steps=600, batch_size=256, width=64, depth=2, sync_every=100, hold=HOLD
    )
    return vi.fit(
        jax.random.key(0),
        task,
        _sampler,
        config=config,
        state_scale=(10.0, 10.0, 10.0, 10.0),
        flag_fn=lambda s: task.in_collision(s[:2]),
    )


def test_the_fit_learns_the_obstacles_and_the_goal(task, fitted):
    net, history = fitted
    assert len(history["loss"]) >= 2 and all(math.isfinite(x) for x in history["loss"])
    values = vi.grid_values(
        net,
        [
            (-6.0, -6.0, 0.0, 0.0),  # in an obstacle, 21 m from the goal
            (-6.0, 6.0, 0.0, 0.0),  # in one 15 m away
            (-9.0, -9.0, 0.0, 0.0),  # the start, 25 m away, free
            (-4.0, 8.0, 0.0, 0.0),  # free, 13 m away
            (9.0, 9.0, 0.0, 0.0),  # the goal
        ],
    )
    obstacle_far, obstacle_near, start, free_near, goal = values
    # Frozen in an obstacle costs 2000 per step for ever; free states move on.
    assert obstacle_far > 3.0 * start and obstacle_near > 3.0 * free_near
    assert goal < free_near < start
    assert np.all(values >= -1.0)  # J >= 0 up to the fit's error near 0


def test_smc_value_is_minus_cost_over_temperature(task, fitted):
    net, _ = fitted
    states = jnp.asarray([[-9.0, -9.0, 0.0, 0.0], [9.0, 9.0, 1.0, 0.0]])
    value = vi.smc_value(net, 4.0)
    check_value(value, states)  # shape [N]
    np.testing.assert_allclose(
        value.value(states), -vi.grid_values(net, states) / 4.0, rtol=1e-6
    )
    with pytest.raises(ValueError, match="temperature must be > 0"):
        vi.smc_value(net, 0.0)


def test_save_and_load_round_trip(task, fitted, tmp_path):
    net, _ = fitted
    path = tmp_path / "j.eqx"
    vi.save(path, net)
    like = vi.init(
        state_dim=4,
        state_scale=(10.0, 10.0, 10.0, 10.0),
        config=vi.ValueIterationConfig(width=64, depth=2),
        flag_fn=net.flag_fn,
        key=jax.random.key(5),
    )
    loaded = vi.load(path, like)
    states = _sampler(jax.random.key(3), 8)
    np.testing.assert_array_equal(
        vi.grid_values(loaded, states), vi.grid_values(net, states)
    )
    assert not list(tmp_path.glob("*.tmp"))
