"""The whole-horizon hook (``simulate``) against the per-step path, without MuJoCo:
the same states, costs and noise from the same keys, the wrappers' forwarding,
jit and vmap."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from vimpc.models.analytic import AnalyticModel
from vimpc.models.horizon import StepOnly, offers_simulate, simulate, step_through
from vimpc.models.noise import ControlNoise
from vimpc.rollout import ModelProblem
from vimpc.tasks.gym_env import _Absorbing

CALLS = {"simulate": 0, "step": 0}


def _dynamics(key, state, action):
    # Nonlinear and stochastic, so that keys and step order both matter.
    noise = 0.1 * jax.random.normal(key, state.shape, state.dtype)
    return jnp.tanh(state) + jnp.concatenate([action, action]) + noise


class Hooked(eqx.Module):
    """An analytic model that also offers the hook (counting traces)."""

    def init_rollout(self, key, num_rows):
        del key, num_rows
        return None

    init_step = init_rollout

    def step(self, key, rollout_state, states, actions):
        CALLS["step"] += 1
        keys = jax.random.split(key, states.shape[0])
        return jax.vmap(_dynamics)(keys, states, actions)

    def simulate(self, keys, rollout_state, states, actions):
        CALLS["simulate"] += 1
        return step_through(self, keys, rollout_state, states, actions)


def _cost(state, action, next_state):
    return jnp.sum(next_state**2) + 0.1 * jnp.sum(action**2) + state[0]


def _problem(model, state=None):
    state = jnp.asarray([0.3, -0.2, 0.1, 0.5]) if state is None else state
    return ModelProblem(model, state, _cost, terminal_fn=lambda s: s[1], action_dim=2)


def _controls(key, num=5, horizon=7):
    return jax.random.uniform(key, (num, horizon, 2), jnp.float32, -1.5, 1.5)


def _both(model, key):
    controls = _controls(jax.random.key(11))
    rollout = eqx.filter_jit(lambda p, k, c: p.rollout(k, c))
    hooked = rollout(_problem(model), key, controls)
    stepped = rollout(_problem(StepOnly(model)), key, controls)
    return hooked, stepped


def test_offers_simulate_follows_the_wrapped_model():
    assert offers_simulate(Hooked())
    assert not offers_simulate(StepOnly(Hooked()))
    assert not offers_simulate(AnalyticModel(_dynamics))
    assert offers_simulate(ControlNoise(Hooked(), 0.5))
    assert not offers_simulate(ControlNoise(AnalyticModel(_dynamics), 0.5))
    assert offers_simulate(_Absorbing(Hooked(), lambda s, a, n: n[0] > 1.0))
    assert not offers_simulate(_Absorbing(StepOnly(Hooked()), lambda s, a, n: False))


def test_the_rollout_uses_the_hook_and_equals_the_per_step_path(key):
    CALLS.update(simulate=0, step=0)
    (states, costs), (states_s, costs_s) = _both(Hooked(), key)
    assert CALLS["simulate"] == 1  # traced once, for the hooked problem only
    assert states.shape == (5, 1, 8, 4) and costs.shape == (5, 1)
    np.testing.assert_array_equal(np.asarray(states), np.asarray(states_s))
    np.testing.assert_array_equal(np.asarray(costs), np.asarray(costs_s))
    # Deterministic: the same key gives the same batch again, another key another.
    again, _ = _both(Hooked(), key)
    np.testing.assert_array_equal(np.asarray(again[1]), np.asarray(costs))
    other, _ = _both(Hooked(), jax.random.key(99))
    assert not np.allclose(np.asarray(other[1]), np.asarray(costs))


def test_control_noise_draws_the_same_noise_on_both_paths(key):
    # The wrapped model returns (part of) the noisy action it was given, so equal
    # states mean the same noise, step by step, as ControlNoise.step draws it.
    for model in (ControlNoise(Hooked(), 0.5), ControlNoise(Hooked(), 0.0)):
        (states, costs), (states_s, costs_s) = _both(model, key)
        np.testing.assert_array_equal(np.asarray(states), np.asarray(states_s))
        np.testing.assert_array_equal(np.asarray(costs), np.asarray(costs_s))
    keys = jax.random.split(key, 7)
    rows = jnp.zeros((5, 4))
    actions = _controls(jax.random.key(3))
    noisy = ControlNoise(Hooked(), 0.5)
    hooked = jax.jit(lambda k, a: simulate(noisy, k, None, rows, a))(keys, actions)
    stepped = jax.jit(lambda k, a: step_through(noisy, k, None, rows, a))(keys, actions)
    np.testing.assert_array_equal(np.asarray(hooked), np.asarray(stepped))


def test_absorbing_rows_stop_counting_as_step_by_step(key):
    model = _Absorbing(Hooked(), lambda s, a, n: n[0] > 1.2)
    controls = _controls(jax.random.key(5), num=8, horizon=9)
    state = jnp.asarray([0.3, -0.2, 0.1, 0.5, 1.0])
    rollout = eqx.filter_jit(lambda p, k, c: p.rollout(k, c))
    states, costs = rollout(_problem(model, state), key, controls)
    states_s, costs_s = rollout(_problem(StepOnly(model), state), key, controls)
    alive = np.asarray(states[:, 0, :, -1])
    assert 0.0 < alive.mean() < 1.0  # some rows end, some do not
    assert (np.diff(alive, axis=1) <= 0).all()  # once ended, ended
    np.testing.assert_array_equal(np.asarray(states), np.asarray(states_s))
    # The states are equal to the bit; the costs to float32 rounding, because in
    # the per-step scan XLA fuses this analytic step with the cost (a host
    # simulator's states are opaque to it, and its costs are equal: see
    # tests/models/test_mujoco_horizon.py).
    np.testing.assert_allclose(np.asarray(costs), np.asarray(costs_s), rtol=1e-6)


def test_vmap_over_start_states_equals_separate_rollouts(key):
    controls = _controls(jax.random.key(8))
    starts = jnp.asarray([[0.3, -0.2, 0.1, 0.5], [1.0, 0.0, -1.0, 0.2]])

    def costs_from(state):
        return _problem(Hooked(), state).evaluate(key, controls)

    batched = jax.jit(jax.vmap(costs_from))(starts)
    for i in range(2):
        np.testing.assert_allclose(
            np.asarray(batched[i]),
            np.asarray(jax.jit(costs_from)(starts[i])),
            rtol=1e-6,
        )


def test_rollouts_per_sample_rows_are_sequence_major(key):
    controls = _controls(jax.random.key(9), num=3, horizon=4)
    problem = ModelProblem(
        ControlNoise(Hooked(), 0.3),
        jnp.zeros(4),
        _cost,
        rollouts_per_sample=2,
        action_dim=2,
    )
    stepped = eqx.tree_at(lambda p: p.model, problem, StepOnly(problem.model))
    states, costs = eqx.filter_jit(problem.rollout)(key, controls)
    states_s, costs_s = eqx.filter_jit(stepped.rollout)(key, controls)
    assert states.shape == (3, 2, 5, 4) and costs.shape == (3, 2)
    np.testing.assert_array_equal(np.asarray(states), np.asarray(states_s))
    np.testing.assert_array_equal(np.asarray(costs), np.asarray(costs_s))


def test_an_empty_horizon_takes_the_per_step_path(key):
    # H = 0: no step to simulate; both paths return the start state and the
    # terminal cost alone.
    controls = jnp.zeros((3, 0, 2))
    states, costs = _problem(Hooked()).rollout(key, controls)
    states_s, costs_s = _problem(StepOnly(Hooked())).rollout(key, controls)
    assert states.shape == (3, 1, 1, 4)
    np.testing.assert_array_equal(np.asarray(states), np.asarray(states_s))
    np.testing.assert_array_equal(np.asarray(costs), np.asarray(costs_s))
    np.testing.assert_array_equal(np.asarray(costs), np.float32(-0.2))
