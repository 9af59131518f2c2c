"""planar_nav and motion_planning_2d (Lambert et al. 2020, app. K, tables 2-3)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vimpc.tasks import TASKS, Planar, make_task


def test_registered_and_planar():
    for name in ("planar_nav", "motion_planning_2d"):
        assert name in TASKS
        task = make_task(name)
        assert isinstance(task, Planar)
        assert len(task.route_points()) == len(task.obstacles)
        assert task.positions(jnp.zeros((3, task.state_dim))).shape == (3, 2)


def test_table2_parameters():
    task = make_task("planar_nav")
    assert (task.episode_length, task.horizon, task.state_dim, task.action_dim) == (
        300,
        64,
        4,
        2,
    )
    assert (task.dt, task.max_accel, task.noise_var) == (0.015, 50.0, 0.1)
    assert len(task.obstacles) == 16
    # The straight line from start to goal is blocked (4 obstacles on the diagonal).
    line = jnp.linspace(jnp.asarray(task.start), jnp.asarray(task.goal), 200)
    assert bool(jnp.any(task.in_collision(line)))


def test_random_start_draws_free_positions_at_rest():
    # Exploring starts: at rest, inside the box, outside every obstacle (and the
    # walls of the walled map), a function of the key; the default is the start.
    keys = jax.random.split(jax.random.key(0), 2000)
    for fields in ({}, {"wall": 10.8}):
        task = make_task("planar_nav", random_start=True, **fields)
        states = np.asarray(jax.jit(jax.vmap(task.initial_state))(keys))
        lo, hi = task.bounds
        assert states.shape == (2000, 4) and np.all(states[:, 2:] == 0.0)
        assert np.all((states[:, :2] >= lo) & (states[:, :2] <= hi))
        assert not np.any(np.asarray(task.in_collision(jnp.asarray(states[:, :2]))))
        # Spread over the whole map: every quadrant gets about a quarter.
        quadrant = (states[:, 0] > 0).astype(int) * 2 + (states[:, 1] > 0)
        assert np.all(np.abs(np.bincount(quadrant, minlength=4) / 2000 - 0.25) < 0.05)
        np.testing.assert_array_equal(
            np.asarray(task.initial_state(keys[3])), states[3]
        )
    fixed = make_task("planar_nav").initial_state(keys[0])
    np.testing.assert_array_equal(np.asarray(fixed), [-9.0, -9.0, 0.0, 0.0])


def test_free_motion_is_explicit_euler():
    task = make_task("planar_nav", noise_var=0.0)
    state = jnp.array([-9.0, -9.0, 1.0, -2.0])
    action = jnp.array([0.5, -1.0])
    nxt = np.asarray(task.dynamics(jax.random.key(0), state, action))
    want = [
        -9.0 + 0.015 * 1.0,
        -9.0 - 0.015 * 2.0,
        1.0 + 0.015 * 25.0,
        -2.0 - 0.015 * 50.0,
    ]
    np.testing.assert_allclose(nxt, want, rtol=1e-6)


def test_acceleration_noise_has_variance_0_1():
    task = make_task("planar_nav")
    state = jnp.array([-9.0, -9.0, 0.0, 0.0])
    keys = jax.random.split(jax.random.key(1), 4000)
    nxt = jax.vmap(lambda k: task.dynamics(k, state, jnp.zeros(2)))(keys)
    accel = np.asarray(nxt[:, 2:]) / task.dt
    # 8000 draws: the variance estimate has relative std ~ 1.6 %; allow 6 %.
    np.testing.assert_allclose(accel.var(), 0.1, rtol=0.06)


def test_crash_stops_all_motion():
    task = make_task("planar_nav")
    inside = jnp.array([-6.0, -6.0, 3.0, 3.0])
    assert bool(task.in_collision(inside[:2]))
    for seed in range(3):
        action = jax.random.uniform(jax.random.key(seed), (2,), minval=-1, maxval=1)
        np.testing.assert_array_equal(
            task.dynamics(jax.random.key(seed), inside, action), inside
        )


def test_obstacles_are_the_reference_squares():
    task = make_task("planar_nav")
    assert task.obstacle_shape == "square"
    centres = sorted((cx, cy) for cx, cy, _ in task.obstacles)
    grid = (-6.0, -2.0, 2.0, 6.0)
    assert centres == sorted((x, y) for x in grid for y in grid)
    assert {r for _, _, r in task.obstacles} == {1.05}  # side 2.1
    # A square's corner collides, the circle of the same half-width would not.
    corner = jnp.array([-6.0 + 1.0, -6.0 + 1.0])
    assert bool(task.in_collision(corner))
    assert not bool(
        make_task("planar_nav", obstacle_shape="circle").in_collision(corner)
    )
    # Corridors between squares are 4 - 2.1 = 1.9 wide: their centre lines are free.
    for c in (-4.0, 0.0, 4.0):
        line = jnp.stack([jnp.full(200, c), jnp.linspace(-10.5, 10.5, 200)], axis=-1)
        assert not bool(jnp.any(task.in_collision(line)))
        assert not bool(jnp.any(task.in_collision(line[:, ::-1])))
    # Just outside an edge is free, just inside is not.
    assert not bool(task.in_collision(jnp.array([-6.0 + 1.06, -6.0])))
    assert bool(task.in_collision(jnp.array([-6.0 + 1.04, -6.0])))
    with pytest.raises(ValueError, match="obstacle_shape"):
        make_task("planar_nav", obstacle_shape="hexagon")


def test_optional_map_border_is_an_obstacle():
    task = make_task("planar_nav", wall=10.8)
    for point in ([10.9, 0.0], [0.0, -10.9], [12.0, 12.0]):
        assert bool(task.in_collision(jnp.array(point)))
    assert not bool(task.in_collision(jnp.array([10.7, 0.0])))
    assert not bool(make_task("planar_nav").in_collision(jnp.array([12.0, 0])))
    # Batched positions keep their leading shape.
    assert task.in_collision(jnp.zeros((3, 5, 2))).shape == (3, 5)


def test_costs_are_eq_92_93():
    task = make_task("planar_nav")
    state = jnp.array([1.0, 2.0, 3.0, -1.0])
    action = jnp.array([0.2, -0.4])
    c = float(task.cost(state, action, state))
    want = (
        0.5 * ((1 - 9) ** 2 + (2 - 9) ** 2) + 0.25 * (9 + 1) + 0.2 * (10.0**2 + 20.0**2)
    )
    np.testing.assert_allclose(c, want, rtol=1e-6)
    terminal = float(task.terminal_cost(state))
    np.testing.assert_allclose(terminal, 1000 * (64 + 49) + 0.1 * 10, rtol=1e-6)


def test_success_needs_goal_and_no_crash():
    task = make_task("planar_nav")
    path = jnp.linspace(jnp.array([-9.0, -9.0, 0, 0]), jnp.array([8.6, 9.0, 0, 0]), 301)
    # The diagonal runs through obstacles: a crash, no success despite the goal.
    assert bool(task.crashed(path)) and not bool(task.success(path))
    detour = jnp.concatenate(
        [
            jnp.linspace(
                jnp.array([-9.0, -9.0, 0, 0]), jnp.array([-9.0, 9.0, 0, 0]), 150
            ),
            jnp.linspace(
                jnp.array([-9.0, 9.0, 0, 0]), jnp.array([8.5, 9.0, 0, 0]), 151
            ),
        ]
    )
    assert bool(task.success(detour))
    short = detour.at[-1, :2].set(jnp.array([7.0, 9.0]))
    assert not bool(task.success(short))


def test_motion_planning_map_and_costs():
    task = make_task("motion_planning_2d")
    centre = jnp.asarray(task.mixture[0][:2])
    assert 0.5 <= float(task.p_obs(centre)) <= 0.6
    assert float(task.p_obs(jnp.asarray(task.goal))) < 1e-6
    x = jnp.array([1.0, 2.0])
    np.testing.assert_allclose(
        task.dynamics(jax.random.key(0), x, jnp.array([1.0, -0.5])),
        [1.3, 1.85],
        rtol=1e-6,
    )
    np.testing.assert_allclose(
        task.cost(x, jnp.zeros(2), x), 1e5 * task.p_obs(x), rtol=1e-6
    )
    np.testing.assert_allclose(task.terminal_cost(x), 1000 * (9 + 4), rtol=1e-6)
    # Both obstacle circles cover the start-goal line: two routes, above and below.
    line = jnp.linspace(jnp.asarray(task.start), jnp.asarray(task.goal), 200)
    assert bool(jnp.any(task.in_collision(line)))


@pytest.mark.parametrize("name", ["planar_nav", "motion_planning_2d"])
def test_problem_evaluates_batches(name):
    task = make_task(name)
    problem = task.problem(task.initial_state(jax.random.key(0)))
    controls = jnp.zeros((3, task.horizon, task.action_dim))
    costs = problem.evaluate(jax.random.key(1), controls)
    assert costs.shape == (3, 1) and bool(jnp.all(jnp.isfinite(costs)))
