"""``vimpc train --planner sac``: bad input -> one line, exit 2; a tiny run and resume."""

import json

import pytest

from vimpc.cli import main


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (
            ["--env", "CartPole-v1"],
            "'CartPole-v1': vimpc needs a 1-D Box action space, got Discrete(2)",
        ),
        (["--env", "Pendulum-v1", "--set", "bogus=1"], "unknown setting 'bogus'"),
        (
            ["--env", "Pendulum-v1", "--set", "sac.bogus=1"],
            "unknown setting 'sac.bogus'",
        ),
        (
            ["--env", "Pendulum-v1", "--set", "sac.reward_scale=0"],
            "sac.reward_scale must be > 0",
        ),
        ([], "--env or --task is required"),
        (["--env", "NoSuchEnv-v0"], "unknown gymnasium environment 'NoSuchEnv-v0'"),
    ],
)
def test_bad_input_exits_2_with_one_line(argv, needle, capsys, tmp_path):
    out = tmp_path / "run"
    code = main(["train", "--planner", "sac", *argv, "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2
    assert needle in err
    assert err.count("\n") == 1 and err.startswith("vimpc train: error:")
    assert not out.exists()


TINY = [
    "--set",
    "total_steps=60",
    "--set",
    "random_steps=40",
    "--set",
    "task.episode_length=20",
    "--set",
    "sac.hidden_width=8",
    "--set",
    "sac.batch_size=8",
]


@pytest.mark.slow
def test_tiny_run_writes_the_train_json_and_resumes(capsys, tmp_path):
    out = tmp_path / "run"
    argv = ["train", "--planner", "sac", "--env", "Pendulum-v1", "--json"]
    assert main([*argv, *TINY, "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["planner"] == "sac" and summary["task"] == "gym:Pendulum-v1"
    # 40 random steps (2 episodes of 20), then one policy episode of 20.
    assert summary["episodes"] == 1 and summary["total_steps"] == 60
    assert len(summary["returns"]) == len(summary["eval_returns"]) == 1
    rows = [
        json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()
    ]
    assert [r["kind"] for r in rows] == ["random", "random", "sac"]
    assert rows[1]["updates"] == 40 and rows[2]["updates"] == 20
    # Resuming a finished run (no --planner: the run directory says sac) changes
    # nothing and reports the same returns.
    assert main(["train", "--resume", str(out), "--json"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["returns"] == summary["returns"]
    # A second run into the same directory is refused.
    assert main([*argv, *TINY, "--out", str(out)]) == 2
    assert "already holds a run" in capsys.readouterr().err
