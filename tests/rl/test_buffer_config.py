"""Replay buffer, config overrides and atomic writes."""

import os

import jax
import numpy as np
import pytest

from vimpc.io import atomic_write_text
from vimpc.rl import LoopConfig, ReplayBuffer, apply_overrides
from vimpc.rl import checkpoint as ckpt
from vimpc.rl.config import upgrade_keys, with_added_keys


def test_buffer_add_and_errors():
    buf = ReplayBuffer.empty(3, 1)
    assert buf.size == 0
    with pytest.raises(ValueError, match="replay buffer is empty"):
        buf.require_data()
    buf2 = buf.add(np.ones((4, 3)), np.zeros((4, 1)), np.ones((4, 3)))
    assert buf2.size == 4 and buf.size == 0  # immutable
    assert buf2.states.dtype == np.float32
    with pytest.raises(ValueError, match=r"\[T, 3\], \[T, 1\], \[T, 3\]"):
        buf2.add(np.ones((4, 2)), np.zeros((4, 1)), np.ones((4, 2)))


def test_overrides_parse_and_roundtrip():
    cfg = apply_overrides(
        LoopConfig(),
        [
            "rollouts_per_sample=5",
            "hidden=64,64",
            "train.max_epochs=7",
            "train.weight_decay=0.0",
            "planner.num_samples=100",
            "planner.init_std=0.3",
            "task.episode_length=50",
            "propagation=tsinf",
        ],
    )
    assert cfg.rollouts_per_sample == 5 and cfg.hidden == (64, 64)
    assert cfg.train.max_epochs == 7 and cfg.train.weight_decay == (0.0,)
    assert dict(cfg.planner_overrides) == {"num_samples": 100, "init_std": 0.3}
    assert dict(cfg.task_overrides) == {"episode_length": 50}
    assert LoopConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="unknown setting 'particles'"):
        apply_overrides(cfg, ["particles=3"])
    with pytest.raises(ValueError, match="key=value"):
        apply_overrides(cfg, ["rollouts_per_sample"])
    with pytest.raises(ValueError, match="train settings"):
        apply_overrides(cfg, ["train.lr=1"])


def test_config_differences_names_fields():
    a = LoopConfig().to_dict()
    b = apply_overrides(LoopConfig(), ["train.batch_size=32", "episodes=3"]).to_dict()
    diffs = ckpt.config_differences(a, b)
    assert len(diffs) == 1 and diffs[0].startswith("train.batch_size")


def test_atomic_write_leaves_no_temp(tmp_path):
    atomic_write_text(tmp_path / "x.json", "hello")
    atomic_write_text(tmp_path / "x.json", "world")
    assert (tmp_path / "x.json").read_text() == "world"
    assert os.listdir(tmp_path) == ["x.json"]


def test_checkpoint_roundtrip(tmp_path):
    tree = {"a": np.arange(3, dtype=np.float32), "b": (np.ones((2, 2), np.float32),)}
    key = jax.random.key(5)
    cfg = LoopConfig().to_dict()
    ckpt.save(
        tmp_path,
        {
            "config": cfg,
            "episode": 4,
            "key": key,
            "model": tree,
            "opt_state": (),
            "buffer": {"states": np.zeros((1, 2))},
            "metrics": [{"x": 1}],
        },
    )
    episode, key2, model, opt, buffer, metrics = ckpt.load(tmp_path, cfg, tree, ())
    assert episode == 4 and metrics == [{"x": 1}]
    np.testing.assert_array_equal(jax.random.key_data(key2), jax.random.key_data(key))
    np.testing.assert_array_equal(model["b"][0], tree["b"][0])
    with pytest.raises(ValueError, match=r"model array 0 has shape \(3,\)"):
        ckpt.load(
            tmp_path, cfg, {"a": np.zeros(4, np.float32), "b": (np.ones((2, 2)),)}, ()
        )


def test_old_num_particles_key_still_loads_and_matches():
    # Run directories written before the rename store "num_particles" (P); they
    # must still load (config.json, result.json) and resume (the checkpoint check).
    config = LoopConfig(rollouts_per_sample=3)
    old = config.to_dict()
    old["num_particles"] = old.pop("rollouts_per_sample")
    assert LoopConfig.from_dict(old) == config
    assert ckpt.config_differences(upgrade_keys(old), config.to_dict()) == []
    # Without the upgrade the two names would count as a difference.
    assert ckpt.config_differences(old, config.to_dict())


def test_runs_written_before_matmul_dtype_load_as_float32_and_a_bad_value_is_named():
    config = LoopConfig()
    old = config.to_dict()
    del old["matmul_dtype"]
    assert LoopConfig.from_dict(old) == config and config.matmul_dtype == "float32"
    now = config.to_dict()
    assert ckpt.config_differences(with_added_keys(old, now), now) == []
    # A run planned with bfloat16 matmuls is a different configuration.
    half = LoopConfig(matmul_dtype="bfloat16").to_dict()
    assert ckpt.config_differences(with_added_keys(half, now), now) == [
        "matmul_dtype ('bfloat16' in the checkpoint, 'float32' now)"
    ]
    # A config without the key (a SAC run's) gets nothing added.
    assert with_added_keys({"total_steps": 5}, {"total_steps": 5}) == {"total_steps": 5}
    with pytest.raises(ValueError, match="matmul_dtype must be one of .*'float64'"):
        LoopConfig(matmul_dtype="float64")
