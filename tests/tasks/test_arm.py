"""arm7_reach: kinematics against MuJoCo, the native backend against mj_step, costs
of eq. (94)-(95) against MuJoCo's own site and Jacobian, the trap, bad model files."""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from vimpc.models.mujoco import MjcfModel, load_mjcf, simulate_mjcf  # noqa: E402
from vimpc.tasks import make_task  # noqa: E402
from vimpc.tasks.arm import ARM7_XML, forward_kinematics  # noqa: E402


@pytest.fixture(scope="module")
def task():
    return make_task("arm7_reach")


def _mj(task):
    model = load_mjcf(task.model_path)
    return model, mujoco.MjData(model)


def _plain_steps(task, state, controls):
    # The reference: a plain mj_step loop, warm start zeroed at each control step.
    model, data = _mj(task)
    data.qpos[:], data.qvel[:] = state[:7], state[7:]
    out = [np.concatenate([data.qpos, data.qvel])]
    for u in controls:
        data.ctrl[:] = u  # ctrlrange [-1, 1]: the normalised action is the command
        data.qacc_warmstart[:] = 0.0
        for _ in range(task.frame_skip):
            mujoco.mj_step(model, data)
        out.append(np.concatenate([data.qpos, data.qvel]))
    return np.stack(out)


def test_table2_parameters(task):
    assert (task.state_dim, task.action_dim) == (14, 7)
    assert (task.episode_length, task.horizon) == (150, 64)
    np.testing.assert_allclose(task.dt, 0.067, rtol=1e-9)
    model, _ = _mj(task)
    np.testing.assert_array_equal(model.actuator_ctrlrange, [[-1.0, 1.0]] * 7)
    assert not task.is_jax and task.has_success


def test_the_servos_track_the_commanded_joint_velocities(task):
    # Joint-velocity control: a random command held for 3 steps (0.2 s) from rest
    # is tracked within 5 % of the range (joint damping 1 against kv = 40 alone
    # leaves 2.4 %), in free space and away from the limits.
    model, data = _mj(task)
    data.qpos[:] = task.start_qpos
    command = np.random.default_rng(6).uniform(-1, 1, 7)
    data.ctrl[:] = command
    for _ in range(3 * task.frame_skip):
        mujoco.mj_step(model, data)
    assert data.ncon == 0
    np.testing.assert_allclose(data.qvel, command, atol=0.05)


def test_forward_kinematics_matches_mujoco(task):
    # MuJoCo's own kinematics is the independent reference (float32 FK: 1e-5 m).
    model, data = _mj(task)
    rng = np.random.default_rng(0)
    site = model.site("end_effector").id
    for _ in range(5):
        q = rng.uniform(model.jnt_range[:, 0], model.jnt_range[:, 1])
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        fk = forward_kinematics(task.chain, jnp.asarray(q, jnp.float32))
        np.testing.assert_allclose(fk, data.site_xpos[site], atol=1e-5)


def test_end_effector_velocity_is_the_site_jacobian(task):
    model, data = _mj(task)
    rng = np.random.default_rng(1)
    q, qd = rng.uniform(-1, 1, 7), rng.uniform(-1, 1, 7)
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    jac = np.zeros((3, 7))
    mujoco.mj_jacSite(model, data, jac, None, model.site("end_effector").id)
    state = jnp.asarray(np.concatenate([q, qd]), jnp.float32)
    e, e_dot = task.end_effector(state)
    np.testing.assert_allclose(
        e, data.site_xpos[model.site("end_effector").id], atol=1e-5
    )
    np.testing.assert_allclose(e_dot, jac @ qd, atol=1e-5)


def test_costs_are_eq94_and_eq95(task):
    model, data = _mj(task)
    rng = np.random.default_rng(2)
    q, qd = rng.uniform(-1, 1, 7), rng.uniform(-1, 1, 7)
    u = rng.uniform(-1, 1, 7)
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    site = model.site("end_effector").id
    jac = np.zeros((3, 7))
    mujoco.mj_jacSite(model, data, jac, None, site)
    err = data.site_xpos[site] - np.asarray(task.goal)
    e_dot = jac @ qd
    nxt = jnp.asarray(np.concatenate([q, qd]), jnp.float32)
    step = task.cost(jnp.zeros(14), jnp.asarray(u, jnp.float32), nxt)
    np.testing.assert_allclose(
        step, err @ err + 0.25 * e_dot @ e_dot + 0.1 * u @ u, rtol=1e-5
    )
    terminal = task.terminal_cost(nxt)
    np.testing.assert_allclose(
        terminal, 5000.0 * err @ err + 0.1 * e_dot @ e_dot, rtol=1e-5
    )


def test_success_is_the_final_distance(task):
    at_start = task.initial_state(None)
    assert not bool(task.success(at_start[None]))
    start_distance = float(task.goal_distance(at_start))
    near = dataclasses.replace(task, goal_radius=start_distance + 1e-4)
    assert bool(near.success(jnp.stack([at_start, at_start])))


def test_native_backend_matches_a_plain_mj_step_loop(task, key):
    # A 20-step rollout through ModelProblem (mujoco.rollout, float32 states
    # between steps) against the float64 loop: 1e-5 covers the float32 rounding.
    rng = np.random.default_rng(3)
    controls = rng.uniform(-1, 1, (20, 7)).astype(np.float32)
    state0 = np.asarray(task.initial_state(key))
    problem = task.problem(jnp.asarray(state0))
    states, costs = eqx.filter_jit(problem.rollout)(key, jnp.asarray(controls)[None])
    expected = _plain_steps(task, state0, controls)
    np.testing.assert_allclose(np.asarray(states)[0, 0], expected, atol=1e-5)
    assert costs.shape == (1, 1) and np.isfinite(costs).all()


def test_env_step_is_the_same_simulation(task, key):
    env = task.make_env()
    state = env.reset(key)
    np.testing.assert_allclose(state, task.initial_state(key), atol=1e-7)
    rng = np.random.default_rng(4)
    for _ in range(5):
        action = rng.uniform(-1, 1, 7).astype(np.float32)
        batched = simulate_mjcf(
            task.model_path, task.frame_skip, state[None], action[None]
        )
        state = env.step(key, action)
        np.testing.assert_allclose(batched[0], state, atol=1e-6)


def test_two_evaluations_of_one_batch_are_identical(task):
    # Deterministic simulator: the key does not matter and neither does which
    # thread simulated which row before (zero warm start per row).
    rng = np.random.default_rng(5)
    controls = jnp.asarray(rng.uniform(-1, 1, (6, 8, 7)), jnp.float32)
    problem = task.problem(task.initial_state(None))
    evaluate = eqx.filter_jit(problem.evaluate)
    first = evaluate(jax.random.key(1), controls)
    second = evaluate(jax.random.key(2), controls)
    np.testing.assert_array_equal(np.asarray(first), np.asarray(second))
    again = simulate_mjcf(
        task.model_path,
        task.frame_skip,
        np.repeat(np.asarray(problem.state)[None], 6, 0),
        np.asarray(controls[:, 0]),
        num_threads=1,
    )
    threaded = simulate_mjcf(
        task.model_path,
        task.frame_skip,
        np.repeat(np.asarray(problem.state)[None], 6, 0),
        np.asarray(controls[:, 0]),
        num_threads=3,
    )
    np.testing.assert_array_equal(again, threaded)


def test_the_opening_is_narrower_than_the_hand(task):
    model, data = _mj(task)
    mujoco.mj_kinematics(model, data)
    wedge, outer = model.geom("obstacle_wedge").id, model.geom("obstacle_outer").id
    # The wedge is a box turned 45 degrees: its outer corner on the x axis.
    corner = data.geom_xpos[wedge][0] + np.sqrt(2.0) * model.geom_size[wedge][0]
    face = data.geom_xpos[outer][0] - model.geom_size[outer][0]
    hand = max(
        model.geom_size[g][0]
        for g in range(model.ngeom)
        if model.geom_bodyid[g] == model.body("link7").id
    )
    assert 0.0 < face - corner < 2.0 * hand


def _greedy(task, model, steps, gain=3.0):
    # Resolved-rate control straight at the goal: u = clip(J^+ k (g - e)).
    data = mujoco.MjData(model)
    data.qpos[:] = task.start_qpos
    site = model.site("end_effector").id
    for _ in range(steps):
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        jac = np.zeros((3, 7))
        mujoco.mj_jacSite(model, data, jac, None, site)
        velocity = gain * (np.asarray(task.goal) - data.site_xpos[site])
        data.ctrl[:] = np.clip(np.linalg.pinv(jac) @ velocity, -1.0, 1.0)
        for _ in range(task.frame_skip):
            mujoco.mj_step(model, data)
    mujoco.mj_forward(model, data)
    return np.linalg.norm(data.site_xpos[site] - np.asarray(task.goal)), data.ncon


def test_the_greedy_direction_is_a_trap(task):
    # Moving the end effector straight at the goal ends against the obstacles,
    # far from the goal, in contact: the local minimum of fig. 3.
    distance, contacts = _greedy(task, load_mjcf(task.model_path), 120)
    start = float(task.goal_distance(task.initial_state(None)))
    assert contacts > 0 and 0.25 < distance < start
    # Without the obstacles the same controller reaches the goal: they alone
    # make the trap.
    free = mujoco.MjModel.from_xml_string(
        ARM7_XML.read_text().replace(
            'class="obstacle" pos=', 'class="obstacle" conaffinity="0" pos='
        )
    )
    distance, _ = _greedy(task, free, 120)
    assert distance < 0.5 * task.goal_radius


def test_a_missing_model_file_is_one_line_naming_it(tmp_path):
    missing = tmp_path / "nope.xml"
    with pytest.raises(
        ValueError, match=r"MuJoCo model file '.*nope\.xml' does not exist"
    ):
        make_task("arm7_reach", model_file=str(missing))


def test_an_actuator_count_that_does_not_match_is_named(tmp_path):
    text = ARM7_XML.read_text()
    six = text.replace('    <velocity name="joint7" joint="joint7"/>\n', "")
    assert six != text
    path = tmp_path / "six.xml"
    path.write_text(six)
    with pytest.raises(ValueError, match="has 6 actuators; the planner controls 7"):
        make_task("arm7_reach", model_file=str(path))
    broken = tmp_path / "broken.xml"
    broken.write_text("<mujoco><worldbody><body></mujoco>")
    with pytest.raises(ValueError, match="could not be loaded"):
        make_task("arm7_reach", model_file=str(broken))


def test_batch_shapes_are_checked(task):
    with pytest.raises(ValueError, match=r"actuators\), got \(2, 6\)"):
        simulate_mjcf(task.model_path, 1, np.zeros((2, 14)), np.zeros((2, 6)))
    with pytest.raises(ValueError, match=r"states must have shape \[R, 14\]"):
        simulate_mjcf(task.model_path, 1, np.zeros((2, 13)), np.zeros((2, 7)))


def test_the_simulator_model_has_no_gradient(task):
    model = MjcfModel(task.model_path, task.frame_skip)
    states = jnp.zeros((1, 14))

    def loss(actions):
        return model.step(None, None, states, actions).sum()

    with pytest.raises(ValueError, match="has no gradients"):
        jax.grad(loss)(jnp.zeros((1, 7)))
