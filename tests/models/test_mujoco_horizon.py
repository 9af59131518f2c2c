"""The native MuJoCo backends' whole-horizon hook: one host call and one
``mujoco.rollout`` call per planner rollout, the same simulation as a plain float64
``mj_step`` loop, the per-step path's results (to the bit for one step, to float32
rounding over many), determinism, shapes, no gradient, vmap, and the control noise
of ``stochastic_halfcheetah`` kept exactly."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")
from mujoco import rollout as mj_rollout  # noqa: E402

from vimpc.models import mujoco as backend  # noqa: E402
from vimpc.models.horizon import (  # noqa: E402
    StepOnly,
    offers_simulate,
    simulate,
    step_through,
)
from vimpc.models.noise import noisy_controls  # noqa: E402
from vimpc.tasks import make_task  # noqa: E402


@pytest.fixture(scope="module")
def arm():
    return make_task("arm7_reach")


def _per_step(problem):
    return eqx.tree_at(lambda p: p.model, problem, StepOnly(problem.model))


def _rollout(problem, key, controls):
    return eqx.filter_jit(lambda p, k, c: p.rollout(k, c))(problem, key, controls)


def _controls(seed, shape):
    return jnp.asarray(np.random.default_rng(seed).uniform(-1, 1, shape), jnp.float32)


def _plain_loop(task, state, controls):
    # One row, all steps in one mj_step loop: float64 state and the solver's warm
    # start carried over, zeroed only at the start (as the hook's one call does).
    model = backend.load_mjcf(task.model_path)
    data = mujoco.MjData(model)
    data.qpos[:], data.qvel[:] = state[:7], state[7:]
    data.qacc_warmstart[:] = 0.0
    out = []
    for u in controls:
        data.ctrl[:] = backend.mjcf_controls(model, u)
        for _ in range(task.frame_skip):
            mujoco.mj_step(model, data)
        out.append(np.concatenate([data.qpos, data.qvel]))
    return np.stack(out)


def test_the_native_models_offer_the_hook(arm):
    assert offers_simulate(arm.oracle_model())
    assert offers_simulate(make_task("halfcheetah").oracle_model())
    assert offers_simulate(make_task("stochastic_halfcheetah").oracle_model())
    assert offers_simulate(
        make_task("gym:InvertedPendulum-v5", state="qpos_qvel")
        .problem(jnp.zeros(4))
        .model
    )


def test_one_host_call_and_one_mujoco_rollout_call_per_evaluation(arm, monkeypatch):
    calls = []

    def counting(*args, **kwargs):
        calls.append(kwargs["nstep"])
        return original(*args, **kwargs)

    original = mj_rollout.rollout
    monkeypatch.setattr(mj_rollout, "rollout", counting)
    problem = arm.problem(arm.initial_state(None))
    controls = _controls(0, (5, 12, 7))
    evaluate = eqx.filter_jit(lambda p, k, c: p.evaluate(k, c))
    evaluate(problem, jax.random.key(0), controls).block_until_ready()
    assert calls == [12 * arm.frame_skip]
    calls.clear()
    evaluate(_per_step(problem), jax.random.key(0), controls).block_until_ready()
    assert calls == [arm.frame_skip] * 12


def test_the_hook_is_a_plain_mj_step_loop(arm, key):
    state0 = np.asarray(arm.initial_state(key))
    controls = _controls(1, (3, 20, 7))
    states, costs = _rollout(arm.problem(jnp.asarray(state0)), key, controls)
    assert states.shape == (3, 1, 21, 14) and costs.shape == (3, 1)
    for row in range(3):
        expected = _plain_loop(arm, state0, np.asarray(controls[row]))
        np.testing.assert_array_equal(
            np.asarray(states[row, 0, 1:]), expected.astype(np.float32)
        )


def test_one_step_is_the_per_step_path_to_the_bit(arm, key):
    problem = arm.problem(arm.initial_state(key))
    controls = _controls(2, (6, 1, 7))
    states, costs = _rollout(problem, key, controls)
    states_s, costs_s = _rollout(_per_step(problem), key, controls)
    np.testing.assert_array_equal(np.asarray(states), np.asarray(states_s))
    np.testing.assert_array_equal(np.asarray(costs), np.asarray(costs_s))
    batch = np.repeat(np.asarray(problem.state)[None], 6, 0)
    np.testing.assert_array_equal(
        backend.simulate_mjcf_horizon(
            arm.model_path, arm.frame_skip, batch, np.asarray(controls)
        )[:, 0],
        backend.simulate_mjcf(
            arm.model_path, arm.frame_skip, batch, np.asarray(controls[:, 0])
        ),
    )


def test_many_steps_equal_the_per_step_path_to_float32_rounding(arm, key):
    # The per-step path starts each control step from the float32 state with a
    # zero warm start; the hook runs on in float64. On the arm (64 steps, random
    # controls, contacts included) that is below 1e-5 in the states.
    problem = arm.problem(arm.initial_state(key))
    controls = _controls(3, (8, 64, 7))
    states, costs = _rollout(problem, key, controls)
    states_s, costs_s = _rollout(_per_step(problem), key, controls)
    np.testing.assert_allclose(np.asarray(states), np.asarray(states_s), atol=1e-5)
    np.testing.assert_allclose(np.asarray(costs), np.asarray(costs_s), rtol=1e-5)


def test_two_evaluations_and_thread_counts_give_identical_results(arm):
    problem = arm.problem(arm.initial_state(None))
    controls = _controls(4, (6, 10, 7))
    evaluate = eqx.filter_jit(lambda p, k, c: p.evaluate(k, c))
    first = evaluate(problem, jax.random.key(1), controls)
    second = evaluate(problem, jax.random.key(2), controls)
    np.testing.assert_array_equal(np.asarray(first), np.asarray(second))
    batch = np.repeat(np.asarray(problem.state)[None], 6, 0)
    one, three = (
        backend.simulate_mjcf_horizon(
            arm.model_path, arm.frame_skip, batch, np.asarray(controls), num_threads=n
        )
        for n in (1, 3)
    )
    np.testing.assert_array_equal(one, three)
    assert one.shape == (6, 10, 14) and one.dtype == np.float32


def test_horizon_batch_shapes_are_checked(arm):
    path = arm.model_path
    with pytest.raises(ValueError, match=r"actions must have shape \[2, H, 7\]"):
        backend.simulate_mjcf_horizon(path, 1, np.zeros((2, 14)), np.zeros((2, 7)))
    with pytest.raises(ValueError, match=r"actuators\), got \(2, 3, 6\)"):
        backend.simulate_mjcf_horizon(path, 1, np.zeros((2, 14)), np.zeros((2, 3, 6)))
    with pytest.raises(ValueError, match=r"states must have shape \[R, 14\]"):
        backend.simulate_mjcf_horizon(path, 1, np.zeros((2, 13)), np.zeros((2, 3, 7)))
    assert backend.simulate_mjcf_horizon(
        path, 1, np.zeros((0, 14)), np.zeros((0, 3, 7))
    ).shape == (0, 3, 14)
    with pytest.raises(ValueError, match=r"actions must have shape \[2, H, 6\]"):
        backend.simulate_batch_horizon(
            "HalfCheetah-v5", 5.0, 1, np.zeros((2, 17)), np.zeros((2, 6))
        )


def test_the_hook_has_no_gradient(arm):
    problem = arm.problem(arm.initial_state(None))

    def loss(controls):
        return problem.evaluate(jax.random.key(0), controls).sum()

    with pytest.raises(ValueError, match="has no gradients"):
        jax.grad(loss)(jnp.zeros((2, 3, 7)))


def test_vmap_over_start_states_equals_separate_evaluations(arm):
    controls = _controls(5, (4, 6, 7))
    start = arm.initial_state(None)
    starts = jnp.stack([start, start.at[0].add(0.2)])

    def costs_from(state):
        return arm.problem(state).evaluate(jax.random.key(0), controls)

    batched = jax.jit(jax.vmap(costs_from))(starts)
    for i in range(2):
        np.testing.assert_array_equal(
            np.asarray(batched[i]), np.asarray(jax.jit(costs_from)(starts[i]))
        )


def test_halfcheetah_hook_follows_the_env(key):
    # The host env runs on in float64 as the hook does; the per-step path's
    # float32 restarts drift from both over many contact-rich steps.
    task = make_task("halfcheetah")
    env = task.make_env()
    state0 = env.reset(key)
    controls = _controls(6, (1, 20, 6))
    expected = np.stack([env.step(key, u) for u in np.asarray(controls[0])])
    states, _ = _rollout(task.problem(jnp.asarray(state0)), key, controls)
    np.testing.assert_allclose(np.asarray(states[0, 0, 1:]), expected, atol=1e-4)
    batch = np.repeat(state0[None], 3, 0)
    actions = np.asarray(_controls(7, (3, 1, 6)))
    np.testing.assert_array_equal(
        backend.simulate_batch_horizon(
            task.env_id, task.action_scale, task.qpos_drop, batch, actions
        )[:, 0],
        backend.simulate_batch(
            task.env_id, task.action_scale, task.qpos_drop, batch, actions[:, 0]
        ),
    )


def test_stochastic_halfcheetah_keeps_its_control_noise_exactly(key):
    # The hook path applies clip(u + 0.5 eps) with each step's eps drawn from
    # that step's key exactly as ControlNoise.step does: the simulator gets the
    # same noisy controls, so its states equal the simulator's on them.
    task = make_task("stochastic_halfcheetah")
    assert task.control_noise_std**2 == 0.25
    model = task.oracle_model()
    state0 = task.initial_state(key)
    rows = jnp.repeat(state0[None], 4, 0)
    actions = _controls(8, (4, 6, 6))
    keys = jax.random.split(jax.random.key(3), 6)

    @jax.jit
    def noisy_by_step(keys, actions):
        noise_keys = [jax.random.split(k)[0] for k in keys]
        return jnp.stack(
            [
                noisy_controls(k, actions[:, t], task.control_noise_std)
                for t, k in enumerate(noise_keys)
            ],
            axis=1,
        )

    noisy = noisy_by_step(keys, actions)
    assert not np.allclose(np.asarray(noisy), np.asarray(actions))
    hooked = jax.jit(lambda k, a: simulate(model, k, None, rows, a))(keys, actions)
    on_noisy = jax.jit(lambda a: model.model.simulate(keys, None, rows, a))(noisy)
    np.testing.assert_array_equal(np.asarray(hooked), np.asarray(on_noisy))
    # One step: the per-step path (ControlNoise.step) to the bit.
    stepped = jax.jit(lambda k, a: step_through(model, k, None, rows, a))(
        keys[:1], actions[:, :1]
    )
    np.testing.assert_array_equal(np.asarray(hooked[:, :1]), np.asarray(stepped))


def test_gym_simulator_tasks_with_termination_use_the_hook(key):
    task = make_task("gym:InvertedPendulum-v5", state="qpos_qvel")
    problem = task.problem(jnp.zeros(4, jnp.float32))
    controls = jnp.concatenate(
        [jnp.zeros((1, 20, 1)), jnp.ones((1, 20, 1)), _controls(9, (2, 20, 1))]
    )
    states, costs = _rollout(problem, key, controls)
    states_s, costs_s = _rollout(_per_step(problem), key, controls)
    np.testing.assert_array_equal(
        np.asarray(states[..., -1]), np.asarray(states_s[..., -1])
    )  # the same steps end the same rows
    np.testing.assert_allclose(np.asarray(states), np.asarray(states_s), atol=1e-5)
    np.testing.assert_allclose(np.asarray(costs), np.asarray(costs_s), rtol=1e-5)
