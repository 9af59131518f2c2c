"""The ``vimpc`` command line (DESIGN.md section 5; JSON field names are a contract).

Bad input gets one line on stderr naming the bad value and exit status 2. Results are
written atomically and as strict JSON (:mod:`vimpc.io`), so nothing half-written is
left and a non-finite number is null.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

from vimpc.io import dumps, parse_assignments, write_json

RUNS = Path("runs")


class UsageError(Exception):
    """Bad input from the user: reported on one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        raise UsageError(message)


def parse_settings(items: Sequence[str] | None) -> dict[str, Any]:
    """Parse ``--set key=value`` pairs (:func:`vimpc.io.parse_assignment`).

    Args:
        items: the raw ``key=value`` strings.

    Returns:
        The settings.

    Raises:
        UsageError: an item without ``=`` or with an empty key.
    """
    try:
        return parse_assignments(items)
    except ValueError as err:
        raise UsageError(f"--set {err}") from None


def _progress(message: str) -> None:
    if sys.stderr.isatty():
        sys.stderr.write(f"\r\033[K{message}")
    else:
        sys.stderr.write(message + "\n")
    sys.stderr.flush()


def _done_progress() -> None:
    if sys.stderr.isatty():
        sys.stderr.write("\r\033[K")
        sys.stderr.flush()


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
    except KeyError as err:
        raise UsageError(str(err.args[0])) from None
    if args.json:
        print(dumps(description))
    else:
        print(describe.format_text(description))
    return 0


def _rate(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.2f}"


def cmd_run(args: argparse.Namespace) -> int:
    """``vimpc run``: closed-loop episodes and their summary."""
    from vimpc.experiments.planning import closed_loop, host_closed_loop, make

    _check_names(args.task, args.planner)
    if args.episodes < 1:
        raise UsageError(f"--episodes must be >= 1, got {args.episodes}")
    settings = parse_settings(args.set)
    if args.env is not None:
        # The task gym:ID, planning with the env's own model (tasks/gym_env.py).
        from vimpc.tasks.gym_env import GYM_PREFIX, run_settings

        args.task = GYM_PREFIX + args.env
        settings = run_settings(args.env, settings)
    # Builds the task (a MODULE:NAME reference is loaded and checked here) and the
    # planner, so that bad input fails before any output.
    task, _ = make(args.task, args.planner, settings)
    if not task.is_jax and args.env is None:
        raise UsageError(
            f"task {args.task!r} runs on a simulator with a learned model; use 'vimpc train'"
        )
    _progress(f"running {args.episodes} episodes of {args.planner} on {args.task} ...")
    summary = (closed_loop if args.env is None else host_closed_loop)(
        args.task,
        args.planner,
        episodes=args.episodes,
        seed=args.seed,
        overrides=settings,
    )
    _done_progress()
    result = summary.pop("result")
    if summary["steps_without_finite_cost"]:
        print(
            f"warning: {summary['steps_without_finite_cost']} MPC steps had no finite cost "
            "(the plan was kept unchanged there)",
            file=sys.stderr,
        )
    out = (
        Path(args.out)
        if args.out
        else RUNS / "run" / f"{task.name}-{args.planner}-s{args.seed}"
    )
    write_json(
        out / "summary.json", {**summary, "task_spec": args.task, "settings": settings}
    )
    if args.json:
        print(dumps(summary))
    else:
        print(
            f"{args.planner} on {task.name}: success {_rate(summary['success_rate'])}, cost "
            f"{summary['mean_cost']:.3g} ± {summary['cost_ci95']:.2g}, "
            f"{summary['ms_per_step_median']:.2f} ms/step (compile {summary['compile_s']:.1f} s)"
        )
    del result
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


def cmd_plan(args: argparse.Namespace) -> int:
    """``vimpc plan``: one open-loop plan from the start state, drawn."""
    from vimpc.experiments.planning import open_loop
    from vimpc.plotting.planar import plan_figure

    _check_names(args.task, args.planner)
    if args.warm_start < 0:
        raise UsageError(f"--warm-start must be >= 0, got {args.warm_start}")
    plan = open_loop(
        args.task,
        args.planner,
        seed=args.seed,
        overrides=parse_settings(args.set),
        warm_start=args.warm_start,
    )
    name = f"{plan['task'].name}-{args.planner}-s{args.seed}.png"
    # --out is the figure's path, or a folder (no suffix) to put it in.
    figure = RUNS / "plan" / name if not args.out else Path(args.out)
    if not figure.suffix:
        figure = figure / name
    if args.task == "planar_nav" and args.planner.startswith("svmpc"):
        # Fig. 2 of Lambert et al. (each particle's rollouts in its own colour),
        # drawn from the plan that the JSON summarises.
        from vimpc.experiments.svmpc_fig2 import plan_figure as svmpc_figure

        figure = Path(svmpc_figure(plan, figure))
    elif "modes" in plan:
        plan_figure([plan], figure)
    else:
        figure = None
    payload = _plan_json(plan, args, figure)
    if args.json:
        print(dumps(payload))
    else:
        print(
            f"{args.planner} on {payload['task']}: modes {payload['modes']}, mass "
            f"{ {k: round(v, 2) for k, v in (payload['mode_mass'] or {}).items()} }, "
            f"best cost {payload['best_cost']:.3g}; figure {figure}"
        )
    return 0


DEMO_PLANNERS = ("cem", "mppi", "pets", "paets", "smc_sir", "svmpc")


def cmd_demo(args: argparse.Namespace) -> int:
    """``vimpc demo``: several planners on the multimodal 2-D task."""
    from vimpc.experiments.planning import closed_loop, open_loop
    from vimpc.planners import PLANNERS
    from vimpc.plotting.planar import episodes_figure, plan_figure
    from vimpc.tasks import make_task

    task_name = "pointmass_obstacles"
    out = Path(args.out) if args.out else RUNS / "demo"
    planners = [p for p in DEMO_PLANNERS if p in PLANNERS]
    episodes = 2 if args.quick else 4
    start = time.perf_counter()
    rows, plans, runs = [], [], {}
    for i, name in enumerate(planners):
        _progress(
            f"[{i + 1}/{len(planners)}] {name}: open-loop plan and {episodes} episodes"
        )
        plans.append(open_loop(task_name, name, seed=args.seed))
        summary = closed_loop(
            task_name, name, episodes=episodes, seed=args.seed, timing_steps=10
        )
        runs[name] = summary.pop("result").states
        summary["modes"] = plans[-1].get("modes")
        rows.append(summary)
    _done_progress()
    figures = [
        str(plan_figure(plans, out / "plans.png")),
        str(episodes_figure(make_task(task_name), runs, out / "episodes.png")),
    ]
    write_json(out / "summary.json", {"rows": rows, "figures": figures})
    print(f"vimpc demo: {task_name}, {episodes} episodes per planner, seed {args.seed}")
    print(f"{'planner':<10} {'success':>8} {'cost':>10} {'ms/step':>9} {'modes':>6}")
    for row in rows:
        print(
            f"{row['planner']:<10} {_rate(row['success_rate']):>8} {row['mean_cost']:>10.2f} "
            f"{row['ms_per_step_median']:>9.2f} {row['modes']!s:>6}"
        )
    print(f"figures: {', '.join(figures)}  ({time.perf_counter() - start:.0f} s)")
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    """``vimpc reproduce NAME``: a paper table or figure beside the paper's numbers."""
    from vimpc.experiments import reproduce

    try:
        run = reproduce.get(args.name)
    except KeyError as err:
        raise UsageError(str(err.args[0])) from None
    out = Path(args.out) if args.out else RUNS / "reproduce" / args.name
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


def cmd_train(argv: Sequence[str]) -> int:
    """``vimpc train``: model-based RL, handled by :mod:`vimpc.experiments.train_cli`."""
    try:
        from vimpc.experiments import train_cli
    except ImportError as err:
        raise UsageError(f"vimpc train is not available: {err}") from None
    return train_cli.main(list(argv))


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``vimpc``."""
    parser = _Parser(prog="vimpc", description="MPC as probabilistic inference (JAX).")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)

    p = sub.add_parser("list", help="tasks, planners, reproductions, bench cases")
    p.add_argument("--json", action="store_true")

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
    p.add_argument("--json", action="store_true")

    for name, help_text in (
        ("run", "closed-loop episodes"),
        ("plan", "one open-loop plan"),
    ):
        p = sub.add_parser(name, help=help_text)
        # run: a task or a gymnasium environment as the plant (docs/gym.md).
        target = p.add_mutually_exclusive_group(required=True) if name == "run" else p
        target.add_argument(
            "--task",
            required=name != "run",
            help="a registered task name or MODULE:NAME",
        )
        if name == "run":
            target.add_argument(
                "--env", metavar="GYM_ID", help="a gymnasium environment id"
            )
        p.add_argument("--planner", required=True)
        p.add_argument("--seed", type=int, default=0)
        p.add_argument(
            "--set",
            action="append",
            metavar="KEY=VALUE",
            help="planner setting, or task field as task.<field>",
        )
        p.add_argument("--out", default=None)
        p.add_argument("--json", action="store_true")
        if name == "run":
            p.add_argument("--episodes", type=int, default=10)
        else:
            p.add_argument(
                "--warm-start",
                type=int,
                default=PLAN_WARM_START,
                metavar="N",
                help="plans at the start state before the one that is read "
                f"(default {PLAN_WARM_START})",
            )

    p = sub.add_parser("demo", help="the embedded demo (about a minute)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None)
    p.add_argument("--quick", action="store_true")

    p = sub.add_parser("reproduce", help="a paper table or figure")
    p.add_argument("name")
    p.add_argument("--quick", action="store_true")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None)
    p.add_argument("--json", action="store_true")

    p = sub.add_parser("bench", help="speed suites")
    p.add_argument("--only", default=None)
    p.add_argument("--repeats", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")

    sub.add_parser(
        "train", help="model-based RL (see 'vimpc train --help')", add_help=False
    )
    return parser


COMMANDS = {
    "list": cmd_list,
    "describe": cmd_describe,
    "run": cmd_run,
    "plan": cmd_plan,
    "demo": cmd_demo,
    "reproduce": cmd_reproduce,
    "bench": cmd_bench,
}


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``vimpc`` console script.

    SIGINT and SIGTERM end any command with one line on stderr and exit status 130
    or 143 (:mod:`vimpc._signals`); completed checkpoints stay.
    """
    from vimpc import _signals

    return _signals.run(_main, argv)


def _main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        if argv and argv[0] == "train":
            return cmd_train(argv[1:])
        args = build_parser().parse_args(argv)
        if args.command is None:
            build_parser().print_help()
            return 2
        return COMMANDS[args.command](args)
    except UsageError as err:
        print(f"vimpc: error: {err}", file=sys.stderr)
        return 2
    except (ValueError, KeyError) as err:
        message = err.args[0] if err.args else repr(err)
        print(f"vimpc: error: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
