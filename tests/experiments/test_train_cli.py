"""``vimpc train`` argument handling: bad input -> one-line error, exit status 2."""

import pytest

from vimpc.experiments.train_cli import main


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--task", "nope", "--planner", "pets"], "unknown task 'nope'"),
        (["--task", "cartpole_swingup", "--planner", "nope"], "unknown planner 'nope'"),
        (["--planner", "pets"], "--task is required"),
        (
            ["--task", "cartpole_swingup", "--planner", "pets", "--set", "bogus=1"],
            "unknown setting 'bogus'",
        ),
        (
            [
                "--task",
                "cartpole_swingup",
                "--planner",
                "pets",
                "--set",
                "planner.bogus=1",
            ],
            "no setting 'bogus'",
        ),
        (
            ["--task", "cartpole_swingup", "--planner", "pets", "--episodes", "x"],
            "invalid int",
        ),
        (["--resume", "/nonexistent/run"], "no config.json"),
        # One SMCP run of Piché et al. fig. 4.2 (experiments/smcp_train.py).
        (
            ["--planner", "smcp", "--env", "Pendulum-v1", "--set", "planner=nope"],
            "planner must be one of smc_sir, smc_sis, cem, random_shooting",
        ),
        (
            ["--planner", "smcp", "--env", "Pendulum-v1", "--set", "bogus=1"],
            "unknown setting 'bogus'",
        ),
        (
            ["--planner", "smcp", "--env", "Pendulum-v1", "--episodes", "3"],
            "use --set total_steps=N",
        ),
        (["--planner", "smcp"], "--env or --task is required"),
        (
            ["--planner", "smcp", "--resume", "/nonexistent/run"],
            "not an SMCP run folder (FileNotFoundError)",
        ),
        (
            ["--planner", "smcp", "--resume", "/tmp", "--set", "horizon=3"],
            "--resume continues a run with its own settings",
        ),
    ],
)
def test_bad_input_exits_2_with_one_line(argv, needle, capsys, tmp_path):
    code = main(
        argv + (["--out", str(tmp_path / "run")] if "--resume" not in argv else [])
    )
    err = capsys.readouterr().err
    assert code == 2
    assert needle in err
    assert err.count("\n") == 1 and err.startswith("vimpc train: error:")
    assert not (tmp_path / "run").exists()  # nothing half-written


SMCP_TINY = [
    "total_steps=60",
    "random_steps=40",
    "task.episode_length=20",
    "num_samples=8",
    "horizon=2",
    "num_members=2",
    "hidden=8,8",
    "reward_width=8",
    "reward_depth=1",
    "sac.hidden_width=8",
    "sac.batch_size=8",
]


@pytest.mark.slow
def test_smcp_run_checkpoints_and_resumes_without_planner(capsys, tmp_path):
    import json

    out = tmp_path / "run"
    argv = ["--planner", "smcp", "--env", "Pendulum-v1", "--json", "--out", str(out)]
    for setting in SMCP_TINY:
        argv += ["--set", setting]
    assert main(argv) == 0
    first = json.loads(capsys.readouterr().out)
    assert first["episodes"] == 1 and first["total_steps"] == 60
    # The folder says smcp: --resume alone continues it (here: nothing left to run).
    assert main(["--resume", str(out), "--json"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["returns"] == first["returns"]
    assert main(argv) == 2
    assert "already holds a run" in capsys.readouterr().err
