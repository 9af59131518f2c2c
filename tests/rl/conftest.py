"""A tiny finished ``vimpc train`` run, shared by the checkpoint and load tests."""

import jax
import pytest

from vimpc import cli

#: 1 random + 2 MPC episodes of 12 steps with a 2 x 16 ensemble: seconds on 2 cores.
TINY_SETTINGS = (
    "hidden=16",
    "num_members=2",
    "rollouts_per_sample=2",
    "planner.num_samples=16",
    "planner.num_iterations=2",
    "planner.horizon=5",
    "train.max_epochs=2",
    "task.episode_length=12",
)


def tiny_train_argv(out, *, seed=3):
    """``vimpc train`` arguments of the tiny run, writing to ``out``."""
    argv = ["train", "--task", "cartpole_swingup", "--planner", "pets"]
    argv += ["--episodes", "2", "--seed", str(seed), "--out", str(out)]
    for setting in TINY_SETTINGS:
        argv += ["--set", setting]
    return argv


@pytest.fixture
def tiny_argv():
    """:func:`tiny_train_argv`, for tests that start their own runs."""
    return tiny_train_argv


@pytest.fixture(scope="session")
def tiny_run(tmp_path_factory):
    """The directory of a finished tiny run (do not modify it: copy it)."""
    out = tmp_path_factory.mktemp("tiny") / "run"
    # The foundation planner divides a float by an int32 count, which the strict
    # promotion of tests/conftest.py rejects (see tests/rl/test_loop.py); a CLI
    # process runs with JAX's standard promotion, as here.
    with jax.numpy_dtype_promotion("standard"):
        assert cli.main(tiny_train_argv(out)) == 0
    return out
