import json
import math

import pytest

from vimpc import cli


def _reject(token):
    raise ValueError(f"non-standard JSON token {token}")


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
        (
            (
                "run",
                "--task",
                "pointmass_wall",
                "--planner",
                "smc_sis",
                "--set",
                "resampling=systematic",
            ),
            "planner 'smc_sis' has no setting 'resampling'; valid: ",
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


def test_plan_json_mode_mass_of_a_multimodal_planner(capsys, tmp_path):
    # SV-MPC's particles on the three-obstacle toy: the route masses (of the
    # particles, by weight) are a distribution over three-letter routes (one letter
    # per obstacle), and the modes are the routes with at least 10 % of it.
    code, out, _ = run(
        capsys,
        "plan",
        "--task",
        "pointmass_obstacles",
        "--planner",
        "svmpc",
        "--json",
        "--set",
        "num_iterations=2",
        "--out",
        str(tmp_path / "p"),
    )
    payload = json.loads(out, parse_constant=_reject)
    assert code == 0
    assert (payload["task"], payload["planner"], payload["seed"]) == (
        "pointmass_obstacles",
        "svmpc",
        0,
    )
    mass = payload["mode_mass"]
    assert mass and all(len(k) == 3 and set(k) <= {"L", "R"} for k in mass)
    assert all(v >= 0.0 for v in mass.values())
    assert sum(mass.values()) == pytest.approx(1.0, abs=1e-6)
    assert list(mass.values()) == sorted(mass.values(), reverse=True)
    assert payload["modes"] == sum(v >= 0.1 for v in mass.values()) >= 1
    # The particles keep more than one route around the obstacles (their weights,
    # eq. 22, may put nearly all the mass on one of them).
    assert len(mass) >= 2
    assert math.isfinite(payload["best_cost"]) and payload["ess"] >= 1.0 - 1e-6
    assert payload["compile_s"] > 0
    # --out is the folder of the figure and the summary.
    assert payload["figure"] == str(tmp_path / "p" / "plan.png")
    assert (tmp_path / "p" / "plan.png").stat().st_size > 0
    summary = json.loads((tmp_path / "p" / "summary.json").read_text())
    assert {k: summary[k] for k in payload} == payload


def test_plan_out_folder_and_figure_format(capsys, tmp_path):
    # --out is always a folder (a suffix does not make it a file name); --format
    # picks the figure's format, and an unknown one is one error line naming it,
    # before any work, with nothing left behind.
    argv = ["plan", "--task", "pointmass_wall", "--planner", "cem", "--json"]
    argv += ["--set", "num_samples=32", "--set", "num_iterations=1"]
    code, out, _ = run(capsys, *argv, "--out", str(tmp_path / "figs.png"))
    assert code == 0
    payload = json.loads(out)
    assert payload["figure"] == str(tmp_path / "figs.png" / "plan.png")
    # A Gaussian's plan is one route, named by the task.
    ((route, mass),) = payload["mode_mass"].items()
    assert route in ("above", "below") and mass == 1.0 and payload["modes"] == 1
    assert sorted(p.name for p in (tmp_path / "figs.png").iterdir()) == [
        "plan.png",
        "summary.json",
    ]
    code, out, _ = run(capsys, *argv, "--out", str(tmp_path / "svg"), "--format", "svg")
    assert code == 0 and json.loads(out)["figure"] == str(tmp_path / "svg" / "plan.svg")
    assert (tmp_path / "svg" / "plan.svg").read_text().lstrip().startswith("<?xml")
    code, _, err = run(
        capsys, *argv, "--out", str(tmp_path / "bad" / "p"), "--format", "xyz"
    )
    lines = [line for line in err.splitlines() if line.startswith("vimpc: error")]
    assert code == 2 and len(lines) == 1 and "xyz" in lines[0]
    assert not (tmp_path / "bad").exists()


def test_run_json_fields(capsys, tmp_path):
    code, out, err = run(
        capsys,
        "run",
        "--task",
        "pointmass_wall",
        "--planner",
        "mppi",
        "--episodes",
        "3",
        "--seed",
        "4",
        "--json",
        "--set",
        "num_samples=32",
        "--set",
        "num_iterations=1",
        "--out",
        str(tmp_path),
    )
    assert code == 0
    payload = json.loads(out, parse_constant=_reject)  # strict JSON
    types = {
        "task": str,
        "planner": str,
        "episodes": int,
        "seed": int,
        "success_rate": float,
        "mean_cost": float,
        "cost_ci95": float,
        "mean_return": float,
        "ms_per_step_median": float,
        "compile_s": float,
        "steps_without_finite_cost": int,
    }
    assert set(types) <= set(payload)
    for name, kind in types.items():
        assert type(payload[name]) is kind, name
    assert (payload["task"], payload["planner"]) == ("pointmass_wall", "mppi")
    assert (payload["episodes"], payload["seed"]) == (3, 4)
    # Three episodes: the success rate is a count of them.
    assert 0.0 <= payload["success_rate"] <= 1.0
    assert payload["success_rate"] * 3 == pytest.approx(
        round(payload["success_rate"] * 3)
    )
    mean, ci = payload["mean_cost"], payload["cost_ci95"]
    assert math.isfinite(mean) and math.isfinite(ci) and ci >= 0.0
    # pointmass_wall's cost per step is ratio - 1 with ratio >= 0: at least -1 per
    # step over the 50 steps of an episode.
    assert mean >= -50.0
    assert payload["mean_return"] == -mean
    assert payload["ms_per_step_median"] > 0 and payload["compile_s"] > 0
    assert payload["steps_without_finite_cost"] == 0 and "warning" not in err
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert {k: summary[k] for k in payload} == payload
    assert summary["settings"] == {"num_samples": 32, "num_iterations": 1}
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


def test_non_finite_numbers_are_null_in_stdout_and_files(capsys, tmp_path, monkeypatch):
    # A run whose costs are not finite (a broken task): the summary on stdout and
    # summary.json are strict JSON with null where the numbers are NaN or infinite.
    import numpy as np

    from vimpc.control import EpisodeResult
    from vimpc.experiments import planning

    costs = np.array([[np.nan, 1.0, np.inf]])  # [E, T]: two of three non-finite
    result = EpisodeResult(np.zeros((1, 4, 3)), np.zeros((1, 3, 2)), costs, None, None)

    def broken_closed_loop(task_name, planner_name, **kwargs):
        return {
            "task": task_name,
            "planner": planner_name,
            "episodes": 1,
            "seed": 0,
            "success_rate": 0.0,
            "mean_cost": float("nan"),
            "cost_ci95": float("inf"),
            "mean_return": float("nan"),
            "ms_per_step_median": 1.0,
            "compile_s": 1.0,
            "steps_without_finite_cost": 3,
            "nonfinite_costs": 2,
            "num_costs": 3,
            "result": result,
        }

    monkeypatch.setattr(planning, "closed_loop", broken_closed_loop)
    argv = ["run", "--task", "pointmass_wall", "--planner", "cem", "--json"]
    code, out, err = run(capsys, *argv, "--out", str(tmp_path))
    assert code == 0 and "3 MPC steps had no finite cost" in err
    for text in (out, (tmp_path / "summary.json").read_text()):
        payload = json.loads(text, parse_constant=_reject)
        assert payload["mean_cost"] is None and payload["cost_ci95"] is None
        assert payload["mean_return"] is None and payload["success_rate"] == 0.0
    # Some costs were finite: the run is not a failure.
    assert payload["nonfinite_costs"] == 2
