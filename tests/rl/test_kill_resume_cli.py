"""SIGKILL ``vimpc train`` in the middle of an episode, resume, compare (slow)."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from vimpc.experiments.train_cli import main
from vimpc.rl.loop import TIMING_FIELDS

SETTINGS = [
    "hidden=16",
    "num_members=2",
    "rollouts_per_sample=2",
    "planner.num_samples=64",
    "planner.num_iterations=2",
    "planner.horizon=10",
    "train.max_epochs=2",
    # Long enough (seconds) that the kill below lands inside the next episode.
    "task.episode_length=600",
]


def args(out):
    argv = [
        "--task",
        "cartpole_swingup",
        "--planner",
        "paets",
        "--episodes",
        "3",
        "--seed",
        "4",
        "--out",
        str(out),
    ]
    for s in SETTINGS:
        argv += ["--set", s]
    return argv


def rows(path):
    lines = (path / "metrics.jsonl").read_text().splitlines()
    return [
        {k: v for k, v in json.loads(x).items() if k not in TIMING_FIELDS}
        for x in lines
    ]


@pytest.mark.slow
def test_sigkill_mid_episode_then_resume(tmp_path):
    assert main(args(tmp_path / "full")) == 0
    cut = tmp_path / "cut"
    proc = subprocess.Popen(
        [sys.executable, "-m", "vimpc.experiments.train_cli", *args(cut)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.time() + 600
        # Wait for the second checkpointed episode, then kill at once, while the
        # next one is being fitted or run.
        while time.time() < deadline:
            if (cut / "metrics.jsonl").exists() and len(rows(cut)) >= 2:
                break
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    done = len(rows(cut))
    assert 2 <= done < 4
    assert main(["--resume", str(cut)]) == 0
    assert rows(cut) == rows(tmp_path / "full")
