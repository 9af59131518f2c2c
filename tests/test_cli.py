import json

import pytest

from vimpc import cli


def run(capsys, *argv):
    code = cli.main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_list(capsys):
    code, out, _ = run(capsys, "list", "--json")
    listing = json.loads(out)
    assert (
        code == 0
        and "paets" in listing["planners"]
        and "pointmass_obstacles" in listing["tasks"]
    )


@pytest.mark.parametrize(
    "argv, needle",
    [
        (("run", "--task", "nope", "--planner", "cem"), "valid tasks: "),
        (("run", "--task", "pointmass_wall", "--planner", "nope"), "valid planners: "),
        (
            (
                "plan",
                "--task",
                "pointmass_wall",
                "--planner",
                "cem",
                "--set",
                "novalue",
            ),
            "key=value",
        ),
        (
            ("run", "--task", "pointmass_wall", "--planner", "cem", "--episodes", "0"),
            "--episodes",
        ),
        (
            (
                "run",
                "--task",
                "pointmass_wall",
                "--planner",
                "cem",
                "--set",
                "init_std=-1",
            ),
            "init_std",
        ),
        (("reproduce", "nope"), "unknown reproduction"),
        (("bench", "--only", "nope"), "unknown bench case"),
        (("frobnicate",), "invalid choice"),
    ],
)
def test_bad_input_exits_2_with_one_line(capsys, argv, needle):
    code, _, err = run(capsys, *argv)
    lines = [line for line in err.splitlines() if line.startswith("vimpc: error")]
    assert code == 2 and len(lines) == 1 and needle in lines[0]


def test_plan_json_fields(capsys, tmp_path):
    code, out, _ = run(
        capsys,
        "plan",
        "--task",
        "pointmass_wall",
        "--planner",
        "cem",
        "--json",
        "--set",
        "num_samples=64",
        "--set",
        "num_iterations=2",
        "--out",
        str(tmp_path / "p.png"),
    )
    payload = json.loads(out)
    assert code == 0 and payload["modes"] == 1
    assert set(payload["mode_mass"]) <= {"above", "below"}
    assert (tmp_path / "p.png").exists()


def test_plan_out_folder_and_bad_figure_format(capsys, tmp_path):
    # --out without a suffix is a folder for the default file name; an unknown
    # format is one error line naming it, and nothing half-written is left.
    argv = ["plan", "--task", "pointmass_wall", "--planner", "cem", "--json"]
    argv += ["--set", "num_samples=32", "--set", "num_iterations=1"]
    code, out, _ = run(capsys, *argv, "--out", str(tmp_path / "figs"))
    assert code == 0
    assert json.loads(out)["figure"] == str(
        tmp_path / "figs" / "pointmass_wall-cem-s0.png"
    )
    assert (tmp_path / "figs" / "pointmass_wall-cem-s0.png").exists()
    code, _, err = run(capsys, *argv, "--out", str(tmp_path / "bad" / "p.xyz"))
    lines = [line for line in err.splitlines() if line.startswith("vimpc: error")]
    assert code == 2 and len(lines) == 1 and "xyz" in lines[0]
    assert list((tmp_path / "bad").iterdir()) == []


def test_run_json_fields(capsys, tmp_path):
    code, out, _ = run(
        capsys,
        "run",
        "--task",
        "pointmass_wall",
        "--planner",
        "mppi",
        "--episodes",
        "2",
        "--json",
        "--set",
        "num_samples=32",
        "--set",
        "num_iterations=1",
        "--out",
        str(tmp_path),
    )
    payload = json.loads(out)
    fields = {
        "task",
        "planner",
        "episodes",
        "seed",
        "success_rate",
        "mean_cost",
        "cost_ci95",
        "mean_return",
        "ms_per_step_median",
        "compile_s",
    }
    assert code == 0 and fields <= set(payload)
    assert json.loads((tmp_path / "summary.json").read_text())["episodes"] == 2
    assert not [
        p for p in tmp_path.iterdir() if p.name.startswith(".")
    ]  # no temp files left


def test_plotting_writes_figures(tmp_path):
    import numpy as np

    from vimpc.plotting.planar import episodes_figure
    from vimpc.tasks import make_task

    task = make_task("pointmass_obstacles")
    states = np.zeros((2, 5, 3))
    out = episodes_figure(task, {"a": states, "b": states}, tmp_path / "e.png")
    assert out.exists() and out.stat().st_size > 0
