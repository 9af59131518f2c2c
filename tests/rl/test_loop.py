"""MBRL loop: kill-and-resume equals an uninterrupted run; clear errors."""

import json

import jax
import numpy as np
import pytest

from vimpc.rl import LoopConfig, apply_overrides, train
from vimpc.rl.loop import TIMING_FIELDS

SMALL = (
    "episodes=2",
    "hidden=16",
    "num_members=2",
    "rollouts_per_sample=2",
    "planner.num_samples=16",
    "planner.num_iterations=2",
    "planner.horizon=5",
    "train.max_epochs=2",
    "task.episode_length=12",
)


def small_config(planner="pets"):
    return apply_overrides(LoopConfig(task="cartpole_swingup", planner=planner), SMALL)


@pytest.fixture(autouse=True)
def _standard_promotion():
    # The foundation planner (planners/sampling.py, PlanInfo.mean_cost) divides a float
    # by an int32 count, which the strict mode of conftest.py rejects; the MBRL loop
    # itself is strict-clean (tests/models). Remove once sampling.py casts the count.
    with jax.numpy_dtype_promotion("standard"):
        yield


class KilledError(Exception):
    pass


def strip_timing(rows):
    return [{k: v for k, v in row.items() if k not in TIMING_FIELDS} for row in rows]


def test_kill_mid_episode_and_resume_equals_uninterrupted(tmp_path):
    config = small_config()
    key = jax.random.key(0)
    full, _ = train(key, config, out_dir=tmp_path / "full")

    def kill(event):
        # Interrupt the second MPC episode (episode index 2) half way through.
        if event["event"] == "step" and event["episode"] == 2 and event["t"] == 5:
            raise KilledError

    with pytest.raises(KilledError):
        train(key, config, out_dir=tmp_path / "cut", progress_fn=kill)
    partial = [
        json.loads(x)
        for x in (tmp_path / "cut" / "metrics.jsonl").read_text().splitlines()
    ]
    assert len(partial) == 2  # random episode + first MPC episode were checkpointed
    resumed, _ = train(
        jax.random.key(123), config, out_dir=tmp_path / "cut", resume=True
    )
    assert resumed.episode == full.episode == 3
    assert strip_timing(resumed.metrics) == strip_timing(full.metrics)
    np.testing.assert_array_equal(resumed.buffer.states, full.buffer.states)
    for a, b in zip(
        jax.tree.leaves(resumed.model), jax.tree.leaves(full.model), strict=True
    ):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(
        jax.random.key_data(resumed.key), jax.random.key_data(full.key)
    )


def test_checkpoint_from_other_config_is_rejected(tmp_path):
    config = apply_overrides(small_config(), ["episodes=0"])
    train(jax.random.key(0), config, out_dir=tmp_path)
    other = apply_overrides(config, ["rollouts_per_sample=3"])
    with pytest.raises(
        ValueError,
        match=r"different configuration: rollouts_per_sample \(2 in the checkpoint, 3 now\)",
    ):
        train(jax.random.key(0), other, out_dir=tmp_path, resume=True)
    with pytest.raises(ValueError, match="no checkpoint"):
        train(jax.random.key(0), config, out_dir=tmp_path / "nothing", resume=True)
