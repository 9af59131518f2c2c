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
