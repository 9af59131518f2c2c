"""Gymnasium envs as tasks: action scaling, state layouts, rewards against the env."""

import json
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")
pytest.importorskip("mujoco")

from vimpc import cli  # noqa: E402
from vimpc.control import run_host_episode as run_episode  # noqa: E402
from vimpc.tasks import gym_env, make_task  # noqa: E402

IDS = ("Pendulum-v1", "InvertedPendulum-v5")


def _transitions(task, key, num_steps, scale=1.0):
    """Random transitions of the real env: states, normalised actions, rewards."""
    env = task.make_env()
    states, actions, rewards, done = [env.reset(key)], [], [], []
    for key_t in jax.random.split(key, num_steps):
        action = np.asarray(
            jax.random.uniform(key_t, (task.action_dim,), jnp.float32, -scale, scale)
        )
        states.append(env.step(key_t, action))
        actions.append(action)
        rewards.append(env.reward)
        done.append(env.terminated)
        if env.done:
            break
    return np.stack(states), np.stack(actions), np.asarray(rewards), done


@pytest.mark.parametrize("env_id", IDS)
def test_action_scaling_round_trip(env_id, key):
    task = make_task("gym:" + env_id)
    space = gym.make(env_id).action_space
    assert task.action_low == tuple(space.low) and task.action_high == tuple(space.high)
    low, high = jnp.asarray(space.low), jnp.asarray(space.high)
    # The affine map hits both bounds exactly and the midpoint at u = 0.
    np.testing.assert_array_equal(task.physical_action(-jnp.ones_like(low)), low)
    np.testing.assert_array_equal(task.physical_action(jnp.ones_like(low)), high)
    np.testing.assert_allclose(
        task.physical_action(jnp.zeros_like(low)), 0.5 * (low + high)
    )
    u = jax.random.uniform(key, (64, task.action_dim), jnp.float32, -1.0, 1.0)
    physical = jax.vmap(task.physical_action)(u)
    assert jnp.all((physical >= low[None]) & (physical <= high[None]))
    # float32 round trip: a few ulps of the range.
    np.testing.assert_allclose(jax.vmap(task.normalised_action)(physical), u, atol=1e-6)
    # The host env applies the same map, in the action space's dtype.
    env = task.make_env()
    host = np.stack([env.physical_action(np.asarray(row)) for row in u])
    assert host.dtype == space.dtype
    np.testing.assert_allclose(host, physical, rtol=1e-6)
    # Out-of-range controls are clipped to the bounds.
    np.testing.assert_array_equal(env.physical_action(np.full(1, 3.0)), space.high)


def test_obs_state_matches_the_env_reset_with_the_same_seed(key):
    task = make_task("gym:Pendulum-v1")
    state = task.make_env().reset(key)
    reference, _ = gym.make("Pendulum-v1").reset(seed=gym_env.reset_seed(key))
    assert state.dtype == np.float32 and state.shape == (task.state_dim,) == (3,)
    np.testing.assert_array_equal(state, reference)


def test_qpos_qvel_state_reads_the_simulator(key):
    task = make_task("gym:InvertedPendulum-v5", state="qpos_qvel")
    env = task.make_env()
    reference = gym.make("InvertedPendulum-v5")
    obs, _ = reference.reset(seed=gym_env.reset_seed(key))
    state = env.reset(key)
    action = np.asarray([0.4], np.float32)
    for _ in range(3):
        data = env.env.unwrapped.data
        np.testing.assert_allclose(
            state, np.concatenate([data.qpos, data.qvel]), rtol=1e-6
        )
        # InvertedPendulum's observation is (qpos, qvel) itself.
        np.testing.assert_allclose(task.observation(jnp.asarray(state)), obs, rtol=1e-6)
        state = env.step(key, action)
        obs, *_ = reference.step(np.asarray([1.2], np.float32))  # 3 * 0.4


def test_pendulum_reward_and_replica_match_the_env(key):
    task = make_task("gym:Pendulum-v1")
    states, actions, rewards, _ = _transitions(task, key, 100)
    s, a, s_next = jnp.asarray(states[:-1]), jnp.asarray(actions), states[1:]
    # Gymnasium computes in float64 from its own state; the obs is float32.
    np.testing.assert_allclose(
        -jax.vmap(task.cost)(s, a, jnp.asarray(s_next)), rewards, rtol=1e-4, atol=1e-5
    )
    np.testing.assert_allclose(
        task.oracle_model().step(key, None, s, a), s_next, rtol=1e-4, atol=1e-5
    )


def test_inverted_pendulum_reward_termination_and_simulator_match_the_env(key):
    task = make_task("gym:InvertedPendulum-v5", state="qpos_qvel")
    # Full-scale pushes topple the pole within a few steps: a termination.
    states, actions, rewards, done = _transitions(task, key, 100)
    assert done[-1] and not any(done[:-1]) and rewards[-1] == 0.0
    s, a = jnp.asarray(states[:-1]), jnp.asarray(actions)
    s_next = jnp.asarray(states[1:])
    np.testing.assert_array_equal(-jax.vmap(task.cost)(s, a, s_next), rewards)
    np.testing.assert_array_equal(jax.vmap(task.terminated)(s, a, s_next), done)
    # The batched simulator (mujoco.rollout) reproduces the env's steps; float32
    # states in, so agreement to float32 precision.
    np.testing.assert_allclose(
        task.oracle_model().step(key, None, s, a), s_next, rtol=1e-4, atol=1e-5
    )


def test_planning_stops_counting_at_termination():
    task = make_task("gym:InvertedPendulum-v5", state="qpos_qvel")
    problem = task.problem(jnp.zeros(4, jnp.float32))
    assert problem.state.shape == (5,)  # (qpos, qvel) and the alive flag
    controls = jnp.stack([jnp.zeros((20, 1)), jnp.ones((20, 1))])
    states, costs = problem.rollout(jax.random.key(0), controls)
    alive = np.asarray(states[:, 0, :, -1])
    # At rest the pole stays up (20 alive steps, -1 each, plus the terminal cost
    # of where it ends); full thrust topples it, and its rollout is then credited
    # only with the steps before, without a terminal cost.
    assert alive[0].min() == 1.0
    terminal = task.terminal_cost(states[0, 0, -1, :-1])
    assert 0.0 <= terminal < 1.0 and costs[0, 0] == -20.0 + terminal
    first_dead = int(np.argmin(alive[1]))
    assert 0 < first_dead < 20 and not alive[1, first_dead:].any()
    assert costs[1, 0] == -(first_dead - 1)


def test_inverted_pendulum_terminal_cost_only_ranks_survivors():
    task = make_task("gym:InvertedPendulum-v5", state="qpos_qvel")
    rest = jnp.zeros(4, jnp.float32)
    at_rail = jnp.asarray([1.0, 0.1, 0.5, 0.5], jnp.float32)
    assert task.terminal_cost(rest) == 0.0
    # Below one step's reward: surviving one step longer always costs less.
    assert 0.5 < task.terminal_cost(at_rail) < 1.0
    problem = task.problem(rest)
    for state, alive in ((at_rail, 1.0), (at_rail, 0.0)):
        flagged = jnp.concatenate([state, jnp.asarray([alive])])
        assert problem.terminal_fn(flagged) == alive * task.terminal_cost(state)


def test_episodes_end_at_termination_and_truncation(key):
    task = make_task("gym:InvertedPendulum-v5", episode_length=50)
    episode = run_episode(key, task, task.make_env(), length=50)
    assert episode.terminated and episode.actions.shape[0] < 50
    assert episode.rewards[-1] == 0.0 and np.all(episode.rewards[:-1] == 1.0)
    # Pendulum never terminates: the TimeLimit (episode_length) truncates it.
    task = make_task("gym:Pendulum-v1", episode_length=7)
    env = task.make_env()
    episode = run_episode(key, task, env, length=7)
    assert episode.actions.shape[0] == 7 and env.truncated and not episode.terminated


def test_a_given_cost_replaces_the_env_reward(key):
    task = make_task(
        "gym:Pendulum-v1", cost_fn=lambda s, a, s_next: jnp.sum(a**2), episode_length=5
    )
    assert not task.uses_env_reward
    episode = run_episode(key, task, task.make_env(), length=5)
    physical = 2.0 * episode.actions  # the range is [-2, 2]
    np.testing.assert_allclose(episode.rewards, -np.sum(physical**2, axis=1), rtol=1e-5)


def test_missing_reward_and_bad_ids_are_one_line_errors():
    with pytest.raises(
        ValueError,
        match=r"no reward function for 'HalfCheetah-v5'.*"
        r"InvertedPendulum-v5, Pendulum-v1",
    ):
        make_task("gym:HalfCheetah-v5")
    with pytest.raises(ValueError, match="unknown gymnasium environment 'Nope-v0'"):
        make_task("gym:Nope-v0")
    with pytest.raises(ValueError, match="not a MuJoCo environment"):
        make_task("gym:Pendulum-v1", state="qpos_qvel")
    with pytest.raises(ValueError, match="no model to plan with"):
        make_task("gym:InvertedPendulum-v5").oracle_model()


def test_missing_gymnasium_says_what_to_install(monkeypatch):
    gym_env.env_info.cache_clear()
    monkeypatch.setitem(sys.modules, "gymnasium", None)  # import raises ImportError
    try:
        with pytest.raises(ValueError, match=r"needs gymnasium: pip install"):
            make_task("gym:Pendulum-v1")
    finally:
        gym_env.env_info.cache_clear()


def _cli(capsys, *argv):
    code = cli.main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.parametrize(
    "argv, needle",
    [
        (("run", "--env", "Nope-v0", "--planner", "mppi"), "'Nope-v0'"),
        (("train", "--env", "Nope-v0", "--planner", "pets"), "'Nope-v0'"),
        (
            (
                "run",
                "--env",
                "Pendulum-v1",
                "--task",
                "pointmass_wall",
                "--planner",
                "cem",
            ),
            "not allowed with",
        ),
        (
            (
                "train",
                "--env",
                "Pendulum-v1",
                "--task",
                "cartpole_swingup",
                "--planner",
                "pets",
            ),
            "mutually exclusive",
        ),
        (("run", "--env", "HalfCheetah-v5", "--planner", "mppi"), "no reward function"),
    ],
)
def test_cli_env_errors_exit_2_with_one_line(capsys, tmp_path, argv, needle):
    code, out, err = _cli(capsys, *argv, "--out", str(tmp_path / "run"))
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2 and out == ""
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in err


def test_cli_run_env_pendulum_smoke(capsys, tmp_path):
    code, out, _ = _cli(
        capsys,
        "run",
        "--env",
        "Pendulum-v1",
        "--planner",
        "mppi",
        "--episodes",
        "2",
        "--set",
        "task.episode_length=3",
        "--set",
        "num_samples=16",
        "--set",
        "num_iterations=1",
        "--set",
        "horizon=5",
        "--json",
        "--out",
        str(tmp_path),
    )
    assert code == 0
    payload = json.loads(out)
    assert (payload["task"], payload["episodes"]) == ("Pendulum-v1", 2)
    assert payload["steps"] == [3, 3] and payload["terminated"] == [False, False]
    # Pendulum's reward is at most 0 and at least -(pi^2 + 6.4 + 0.004) per step.
    assert all(-3 * 16.3 <= r <= 0.0 for r in payload["returns"])
    assert payload["mean_return"] == pytest.approx(np.mean(payload["returns"]))
    assert payload["success_rate"] is None and payload["steps_without_finite_cost"] == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["task_spec"] == "gym:Pendulum-v1"


def test_cli_train_env_records_the_env_rewards(capsys, tmp_path):
    # Random episodes only (no planner to compile): the returns are the env's.
    code, out, _ = _cli(
        capsys,
        "train",
        "--env",
        "Pendulum-v1",
        "--planner",
        "pets",
        "--episodes",
        "0",
        "--set",
        "task.episode_length=4",
        "--json",
        "--out",
        str(tmp_path),
    )
    assert code == 0
    payload = json.loads(out)
    assert payload["task"] == "gym:Pendulum-v1" and payload["returns"] == []
    config = json.loads((tmp_path / "config.json").read_text())["config"]
    # The tuned loop settings of Pendulum-v1 (vimpc.tuning.LOOP_TUNING).
    assert config["rollouts_per_sample"] == 5 and config["hidden"] == [200, 200, 200]
    row = json.loads((tmp_path / "metrics.jsonl").read_text().splitlines()[0])
    assert row["steps"] == 4 and row["return"] == payload["random_return"] < 0.0


@pytest.mark.slow
def test_inverted_pendulum_mppi_keeps_the_pole_up_with_the_simulator():
    # vimpc run --env's setting: gymnasium's 1000-step episode, the tuned MPPI and
    # the true simulator. The pole never leaves |angle| <= 0.2 (the alive reward is
    # 1 per step) and the cart stays clear of the rail's ends at +-1.
    from vimpc.experiments.planning import host_closed_loop

    summary = host_closed_loop(
        "gym:InvertedPendulum-v5",
        "mppi",
        episodes=1,
        seed=1,
        overrides=gym_env.run_settings("InvertedPendulum-v5", {}),
    )
    assert summary["steps"] == [1000] and summary["terminated"] == [False]
    assert summary["returns"] == [1000.0]
    assert np.abs(summary["result"][0].states[:, 0]).max() < 0.9


def test_run_settings_pick_the_simulator_for_mujoco_envs():
    assert gym_env.run_settings("InvertedPendulum-v5", {}) == {
        "task.state": "qpos_qvel"
    }
    assert gym_env.run_settings("InvertedPendulum-v5", {"task.state": "obs"}) == {
        "task.state": "obs"
    }
    assert gym_env.run_settings("Pendulum-v1", {"horizon": 5}) == {"horizon": 5}


def test_cost_fn_reference_from_a_file(tmp_path):
    path = tmp_path / "costs.py"
    path.write_text("def effort(s, a, s_next):\n    return (a**2).sum()\n")
    task = make_task("gym:Pendulum-v1", cost_fn=f"{path}:effort")
    state = jnp.zeros(3, jnp.float32)
    assert task.cost(state, jnp.ones(1, jnp.float32), state) == 4.0  # (2 N m)^2
    with pytest.raises(ValueError, match="has no name 'nope'"):
        make_task("gym:Pendulum-v1", cost_fn=f"{path}:nope")
