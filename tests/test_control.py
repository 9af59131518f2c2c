"""Options of the closed-loop controller (control.py): warm start and action noise.

A stub planner makes the checks exact and cheap: its plan is a constant sequence
(``value``), its state counts the plans, and it never evaluates the problem, so the
runners' bookkeeping (which planner plans which step, which key the noise uses) is
all that is tested.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vimpc import control
from vimpc.planners import build_planner
from vimpc.rl.host import make_env
from vimpc.tasks import make_task
from vimpc.types import PlanInfo, Planner

H, T, E = 4, 5, 2


class _State(NamedTuple):
    plans: jax.Array


def stub(value: float, action_dim: int = 2) -> Planner:
    """A planner whose plan is ``value`` at every step (clipped like any plan)."""

    def init(key, nominal=None):
        del key, nominal
        return _State(jnp.zeros((), jnp.int32))

    def plan(key, state, problem):
        del key, problem
        controls = jnp.full((H, action_dim), value, jnp.float32)
        zero = jnp.zeros((), jnp.float32)
        info = PlanInfo(
            costs=jnp.zeros((1,), jnp.float32),
            log_weights=jnp.zeros((1,), jnp.float32),
            ess=zero + 1.0,
            best_cost=zero,
            mean_cost=zero,
            num_finite=jnp.ones((), jnp.int32),
            component_weights=jnp.ones((1,), jnp.float32),
            ess_per_depth=jnp.ones((1,), jnp.float32),
        )
        return controls, _State(state.plans + 1), info

    def posterior(key, state, num):
        del key, state
        return jnp.full((num, H, action_dim), value), jnp.zeros((num,))

    return Planner(init, plan, lambda s, n: s, posterior, H, action_dim)


def _task():
    return make_task("pointmass_obstacles", episode_length=T)


def test_warm_planner_plans_only_the_first_step():
    task = _task()
    controller = control.make_controller(stub(0.1), task, warm_planner=stub(-0.3))
    out = control.run_episodes(jax.random.key(0), controller, num_episodes=E)
    actions = np.asarray(out.actions)
    assert actions.shape == (E, T, 2)
    np.testing.assert_array_equal(actions[:, 0], np.full((E, 2), -0.3, np.float32))
    np.testing.assert_array_equal(
        actions[:, 1:], np.full((E, T - 1, 2), 0.1, np.float32)
    )
    # Without a warm planner every step is the planner's, as before.
    plain = control.run_episodes(
        jax.random.key(0), control.make_controller(stub(0.1), task), num_episodes=E
    )
    np.testing.assert_array_equal(
        np.asarray(plain.actions), np.full((E, T, 2), 0.1, np.float32)
    )


@pytest.mark.slow
def test_a_warm_start_changes_only_the_first_step_of_a_real_planner():
    # CEM with one iteration per step, warm-started by the same CEM with three: the
    # episodes agree with and without the warm start up to the first action only
    # if the warm start is used for step 0 and then never again.
    task = _task()
    settings = {"num_samples": 8, "horizon": H}
    one = build_planner("cem", horizon=H, action_dim=2, overrides=settings)
    three = build_planner(
        "cem", horizon=H, action_dim=2, overrides={**settings, "num_iterations": 3}
    )
    key = jax.random.key(1)
    warm = control.run_episodes(
        key, control.make_controller(one, task, warm_planner=three), num_episodes=1
    )
    # The warm step alone: the first MPC step of a controller that always uses three.
    first = control.run_episodes(
        key, control.make_controller(three, task), num_episodes=1, episode_length=1
    )
    np.testing.assert_array_equal(
        np.asarray(warm.actions[:, :1]), np.asarray(first.actions)
    )
    cold = control.run_episodes(key, control.make_controller(one, task), num_episodes=1)
    assert not np.array_equal(
        np.asarray(warm.actions[:, 0]), np.asarray(cold.actions[:, 0])
    )


def test_action_noise_samples_around_the_plan_with_the_split_plan_key():
    task = _task()
    std = 0.4
    key = jax.random.key(2)
    out = control.run_episodes(
        key,
        control.make_controller(stub(0.9), task, action_noise_std=std),
        num_episodes=E,
    )
    # The keys of run_episodes: per episode (init, reset, loop), per step (plan,
    # env), and the noise key split off the plan key.

    def noise_of_step(key_t):
        key_plan, _ = jax.random.split(key_t)
        _, key_noise = jax.random.split(key_plan)
        return jax.random.normal(key_noise, (2,), jnp.float32)

    def noise_of_episode(key_e):
        _, _, key_loop = jax.random.split(key_e, 3)
        return jax.vmap(noise_of_step)(jax.random.split(key_loop, T))

    noise = jax.jit(jax.vmap(noise_of_episode))(jax.random.split(key, E))
    expected = np.clip(np.float32(0.9) + np.float32(std) * np.asarray(noise), -1, 1)
    # float32 arithmetic on both sides, in the same order.
    np.testing.assert_allclose(np.asarray(out.actions), expected, rtol=0, atol=1e-6)
    assert np.any(np.asarray(out.actions) == 1.0)  # clipped to the control box
    # A zero std executes the plan itself.
    zero = control.run_episodes(
        key,
        control.make_controller(stub(0.9), task, action_noise_std=0.0),
        num_episodes=E,
    )
    np.testing.assert_array_equal(
        np.asarray(zero.actions), np.full((E, T, 2), 0.9, np.float32)
    )


def test_negative_action_noise_is_refused():
    with pytest.raises(ValueError, match="action_noise_std"):
        control.make_controller(stub(0.0), _task(), action_noise_std=-0.1)


def test_host_episode_uses_the_warm_planner_at_step_zero():
    task = _task()
    controller = control.make_controller(stub(0.2), task, warm_planner=stub(-0.5))
    episode = control.run_host_episode(
        jax.random.key(3), task, make_env(task), length=T, controller=controller
    )
    np.testing.assert_array_equal(episode.actions[0], np.full(2, -0.5, np.float32))
    np.testing.assert_array_equal(
        episode.actions[1:], np.full((T - 1, 2), 0.2, np.float32)
    )
    assert episode.states.shape == (T + 1, 3) and episode.rewards.shape == (T,)


def test_step_info_records_the_heaviest_component_of_each_plan():
    # A stub whose plan number n puts weight 0.6 on component n % 3: the runner
    # records that index and its weight at every step.
    base = stub(0.1)

    def plan(key, state, problem):
        controls, new_state, info = base.plan(key, state, problem)
        weights = jnp.full((3,), 0.2).at[state.plans % 3].set(0.6)
        return controls, new_state, info._replace(component_weights=weights)

    out = control.run_episodes(
        jax.random.key(0),
        control.make_controller(base._replace(plan=plan), _task()),
        num_episodes=E,
    )
    want = np.broadcast_to(np.arange(T) % 3, (E, T))
    np.testing.assert_array_equal(np.asarray(out.info.heaviest), want)
    np.testing.assert_allclose(np.asarray(out.info.heaviest_weight), 0.6, rtol=1e-6)
