"""The ``vimpc`` command line (DESIGN.md section 5; JSON field names are a contract).

Every input is checked before any work: names, ``--set`` keys and the types of
their values (against the factory's signature and the task's fields, through
:mod:`vimpc.settings`), and that ``--out`` is a folder that can be written. Bad
input gets one line on stderr naming the bad value and exit status 2; a run whose
costs were all non-finite, or any other failure, gets one line and exit status 1; no
Python traceback reaches the user (set ``VIMPC_DEBUG=1`` to see it). Results are
written atomically and as strict JSON (:mod:`vimpc.io`), so nothing half-written is
left and a non-finite number is null. Progress goes to stderr
(:mod:`vimpc.progress`): a bar on a terminal, timestamped lines otherwise, nothing
with ``--quiet``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

from vimpc import progress
from vimpc.io import (
    dumps,
    ensure_dir,
    remove_empty_dirs,
    write_json,
    write_npz,
)
from vimpc.settings import (
    SettingError,
    check_run_settings,
    parse_items,
    task_fields_of,
)

RUNS = Path("runs")

#: Exit statuses (docs/cli.md): bad input, a failed run, stdout closed early.
EXIT_FAILED = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130
EXIT_BROKEN_PIPE = 141

FIGURE_FORMATS = ("png", "pdf", "svg")
MAX_SEED = 2**63 - 1

# Folders created by the --out checks of this invocation: removed again (where
# still empty) when the command fails.
_CREATED: list[Path] = []
_NOTES: set[str] = set()


class UsageError(Exception):
    """Bad input from the user: reported on one line, exit status 2."""


class RunFailedError(Exception):
    """The command ran but has no usable result (no finite cost): one line, exit 1."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        raise UsageError(message)


def single_line(text: str) -> str:
    """``text`` on one line: lines joined, control characters escaped.

    A user's value may hold line breaks or terminal escapes; a message that quotes
    it stays one line on any terminal.
    """
    return "".join(
        char if char.isprintable() or char == " " else repr(char)[1:-1]
        for char in " ".join(str(text).strip().splitlines())
    )


def note_once(message: str) -> None:
    """Print ``vimpc: warning: message`` on stderr, once per process."""
    if message not in _NOTES:
        _NOTES.add(message)
        print(f"vimpc: warning: {single_line(message)}", file=sys.stderr)


def seed_type(text: str) -> int:
    """The ``--seed`` value: an integer in ``[0, 2**63 - 1]`` (argparse ``type``)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"must be in [0, 2**63 - 1], got {value}")
    return value


def _int_at_least(text: str, least: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < least:
        raise argparse.ArgumentTypeError(f"must be >= {least}, got {value}")
    return value


def positive_type(text: str) -> int:
    """An integer >= 1 (argparse ``type``)."""
    return _int_at_least(text, 1)


def nonnegative_type(text: str) -> int:
    """An integer >= 0 (argparse ``type``)."""
    return _int_at_least(text, 0)


def prepare_out(path: str | os.PathLike) -> Path:
    """Create the ``--out`` folder and check that it can be written, before any work.

    Raises:
        UsageError: the path is (under) a file or cannot be written.
    """
    try:
        _CREATED.extend(ensure_dir(path))
    except ValueError as err:
        raise UsageError(str(err)) from None
    return Path(path)


def _check_names(task: str | None, planner: str | None) -> None:
    from vimpc.planners import PLANNERS
    from vimpc.tasks import TASKS

    # A MODULE:NAME reference is checked when it is loaded.
    if task is not None and ":" not in task and task not in TASKS:
        raise UsageError(
            f"unknown task {task!r}; valid tasks: {', '.join(sorted(TASKS))} "
            "(or MODULE:NAME)"
        )
    if planner is not None and ":" not in planner and planner not in PLANNERS:
        raise UsageError(
            f"unknown planner {planner!r}; valid planners: {', '.join(sorted(PLANNERS))} "
            "(or MODULE:NAME)"
        )


def _message(err: BaseException) -> str:
    return str(err.args[0]) if isinstance(err, KeyError) and err.args else str(err)


def resolve_settings(
    task_spec: str, planner: str, items: Sequence[str] | None, env: str | None = None
) -> tuple[str, dict[str, Any]]:
    """The task to make and the checked ``--set`` settings of ``run``/``plan``.

    Args:
        task_spec: ``--task`` (ignored with ``env``).
        planner: ``--planner``.
        items: the ``--set`` items.
        env: ``--env GYM_ID``, the task ``gym:GYM_ID``.

    Returns:
        ``(task spec, settings)`` for :func:`vimpc.experiments.planning.make`.

    Raises:
        UsageError: an unknown name or reference, an unknown key or a value of the
            wrong type (the line names it).
    """
    _check_names(None if env else task_spec, planner)
    try:
        parsed = parse_items(items)
        if env is not None:
            # The task gym:ID, planning with the env's own model (tasks/gym_env.py).
            from vimpc.tasks.gym_env import GYM_PREFIX, run_settings

            task_spec = GYM_PREFIX + env
            values = {key: value for key, (_, value) in parsed.items()}
            for key, value in run_settings(env, values).items():
                parsed.setdefault(key, (repr(value), value))
        fields_of = task_fields_of(task_spec)
        return task_spec, check_run_settings(task_spec, fields_of, planner, parsed)
    except (ValueError, KeyError) as err:
        raise UsageError(_message(err)) from None


def _make(task_spec: str, planner: str, settings: dict[str, Any]):
    from vimpc.experiments.planning import make

    try:
        return make(task_spec, planner, settings)
    except (ValueError, KeyError) as err:
        raise UsageError(_message(err)) from None


def _plotting() -> bool:
    """Whether figures can be drawn; says once that matplotlib is missing if not."""
    try:
        import vimpc.plotting  # noqa: F401
    except ImportError:
        note_once(
            "matplotlib is not installed (pip install 'vimpc[plot]'): figures are "
            "not drawn; the data files are written"
        )
        return False
    return True


def _report_warnings(caught: list[warnings.WarningMessage]) -> None:
    for item in caught:
        print(f"vimpc: warning: {single_line(str(item.message))}", file=sys.stderr)


def cmd_list(args: argparse.Namespace) -> int:
    """``vimpc list``: tasks, planners, reproductions and bench cases."""
    from vimpc.experiments.bench import CASES
    from vimpc.experiments.reproduce import REPRODUCTIONS
    from vimpc.planners import PLANNERS
    from vimpc.tasks import TASKS

    listing = {
        "tasks": sorted(TASKS),
        "planners": sorted(PLANNERS),
        "reproductions": sorted(REPRODUCTIONS),
        "bench": sorted(CASES),
    }
    if args.json:
        print(dumps(listing))
    else:
        for kind, names in listing.items():
            print(f"{kind}: {', '.join(names) or '(none)'}")
    return 0


def cmd_describe(args: argparse.Namespace) -> int:
    """``vimpc describe NAME``: every setting with its type, default and meaning."""
    from vimpc import describe

    try:
        description = describe.describe(args.name, kind=args.kind)
    except (KeyError, ValueError) as err:
        raise UsageError(_message(err)) from None
    if args.json:
        print(dumps(description))
    else:
        print(describe.format_text(description))
    return 0


def _rate(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.2f}"


def _num(value: float | None, spec: str) -> str:
    return "n/a" if value is None else format(value, spec)


def _episode_arrays(summary: dict[str, Any], result: Any) -> dict[str, Any]:
    """``states, actions, costs, steps`` of every episode, padded with NaN."""
    import numpy as np

    if isinstance(result, list):  # host episodes, one after another
        steps = np.asarray([run.actions.shape[0] for run in result], np.int64)
        length = int(steps.max())
        nx = result[0].states.shape[-1]
        nu = result[0].actions.shape[-1]
        states = np.full((len(result), length + 1, nx), np.nan, np.float32)
        actions = np.full((len(result), length, nu), np.nan, np.float32)
        costs = np.full((len(result), length), np.nan, np.float64)
        for index, run in enumerate(result):
            count = run.actions.shape[0]
            states[index, : count + 1] = run.states
            actions[index, :count] = run.actions
            costs[index, :count] = -np.asarray(run.rewards, np.float64)
    else:
        states = np.asarray(result.states, np.float32)
        actions = np.asarray(result.actions, np.float32)
        costs = np.asarray(result.costs, np.float64)
        steps = np.full(states.shape[0], actions.shape[1], np.int64)
    return {"states": states, "actions": actions, "costs": costs, "steps": steps}


def _run_figures(task, arrays: dict[str, Any], out: Path, fmt: str, title: str):
    figures: list[str] = []
    if not _plotting():
        return figures
    from vimpc.plotting.timeseries import episodes_timeseries
    from vimpc.tasks.base import Planar

    figures.append(
        str(
            episodes_timeseries(
                arrays["states"],
                arrays["actions"],
                arrays["costs"],
                out / f"episodes.{fmt}",
                title=title,
                steps=arrays["steps"],
            )
        )
    )
    if isinstance(task, Planar):
        import numpy as np

        from vimpc import routes
        from vimpc.plotting.planar import episodes_figure

        states = arrays["states"]
        points = task.route_points()
        labels = None
        if points:
            names = task.route_names() if hasattr(task, "route_names") else {}
            raw = routes.route_labels(np.asarray(task.positions(states)), points)
            labels = {title: [names.get(label, label) for label in raw]}
        figures.append(
            str(
                episodes_figure(
                    task, {title: states}, out / f"paths.{fmt}", routes=labels
                )
            )
        )
    return figures


def cmd_run(args: argparse.Namespace) -> int:
    """``vimpc run``: closed-loop episodes and their summary."""
    task_spec, settings = resolve_settings(args.task, args.planner, args.set, args.env)
    # Builds the task (a MODULE:NAME reference is loaded and checked here) and the
    # planner, so that bad input fails before any output.
    task, _ = _make(task_spec, args.planner, settings)
    # Simulator tasks whose planner plans with the simulator itself run here too.
    oracle = getattr(task, "oracle_planning", False)
    if not task.is_jax and args.env is None and not oracle:
        raise UsageError(
            f"task {task_spec!r} runs on a simulator with a learned model; use 'vimpc train'"
        )
    out = prepare_out(
        args.out
        if args.out is not None
        else RUNS / "run" / f"{task.name}-{args.planner}-s{args.seed}"
    )
    from vimpc.experiments.planning import (
        NonFiniteCostWarning,
        closed_loop,
        host_closed_loop,
    )

    title = f"{args.planner} on {task.name}"
    # The run's warnings are printed as one line each (others keep their filters).
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", NonFiniteCostWarning)
        if task.is_jax:
            length = task.episode_length
            bar = progress.Bar(
                f"run: {args.episodes} episodes of {title}", total=length, unit="step"
            )
            with bar:
                summary = closed_loop(
                    task_spec,
                    args.planner,
                    episodes=args.episodes,
                    seed=args.seed,
                    overrides=settings,
                    progress_fn=bar.update,
                )
        else:
            length = task.episode_length
            bar = progress.Bar(
                f"run: {args.episodes} episodes of {title}",
                total=args.episodes * length,
                unit="step",
            )
            with bar:
                summary = host_closed_loop(
                    task_spec,
                    args.planner,
                    episodes=args.episodes,
                    seed=args.seed,
                    overrides=settings,
                    progress_fn=lambda episode, step: bar.update(
                        episode * length + step
                    ),
                )
    _report_warnings(caught)
    result = summary.pop("result")
    if summary["steps_without_finite_cost"]:
        print(
            f"vimpc: warning: {summary['steps_without_finite_cost']} MPC steps had no "
            "finite cost (the plan was kept unchanged there)",
            file=sys.stderr,
        )
    arrays = _episode_arrays(summary, result)
    write_npz(out / "trajectories.npz", arrays)
    summary["out"] = str(out)
    summary["figures"] = (
        [] if args.no_figures else _run_figures(task, arrays, out, args.format, title)
    )
    write_json(
        out / "summary.json", {**summary, "task_spec": task_spec, "settings": settings}
    )
    if args.json:
        print(dumps(summary))
    else:
        print(
            f"{title}: success {_rate(summary['success_rate'])}, cost "
            f"{_num(summary['mean_cost'], '.3g')} ± {_num(summary['cost_ci95'], '.2g')}, "
            f"{summary['ms_per_step_median']:.2f} ms/step "
            f"(compile {summary['compile_s']:.1f} s); results in {out}"
        )
    if summary["num_costs"] and summary["nonfinite_costs"] == summary["num_costs"]:
        raise RunFailedError(
            f"no step cost of the run was finite ({summary['num_costs']} NaN or "
            f"infinite); results in {out}"
        )
    return 0


#: ``vimpc plan --warm-start``: plans at the start state before the read plan.
PLAN_WARM_START = 10


def _plan_json(
    plan: dict[str, Any], args: argparse.Namespace, figure: Path | None
) -> dict:
    return {
        "task": plan["task"].name,
        "planner": args.planner,
        "seed": args.seed,
        "modes": plan.get("modes"),
        "mode_mass": plan.get("mode_mass"),
        "routes_to_goal": plan.get("routes_to_goal"),
        "warm_start": args.warm_start,
        "best_cost": plan["best_cost"],
        "ess": plan["ess"],
        "compile_s": plan["compile_s"],
        "figure": str(figure) if figure else None,
    }


def _plan_figure(plan: dict[str, Any], args, task_spec: str, path: Path) -> Path | None:
    if not _plotting():
        return None
    if task_spec == "planar_nav" and args.planner.startswith("svmpc"):
        # Fig. 2 of Lambert et al. (each particle's rollouts in its own colour),
        # drawn from the plan that the JSON summarises.
        from vimpc.experiments.svmpc_fig2 import plan_figure as svmpc_figure

        return Path(svmpc_figure(plan, path))
    if "modes" in plan:
        from vimpc.plotting.planar import plan_figure

        return plan_figure([plan], path)
    from vimpc.plotting.timeseries import plan_timeseries

    return plan_timeseries(
        plan["plan_states"],
        plan["controls"],
        plan["sample_states"],
        path,
        title=f"{args.planner} on {plan['task'].name}: one open-loop plan",
    )


def cmd_plan(args: argparse.Namespace) -> int:
    """``vimpc plan``: one open-loop plan from the start state, drawn."""
    task_spec, settings = resolve_settings(args.task, args.planner, args.set, args.env)
    task, _ = _make(task_spec, args.planner, settings)
    out = prepare_out(
        args.out
        if args.out is not None
        else RUNS / "plan" / f"{task.name}-{args.planner}-s{args.seed}"
    )
    from vimpc.experiments.planning import open_loop

    with progress.Bar(f"plan: {args.planner} on {task.name}"):
        plan = open_loop(
            task_spec,
            args.planner,
            seed=args.seed,
            overrides=settings,
            warm_start=args.warm_start,
        )
    figure = _plan_figure(plan, args, task_spec, out / f"plan.{args.format}")
    payload = _plan_json(plan, args, figure)
    write_json(
        out / "summary.json", {**payload, "task_spec": task_spec, "settings": settings}
    )
    if args.json:
        print(dumps(payload))
    else:
        mass = payload["mode_mass"]
        routes = (
            "routes n/a (not a 2-D task)"
            if mass is None
            else f"modes {payload['modes']}, mass "
            + str({k: round(v, 2) for k, v in mass.items()})
        )
        print(
            f"{args.planner} on {payload['task']}: {routes}, best cost "
            f"{_num(payload['best_cost'], '.3g')}; results in {out}"
        )
    if plan.get("num_finite") == 0:
        raise RunFailedError(
            "no sample of the plan had a finite cost (all NaN or infinite); "
            f"results in {out}"
        )
    return 0


DEMO_PLANNERS = ("cem", "mppi", "pets", "paets", "smc_sir", "svmpc")


def cmd_demo(args: argparse.Namespace) -> int:
    """``vimpc demo``: several planners on the multimodal 2-D task."""
    out = prepare_out(args.out if args.out is not None else RUNS / "demo")
    from vimpc.experiments.planning import closed_loop, open_loop
    from vimpc.planners import PLANNERS
    from vimpc.tasks import make_task

    task_name = "pointmass_obstacles"
    planners = [p for p in DEMO_PLANNERS if p in PLANNERS]
    episodes = 2 if args.quick else 4
    start = time.perf_counter()
    rows, plans, runs = [], [], {}
    with progress.Bar("demo: planners", total=len(planners), unit="planner") as bar:
        for name in planners:
            bar.update(
                bar.completed, description=f"demo: {name}, plan and {episodes} episodes"
            )
            plans.append(open_loop(task_name, name, seed=args.seed))
            summary = closed_loop(
                task_name, name, episodes=episodes, seed=args.seed, timing_steps=10
            )
            runs[name] = summary.pop("result").states
            summary["modes"] = plans[-1].get("modes")
            rows.append(summary)
            bar.update()
    figures: list[str] = []
    if _plotting():
        from vimpc.plotting.planar import episodes_figure, plan_figure

        figures = [
            str(plan_figure(plans, out / "plans.png")),
            str(episodes_figure(make_task(task_name), runs, out / "episodes.png")),
        ]
    write_json(out / "summary.json", {"rows": rows, "figures": figures})
    print(f"vimpc demo: {task_name}, {episodes} episodes per planner, seed {args.seed}")
    print(f"{'planner':<10} {'success':>8} {'cost':>10} {'ms/step':>9} {'modes':>6}")
    for row in rows:
        print(
            f"{row['planner']:<10} {_rate(row['success_rate']):>8} "
            f"{_num(row['mean_cost'], '.2f'):>10} "
            f"{row['ms_per_step_median']:>9.2f} {row['modes']!s:>6}"
        )
    print(f"figures: {', '.join(figures)}  ({time.perf_counter() - start:.0f} s)")
    return 0


def cmd_render(args: argparse.Namespace) -> int:
    """``vimpc render``: one episode of a MuJoCo task as a ``.gif`` or ``.mp4``."""
    # MuJoCo reads MUJOCO_GL when it is first imported, which building the task
    # does: headless EGL unless the user chose a backend.
    os.environ.setdefault("MUJOCO_GL", "egl")
    task_spec, settings = resolve_settings(args.task, args.planner, args.set)
    try:
        from vimpc.experiments.render import check_renderable
        from vimpc.plotting.video import check_video_path

        check_video_path(args.out)
    except ImportError as err:
        raise UsageError(
            f"vimpc render needs matplotlib and mujoco ({err}); pip install "
            "'vimpc[plot,mujoco]'"
        ) from None
    except ValueError as err:
        raise UsageError(str(err)) from None
    task, _ = _make(task_spec, args.planner, settings)
    try:
        check_renderable(task)
    except ValueError as err:
        raise UsageError(str(err)) from None
    prepare_out(Path(args.out).parent if Path(args.out).parent != Path() else ".")
    from vimpc.experiments.render import render_episode
    from vimpc.models.mujoco import RenderBackendError, check_gl_backend

    try:
        check_gl_backend()  # a missing OpenGL library: one line, before any step
    except RenderBackendError as err:
        # The machine lacks what MUJOCO_GL names: set-up, like a missing package.
        raise UsageError(str(err)) from None
    with progress.Bar(
        f"render: {args.planner} on {task.name}",
        total=task.episode_length,
        unit="step",
    ) as bar:
        try:
            result = render_episode(
                task_spec,
                args.planner,
                args.out,
                seed=args.seed,
                overrides=settings,
                width=args.width,
                height=args.height,
                camera=args.camera,
                progress_fn=bar.update,
            )
        except ImportError as err:
            raise UsageError(
                f"vimpc render needs the mujoco package ({err}); pip install "
                "'vimpc[mujoco]'"
            ) from None
        except RenderBackendError as err:
            # The machine lacks what MUJOCO_GL names: set-up, like a missing package.
            raise UsageError(str(err)) from None
        except RuntimeError as err:
            raise RunFailedError(str(err)) from None
    if args.json:
        print(dumps(result))
    else:
        print(
            f"{args.planner} on {result['task']}: {result['frames']} frames, return "
            f"{result['episode_return']:.3g}, rendered with MUJOCO_GL="
            f"{result['mujoco_gl']}; video in {result['out']}"
        )
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    """``vimpc reproduce NAME``: a paper table or figure beside the paper's numbers."""
    from vimpc.experiments import reproduce

    try:
        run = reproduce.get(args.name)
    except KeyError as err:
        raise UsageError(str(err.args[0])) from None
    out = prepare_out(
        args.out if args.out is not None else RUNS / "reproduce" / args.name
    )
    with progress.Bar(f"reproduce {args.name}{' --quick' if args.quick else ''}"):
        result = run(quick=args.quick, out_dir=out, seed=args.seed)
    payload = {"name": args.name, "quick": args.quick, **result}
    write_json(out / "result.json", payload)
    if args.json:
        print(dumps(payload))
    else:
        for row in payload.get("rows", []):
            paper = row.get("paper", {})
            cells = [
                f"{k}={_fmt(v)}" + (f" (paper {_fmt(paper[k])})" if k in paper else "")
                for k, v in row.items()
                if k not in ("label", "paper") and not isinstance(v, list | dict)
            ]
            print(f"{row.get('label', '?'):<12} " + ", ".join(cells))
        print(f"figures: {', '.join(map(str, payload.get('figures', [])))}")
    return 0


def _fmt(value: Any) -> str:
    return f"{value:.3g}" if isinstance(value, float) else str(value)


def cmd_bench(args: argparse.Namespace) -> int:
    """``vimpc bench``: speed suites, one JSON object per case."""
    from vimpc.experiments import bench

    if args.scaling:
        return _bench_scaling(args)
    if args.quick or args.out:
        raise UsageError("--quick and --out go with --scaling")

    names = [args.only] if args.only else sorted(bench.CASES)
    for name in names:
        if name not in bench.CASES:
            raise UsageError(
                f"unknown bench case {name!r}; valid: {', '.join(sorted(bench.CASES))}"
            )
    if args.repeats < 5:
        raise UsageError(f"--repeats must be >= 5, got {args.repeats}")
    for name in names:
        record = bench.run_case(name, repeats=args.repeats, seed=args.seed)
        if args.json:
            print(dumps(record), flush=True)
        else:
            print(
                f"{name}: median {record['median_ms']:.2f} ms, p90 {record['p90_ms']:.2f} ms, "
                f"compile {record['compile_s']:.1f} s, {record['samples_per_s']:.3g} samples/s "
                f"({record['device']}, jax {record['jax_version']})",
                flush=True,
            )
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    """``vimpc sweep CONFIG.yaml``: a grid of run/train/reproduce jobs on Ray."""
    from vimpc.experiments import sweep

    if sweep.extras_missing():
        raise UsageError(sweep.INSTALL_HINT)
    if args.max_concurrent is not None and args.max_concurrent < 1:
        raise UsageError(f"--max-concurrent must be >= 1, got {args.max_concurrent}")
    try:
        config = sweep.load_config(args.config)
        trials = sweep.expand(config)
        if args.address is not None:
            sweep.parse_address(args.address)
        # Every trial's arguments, as its command checks them, before any trial.
        sweep.check_trials(config, trials)
        if args.address is not None:
            sweep.check_address(args.address)
    except sweep.ConfigError as err:
        raise UsageError(str(err)) from None
    out = prepare_out(args.out if args.out is not None else RUNS / "sweeps" / config.name)
    from vimpc import _signals
    from vimpc.experiments.provenance import package_commit
    from vimpc.experiments.sweep_results import ResultsTable, write_report

    db_path = out / "results.sqlite"
    if db_path.exists() and not args.resume:
        with ResultsTable(db_path) as old:
            done, count = len(old.finished_ids()), old.count()
        raise UsageError(
            f"{str(out)!r} holds a sweep already ({done} of {count} trials finished); "
            "add --resume to continue it, or give another --out"
        )
    table = ResultsTable(db_path)
    table.set_meta(
        name=config.name,
        config_file=str(args.config),
        command=config.command,
        driver_commit=package_commit(),
        address=args.address or "local",
    )
    table.register(
        trials,
        {"command": config.command, "cpus": config.cpus, "gpus": config.gpus},
    )
    todo = len(trials) - len(table.finished_ids() & {t.trial_id for t in trials})
    bar = progress.Bar(
        f"sweep {config.name}: {todo} of {len(trials)} trials", total=todo, unit="trial"
    )

    def on_event(kind: str, trial, info: dict[str, Any]) -> None:
        if kind == "ok":
            bar.update()
        elif kind == "retry":
            progress.log(
                f"trial {trial.index} ({trial.label}) attempt {info['attempt']} "
                f"failed: {info['error']}; retrying"
            )
        elif kind == "failed":
            bar.update()
            progress.log(f"trial {trial.index} ({trial.label}) failed: {info['error']}")

    import shlex

    again = ["vimpc", "sweep", str(args.config), "--resume"]
    if args.out is not None:
        again[3:3] = ["--out", str(args.out)]
    if args.address is not None:
        again[3:3] = ["--address", args.address]
    resume_hint = (
        f"the finished trials are kept in {db_path}: continue with "
        f"'{shlex.join(again)}'"
    )
    import contextlib

    try:
        # Ray's driver prints its workers' failures on stdout: they go to stderr,
        # so that stdout holds only the one JSON object.
        with bar, contextlib.redirect_stdout(sys.stderr):
            outcome = sweep.run_sweep(
                config,
                trials,
                table,
                out_dir=out,
                address=args.address,
                max_concurrent=args.max_concurrent,
                on_event=on_event,
            )
            report = write_report(config, table, [t.trial_id for t in trials], out)
    except sweep.ConfigError as err:
        raise UsageError(str(err)) from None
    except _signals.Interrupted as stop:
        stop.hint = resume_hint
        raise
    finally:
        table.close()
    payload = {
        "name": config.name,
        "config": str(args.config),
        "command": config.command,
        "out": str(out),
        "table": str(db_path),
        "summary": report["summary"],
        "figures": report["figures"],
        "trials": outcome.trials,
        "ok": outcome.ok,
        "failed": outcome.failed,
        "skipped": outcome.skipped,
        "ran": outcome.ran,
        "retried": outcome.retried,
        "max_concurrent": args.max_concurrent,
        "address": args.address or "local",
        "ray_start_s": outcome.ray_start_s,
        "wall_s": outcome.wall_s,
        "tests": report["data"]["tests"],
    }
    if args.json:
        print(dumps(payload))
    else:
        print(
            f"sweep {config.name}: {outcome.ok} of {outcome.trials} trials finished "
            f"({outcome.skipped} before this run, {outcome.retried} retries), "
            f"{outcome.wall_s:.1f} s; summary {report['summary']}"
        )
    if outcome.failed:
        raise RunFailedError(
            f"{outcome.failed} of {outcome.trials} trials failed after their retries "
            f"(first: {outcome.failures[0]}); see {report['summary']}; rerun with --resume"
        )
    return 0


def _bench_scaling(args: argparse.Namespace) -> int:
    """``vimpc bench --scaling``: the N and H sweeps, their JSON and a log-log figure."""
    from vimpc.experiments import bench_scaling

    if args.only:
        raise UsageError("--only does not go with --scaling")
    if args.repeats < 5:
        raise UsageError(f"--repeats must be >= 5, got {args.repeats}")
    out = prepare_out(args.out if args.out else RUNS / "bench" / "scaling")

    def on_point(record: dict) -> None:
        if args.json:
            print(dumps(record), flush=True)
        else:
            print(
                f"{record['planner']} N={record['N']} H={record['H']}: "
                f"median {record['median_ms']:.3g} ms",
                flush=True,
            )

    records = bench_scaling.run(
        quick=args.quick, repeats=args.repeats, seed=args.seed, on_point=on_point
    )
    from vimpc.plotting.scaling import scaling_figure

    write_json(out / "scaling.json", {"records": records})
    figure = scaling_figure(records, out / "scaling.png")
    progress.log(f"written: {out / 'scaling.json'}, {figure}")
    return 0


def cmd_train(argv: Sequence[str]) -> int:
    """``vimpc train``: model-based RL, handled by :mod:`vimpc.experiments.train_cli`."""
    try:
        from vimpc.experiments import train_cli
    except ImportError as err:
        raise UsageError(f"vimpc train is not available: {err}") from None
    return train_cli.main(list(argv))


def _add_common(p: argparse.ArgumentParser, *, out: str | None, json: bool) -> None:
    p.add_argument(
        "--seed",
        type=seed_type,
        default=0,
        help="PRNG seed, an integer in [0, 2**63 - 1] (default 0)",
    )
    if out is not None:
        p.add_argument("--out", metavar="DIR", default=None, help=out)
    if json:
        p.add_argument(
            "--json",
            action="store_true",
            help="print the result as one JSON object on stdout",
        )
    p.add_argument(
        "--quiet",
        action="store_true",
        help="no progress on stderr (warnings and errors are still printed)",
    )


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``vimpc``."""
    from vimpc.experiments.reproduce import REPRODUCTIONS

    parser = _Parser(
        prog="vimpc",
        description="MPC as probabilistic inference (JAX).",
        epilog="Exit status: 0 done, 1 failed (e.g. no finite cost), 2 bad input.",
    )
    sub = parser.add_subparsers(dest="command", parser_class=_Parser, metavar="COMMAND")

    p = sub.add_parser("list", help="tasks, planners, reproductions, bench cases")
    p.add_argument("--json", action="store_true", help="print one JSON object")

    p = sub.add_parser(
        "describe",
        help="the settings of a planner, task, reproduction or bench case",
    )
    p.add_argument("name", help="a name from 'vimpc list', or a task MODULE:NAME")
    p.add_argument(
        "--kind",
        default=None,
        choices=("planner", "task", "reproduction", "bench"),
        help="where a name is registered under several kinds",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")

    for name, help_text, default_out in (
        ("run", "closed-loop episodes", "runs/run/<task>-<planner>-s<seed>"),
        ("plan", "one open-loop plan, drawn", "runs/plan/<task>-<planner>-s<seed>"),
    ):
        p = sub.add_parser(name, help=help_text)
        # A task or a gymnasium environment as the plant (docs/gym.md).
        target = p.add_mutually_exclusive_group(required=True)
        target.add_argument(
            "--task", help="a registered task name (vimpc list) or MODULE:NAME"
        )
        target.add_argument(
            "--env",
            metavar="GYM_ID",
            help="a gymnasium environment id, the task gym:GYM_ID (docs/gym.md)",
        )
        p.add_argument(
            "--planner",
            required=True,
            help="a registered planner name (vimpc list) or MODULE:NAME",
        )
        p.add_argument(
            "--set",
            action="append",
            metavar="KEY=VALUE",
            help="a planner setting (KEY or planner.KEY) or a task field "
            "(task.FIELD), repeatable; 'vimpc describe NAME' lists them with types",
        )
        if name == "run":
            p.add_argument(
                "--episodes",
                type=positive_type,
                default=10,
                help="closed-loop episodes, at least 1 (default 10)",
            )
            p.add_argument(
                "--no-figures",
                action="store_true",
                help="draw no figures (the data files are written; vimpc sweep's "
                "trials use it)",
            )
        else:
            p.add_argument(
                "--warm-start",
                type=nonnegative_type,
                default=PLAN_WARM_START,
                metavar="N",
                help="plans at the start state before the one that is read, at "
                f"least 0 (default {PLAN_WARM_START})",
            )
        p.add_argument(
            "--format",
            choices=FIGURE_FORMATS,
            default="png",
            help="file format of the figures (default png)",
        )
        _add_common(
            p,
            out=f"folder for the results (created; default {default_out})",
            json=True,
        )

    p = sub.add_parser("demo", help="the embedded demo (about a minute)")
    p.add_argument(
        "--quick", action="store_true", help="2 episodes per planner instead of 4"
    )
    _add_common(p, out="folder for the results (default runs/demo)", json=False)

    names = ", ".join(sorted(REPRODUCTIONS))
    p = sub.add_parser(
        "reproduce",
        help="a paper table or figure",
        description=f"Reproduce a paper table or figure. NAME is one of: {names}.",
    )
    p.add_argument("name", metavar="NAME", help=f"one of: {names}")
    p.add_argument("--quick", action="store_true", help="a reduced run that fits a CPU")
    _add_common(
        p, out="folder for the results (default runs/reproduce/NAME)", json=True
    )

    p = sub.add_parser(
        "render", help="one episode of a MuJoCo task as a video (.gif or .mp4)"
    )
    p.add_argument("--task", required=True, help="a MuJoCo task (vimpc list)")
    p.add_argument("--planner", required=True, help="a planner (vimpc list)")
    p.add_argument(
        "--out", required=True, metavar="FILE", help="the video, FILE.gif or FILE.mp4"
    )
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="a planner setting or a task field (task.FIELD), repeatable",
    )
    p.add_argument("--width", type=positive_type, default=480, help="pixels (480)")
    p.add_argument("--height", type=positive_type, default=360, help="pixels (360)")
    p.add_argument(
        "--camera", default=None, help="a camera of the model (default: its first)"
    )
    _add_common(p, out=None, json=True)

    p = sub.add_parser("bench", help="speed suites")
    p.add_argument(
        "--only", metavar="NAME", default=None, help="run only this case (vimpc list)"
    )
    p.add_argument(
        "--repeats",
        type=int,
        default=20,
        help="timed steps per case, at least 5 (default 20)",
    )
    p.add_argument("--seed", type=seed_type, default=0, help="PRNG seed (default 0)")
    p.add_argument(
        "--json", action="store_true", help="one JSON object per line and case"
    )
    p.add_argument(
        "--scaling",
        action="store_true",
        help="time per step against N and H for MPPI and PETS, with a log-log figure",
    )
    p.add_argument(
        "--quick", action="store_true", help="with --scaling: fewer, smaller points"
    )
    p.add_argument(
        "--out",
        metavar="DIR",
        default=None,
        help="with --scaling: folder for scaling.json and scaling.png "
        "(default runs/bench/scaling)",
    )

    p = sub.add_parser(
        "sweep",
        help="a grid of run/train/reproduce jobs on Ray (docs/sweep.md)",
        description="Run the trials of a sweep file on Ray and gather one results "
        "table (docs/sweep.md). Needs pip install 'vimpc[sweep]'.",
    )
    p.add_argument("config", metavar="CONFIG.yaml", help="the sweep file (sweeps/*.yaml)")
    p.add_argument(
        "--address",
        metavar="ADDR",
        default=None,
        help="a Ray cluster: HOST:PORT, ray://HOST:PORT or auto (default: start a "
        "local Ray)",
    )
    p.add_argument(
        "--max-concurrent",
        type=positive_type,
        default=None,
        metavar="N",
        help="trials running at once, at least 1 (default: as many as Ray's CPUs allow)",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the sweep in its folder: finished trials are not run again",
    )
    p.add_argument(
        "--out",
        metavar="DIR",
        default=None,
        help="folder of the table and summary (default runs/sweeps/NAME)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--quiet",
        action="store_true",
        help="no progress on stderr (warnings and errors are still printed)",
    )

    sub.add_parser(
        "train", help="model-based RL (see 'vimpc train --help')", add_help=False
    )
    return parser


COMMANDS: dict[str, Callable[[argparse.Namespace], int]] = {
    "list": cmd_list,
    "describe": cmd_describe,
    "run": cmd_run,
    "plan": cmd_plan,
    "demo": cmd_demo,
    "reproduce": cmd_reproduce,
    "render": cmd_render,
    "bench": cmd_bench,
    "sweep": cmd_sweep,
}


def silence_stdout() -> None:
    """Point stdout at /dev/null after its reader has gone (``vimpc ... | head``).

    The interpreter's final flush of stdout then does not fail a second time.
    """
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):
        pass


def _dispatch(argv: list[str]) -> int:
    if argv and argv[0] == "train":
        _enable_cache()
        return cmd_train(argv[1:])
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return EXIT_USAGE
    progress.configure(quiet=getattr(args, "quiet", False))
    if args.command not in ("list", "describe"):
        _enable_cache()
    return COMMANDS[args.command](args)


def _enable_cache() -> None:
    """Turn on the persistent compilation cache (docs/speed.md)."""
    from vimpc import compilation_cache

    compilation_cache.enable()


def _error(message: str, code: int) -> int:
    try:
        print(f"vimpc: error: {single_line(message)}", file=sys.stderr)
    except (OSError, ValueError):
        pass
    return code


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``vimpc`` console script; returns the exit status.

    0: done; 1: the command failed (no finite cost, or an unexpected error, one
    line each); 2: bad input (one line naming it); 130 / 143: interrupted by
    SIGINT / SIGTERM (one line, :mod:`vimpc._signals`; completed checkpoints
    stay); 141: stdout was closed early (``vimpc ... | head``), quietly.
    """
    from vimpc import _signals

    return _signals.run(_run, list(sys.argv[1:] if argv is None else argv))


def _run(argv: list[str]) -> int:
    _CREATED.clear()
    try:
        code = _main(argv)
    finally:
        progress.configure()
    if code != 0:
        remove_empty_dirs(_CREATED)
    return code


def _main(argv: list[str]) -> int:
    try:
        return _dispatch(argv)
    except (UsageError, SettingError) as err:
        return _error(str(err), EXIT_USAGE)
    except RunFailedError as err:
        return _error(str(err), EXIT_FAILED)
    except BrokenPipeError:
        silence_stdout()
        return EXIT_BROKEN_PIPE
    except KeyboardInterrupt:
        return _error("interrupted", EXIT_INTERRUPTED)
    except ValueError as err:
        # The library's own checks of a value that reached it (a setting out of
        # range, a task that refuses its fields); registry lookups (KeyError) are
        # turned into UsageError where the names are read.
        if os.environ.get("VIMPC_DEBUG"):
            raise
        return _error(str(err), EXIT_USAGE)
    except Exception as err:
        if os.environ.get("VIMPC_DEBUG"):
            raise
        from vimpc._loading import one_line

        return _error(
            f"failed: {one_line(err)} (VIMPC_DEBUG=1 shows the traceback)", EXIT_FAILED
        )


if __name__ == "__main__":
    sys.exit(main())
