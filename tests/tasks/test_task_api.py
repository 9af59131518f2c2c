"""The public task API: task_from_functions, register_task / register_planner, MODULE:NAME.

Cheap by design: the closed-loop checks use a handful of samples and steps.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vimpc import control
from vimpc.experiments.planning import closed_loop
from vimpc.planners import PLANNERS, build_planner, mppi, register_planner
from vimpc.tasks import (
    TASKS,
    FunctionTask,
    load_task,
    make_task,
    register_task,
    task_from_functions,
)
from vimpc.tasks.cartpole import CartpoleSwingup

LOW = (-2.0, 0.0)
HIGH = (2.0, 5.0)


def echo_task(**kwargs):
    """next_state = the physical action the dynamics receives; cost = its sum."""
    base = dict(
        initial_state=jnp.zeros(2),
        action_low=LOW,
        action_high=HIGH,
        horizon=5,
        episode_length=6,
    )
    base.update(kwargs)
    return task_from_functions(
        "echo", lambda x, u: u, lambda x, u, x_next: jnp.sum(u), **base
    )


@pytest.fixture
def registries():
    """Restore TASKS and PLANNERS after a test that registers into them."""
    tasks, planners = dict(TASKS), dict(PLANNERS)
    yield
    TASKS.clear()
    TASKS.update(tasks)
    PLANNERS.clear()
    PLANNERS.update(planners)


def test_normalised_bounds_map_to_physical_bounds():
    task = echo_task()
    state = task.initial_state(None)
    low, high = jnp.asarray(LOW), jnp.asarray(HIGH)
    # The endpoints are exact (the interpolation hits them at t = 0 and 1).
    assert jnp.array_equal(task.dynamics(None, state, -jnp.ones(2)), low)
    assert jnp.array_equal(task.dynamics(None, state, jnp.ones(2)), high)
    np.testing.assert_allclose(
        task.dynamics(None, state, jnp.zeros(2)), (low + high) / 2, atol=1e-7
    )
    # Normalised actions outside [-1, 1] are clipped before scaling.
    assert jnp.array_equal(
        task.dynamics(None, state, jnp.array([-3.0, 7.0])), jnp.array([LOW[0], HIGH[1]])
    )
    # The cost sees the same physical action.
    assert task.cost(state, jnp.ones(2), state) == pytest.approx(sum(HIGH))


def test_scaling_round_trip(key):
    task = echo_task()
    action = jax.random.uniform(key, (100, 2), minval=-1.0, maxval=1.0)
    physical = jax.vmap(task.physical_action)(action)
    assert jnp.all(physical >= jnp.asarray(LOW)[None]) and jnp.all(
        physical <= jnp.asarray(HIGH)[None]
    )
    # float32 rounding of one scale and one unscale: a few ulps of 1.
    np.testing.assert_allclose(
        jax.vmap(task.normalised_action)(physical), action, atol=1e-6
    )


def test_closed_loop_within_bounds_and_without_success(key):
    task = echo_task()
    planner = mppi(horizon=5, action_dim=2, num_samples=16, num_iterations=1)
    result = control.run_episodes(
        key, control.make_controller(planner, task), num_episodes=2
    )
    physical = result.states[:, 1:]
    assert jnp.all(physical >= jnp.asarray(LOW)[None, None]) and jnp.all(
        physical <= jnp.asarray(HIGH)[None, None]
    )
    # EpisodeResult.actions are normalised; the task maps them to what dynamics saw.
    np.testing.assert_array_equal(
        jax.vmap(jax.vmap(task.physical_action))(result.actions), physical
    )
    # Without a success criterion the runner reports none (not False).
    assert not task.has_success and result.success is None
    with pytest.raises(ValueError, match="no success criterion"):
        task.success(result.states[0])


def cartpole_from_functions(builtin: CartpoleSwingup) -> FunctionTask:
    """The built-in cart-pole, rewritten with the force in newtons."""
    scale = builtin.max_force
    return task_from_functions(
        "cartpole_fn",
        lambda x, force: builtin.dynamics(None, x, force / scale),
        lambda x, force, x_next: builtin.cost(x, force / scale, x_next),
        initial_state=builtin.initial_state(jax.random.key(0)),
        action_low=[-scale],
        action_high=[scale],
        horizon=builtin.horizon,
        episode_length=builtin.episode_length,
        success=builtin.success,
        dt=builtin.dt,
    )


def test_task_from_functions_equals_the_built_in_cartpole(key):
    builtin = CartpoleSwingup(init_noise=0.0, episode_length=15, horizon=10)
    task = cartpole_from_functions(builtin)
    assert (task.state_dim, task.action_dim) == (4, 1)
    assert jnp.array_equal(task.initial_state(key), builtin.initial_state(key))
    # Open loop: the same normalised controls give the same rollouts and costs.
    controls = jax.random.uniform(key, (8, 10, 1), minval=-1.0, maxval=1.0)
    states_a, costs_a = builtin.problem(builtin.initial_state(key)).rollout(
        key, controls
    )
    states_b, costs_b = task.problem(task.initial_state(key)).rollout(key, controls)
    # Scaling to newtons and back may round by an ulp per step.
    np.testing.assert_allclose(states_b, states_a, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(costs_b, costs_a, rtol=1e-5, atol=1e-5)
    # Same success on the same episodes (the rollouts as episodes [H + 1, nx]).
    episodes = states_a[:, 0]
    np.testing.assert_array_equal(
        jax.vmap(task.success)(episodes), jax.vmap(builtin.success)(episodes)
    )
    assert task.terminal_cost(episodes[0, -1]) == 0.0


def test_tasks_are_hashable_and_equal_when_built_alike():
    dynamics, cost = (lambda x, u: x + u), (lambda x, u, x_next: jnp.sum(x_next**2))
    kwargs = dict(
        initial_state=[1.0],
        action_low=[-1.0],
        action_high=[1.0],
        horizon=3,
        episode_length=4,
    )
    a = task_from_functions("t", dynamics, cost, **kwargs)
    b = task_from_functions("t", dynamics, cost, **kwargs)
    assert a == b and hash(a) == hash(b)
    assert dataclasses.replace(a, episode_length=9).episode_length == 9


def test_terminal_cost_enters_the_plan_cost(key):
    task = task_from_functions(
        "terminal",
        lambda x, u: x + u,
        lambda x, u, x_next: jnp.zeros(()),
        initial_state=[0.0],
        action_low=[-1.0],
        action_high=[1.0],
        horizon=2,
        episode_length=2,
        terminal_cost=lambda x: 10.0 * x[0],
    )
    controls = jnp.ones((1, 2, 1))
    _, costs = task.problem(task.initial_state(None)).rollout(key, controls)
    assert float(costs[0, 0]) == pytest.approx(20.0)


def test_built_in_tasks_have_success():
    assert make_task("pointmass_wall").has_success


@pytest.mark.parametrize(
    "kwargs, needle",
    [
        (
            {"action_low": [-1.0], "action_high": [1.0, 2.0]},
            r"action_low shape \(1,\) != action_high shape \(2,\)",
        ),
        (
            {"action_low": [[-1.0, -1.0]], "action_high": [[1.0, 1.0]]},
            r"action_low must be 1-D \[nu\].*got shape \(1, 2\)",
        ),
        (
            {"action_low": -1.0, "action_high": 1.0},
            r"action_low must be 1-D \[nu\].*got shape \(\)",
        ),
        (
            {"action_low": [-1.0, 3.0], "action_high": [1.0, 3.0]},
            "axis 1 has low 3 >= high 3",
        ),
        (
            {"action_low": [-1.0, 0.0], "action_high": [1.0, float("inf")]},
            "action_high must be finite",
        ),
        (
            {"initial_state": jnp.zeros((2, 2))},
            r"initial_state must be 1-D \[nx\].*got shape \(2, 2\)",
        ),
        ({"initial_state": 0.0}, r"initial_state must be 1-D \[nx\].*got shape \(\)"),
        ({"horizon": 0}, "horizon must be an int >= 1, got 0"),
        ({"episode_length": 2.5}, "episode_length must be an int >= 1"),
        ({"dt": -0.1}, "dt must be > 0"),
    ],
)
def test_bad_fields_raise_one_clear_error(kwargs, needle):
    with pytest.raises(ValueError, match=needle):
        echo_task(**kwargs)


def _task(dynamics=lambda x, u: x + u[0], cost=lambda x, u, xn: jnp.sum(xn**2), **kw):
    return task_from_functions(
        "bad",
        dynamics,
        cost,
        initial_state=jnp.zeros(2),
        action_low=[-1.0],
        action_high=[1.0],
        horizon=3,
        episode_length=4,
        **kw,
    )


@pytest.mark.parametrize(
    "kwargs, needle",
    [
        (
            {"dynamics": lambda x, u: jnp.concatenate([x, u])},
            r"dynamics must return next_state of shape \(2,\) \(the shape of "
            r"initial_state\), got shape \(3,\)",
        ),
        (
            {"dynamics": lambda x, u: jnp.sum(x)},
            r"dynamics must return next_state of shape \(2,\).*got shape \(\)",
        ),
        (
            {"dynamics": lambda x, u: x.astype(jnp.int32)},
            "dynamics must return next_state of dtype float32",
        ),
        (
            {"dynamics": lambda x, u: (x, x)},
            "dynamics must return one array, got tuple",
        ),
        (
            {"dynamics": lambda x, u: x @ jnp.ones((3, 3))},
            "calling dynamics on the initial state failed: TypeError",
        ),
        ({"cost": lambda x, u, xn: xn}, r"cost must return a scalar, got shape \(2,\)"),
        ({"terminal_cost": lambda x: x}, r"terminal_cost must return a scalar"),
        ({"success": lambda xs: xs[-1] > 0}, r"success must return a scalar"),
        ({"dynamics": None}, "dynamics must be a function, got NoneType"),
    ],
)
def test_bad_functions_raise_one_clear_error(kwargs, needle):
    with pytest.raises(ValueError, match=needle):
        _task(**kwargs)


def test_register_task_and_planner(registries):
    task = echo_task()
    register_task("echo", task)
    assert make_task("echo") is task
    assert make_task("echo", episode_length=3).episode_length == 3
    with pytest.raises(ValueError, match="already registered"):
        register_task("echo", task)
    register_task("echo", CartpoleSwingup, overwrite=True)
    assert isinstance(make_task("echo", horizon=7), CartpoleSwingup)
    with pytest.raises(ValueError, match="without ':'"):
        register_task("a:b", task)
    with pytest.raises(ValueError, match="a Task or a function"):
        register_task("number", 3)

    def tiny_mppi(*, horizon, action_dim, num_samples=8):
        return mppi(horizon=horizon, action_dim=action_dim, num_samples=num_samples)

    register_planner("tiny_mppi", tiny_mppi)
    planner = build_planner(
        "tiny_mppi", horizon=4, action_dim=2, overrides={"num_samples": 4}
    )
    assert planner.action_dim == 2
    with pytest.raises(ValueError, match="already registered"):
        register_planner("tiny_mppi", tiny_mppi)
    with pytest.raises(ValueError, match="missing: action_dim, horizon"):
        register_planner("broken", lambda *, num_samples=1: None)
    with pytest.raises(ValueError, match="needs a factory"):
        register_planner("broken", 3)


MODULE = """
import jax.numpy as jnp
from vimpc.tasks import task_from_functions

def make(episode_length=4):
    return task_from_functions(
        "integrator", lambda x, u: x + u, lambda x, u, xn: jnp.sum(xn**2),
        initial_state=jnp.ones(1), action_low=[-1.0], action_high=[1.0],
        horizon=3, episode_length=episode_length,
    )

task = make()
number = 3
"""


def test_load_task_from_file_and_module(tmp_path, monkeypatch):
    path = tmp_path / "user_tasks_a.py"
    path.write_text(MODULE)
    from_object = load_task(f"{path}:task")
    from_function = load_task(f"{path}:make")
    assert from_object.name == "integrator" and from_object.episode_length == 4
    # One module per file: loading twice gives equal tasks (no retrace).
    assert from_object == load_task(f"{path}:task")
    assert from_function.name == "integrator" and from_function.episode_length == 4
    assert make_task(f"{path}:task", episode_length=9).episode_length == 9
    monkeypatch.syspath_prepend(str(tmp_path))
    assert load_task("user_tasks_a:task").state_dim == 1


@pytest.mark.parametrize(
    "name, needle",
    [
        ("missing.py:task", "no such file 'missing.py'"),
        (
            "no_such_module_xyz:task",
            "importing 'no_such_module_xyz' failed: ModuleNotFoundError",
        ),
        ("{path}:nope", "has no name 'nope'; tasks there: task"),
        ("{path}:number", "'number' is a int, not a Task"),
        ("{path}:", "must have the form MODULE:NAME"),
        (
            "{bad}:task",
            "importing .* failed: ValueError: task 'bad': dynamics must return next_state of shape \\(1,\\)",
        ),
        ("{broken}:task", "importing .* failed: ZeroDivisionError"),
    ],
)
def test_load_task_errors(tmp_path, monkeypatch, name, needle):
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "user_tasks_b.py"
    path.write_text(MODULE)
    bad = tmp_path / "user_tasks_bad.py"
    bad.write_text(
        MODULE.replace(
            "lambda x, u: x + u", "lambda x, u: jnp.concatenate([x, u])"
        ).replace('"integrator"', '"bad"')
    )
    broken = tmp_path / "user_tasks_broken.py"
    broken.write_text("1 / 0\n")
    with pytest.raises(ValueError, match=needle):
        load_task(name.format(path=path, bad=bad, broken=broken))


def test_closed_loop_summary_of_a_task_without_success(registries):
    register_task("echo", echo_task())
    summary = closed_loop(
        "echo",
        "mppi",
        episodes=2,
        overrides={"num_samples": 8, "num_iterations": 1, "task.episode_length": 3},
        timing_steps=2,
    )
    assert summary["success_rate"] is None and summary["task"] == "echo"
    assert summary["result"].states.shape == (2, 4, 2)
