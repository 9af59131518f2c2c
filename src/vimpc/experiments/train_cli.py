"""``vimpc train``: model-based RL (PETS, PaETS, MPPI, ...) with checkpoints and resume.

Okada & Taniguchi 2019 (https://arxiv.org/abs/1907.04202), alg. 1 / sec. 5:

    vimpc train --task T --planner P [--episodes N] [--seed S] [--set key=value ...]
                [--out DIR] [--resume DIR] [--json]

``T`` is a registered task or ``MODULE:NAME`` (see :func:`vimpc.tasks.make_task`).
``--set`` takes the keys of :class:`vimpc.rl.config.LoopConfig` (``rollouts_per_sample=5``,
``hidden=64,64``), ``train.<field>``, ``planner.<field>`` and ``task.<field>``. The run
directory holds ``config.json``, the checkpoint (``checkpoint.json`` and its data file,
:mod:`vimpc.rl.checkpoint`, after every episode, written atomically),
``metrics.jsonl`` and ``learning_curve.png``; ``--resume DIR`` continues the run
stored there (its config, updated by ``--episodes``/``--set`` only where the values
agree, must match). Bad input, and a checkpoint that is damaged, foreign or of the
old pickle format, print one line on stderr and return 2. SIGINT or SIGTERM (under
:func:`vimpc.cli.main`) ends the run at once; the completed episodes are kept and the
one line says how to resume. ``--planner sac`` runs Soft Actor-Critic alone
(:mod:`vimpc.experiments.sac_train`).
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

import jax
import numpy as np

from vimpc import _signals
from vimpc.rl import checkpoint as ckpt
from vimpc.rl.config import LoopConfig, apply_overrides


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit status 2 (DESIGN.md section 5)
        raise ValueError(message)


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="vimpc train", description="Model-based RL with a learned ensemble."
    )
    parser.add_argument(
        "--task",
        help="task name (e.g. cartpole_swingup, halfcheetah) or MODULE:NAME",
    )
    parser.add_argument(
        "--env", metavar="GYM_ID", help="a gymnasium environment id (task gym:ID)"
    )
    parser.add_argument(
        "--planner", help="planner name (pets, paets, mppi, cem, ...) or sac"
    )
    parser.add_argument(
        "--episodes", type=int, help="MPC episodes after the random one(s)"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument(
        "--out", help="run directory (default runs/train/<task>-<planner>-s<seed>)"
    )
    parser.add_argument("--resume", metavar="DIR", help="continue the run in DIR")
    parser.add_argument("--json", action="store_true", help="print one JSON summary")
    return parser


def _resolve(args) -> tuple[LoopConfig, Path, int, bool]:
    if args.env is not None:
        # A gymnasium environment is the task gym:ID (vimpc.tasks.gym_env).
        if args.task:
            raise ValueError("--env and --task are mutually exclusive")
        args.task = f"gym:{args.env}"
    if args.resume:
        out = Path(args.resume)
        meta_file = out / "config.json"
        if not meta_file.is_file():
            raise ValueError(
                f"--resume {args.resume!r}: no config.json in that directory"
            )
        meta = json.loads(meta_file.read_text())
        config = LoopConfig.from_dict(meta["config"])
        seed = int(meta.get("seed", args.seed))
        if args.task and args.task != config.task:
            raise ValueError(
                f"--task {args.task!r} differs from the run's task {config.task!r}"
            )
        if args.planner and args.planner != config.planner:
            raise ValueError(
                f"--planner {args.planner!r} differs from the run's planner "
                f"{config.planner!r}"
            )
        return config, out, seed, True
    if not args.task:
        raise ValueError("--task is required (or --resume DIR)")
    if not args.planner:
        raise ValueError("--planner is required (or --resume DIR)")
    config = LoopConfig(task=args.task, planner=args.planner)
    out = (
        Path(args.out)
        if args.out
        # A MODULE:NAME reference is named by its NAME (no path separators).
        else Path("runs/train")
        / f"{args.task.rpartition(':')[2]}-{args.planner}-s{args.seed}"
    )
    return config, out, args.seed, False


def _validate(config: LoopConfig) -> None:
    from vimpc.planners import PLANNERS
    from vimpc.tasks import TASKS

    if ":" not in config.task and config.task not in TASKS:
        raise KeyError(
            f"unknown task {config.task!r}; valid tasks: {', '.join(sorted(TASKS))}"
        )
    if ":" not in config.planner and config.planner not in PLANNERS:
        raise KeyError(
            f"unknown planner {config.planner!r}; valid planners: "
            f"{', '.join(sorted(PLANNERS))}"
        )


def _is_sac_run(directory: str) -> bool:
    from vimpc.experiments.sac_train import is_sac_run

    return is_sac_run(directory)


def main(argv: list[str]) -> int:
    """Run ``vimpc train`` with the arguments after ``train``; the exit status."""
    try:
        args = _parser().parse_args(argv)
        if args.planner == "sac" or (
            args.resume and not args.planner and _is_sac_run(args.resume)
        ):
            from vimpc.experiments import sac_train

            return sac_train.main(args)
        config, out, seed, resume = _resolve(args)
        if not resume:  # the task's tuned loop settings, under the user's --set
            from vimpc.tasks import make_task
            from vimpc.tuning import tuned_loop_settings

            tuned = tuned_loop_settings(make_task(config.task))
            config = apply_overrides(config, tuned)
        if args.episodes is not None:
            config = apply_overrides(config, [f"episodes={args.episodes}"])
        config = apply_overrides(config, args.set)
        _validate(config)
        if not resume and ckpt.exists(out):
            raise ValueError(
                f"{str(out)!r} already holds a run; use --resume {out} or another --out"
            )
        from vimpc.rl.loop import setup

        setup(config)  # bad task or planner settings fail here, before any output
    except (ValueError, KeyError, TypeError) as err:
        message = err.args[0] if isinstance(err, KeyError) and err.args else str(err)
        print(f"vimpc train: error: {message}", file=sys.stderr)
        return 2

    from vimpc.experiments.bench import git_commit
    from vimpc.rl.loop import train

    started = time.perf_counter()
    line_open = [False]  # a step line without its newline is on stderr

    def progress(event):
        line_open[0] = event["event"] == "step"
        if event["event"] == "step":
            if event["t"] % 10 == 0 or event["t"] + 1 == event["length"]:
                print(
                    f"\r  episode {event['episode']} step "
                    f"{event['t'] + 1}/{event['length']}",
                    end="",
                    file=sys.stderr,
                    flush=True,
                )
        else:
            extra = (
                f" holdout_mse {event['holdout_mse']:.4g}"
                if "holdout_mse" in event
                else ""
            )
            print(
                f"\repisode {event['episode']:3d} [{event['kind']}] return "
                f"{event['return']:9.2f}  ms/step "
                f"{event['ms_per_step_median']:7.1f}{extra}",
                file=sys.stderr,
                flush=True,
            )

    try:
        state, metrics = train(
            jax.random.key(seed),
            config,
            out_dir=out,
            resume=resume,
            progress_fn=progress,
            extra_config={"seed": seed, "commit": git_commit()},
        )
    except (ValueError, KeyError) as err:
        message = err.args[0] if isinstance(err, KeyError) and err.args else str(err)
        print(f"vimpc train: error: {message}", file=sys.stderr)
        return 2
    except _signals.Interrupted as stop:
        stop.line_open = line_open[0]
        stop.hint = (
            "the completed episodes are kept: continue with "
            f"'vimpc train --resume {shlex.quote(str(out))}'"
            if ckpt.exists(out)
            else "no episode was completed"
        )
        raise
    kinds = metrics["kind"]
    returns = metrics["return"][kinds == "mpc"]
    figure = None
    try:
        from vimpc.plotting.mbrl import learning_curves

        figure = str(
            learning_curves(
                {config.planner: [returns.tolist()]},
                out / "learning_curve.png",
                title=config.task,
            )
        )
    except ImportError:  # matplotlib is an extra
        pass
    summary = {
        "task": config.task,
        "planner": config.planner,
        "seed": seed,
        "episodes": int(returns.size),
        "returns": returns.tolist(),
        "random_return": float(metrics["return"][kinds == "random"].mean()),
        "final_return": float(returns[-1]) if returns.size else None,
        "ms_per_step_median": float(
            np.nanmedian(metrics["ms_per_step_median"][kinds == "mpc"])
        )
        if returns.size
        else None,
        "out": str(out),
        "figure": figure,
        "wall_s": time.perf_counter() - started,
    }
    if args.json:
        print(json.dumps(summary))
    else:
        print(
            f"{config.task} / {config.planner}: final return "
            f"{summary['final_return']}, "
            f"run in {out}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
