"""Hardened CLI input handling: bad input, non-finite results, files, progress, help.

Bad input must give exit status 2 and exactly one line on stderr that names the bad
value, before any planning (so these cases take milliseconds); no input may put a
Python traceback in front of the user. Runs that do plan use the smallest settings.
"""

import json
import math
import os
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vimpc import cli, io, progress
from vimpc.experiments.reproduce import REPRODUCTIONS
from vimpc.io import parse_value
from vimpc.planners import PLANNERS
from vimpc.tasks import TASKS

SRC = Path(__file__).resolve().parents[1] / "src"
TINY = ["--set", "num_samples=8", "--set", "num_iterations=1"]


def _reject(token):
    raise ValueError(f"non-standard JSON token {token}")


def strict(text):
    return json.loads(text, parse_constant=_reject)


def run(capsys, *argv):
    code = cli.main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


RUN = ["run", "--task", "pointmass_wall", "--planner", "cem"]
PLAN = ["plan", "--task", "pointmass_wall", "--planner", "cem"]
TRAIN = ["train", "--task", "cartpole_swingup", "--planner", "cem"]

# argv ({file}: an existing regular file) -> a piece of the one error line.
BAD = [
    (["run", "--task", "nope", "--planner", "cem"], "unknown task 'nope'"),
    (["run", "--task", "pointmass_wall", "--planner", "nope"], "unknown planner"),
    ([*RUN, "--set", "num_samples=abc"], "num_samples='abc': expected int, got str"),
    ([*RUN, "--set", "num_samples=1.5"], "num_samples='1.5': expected int, got float"),
    ([*RUN, "--set", "num_samples=true"], "expected int, got bool"),
    ([*RUN, "--set", "planner.num_samples=x"], "planner.num_samples='x': expected"),
    (
        ["run", "--task", "pointmass_wall", "--planner", "mppi"]
        + ["--set", "temperature=hot"],
        "temperature='hot': expected float, got str",
    ),
    (
        ["run", "--task", "pointmass_wall", "--planner", "mppi"]
        + ["--set", "temperature=nan"],
        "temperature='nan': expected float",
    ),
    ([*RUN, "--set", "update_std=yes"], "update_std='yes': expected bool"),
    ([*RUN, "--set", "fill=3"], "fill='3': expected str, got int"),
    ([*RUN, "--set", "fill=bogus"], "fill must be one of"),
    ([*RUN, "--set", "num_samples=0"], "num_samples must be >= 1"),
    ([*RUN, "--set", "task.episode_length=abc"], "task.episode_length='abc'"),
    ([*RUN, "--set", "task.episode_length=0"], "must be >= 1"),
    ([*RUN, "--set", "task.goal=1"], "expected tuple[float, float], got int"),
    ([*RUN, "--set", "task.goal=(1, 2, 3)"], "got tuple[int, int, int]"),
    ([*RUN, "--set", "task.nope=1"], "has no field 'nope'"),
    ([*RUN, "--set", "nope=1"], "has no setting 'nope'"),
    ([*RUN, "--set", "action_dim=3"], "action_dim is the task's"),
    ([*RUN, "--set", "novalue"], "expected key=value"),
    ([*RUN, "--set", "=3"], "expected key=value"),
    ([*RUN, "--episodes", "0"], "--episodes: must be >= 1"),
    ([*RUN, "--episodes", "x"], "--episodes: expected an integer"),
    ([*RUN, "--seed", "-1"], "--seed: must be in"),
    ([*RUN, "--out", "{file}/sub"], "under the file"),
    ([*RUN, "--out", "{file}"], "must be a folder; it is the file"),
    ([*RUN, "--out", ""], "--out is empty"),
    ([*RUN, "--out", "a\0b"], "NUL"),
    (["run", "--task", "halfcheetah", "--planner", "cem"], "use 'vimpc train'"),
    (["run", "--task", "nofile.py:task", "--planner", "cem"], "no such file"),
    (["run", "--task", "vimpc.tasks:nope", "--planner", "cem"], "has no name 'nope'"),
    (["run", "--planner", "cem"], "one of the arguments --task --env is required"),
    ([*RUN, "--env", "Pendulum-v1"], "not allowed with argument"),
    ([*PLAN, "--set", "num_samples=abc"], "num_samples='abc': expected int"),
    ([*PLAN, "--format", "xyz"], "invalid choice: 'xyz'"),
    ([*PLAN, "--out", "{file}/x"], "under the file"),
    (
        ["plan", "--env", "Pendulum-v1", "--planner", "cem", "--set", "num_samples=x"],
        "num_samples='x': expected int",
    ),
    ([*TRAIN, "--set", "num_particles=abc"], "now called 'rollouts_per_sample'"),
    ([*TRAIN, "--set", "train.learning_rate=fast"], "expected float, got str"),
    ([*TRAIN, "--set", "rollouts_per_sample=2.5"], "expected int, got float"),
    ([*TRAIN, "--set", "num_samples=abc"], "num_samples='abc': expected int"),
    ([*TRAIN, "--set", "planner.num_samples=1.5"], "expected int, got float"),
    ([*TRAIN, "--set", "task.episode_length=x"], "task.episode_length='x'"),
    ([*TRAIN, "--set", "hidden=abc"], "expected tuple[int, ...], got tuple[str]"),
    ([*TRAIN, "--set", "bogus=1"], "unknown setting 'bogus'"),
    ([*TRAIN, "--out", "{file}/x"], "under the file"),
    (["describe", "nope"], "unknown name 'nope'"),
    (["describe", "cem", "--kind", "nope"], "invalid choice: 'nope'"),
    (["reproduce", "nope"], "unknown reproduction 'nope'"),
    (["reproduce", "smcp-toy", "--out", "{file}/x"], "under the file"),
    (["demo", "--out", "{file}"], "it is the file"),
    (["bench", "--only", "nope"], "unknown bench case 'nope'"),
    (["bench", "--repeats", "2"], "--repeats must be >= 5"),
    (["bench", "--quick"], "--quick and --out go with --scaling"),
    (["bench", "--scaling", "--only", "smc_sir_pointmass_wall"], "--only does not go"),
    (["bench", "--scaling", "--repeats", "3"], "--repeats must be >= 5"),
    (["bench", "--scaling", "--out", "{file}/x"], "under the file"),
    (["frobnicate"], "invalid choice: 'frobnicate'"),
]


@pytest.fixture
def a_file(tmp_path):
    path = tmp_path / "afile"
    path.write_text("not a folder\n")
    return path


def _one_error_line(code, out, err):
    assert "Traceback" not in err and "Traceback" not in out
    lines = err.splitlines()
    assert code == 2, (code, err)
    assert len(lines) == 1, lines
    assert lines[0].startswith(("vimpc: error: ", "vimpc train: error: ")), lines
    return lines[0]


@pytest.mark.parametrize(("argv", "needle"), BAD, ids=[" ".join(a) for a, _ in BAD])
def test_bad_input_is_one_line_and_exit_2(capsys, tmp_path, a_file, argv, needle):
    argv = [a.replace("{file}", str(a_file)) for a in argv]
    before = sorted(tmp_path.rglob("*"))
    line = _one_error_line(*run(capsys, *argv))
    assert needle in line
    # Nothing written (no --out folder left behind either).
    assert sorted(tmp_path.rglob("*")) == before


def test_value_errors_name_the_key_the_value_and_the_type(capsys):
    line = _one_error_line(*run(capsys, *RUN, "--set", "num_samples=12abc"))
    assert "num_samples" in line and "12abc" in line and "int" in line


# Inputs that fail validation before any planning, generated.
INT_KEYS = ("num_samples", "num_iterations", "horizon", "task.episode_length")
FLOAT_KEYS = ("init_std", "smoothing", "task.max_step")


def _not_int(text):
    value = parse_value(text)
    return not isinstance(value, int) or isinstance(value, bool)


def _not_float(text):
    value = parse_value(text)
    if isinstance(value, str) and value.strip().lower() in ("inf", "+inf", "-inf"):
        return False
    is_number = isinstance(value, int | float) and not isinstance(value, bool)
    return not is_number or math.isnan(value)


_TEXT = st.text(st.characters(blacklist_categories=("Cs",)), max_size=24)
# Not a MODULE:NAME reference (that would import a module), not an option and no
# valid name: Hypothesis also draws the string constants of the code it sees, and
# once drew "paets-table2", whose full reproduction then ran for hours.
_VALID_NAMES = set(TASKS) | set(PLANNERS) | set(REPRODUCTIONS)
_NAME = st.text(st.characters(blacklist_categories=("Cs",)), max_size=24).filter(
    lambda s: ":" not in s and not s.startswith("-") and s not in _VALID_NAMES
)
_KEY = st.from_regex(r"(planner\.)?[a-z][a-z0-9_]{0,15}", fullmatch=True)


def _cem_keys():
    from vimpc.settings import planner_rows

    return set(planner_rows("cem"))


_BAD_ARGV = st.one_of(
    st.tuples(st.sampled_from(INT_KEYS), _TEXT.filter(_not_int)).map(
        lambda kv: [*RUN, "--set", f"{kv[0]}={kv[1]}"]
    ),
    st.tuples(st.sampled_from(FLOAT_KEYS), _TEXT.filter(_not_float)).map(
        lambda kv: [*PLAN, "--set", f"{kv[0]}={kv[1]}"]
    ),
    st.tuples(
        st.sampled_from(("num_samples", "planner.horizon")), _TEXT.filter(_not_int)
    ).map(lambda kv: [*TRAIN, "--set", f"{kv[0]}={kv[1]}"]),
    _KEY.filter(lambda k: k.removeprefix("planner.") not in _cem_keys()).map(
        lambda key: [*RUN, "--set", f"{key}=1"]
    ),
    _NAME.map(lambda name: ["run", "--task", name, "--planner", "cem"]),
    _NAME.map(lambda name: ["plan", "--task", "pointmass_wall", "--planner", name]),
    _NAME.map(lambda name: ["reproduce", name]),
    _TEXT.map(lambda sub: [*RUN, "--out", "{file}/" + sub]),
    _TEXT.map(lambda sub: [*TRAIN, "--out", "{file}/" + sub]),
)


@settings(
    max_examples=60,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(argv=_BAD_ARGV)
def test_generated_bad_input_is_one_line_and_exit_2(capsys, a_file, argv):
    # Validated before planning: each example takes milliseconds.
    argv = [a.replace("{file}", str(a_file)) for a in argv]
    code, out, err = run(capsys, *argv)
    _one_error_line(code, out, err)
    assert out == ""


# Non-finite costs: a task whose cost is NaN from its third step on.
NAN_TASKS = textwrap.dedent(
    """
    import jax.numpy as jnp

    from vimpc.tasks import task_from_functions


    def dynamics(x, u):  # x = (position, step counter)
        return jnp.stack([x[0] + 0.1 * u[0], x[1] + 1.0])


    def some_nan(x, u, x_next):  # NaN from the third step on
        return jnp.where(x[1] >= 2.0, jnp.nan, x[0] ** 2)


    some = task_from_functions("some_nan", dynamics, some_nan, initial_state=[1.0, 0.0],
        action_low=[-1.0], action_high=[1.0], horizon=3, episode_length=4)
    """
)


@pytest.fixture(scope="module")
def nan_tasks(tmp_path_factory):
    path = tmp_path_factory.mktemp("nan") / "nan_tasks.py"
    path.write_text(NAN_TASKS)
    return path


def test_python_api_flags_nonfinite_costs_with_one_warning(nan_tasks):
    from vimpc.experiments.planning import NonFiniteCostWarning, closed_loop

    with pytest.warns(NonFiniteCostWarning) as record:
        summary = closed_loop(
            f"{nan_tasks}:some",
            "cem",
            episodes=2,
            overrides={"num_samples": 4, "num_iterations": 1},
            timing_steps=1,
        )
    ours = [w for w in record if issubclass(w.category, NonFiniteCostWarning)]
    assert len(ours) == 1
    # Steps 2 and 3 of each of 2 episodes of 4 steps.
    assert (summary["nonfinite_costs"], summary["num_costs"]) == (4, 8)
    assert "4 of 8 step costs" in str(ours[0].message)
    assert math.isnan(summary["mean_cost"])


@pytest.fixture
def fake_run(monkeypatch):
    """Make `vimpc run` use closed-loop results with the given step costs [E, T]."""
    from vimpc.control import EpisodeResult
    from vimpc.experiments import planning

    def install(costs):
        costs = np.asarray(costs, np.float64)
        num, length = costs.shape
        result = EpisodeResult(
            np.zeros((num, length + 1, 3)),
            np.zeros((num, length, 2)),
            costs,
            None,
            None,
        )
        nonfinite = int(np.sum(~np.isfinite(costs)))

        def closed_loop(task_name, planner_name, **kwargs):
            total = costs.sum(axis=1)
            return {
                "task": task_name,
                "planner": planner_name,
                "episodes": num,
                "seed": 0,
                "success_rate": 0.0,
                "mean_cost": float(total.mean()),
                "cost_ci95": float(total.std()),
                "mean_return": -float(total.mean()),
                "ms_per_step_median": 1.0,
                "compile_s": 1.0,
                "steps_without_finite_cost": 0,
                "nonfinite_costs": nonfinite,
                "num_costs": costs.size,
                "result": result,
            }

        monkeypatch.setattr(planning, "closed_loop", closed_loop)

    return install


def test_run_with_no_finite_cost_exits_1_and_keeps_strict_json(
    capsys, fake_run, tmp_path
):
    fake_run([[np.nan, np.inf, np.nan], [np.nan, np.nan, -np.inf]])
    code, out, err = run(capsys, *RUN, "--json", "--out", tmp_path, "--quiet")
    assert code == 1 and "Traceback" not in err
    (line,) = err.splitlines()
    assert line == (
        "vimpc: error: no step cost of the run was finite (6 NaN or infinite); "
        f"results in {tmp_path}"
    )
    for text in (out, (tmp_path / "summary.json").read_text()):
        payload = strict(text)
        assert payload["mean_cost"] is None and payload["mean_return"] is None
        assert payload["nonfinite_costs"] == payload["num_costs"] == 6
    costs = np.load(tmp_path / "trajectories.npz")["costs"]
    assert costs.shape == (2, 3) and not np.isfinite(costs).any()


def test_run_with_some_finite_costs_exits_0(capsys, fake_run, tmp_path):
    fake_run([[np.nan, 1.0, 2.0]])
    code, out, err = run(capsys, *RUN, "--json", "--out", tmp_path, "--quiet")
    assert code == 0 and err == ""
    assert strict(out)["nonfinite_costs"] == 1 and strict(out)["mean_cost"] is None


def test_plan_with_no_finite_cost_exits_1(capsys, tmp_path, monkeypatch):
    # The plan of a task whose every cost is NaN (num_finite 0, best cost +inf).
    from vimpc.experiments import planning
    from vimpc.tasks import make_task

    def open_loop(task_name, planner_name, **kwargs):
        return {
            "task": make_task("cartpole_swingup"),
            "planner_name": planner_name,
            "controls": np.zeros((3, 1)),
            "plan_states": np.full((4, 4), np.nan),
            "sample_states": np.full((5, 4, 4), np.nan),
            "sample_weights": np.full(5, 0.2),
            "best_cost": float("inf"),
            "ess": 5.0,
            "num_finite": 0,
            "compile_s": 1.0,
        }

    monkeypatch.setattr(planning, "open_loop", open_loop)
    argv = ["plan", "--task", "cartpole_swingup", "--planner", "cem", "--json"]
    code, out, err = run(capsys, *argv, "--out", tmp_path, "--quiet")
    assert code == 1 and "no sample of the plan had a finite cost" in err
    assert len(err.splitlines()) == 1 and strict(out)["best_cost"] is None
    assert strict((tmp_path / "summary.json").read_text())["best_cost"] is None


# Files.
def test_atomic_writes_get_the_umask_mode_and_keep_an_existing_files_mode(tmp_path):
    old = os.umask(0o027)
    try:
        assert io.current_umask() == 0o027
        new = io.write_json(tmp_path / "new.json", {"a": 1})
        assert stat.S_IMODE(new.stat().st_mode) == 0o640
        existing = tmp_path / "existing.json"
        existing.write_text("{}")
        existing.chmod(0o604)
        io.write_json(existing, {"b": 2})
        assert stat.S_IMODE(existing.stat().st_mode) == 0o604
        os.umask(0o002)
        npz = io.write_npz(tmp_path / "a.npz", {"x": np.arange(3)})
        assert stat.S_IMODE(npz.stat().st_mode) == 0o664
        assert np.load(npz)["x"].tolist() == [0, 1, 2]
    finally:
        os.umask(old)
    assert strict(existing.read_text()) == {"b": 2}
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_ensure_dir_creates_checks_and_reports_what_it_made(tmp_path, a_file):
    made = io.ensure_dir(tmp_path / "a" / "b")
    assert made == [tmp_path / "a", tmp_path / "a" / "b"]
    assert io.ensure_dir(tmp_path / "a") == []
    with pytest.raises(ValueError, match="under the file"):
        io.ensure_dir(a_file / "x" / "y")
    io.remove_empty_dirs(made)
    assert not (tmp_path / "a").exists()


def test_run_out_writes_trajectories_figures_and_progress_lines(capsys, tmp_path):
    argv = ["run", "--task", "pointmass_wall", "--planner", "mppi", "--json"]
    # The planner key with its planner. prefix and a task field, as train takes them.
    argv += ["--set", "planner.num_samples=8", "--set", "num_iterations=1"]
    argv += ["--set", "task.episode_length=5", "--episodes", "2"]
    code, out, err = run(capsys, *argv, "--out", tmp_path / "r")
    assert code == 0
    payload = strict(out)
    data = np.load(tmp_path / "r" / "trajectories.npz")
    assert data["states"].shape == (2, 6, 3)  # [E, T + 1, nx]
    assert data["actions"].shape == (2, 5, 2)  # [E, T, nu]
    assert data["costs"].shape == (2, 5) and data["steps"].tolist() == [5, 5]
    assert np.all(np.abs(data["actions"]) <= 1.0)
    # The costs in the file are the run's: their episode sums give mean_cost.
    assert data["costs"].sum(axis=1).mean() == pytest.approx(payload["mean_cost"])
    figures = [Path(f) for f in payload["figures"]]
    assert [f.name for f in figures] == ["episodes.png", "paths.png"]
    assert all(f.read_bytes()[:4] == b"\x89PNG" for f in figures)
    assert strict((tmp_path / "r" / "summary.json").read_text())["settings"] == {
        "num_samples": 8,
        "num_iterations": 1,
        "task.episode_length": 5,
    }
    # stderr is not a terminal: plain lines, each with a timestamp, no \r.
    assert "\r" not in err and err.strip()
    for line in err.splitlines():
        assert line[:4].isdigit() and line[4] == "-" and line[10] == " ", line


def test_run_without_matplotlib_says_so_once_and_writes_the_data(
    capsys, fake_run, tmp_path, monkeypatch
):
    for name in [m for m in sys.modules if m.startswith(("matplotlib", "vimpc.plot"))]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import fails
    monkeypatch.setattr(cli, "_NOTES", set())
    fake_run([[1.0, 2.0, 3.0]])
    for out in (tmp_path / "a", tmp_path / "b"):
        code, _, err = run(capsys, *RUN, "--quiet", "--out", out)
        assert code == 0
        assert strict((out / "summary.json").read_text())["figures"] == []
        assert np.load(out / "trajectories.npz")["costs"].tolist() == [[1.0, 2.0, 3.0]]
        # Said once per process: on the first run only.
        assert err.count("matplotlib is not installed") == (out.name == "a")
        assert len(err.splitlines()) == (out.name == "a")


def test_plan_of_a_task_that_is_not_2d_draws_a_generic_figure(capsys, tmp_path):
    argv = ["plan", "--task", "cartpole_swingup", "--planner", "cem", *TINY]
    code, out, err = run(capsys, *argv, "--set", "horizon=4", "--out", tmp_path)
    assert code == 0 and "routes n/a" in out and "None" not in out
    assert (tmp_path / "plan.png").read_bytes()[:4] == b"\x89PNG"
    summary = strict((tmp_path / "summary.json").read_text())
    assert summary["modes"] is None and summary["figure"] == str(tmp_path / "plan.png")


# Progress.
class _Terminal:
    def __init__(self):
        self.chunks = []

    def write(self, text):
        self.chunks.append(text)
        return len(text)

    def flush(self):
        pass

    def isatty(self):
        return True


def test_progress_is_a_bar_on_a_terminal_lines_otherwise_and_silent_when_quiet():
    terminal = _Terminal()
    progress.configure(stream=terminal)
    try:
        with progress.Bar("work", total=4, unit="step") as bar:
            for _ in range(4):
                bar.update()
            progress.log("a note")
        text = "".join(terminal.chunks)
        assert "a note" in text and "\x1b[" in text  # rich's terminal control codes
        assert not any(chunk[:4].isdigit() for chunk in terminal.chunks)

        class _File(_Terminal):
            def isatty(self):
                return False

        plain = _File()
        progress.configure(stream=plain)
        with progress.Bar("work", total=20, unit="step") as bar:
            for _ in range(20):
                bar.update()
        lines = "".join(plain.chunks).splitlines()
        # Start, every tenth (2, 4, ..., 18), end: timestamped, no \r.
        assert len(lines) == 11 and "\r" not in "".join(plain.chunks)
        assert lines[0].endswith("work: started") and "20/20 steps done" in lines[-1]
        quiet = _File()
        progress.configure(quiet=True, stream=quiet)
        with progress.Bar("work", total=3) as bar:
            bar.update()
        progress.log("x")
        assert quiet.chunks == []
    finally:
        progress.configure()


def test_a_total_declared_under_a_running_bar_counts_the_units_of_library_code():
    # vimpc reproduce opens a bar without a total; the reproduction declares its
    # runs with set_total and counts them with advance (no-ops without a bar).
    class _File(_Terminal):
        def isatty(self):
            return False

    progress.set_total(5)  # no bar: nothing happens
    progress.advance()
    plain = _File()
    progress.configure(stream=plain)
    try:
        with progress.Bar("reproduce x", unit="run") as outer:
            progress.set_total(10)
            with progress.Bar("inner", total=2) as inner:
                progress.advance()  # the innermost bar counts
                assert inner.completed == 1 and outer.completed == 0
            for _ in range(10):
                progress.advance()
            assert (outer.total, outer.completed) == (10, 10)
        lines = "".join(plain.chunks).splitlines()
        assert lines[0].endswith("reproduce x: started")
        assert "reproduce x: 1/10 runs" in "\n".join(lines)
        assert "10/10 runs done" in lines[-1]
        # A terminal bar takes a total after it started too.
        terminal = _Terminal()
        progress.configure(stream=terminal)
        with progress.Bar("later") as bar:
            progress.set_total(3)
            progress.advance(3)
        assert bar.completed == 3 and "3/3" in "".join(terminal.chunks)
    finally:
        progress.configure()
    assert progress._STATE["bar"] is None


# Help.
def _subparsers(parser):
    import argparse

    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return action.choices
    return {}


def test_every_option_of_every_command_has_help():
    from vimpc.experiments.train_cli import _parser

    parsers = dict(_subparsers(cli.build_parser()))
    # `vimpc train` is parsed by its own parser (the entry here only dispatches).
    parsers["train"] = _parser()
    assert set(parsers) == set(cli.COMMANDS) | {"train"}
    for name, parser in parsers.items():
        for action in parser._actions:
            assert action.help, (name, action.option_strings or action.dest)


def test_reproduce_help_lists_the_reproductions(capsys):
    from vimpc.experiments.reproduce import REPRODUCTIONS

    with pytest.raises(SystemExit) as exit_info:
        cli.main(["reproduce", "--help"])
    assert exit_info.value.code == 0
    text = capsys.readouterr().out
    assert all(name in text for name in REPRODUCTIONS)


@pytest.mark.parametrize(
    "argv",
    [
        ["run", "--task", "t", "--planner", "p"],
        ["plan", "--task", "t", "--planner", "p"],
        ["reproduce", "x"],
        ["demo"],
    ],
)
def test_long_commands_take_quiet(argv):
    parser = cli.build_parser()
    assert parser.parse_args(argv).quiet is False
    assert parser.parse_args([*argv, "--quiet"]).quiet is True


def test_a_closed_stdout_ends_quietly():
    # `vimpc describe ... | head`: the reader has gone before vimpc writes.
    proc = subprocess.Popen(
        [sys.executable, "-m", "vimpc.cli", "describe", "planar_nav"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env={**os.environ, "PYTHONPATH": str(SRC)},
    )
    proc.stdout.close()
    with proc.stderr:
        err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == cli.EXIT_BROKEN_PIPE
    assert err == ""


def test_bench_commit_is_the_packages_or_null(tmp_path, monkeypatch):
    from vimpc.experiments import bench, provenance

    monkeypatch.chdir(tmp_path)  # outside any checkout
    commit = bench.git_commit()
    assert commit is None or (len(commit) >= 7 and int(commit, 16) >= 0)
    assert provenance.package_commit(tmp_path) is None
    version = provenance.installed_version()
    assert version is None or isinstance(version, str)


def test_train_takes_the_planner_keys_of_run():
    # A bare planner key (as `vimpc run` takes it) is the planner's in train too.
    from vimpc.experiments.train_cli import _planner_task_items, _split_items
    from vimpc.rl.config import LoopConfig

    items = [
        "num_samples=8",
        "planner.horizon=5",
        "task.episode_length=4",
        "episodes=2",
    ]
    loop, other = _split_items(items)
    assert loop == ["episodes=2"]
    config = LoopConfig(task="cartpole_swingup", planner="cem")
    assert _planner_task_items(config, other) == [
        "planner.num_samples=8",
        "planner.horizon=5",
        "task.episode_length=4",
    ]


@pytest.mark.slow
def test_plan_env_plans_a_gymnasium_env(capsys, tmp_path):
    pytest.importorskip("gymnasium")
    argv = ["plan", "--env", "Pendulum-v1", "--planner", "cem", *TINY, "--json"]
    code, out, _ = run(capsys, *argv, "--set", "horizon=4", "--out", tmp_path)
    payload = strict(out)
    assert code == 0 and payload["task"] == "Pendulum-v1" and payload["modes"] is None
    assert strict((tmp_path / "summary.json").read_text())["task_spec"] == (
        "gym:Pendulum-v1"
    )
    assert (tmp_path / "plan.png").stat().st_size > 0
