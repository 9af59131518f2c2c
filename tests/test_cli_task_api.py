"""``--task`` / ``--planner MODULE:NAME`` on the command line: the examples, null success, errors.

The runs are short (a few steps, few samples): they check the plumbing, not control
quality (the pendulum's swing-up results are in docs/tasks.md).
"""

import json
from pathlib import Path

import pytest

from vimpc import cli

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
PENDULUM = EXAMPLES / "pendulum.py"
MIXTURE_MPPI = EXAMPLES / "mixture_mppi.py"

GOOD = """
import jax.numpy as jnp
from vimpc.tasks import task_from_functions

def make():
    return task_from_functions(
        "integrator", lambda x, u: x + 0.1 * u, lambda x, u, xn: jnp.sum(xn**2),
        initial_state=jnp.ones(2), action_low=[-1.0, -1.0], action_high=[1.0, 1.0],
        horizon=4, episode_length=3,
    )

task = make()
number = 3
"""

BAD_SHAPE = GOOD.replace("lambda x, u: x + 0.1 * u", "lambda x, u: jnp.zeros(3)")

SHORT = ("--set", "num_samples=16", "--set", "num_iterations=1")


def run(capsys, *argv):
    code = cli.main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture
def modules(tmp_path):
    (tmp_path / "good.py").write_text(GOOD)
    (tmp_path / "bad_shape.py").write_text(BAD_SHAPE)
    (tmp_path / "broken.py").write_text("import no_such_module_for_vimpc_tests\n")
    return tmp_path


def test_run_the_pendulum_example(capsys, tmp_path):
    code, out, _ = run(
        capsys,
        "run",
        "--task",
        f"{PENDULUM}:pendulum",
        "--planner",
        "mppi",
        "--episodes",
        "2",
        *SHORT,
        "--set",
        "horizon=8",
        "--set",
        "task.episode_length=6",
        "--out",
        tmp_path / "run",
        "--json",
    )
    summary = json.loads(out)
    assert code == 0 and summary["task"] == "pendulum" and summary["episodes"] == 2
    assert summary["success_rate"] in (0.0, 0.5, 1.0)
    stored = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert stored["task_spec"] == f"{PENDULUM}:pendulum"
    assert stored["settings"]["task.episode_length"] == 6


def test_run_the_example_planner_on_the_example_task(capsys, tmp_path):
    # A planner from one user file (examples/mixture_mppi.py), its settings by --set.
    code, out, err = run(
        capsys,
        "run",
        "--task",
        f"{PENDULUM}:pendulum",
        "--planner",
        f"{MIXTURE_MPPI}:mixture_mppi",
        "--episodes",
        "1",
        *SHORT,
        "--set",
        "num_components=2",
        "--set",
        "horizon=8",
        "--set",
        "task.episode_length=4",
        "--out",
        tmp_path / "run",
        "--json",
    )
    assert code == 0, err
    summary = json.loads(out)
    assert summary["planner"] == f"{MIXTURE_MPPI}:mixture_mppi"
    assert summary["episodes"] == 1 and summary["steps_without_finite_cost"] == 0
    # An unknown setting of the user's factory names the key and the valid ones.
    code, out, err = run(
        capsys,
        "run",
        "--task",
        f"{PENDULUM}:pendulum",
        "--planner",
        f"{MIXTURE_MPPI}:mixture_mppi",
        "--set",
        "kappa=1",
    )
    assert code == 2 and "'kappa'" in err and "num_components" in err


def test_build_planner_takes_a_reference_like_a_name():
    from vimpc.planners import build_planner, get_factory

    spec = f"{MIXTURE_MPPI}:mixture_mppi"
    planner = build_planner(spec, horizon=5, action_dim=2, overrides={"num_samples": 8})
    assert planner.horizon == 5 and planner.action_dim == 2
    assert get_factory(spec) is get_factory(spec)  # the file is imported once


@pytest.mark.parametrize(
    "planner, needle",
    [
        ("missing.py:f", "no such file 'missing.py'"),
        ("no_such_module_for_vimpc_tests:f", "ModuleNotFoundError"),
        (f"{MIXTURE_MPPI}:nope", "has no name 'nope'; planners there: mixture_mppi"),
        (f"{PENDULUM}:dynamics", "must take the keywords horizon and action_dim"),
        (f"{PENDULUM}:pendulum", "needs a factory function, got FunctionTask"),
        ("nope", "valid planners: "),
    ],
)
def test_bad_planner_references_exit_2_with_one_line(capsys, planner, needle):
    code, out, err = run(
        capsys, "run", "--task", "pointmass_obstacles", "--planner", planner
    )
    lines = err.strip().splitlines()
    assert code == 2 and out == ""
    assert len(lines) == 1 and lines[0].startswith("vimpc") and needle in lines[0]
    assert "Traceback" not in err


def test_a_task_without_success_reports_null(capsys, modules, monkeypatch):
    monkeypatch.chdir(modules)
    argv = ["run", "--task", "good.py:make", "--planner", "cem", "--episodes", "2"]
    code, out, _ = run(capsys, *argv, *SHORT, "--out", "out", "--json")
    assert code == 0 and '"success_rate": null' in out and "NaN" not in out
    assert json.loads(out)["success_rate"] is None
    stored = (modules / "out" / "summary.json").read_text()
    assert '"success_rate": null' in stored and "NaN" not in stored
    # The text summary says so instead of failing on the format.
    code, out, _ = run(capsys, *argv, *SHORT, "--out", "out2")
    assert code == 0 and "success n/a" in out


def test_plan_accepts_a_module_reference(capsys, modules, monkeypatch):
    monkeypatch.chdir(modules)
    code, out, _ = run(
        capsys, "plan", "--task", "good.py:task", "--planner", "cem", *SHORT, "--json"
    )
    payload = json.loads(out)
    assert code == 0 and payload["task"] == "integrator" and payload["modes"] is None


@pytest.mark.parametrize("command", ["run", "plan", "train"])
@pytest.mark.parametrize(
    "task, needle",
    [
        ("missing.py:task", "no such file 'missing.py'"),
        ("no_such_module_for_vimpc_tests:task", "ModuleNotFoundError"),
        ("broken.py:task", "importing 'broken.py' failed: ModuleNotFoundError"),
        ("good.py:nope", "has no name 'nope'; tasks there: task"),
        ("good.py:number", "'number' is a int, not a Task"),
        (
            "bad_shape.py:task",
            r"dynamics must return next_state of shape (2,) (the shape of "
            r"initial_state), got shape (3,)",
        ),
        ("nope", "valid tasks: "),
    ],
)
def test_bad_task_references_exit_2_with_one_line(
    capsys, modules, monkeypatch, command, task, needle
):
    monkeypatch.chdir(modules)
    code, out, err = run(capsys, command, "--task", task, "--planner", "cem")
    lines = err.strip().splitlines()
    assert code == 2 and out == ""
    assert len(lines) == 1 and lines[0].startswith("vimpc") and needle in lines[0]
    assert "Traceback" not in err


def test_bad_task_field_exits_2(capsys, modules, monkeypatch):
    monkeypatch.chdir(modules)
    code, _, err = run(
        capsys,
        "run",
        "--task",
        "good.py:task",
        "--planner",
        "cem",
        "--set",
        "task.nope=1",
    )
    # One line naming the field and listing the task's settable ones.
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "has no field 'nope'" in err and "episode_length" in err


def test_train_accepts_a_module_reference(capsys, modules, monkeypatch):
    # One random and one MPC episode of 3 steps with a tiny model: the plumbing only.
    monkeypatch.chdir(modules)
    settings = (
        "hidden=8",
        "num_members=2",
        "rollouts_per_sample=2",
        "train.max_epochs=1",
        "planner.num_samples=8",
        "planner.num_iterations=1",
    )
    code, out, err = run(
        capsys,
        "train",
        "--task",
        "good.py:task",
        "--planner",
        "cem",
        "--episodes",
        "1",
        *(arg for s in settings for arg in ("--set", s)),
        "--json",
    )
    assert code == 0, err
    summary = json.loads(out)
    assert summary["task"] == "good.py:task" and summary["episodes"] == 1
    assert Path(summary["out"]) == Path("runs/train/task-cem-s0")
    rows = (modules / summary["out"] / "metrics.jsonl").read_text().splitlines()
    # The task has no success criterion, so the rows carry none.
    assert len(rows) == 2 and not any("success" in json.loads(r) for r in rows)


def test_train_with_zero_mpc_episodes_writes_its_figure(capsys, modules, monkeypatch):
    # Only the random episode: the learning-curve figure has no curve to label and
    # must not warn (warnings are errors here).
    monkeypatch.chdir(modules)
    settings = (
        "hidden=8",
        "num_members=2",
        "rollouts_per_sample=2",
        "train.max_epochs=1",
    )
    code, out, err = run(
        capsys,
        "train",
        "--task",
        "good.py:task",
        "--planner",
        "cem",
        "--episodes",
        "0",
        *(arg for s in settings for arg in ("--set", s)),
        "--json",
    )
    assert code == 0, err
    summary = json.loads(out)
    assert summary["episodes"] == 0 and summary["returns"] == []
