"""``vimpc.load(RUN_DIR)``: the learned model and a controller that acts as in training."""

import importlib.metadata
import json
import shutil
import subprocess
import sys

import jax
import numpy as np
import pytest

import vimpc
from vimpc.rl import checkpoint as ckpt


@pytest.fixture(autouse=True)
def _standard_promotion():
    # The planner's float-by-int32 division (see tests/rl/conftest.py).
    with jax.numpy_dtype_promotion("standard"):
        yield


@pytest.fixture(scope="module")
def loaded(tiny_run):
    # One LoadedRun for the module: its jitted act compiles once.
    return vimpc.load(tiny_run)


def last_episode_keys(run):
    """The keys the loop of rl/loop.py gave the run's last episode.

    ``train`` splits the seed's key into ``(key_model, key_loop)`` and every episode
    splits the loop key into ``(key_next, key_fit, key_episode)``.
    """
    _, key = jax.random.split(jax.random.key(run.seed))
    for _ in range(run.episode):
        key, _, key_episode = jax.random.split(key, 3)
    return key_episode


def test_import_vimpc_is_light_and_has_a_version():
    code = (
        "import sys, vimpc; "
        "assert 'jax' not in sys.modules and 'numpy' not in sys.modules; "
        "print(vimpc.__version__)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == importlib.metadata.version("vimpc")
    assert vimpc.__file__ is not None  # a regular package, not a namespace one
    assert "load" in dir(vimpc) and "load" in vimpc.__all__
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        vimpc.nope  # noqa: B018


def test_load_gives_the_training_run(tiny_run):
    run = vimpc.load(tiny_run)
    meta = json.loads((tiny_run / "config.json").read_text())
    assert run.config.to_dict() == meta["config"] and run.seed == meta["seed"] == 3
    assert run.episode == 3 and run.buffer.size == 3 * 12
    rows = [
        json.loads(x) for x in (tiny_run / "metrics.jsonl").read_text().splitlines()
    ]
    assert list(run.metrics["kind"]) == ["random", "mpc", "mpc"]
    np.testing.assert_array_equal(run.returns, [r["return"] for r in rows[1:]])
    assert run.task.name == "cartpole_swingup" and run.planner.horizon == 5


def test_the_controller_acts_exactly_as_in_training(loaded):
    run = loaded
    length = run.task.episode_length
    key_episode = last_episode_keys(run)
    # The first two steps of the last episode, from its recorded states, with the
    # keys of control.run_host_episode: (reset, ctrl, loop), each step (plan, env).
    _, key_ctrl, key_loop = jax.random.split(key_episode, 3)
    states = run.buffer.states[-length:]
    actions = run.buffer.actions[-length:]
    ctrl_state = run.init(key_ctrl)
    for t, key_t in enumerate(jax.random.split(key_loop, length)[:2]):
        key_plan, _ = jax.random.split(key_t)
        action, ctrl_state, info = run.act(key_plan, states[t], ctrl_state)
        assert action.shape == (run.task.action_dim,)
        np.testing.assert_array_equal(np.asarray(action), actions[t])
        assert int(ctrl_state.step) == t + 1 and int(info.num_finite) > 0
    # The whole episode again in the true environment: the same actions and return.
    episode = run.run_episode(key_episode)
    np.testing.assert_array_equal(episode.actions, actions)
    assert episode.total_return == run.returns[-1]


def test_act_from_a_new_state_is_finite_and_deterministic(loaded):
    run = loaded
    state = np.asarray([0.3, -0.2, 1.0, 0.5], np.float32)
    key = jax.random.key(11)
    a1, s1, _ = run.act(key, state)
    a2, _, _ = run.act(key, state)
    a3, _, _ = run.act(jax.random.key(12), state)
    assert a1.shape == (run.task.action_dim,) and np.isfinite(a1).all()
    assert np.all(np.abs(np.asarray(a1)) <= 1.0)
    np.testing.assert_array_equal(a1, a2)
    assert not np.array_equal(a1, a3)  # another key, other samples
    assert int(s1.step) == 1


def test_load_refuses_what_is_not_a_run(tmp_path, tiny_run):
    with pytest.raises(ValueError, match="not a vimpc run directory"):
        vimpc.load(tmp_path)
    (tmp_path / "config.json").write_text("[1, 2]")
    with pytest.raises(ValueError, match="not a vimpc run config"):
        vimpc.load(tmp_path)
    damaged = tmp_path / "damaged"
    shutil.copytree(tiny_run, damaged)
    (damaged / ckpt.CHECKPOINT).write_bytes(b"\0" * 10)
    with pytest.raises(ValueError, match="not a vimpc checkpoint manifest"):
        vimpc.load(damaged)
