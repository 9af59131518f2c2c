"""vimpc sweep: config checks, grid expansion, the results table, statistics, Ray runs.

The Ray tests share one local Ray (the module fixture ``ray_session``; ``vimpc
sweep`` uses a Ray already running in its process) and skip where Ray is not
installed (``pip install 'vimpc[sweep]'``). The default suite runs the smoke sweep
end to end and the killed-worker retry; the killed-sweep resume is marked slow.
"""

import importlib.util
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from vimpc import cli, stats
from vimpc.experiments import sweep
from vimpc.experiments.sweep_results import ResultsTable, extract_metrics, summarize

ROOT = Path(__file__).resolve().parents[2]
SMOKE = ROOT / "sweeps" / "smoke.yaml"

try:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import ray
except ImportError:  # the sweep extra is not installed
    ray = None

needs_yaml = pytest.mark.skipif(
    importlib.util.find_spec("yaml") is None,
    reason="PyYAML is not installed (pip install 'vimpc[sweep]')",
)
needs_ray = pytest.mark.skipif(
    ray is None or sweep.extras_missing(),
    reason="Ray is not installed (pip install 'vimpc[sweep]')",
)

TINY = """
name: tiny
command: run
fixed:
  task: pointmass_wall
  episodes: 1
  set: {task.episode_length: 6, horizon: 5, num_samples: 16, num_iterations: 1}
grid:
  planner: [cem, mppi]
  seed: [0, 1]
"""


def write(tmp_path, text, name="sweep.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def run_cli(argv, capsys):
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


# --- config and grid --------------------------------------------------------------


@needs_yaml
def test_expand_takes_the_cross_product_in_order_with_stable_ids(tmp_path):
    config = sweep.load_config(write(tmp_path, TINY))
    trials = sweep.expand(config)
    assert [t.params for t in trials] == [
        {"planner": "cem", "seed": 0},
        {"planner": "cem", "seed": 1},
        {"planner": "mppi", "seed": 0},
        {"planner": "mppi", "seed": 1},
    ]
    assert trials[0].argv == (
        "run", "--task", "pointmass_wall", "--planner", "cem", "--episodes", "1",
        "--seed", "0", "--set", "task.episode_length=6", "--set", "horizon=5",
        "--set", "num_samples=16", "--set", "num_iterations=1",
    )  # fmt: skip
    assert len({t.trial_id for t in trials}) == 4
    # The id depends on the command line only: the same file gives the same ids.
    again = sweep.expand(sweep.load_config(write(tmp_path, TINY, "copy.yaml")))
    assert [t.trial_id for t in again] == [t.trial_id for t in trials]


@needs_yaml
def test_a_list_of_grids_is_their_union_and_random_draws_cross_the_grid(tmp_path):
    text = """
command: run
fixed: {task: pointmass_wall}
grid:
  - {planner: [svmpc], set: {num_particles: [4, 8]}, seed: {range: 2}}
  - {planner: [mppi], seed: {range: [0, 2]}}
random:
  samples: 3
  seed: 7
  params: {set: {horizon: {randint: [5, 50]}}}
"""
    config = sweep.load_config(write(tmp_path, text))
    trials = sweep.expand(config)
    assert len(trials) == 3 * (2 * 2 + 2)
    draws = [t.params["set.horizon"] for t in trials[::6]]
    assert all(5 <= h < 50 for h in draws)
    # The draws are fixed by the seed.
    assert [t.trial_id for t in sweep.expand(config)] == [t.trial_id for t in trials]
    assert all("set.num_particles" not in t.params for t in trials if t.params["planner"] == "mppi")


@pytest.mark.parametrize(
    "text, expected",
    [
        ("command: run\ngrid: {planner: [cem]}\nbogus: 1\n", "unknown key 'bogus' in the sweep file"),
        ("command: run\ngrid: {planer: [cem]}\n", "unknown key 'planer' in grid"),
        ("command: run\ngrid: {}\n", "the grid is empty"),
        ("command: run\ngrid: {planner: []}\n", "grid.planner is empty"),
        ("command: run\ngrid: [1, 2\n", "malformed YAML at line"),
        ("- just\n- a list\n", "a sweep file is a mapping"),
        ("command: nope\ngrid: {planner: [cem]}\n", "command must be one of"),
        ("command: run\ngrid: {planner: cem}\n", "grid.planner must be a list"),
        (
            "command: run\nfixed: {task: pointmass_wall}\ngrid: {planner: [cem], seed: [0]}\n"
            "summary: {compare: [[cem, mppi]]}\n",
            "planner=mppi is not in the grid",
        ),
        (
            "command: run\nfixed: {task: pointmass_wall, set: {nope: 1}}\ngrid: {planner: [cem]}\n",
            "planner 'cem' has no setting 'nope'",
        ),
        ("command: run\nfixed: {task: nope}\ngrid: {planner: [cem]}\n", "unknown task 'nope'"),
        ("command: run\ngrid: {planner: [cem]}\nretries: -1\n", "retries must be an integer >= 0"),
    ],
)
@needs_ray  # without the extra the command stops at the install line
def test_bad_sweep_files_get_one_line_and_exit_2_before_any_trial(
    tmp_path, capsys, text, expected
):
    path = write(tmp_path, text)
    out_dir = tmp_path / "out"
    code, out, err = run_cli(["sweep", str(path), "--out", str(out_dir)], capsys)
    assert code == 2
    assert out == ""
    assert err.count("\n") == 1 and err.startswith("vimpc: error: ")
    assert expected in err
    assert not out_dir.exists()  # nothing started, no table


@needs_ray
def test_an_unreachable_address_is_refused_before_any_trial(tmp_path, capsys):
    path = write(tmp_path, TINY)
    # Port 1 on the loopback: nothing listens there.
    code, _, err = run_cli(
        ["sweep", str(path), "--address", "127.0.0.1:1", "--out", str(tmp_path / "o")],
        capsys,
    )
    assert code == 2 and err.count("\n") == 1
    assert "--address '127.0.0.1:1': cannot reach 127.0.0.1:1" in err
    assert not (tmp_path / "o").exists()
    code, _, err = run_cli(["sweep", str(path), "--address", "nowhere"], capsys)
    assert code == 2 and "expected HOST:PORT" in err


@needs_yaml
def test_without_the_extra_the_command_says_how_to_install_it(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(sweep, "extras_missing", lambda: True)
    code, _, err = run_cli(["sweep", str(write(tmp_path, TINY))], capsys)
    assert code == 2
    assert err == "vimpc: error: vimpc sweep needs Ray and PyYAML: pip install 'vimpc[sweep]'\n"


# --- statistics ------------------------------------------------------------------


SAMPLES = [
    ([1.0, 2.0, 4.0], [3.0, 5.0, 9.0, 10.0]),
    ([0.3, 0.31, 0.29, 0.35, 0.33, 0.3, 0.28, 0.34], [0.1, 0.5, 0.2, 0.45]),
    ([-120.5, -80.25, -101.0], [-60.0, -59.5, -75.25]),
]


@pytest.mark.parametrize("a, b", SAMPLES)
def test_statistics_match_scipy(a, b):
    scipy_stats = pytest.importorskip("scipy.stats")
    # Float32 incomplete beta inside student_t_sf: about 6 significant digits.
    for sample in (a, b):
        got = stats.mean_interval(sample)
        low, high = scipy_stats.t.interval(
            0.95, len(sample) - 1, loc=np.mean(sample), scale=scipy_stats.sem(sample)
        )
        assert got["low"] == pytest.approx(low, rel=1e-5, abs=1e-6)
        assert got["high"] == pytest.approx(high, rel=1e-5, abs=1e-6)
    ref = scipy_stats.ttest_ind(a, b, equal_var=False)
    got = stats.welch_test(a, b)
    assert got["t"] == pytest.approx(ref.statistic, rel=1e-9)
    assert got["p_value"] == pytest.approx(ref.pvalue, rel=1e-4, abs=1e-6)
    for q, df in ((0.975, 2), (0.975, 7), (0.995, 3.5), (0.6, 30)):
        assert stats.student_t_quantile(q, df) == pytest.approx(
            scipy_stats.t.ppf(q, df), rel=1e-5
        )


def test_mean_interval_limits():
    one = stats.mean_interval([3.0])
    assert one["mean"] == 3.0 and math.isnan(one["half_width"])
    flat = stats.mean_interval([2.0, 2.0, 2.0])
    assert flat["low"] == flat["high"] == 2.0
    with pytest.raises(ValueError, match="at least 1 finite value"):
        stats.mean_interval([1.0, float("nan")])


@needs_yaml
def test_summary_cells_and_welch_tests_match_scipy(tmp_path):
    scipy_stats = pytest.importorskip("scipy.stats")
    text = TINY + "summary: {metrics: [mean_cost], compare: [[cem, mppi]]}\n"
    text = text.replace("seed: [0, 1]", "seed: [0, 1, 2]")
    config = sweep.load_config(write(tmp_path, text))
    trials = sweep.expand(config)
    values = {"cem": [1.0, 2.5, 2.0], "mppi": [4.0, 3.5, 6.0]}
    rows = []
    for trial in trials:
        cost = values[trial.params["planner"]][trial.params["seed"]]
        rows.append(
            {
                "params": trial.params,
                "seed": trial.seed,
                "status": "ok",
                "metrics": {"mean_cost": cost},
                "curves": {},
            }
        )
    summary = summarize(config, rows)
    assert summary["varying"] == ["planner"]
    by_planner = {c["params"]["planner"]: c["metrics"]["mean_cost"] for c in summary["cells"]}
    for planner, sample in values.items():
        low, _ = scipy_stats.t.interval(
            0.95, 2, loc=np.mean(sample), scale=scipy_stats.sem(sample)
        )
        assert by_planner[planner]["mean"] == pytest.approx(np.mean(sample))
        assert by_planner[planner]["low"] == pytest.approx(low, rel=1e-5)
    (test,) = summary["tests"]
    ref = scipy_stats.ttest_ind(values["cem"], values["mppi"], equal_var=False)
    assert test["p_value"] == pytest.approx(ref.pvalue, rel=1e-4)
    assert test["n_a"] == test["n_b"] == 3


def test_metrics_of_a_result_curves_tails_and_reproduction_rows():
    result = {
        "success_rate": 0.5,
        "returns": [1.0, 2.0, 3.0, 4.0],
        "flag": True,
        "nothing": None,
        "rows": [{"label": "svmpc-32", "success_rate": 0.9, "paper": {"success_rate": 0.96}}],
    }
    metrics, curves = extract_metrics(result, tail=2)
    assert metrics == {"success_rate": 0.5, "returns_tail": 3.5, "svmpc-32/success_rate": 0.9}
    assert curves == {"returns": [1.0, 2.0, 3.0, 4.0]}


@needs_yaml
def test_results_table_keeps_finished_trials(tmp_path):
    config = sweep.load_config(write(tmp_path, TINY))
    trials = sweep.expand(config)
    with ResultsTable(tmp_path / "r.sqlite") as table:
        table.register(trials, {"command": "run"})
        table.mark_running(trials[0].trial_id, 1, "x")
        outcome = {"returncode": 0, "result": {"mean_cost": 1.5}, "host": "h", "wall_s": 2.0}
        table.record_attempt(trials[0], 1, outcome, None)
        table.record_result(trials[0], 1, outcome, tail=10)
        table.record_attempt(trials[1], 1, {"returncode": 1}, "exit status 1")
        table.record_failure(trials[1], 1, "exit status 1")
    with ResultsTable(tmp_path / "r.sqlite") as table:
        table.register(trials, {"command": "run"})  # a second run keeps what is done
        assert table.finished_ids() == {trials[0].trial_id}
        rows = {r["trial_id"]: r for r in table.rows()}
        assert rows[trials[0].trial_id]["metrics"] == {"mean_cost": 1.5}
        assert rows[trials[1].trial_id]["status"] == "failed"
        assert table.attempts_of(trials[1].trial_id) == 1


# --- on Ray ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def ray_session():
    if ray is None or sweep.extras_missing():
        pytest.skip("Ray is not installed (pip install 'vimpc[sweep]')")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ray_module, started = sweep.start_ray(None, num_cpus=2)
    yield ray_module
    if started:
        ray_module.shutdown()


def trial_processes(out_dir):
    """(pid, parent pid) of running trial processes whose --out is under out_dir."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().split(b"\0")
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        args = [a.decode(errors="replace") for a in cmdline]
        if "vimpc.experiments._sweep_child" in args and any(str(out_dir) in a for a in args):
            ppid = int(stat.rpartition(")")[2].split()[1])
            found.append((int(entry.name), ppid))
    return found


@needs_ray
def test_smoke_sweep_end_to_end(ray_session, tmp_path, capsys, monkeypatch):
    # sweeps/smoke.yaml as shipped, on one of its two tasks and 2 of its 3 seeds: 4
    # trials instead of 12 (each is a `vimpc run` process that compiles its planner,
    # ~6 s on 2 cores).
    text = SMOKE.read_text()
    tasks = "task: [pointmass_wall, pointmass_obstacles]"
    assert "seed: [0, 1, 2]" in text and tasks in text
    text = text.replace("seed: [0, 1, 2]", "seed: [0, 1]")
    smoke = write(tmp_path, text.replace(tasks, "task: [pointmass_wall]"), "smoke.yaml")
    monkeypatch.chdir(ROOT)
    out_dir = tmp_path / "smoke"
    code, out, err = run_cli(
        ["sweep", str(smoke), "--out", str(out_dir), "--json", "--quiet"], capsys
    )
    assert code == 0, err
    payload = json.loads(out)
    assert payload["trials"] == payload["ok"] == payload["ran"] == 4
    assert payload["failed"] == payload["skipped"] == 0
    with ResultsTable(out_dir / "results.sqlite") as table:
        rows = table.rows()
    assert len(rows) == 4 and {r["status"] for r in rows} == {"ok"}
    for row in rows:
        assert row["seed"] == row["params"]["seed"]
        assert row["config"]["argv"][0] == "run" and row["config"]["command"] == "run"
        assert row["host"] and row["wall_s"] > 0 and row["code_version"]
        assert math.isfinite(row["metrics"]["mean_cost"])
        assert row["result"]["planner"] == row["params"]["planner"]
        assert Path(row["out"], "summary.json").is_file()
    summary = (out_dir / "summary.md").read_text()
    assert "## mean_cost" in summary and "Welch's t-test" in summary
    # 2 cells of 2 seeds, and 1 test (the one task) per metric.
    data = json.loads((out_dir / "summary.json").read_text())
    assert sorted(c["n"] for c in data["cells"]) == [2, 2]
    assert len(data["tests"]) == 2
    assert all(Path(f).is_file() for f in payload["figures"])
    assert any(Path(f).name == "bars_mean_cost.png" for f in payload["figures"])
    # Run again without --resume: refused; with it: nothing is redone.
    code, _, err = run_cli(["sweep", str(smoke), "--out", str(out_dir)], capsys)
    assert code == 2 and "holds a sweep already (4 of 4 trials finished)" in err
    code, out, _ = run_cli(
        ["sweep", str(smoke), "--out", str(out_dir), "--resume", "--json", "--quiet"],
        capsys,
    )
    assert code == 0 and json.loads(out)["skipped"] == 4 and json.loads(out)["ran"] == 0


@needs_ray
def test_a_killed_worker_is_retried_and_the_table_is_complete(ray_session, tmp_path, capsys):
    # One trial: its worker is killed as soon as the trial's process is seen (it
    # then still imports JAX), and the retry runs it to the end.
    text = TINY.replace("planner: [cem, mppi]", "planner: [cem]")
    text = text.replace("seed: [0, 1]", "seed: [0]")
    path = write(tmp_path, text + "retries: 2\n")
    out_dir = tmp_path / "kill"
    killed = []

    def kill_first_worker():
        deadline = time.time() + 120
        while time.time() < deadline and not killed:
            for _, worker in trial_processes(out_dir):
                os.kill(worker, signal.SIGKILL)  # the Ray worker running the trial
                killed.append(worker)
                break
            time.sleep(0.2)

    killer = threading.Thread(target=kill_first_worker)
    killer.start()
    code, out, err = run_cli(
        ["sweep", str(path), "--out", str(out_dir), "--json", "--quiet", "--max-concurrent", "1"],
        capsys,
    )
    killer.join()
    assert killed, "no trial process was seen"
    assert code == 0, err
    payload = json.loads(out)
    assert payload["ok"] == 1 and payload["retried"] >= 1
    with ResultsTable(out_dir / "results.sqlite") as table:
        rows, attempts = table.rows(), table.attempt_rows()
    assert {r["status"] for r in rows} == {"ok"}
    failed = [a for a in attempts if a["status"] == "failed"]
    assert failed and "worker running the trial died" in failed[0]["error"]
    assert max(r["attempts"] for r in rows) >= 2
    # The killed trial's process went with its worker (PR_SET_PDEATHSIG).
    assert not trial_processes(out_dir)


@needs_ray
@pytest.mark.slow
def test_a_killed_sweep_resumes_without_redoing_finished_trials(ray_session, tmp_path, capsys):
    text = TINY.replace("seed: [0, 1]", "seed: [0, 1, 2]")
    path = write(tmp_path, text)
    out_dir = tmp_path / "resume"
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    proc = subprocess.Popen(
        [sys.executable, "-m", "vimpc.cli", "sweep", str(path), "--out", str(out_dir),
         "--max-concurrent", "1", "--quiet"],
        cwd=ROOT, env=env, start_new_session=True,
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    db = out_dir / "results.sqlite"
    deadline = time.time() + 300
    done_before = set()
    try:
        while time.time() < deadline:
            if db.exists():
                with ResultsTable(db) as table:
                    done_before = table.finished_ids()
                if len(done_before) >= 2:
                    break
            time.sleep(0.3)
    finally:
        # The whole sweep: its driver, its local Ray and the trial processes.
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert 2 <= len(done_before) < 6
    with ResultsTable(db) as table:
        before = {r["trial_id"]: r for r in table.rows() if r["status"] == "ok"}
        attempts_before = [a for a in table.attempt_rows() if a["trial_id"] in before]
    code, out, err = run_cli(
        ["sweep", str(path), "--out", str(out_dir), "--resume", "--json", "--quiet"], capsys
    )
    assert code == 0, err
    payload = json.loads(out)
    assert payload["ok"] == 6
    assert payload["skipped"] == len(before) and payload["ran"] == 6 - len(before)
    with ResultsTable(db) as table:
        after = {r["trial_id"]: r for r in table.rows()}
        attempts = table.attempt_rows()
    assert {r["status"] for r in after.values()} == {"ok"}
    for trial_id, row in before.items():  # untouched: same finish time and attempts
        assert after[trial_id]["finished"] == row["finished"]
        assert after[trial_id]["result"] == row["result"]
    assert [a for a in attempts if a["trial_id"] in before] == attempts_before


SWEEP_FILES = sorted((ROOT / "sweeps").glob("*.yaml"))


@needs_yaml
@pytest.mark.parametrize("path", SWEEP_FILES, ids=lambda p: p.stem)
def test_every_sweep_file_loads_and_has_trials(path):
    config = sweep.load_config(path)
    trials = sweep.expand(config)
    assert trials and config.name == path.stem
    assert len({t.trial_id for t in trials}) == len(trials)
    if path.stem.endswith("-quick"):
        assert (ROOT / "sweeps" / (path.stem.removesuffix("-quick") + ".yaml")).is_file()


@pytest.mark.slow
@pytest.mark.parametrize("path", SWEEP_FILES, ids=lambda p: p.stem)
def test_every_sweep_files_trials_pass_their_commands_checks(path):
    config = sweep.load_config(path)
    sweep.check_trials(config, sweep.expand(config))
