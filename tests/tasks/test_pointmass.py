import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vimpc.tasks import TASKS, make_task


def test_step_norm_is_bounded():
    task = make_task("pointmass_obstacles", obstacles=())
    state = task.initial_state(jax.random.key(0))
    for action in ([1.0, 1.0], [-1.0, 0.3], [0.01, 0.0]):
        nxt = task.dynamics(None, state, jnp.asarray(action))
        assert float(jnp.linalg.norm(nxt[:2] - state[:2])) <= task.max_step + 1e-6
    nxt = task.dynamics(None, state, jnp.asarray([1.0, 0.0]))
    np.testing.assert_allclose(nxt[:2], [task.max_step, 0.0], atol=1e-6)


def test_obstacle_blocks_and_collision_sticks():
    task = make_task("pointmass_obstacles", obstacles=((0.1, 0.0, 0.06),))
    state = jnp.array([0.0, 0.0, 0.0])
    blocked = task.dynamics(None, state, jnp.asarray([1.0, 0.0]))
    np.testing.assert_allclose(blocked, [0.0, 0.0, 1.0])
    # After a collision the point is frozen and the penalty is paid every step.
    frozen = task.dynamics(None, blocked, jnp.asarray([0.0, 1.0]))
    np.testing.assert_allclose(frozen, blocked)
    cost = task.cost(blocked, jnp.zeros(2), frozen)
    assert float(cost) == pytest.approx(2.0 + task.collision_cost)
    assert not bool(task.success(jnp.stack([state, blocked])))


def test_wall_blocks_crossing_but_not_the_gaps():
    task = make_task("pointmass_wall")
    at_wall = jnp.array([0.48, 0.5, 0.0])
    hit = task.dynamics(None, at_wall, jnp.asarray([1.0, 0.0]))
    np.testing.assert_allclose(hit, [0.48, 0.5, 1.0])
    above = jnp.array([0.48, 0.9, 0.0])
    passed = task.dynamics(None, above, jnp.asarray([1.0, 0.0]))
    np.testing.assert_allclose(passed, [0.48 + task.max_step, 0.9, 0.0], atol=1e-6)
    inside = task.dynamics(None, jnp.array([0.99, 0.5, 0.0]), jnp.asarray([1.0, 0.0]))
    assert float(inside[0]) == pytest.approx(1.0)  # clipped to the square


def test_wall_reward_is_relative_closeness():
    task = make_task("pointmass_wall")
    s, s2 = jnp.array([0.2, 0.5, 0.0]), jnp.array([0.25, 0.5, 0.0])
    r = 1 - (0.75**2) / (0.8**2)  # Piché et al. sec. 4.1
    assert float(task.cost(s, jnp.zeros(2), s2)) == pytest.approx(-r, rel=1e-5)


@pytest.mark.parametrize("name", ["pointmass_obstacles", "pointmass_wall"])
def test_success_and_oracle_problem(name):
    task = make_task(name)
    goal = jnp.array([*task.goal, 0.0])
    assert bool(task.success(jnp.stack([task.initial_state(None), goal])))
    problem = task.problem(task.initial_state(None), rollouts_per_sample=2)
    costs = problem.evaluate(jax.random.key(0), jnp.zeros((3, task.horizon, 2)))
    assert costs.shape == (3, 2) and np.all(np.isfinite(np.asarray(costs)))


def test_unknown_task_lists_valid_names():
    with pytest.raises(KeyError, match="pointmass_wall"):
        make_task("nope")
    assert {"pointmass_obstacles", "pointmass_wall"} <= set(TASKS)


def test_wall_goal_absorbs_and_its_reward_stays_finite():
    task = make_task("pointmass_wall")
    near = jnp.array([0.97, 0.5, 0.0])  # 0.03 from the goal: within goal_tolerance
    arrived = task.dynamics(None, near, jnp.asarray([1.0, 0.0]))
    np.testing.assert_array_equal(np.asarray(arrived[:2]), np.asarray(task.goal))
    # Arriving earns the full relative-closeness reward r = 1 ...
    assert float(task.cost(near, jnp.zeros(2), arrived)) == pytest.approx(-1.0)
    # ... and the goal holds the point whatever the action, with r = 0 (not 0/0).
    for action in ([1.0, 1.0], [-1.0, 0.3], [0.0, 0.0]):
        stay = task.dynamics(None, arrived, jnp.asarray(action))
        np.testing.assert_array_equal(np.asarray(stay), np.asarray(arrived))
        assert float(task.cost(arrived, jnp.zeros(2), stay)) == 0.0
    # Outside the tolerance the point moves as before.
    far = jnp.array([0.8, 0.5, 0.0])
    moved = task.dynamics(None, far, jnp.asarray([1.0, 0.0]))
    assert float(moved[0]) == pytest.approx(0.85)


def test_wall_goal_tolerance_zero_is_the_plain_reward():
    task = make_task("pointmass_wall", goal_tolerance=0.0)
    near = jnp.array([0.97, 0.5, 0.0])
    moved = task.dynamics(None, near, jnp.asarray([-1.0, 0.0]))
    assert float(moved[0]) == pytest.approx(0.92)
    r = 1 - (0.08**2) / (0.03**2)
    assert float(task.cost(near, jnp.zeros(2), moved)) == pytest.approx(-r, rel=1e-4)
