"""SIGINT and SIGTERM sent to ``vimpc run`` and ``vimpc train`` subprocesses.

Each ends with one line on stderr and exit status 130 (SIGINT) or 143 (SIGTERM), no
traceback and no crash; an interrupted ``train`` keeps its completed episodes and
``--resume`` then reproduces the uninterrupted run exactly.
"""

import json
import signal
import subprocess
import sys
import time

import jax
import pytest

import vimpc
from vimpc import cli
from vimpc.rl import checkpoint as ckpt
from vimpc.rl.loop import TIMING_FIELDS

SIGNALS = {"SIGINT": (signal.SIGINT, 130), "SIGTERM": (signal.SIGTERM, 143)}
#: Seconds to wait for a subprocess to start working (imports take ~5 s on 2 cores).
START_TIMEOUT_S = 120


def start(argv):
    return subprocess.Popen(
        [sys.executable, "-m", "vimpc.cli", *map(str, argv)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def interrupt(proc, signum):
    proc.send_signal(signum)
    try:
        out, err = proc.communicate(timeout=START_TIMEOUT_S)
    finally:
        proc.kill()
    return proc.returncode, out, err


def assert_one_line(err, name, code, returncode):
    assert returncode == code, err
    assert "Traceback" not in err and "Segmentation" not in err, err
    assert err.count("interrupted") == 1, err
    # The last line is the message, on a line of its own.
    assert err.endswith("\n") and err.splitlines()[-1].startswith(
        f"vimpc: interrupted by {name}"
    ), err


def rows(run):
    lines = (run / "metrics.jsonl").read_text().splitlines()
    return [
        {k: v for k, v in json.loads(line).items() if k not in TIMING_FIELDS}
        for line in lines
    ]


@pytest.mark.parametrize("name", list(SIGNALS))
def test_run_ends_with_one_line(tmp_path, name):
    signum, code = SIGNALS[name]
    out = tmp_path / "run"
    proc = start(
        ["run", "--task", "pointmass_obstacles", "--planner", "mppi"]
        + ["--episodes", "500", "--out", out]
    )
    # The timestamped progress line is printed once the command has started
    # working (stderr is a pipe, so lines, no bar).
    try:
        first = proc.stderr.readline()
        assert "run: 500 episodes of mppi on pointmass_obstacles: started" in first
    except BaseException:
        proc.kill()
        proc.communicate()
        raise
    returncode, stdout, err = interrupt(proc, signum)
    assert_one_line(first + err, name, code, returncode)
    assert stdout == ""
    assert not (out / "summary.json").exists()  # no result for a cut run


def wait_for_checkpoint(proc, run):
    deadline = time.monotonic() + START_TIMEOUT_S
    while not (run / ckpt.CHECKPOINT).exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "no checkpoint in time"
        time.sleep(0.02)


def test_train_sigint_keeps_the_episodes_and_resume_reproduces_the_run(
    tmp_path, tiny_run, tiny_argv
):
    cut = tmp_path / "cut"
    proc = start(tiny_argv(cut))
    wait_for_checkpoint(proc, cut)  # the random episode is done: now fitting
    returncode, stdout, err = interrupt(proc, signal.SIGINT)
    assert_one_line(err, "SIGINT", 130, returncode)
    assert f"vimpc train --resume {cut}" in err.splitlines()[-1]
    assert stdout == ""
    done = rows(cut)
    assert 1 <= len(done) < 3  # completed episodes kept, the run not finished
    assert not [f for f in cut.iterdir() if f.name.endswith(".tmp")]
    assert len(ckpt.data_files(cut)) == 1
    with jax.numpy_dtype_promotion("standard"):  # as in tests/rl/conftest.py
        assert cli.main(["train", "--resume", str(cut)]) == 0
    assert rows(cut) == rows(tiny_run)
    assert len(rows(cut)) == 3
    assert list(vimpc.load(cut).returns) == list(vimpc.load(tiny_run).returns)


def test_train_sigterm_ends_with_one_line_and_a_loadable_checkpoint(
    tmp_path, tiny_argv
):
    cut = tmp_path / "cut"
    proc = start(tiny_argv(cut))
    wait_for_checkpoint(proc, cut)
    returncode, stdout, err = interrupt(proc, signal.SIGTERM)
    assert_one_line(err, "SIGTERM", 143, returncode)
    assert stdout == ""
    run = vimpc.load(cut)
    assert 1 <= run.episode < 3 and len(rows(cut)) == run.episode
