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
(:mod:`vimpc.experiments.sac_train`), ``--planner smcp`` one run of SMCP or a
learned-model baseline of Piché et al. (:mod:`vimpc.experiments.smcp_train`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import jax
import numpy as np

from vimpc import _signals, progress
from vimpc._loading import one_line
from vimpc.io import dumps, parse_value
from vimpc.rl import checkpoint as ckpt
from vimpc.rl.config import RENAMED_KEYS, LoopConfig, apply_overrides
from vimpc.settings import (
    SettingError,
    check_planner_item,
    check_task_item,
    planner_rows,
    split_item,
    task_fields_of,
    task_rows,
)


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit status 2 (DESIGN.md section 5)
        raise ValueError(message)


class _RunFailedError(Exception):
    pass


def _parser() -> argparse.ArgumentParser:
    from vimpc.cli import seed_type

    parser = _Parser(
        prog="vimpc train",
        description="Model-based RL with a learned ensemble.",
        epilog="Exit status: 0 done, 1 failed (no finite return), 2 bad input.",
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
        "--episodes",
        type=int,
        help="MPC episodes after the random one(s) (default 10; a resumed run: its own)",
    )
    parser.add_argument(
        "--seed",
        type=seed_type,
        default=0,
        help="PRNG seed (default 0; a resumed run keeps its own)",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a LoopConfig field, train.FIELD, a planner setting (KEY or "
        "planner.KEY) or task.FIELD, repeatable (docs/mbrl.md)",
    )
    parser.add_argument(
        "--out",
        metavar="DIR",
        help="run folder (created; default runs/train/<task>-<planner>-s<seed>)",
    )
    parser.add_argument("--resume", metavar="DIR", help="continue the run in DIR")
    parser.add_argument("--json", action="store_true", help="print one JSON summary")
    parser.add_argument(
        "--quiet",
        action="store_true",
        help="no progress on stderr (warnings and errors are still printed)",
    )
    return parser


def _resolve(args) -> tuple[LoopConfig, Path, int, bool]:
    if args.env is not None:
        # A gymnasium environment is the task gym:ID (vimpc.tasks.gym_env).
        if args.task:
            raise ValueError("--env and --task are mutually exclusive")
        args.task = f"gym:{args.env}"
    if args.resume is not None:
        if not args.resume.strip():
            raise ValueError("--resume is empty; give the run's folder")
        out = Path(args.resume)
        meta_file = out / "config.json"
        if not meta_file.is_file():
            raise ValueError(
                f"--resume {args.resume!r}: no config.json in that directory"
            )
        try:
            meta = json.loads(meta_file.read_text())
            config = LoopConfig.from_dict(meta["config"])
        except (OSError, ValueError, KeyError, TypeError) as err:
            raise ValueError(
                f"--resume {args.resume!r}: unreadable config.json ({one_line(err)})"
            ) from None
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
    if args.out is not None and not args.out.strip():
        raise ValueError("--out is empty; give a folder")
    out = (
        Path(args.out)
        if args.out is not None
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


def _is_smcp_run(directory: str) -> bool:
    from vimpc.experiments.smcp_train import is_smcp_run

    return is_smcp_run(directory)


def _is_sac_run(directory: str) -> bool:
    from vimpc.experiments.sac_train import is_sac_run

    return is_sac_run(directory)


def _split_items(items: list[str]) -> tuple[list[str], list[str]]:
    """``--set`` items of the loop (and ``train.``) apart from planner and task ones."""
    loop_fields = {f.name for f in dataclasses.fields(LoopConfig)}
    loop, other = [], []
    for item in items:
        key, _ = split_item(item)
        bare = not key.startswith(("planner.", "task.", "train."))
        if key.startswith(("planner.", "task.")) or (
            bare and key not in loop_fields and key not in RENAMED_KEYS
        ):
            other.append(item)
        else:
            loop.append(item)
    return loop, other


def _planner_task_items(config: LoopConfig, items: list[str]) -> list[str]:
    """Planner and task items checked against their signature and fields.

    A bare key that is not a loop field is a planner setting, as in ``vimpc run``;
    the returned items carry the ``planner.`` prefix that ``apply_overrides`` takes.
    """
    p_rows = planner_rows(config.planner)
    fields_of = task_fields_of(config.task)
    t_rows = task_rows(fields_of)
    out = []
    for item in items:
        key, text = split_item(item)
        value = parse_value(text)
        if key.startswith("task."):
            check_task_item(config.task, t_rows, key, text, value)
            out.append(item)
        else:
            if not key.startswith("planner.") and key not in p_rows:
                loop = sorted(
                    f.name
                    for f in dataclasses.fields(LoopConfig)
                    if f.name not in ("train", "planner_overrides", "task_overrides")
                )
                raise SettingError(
                    f"unknown setting {key!r}; valid: "
                    f"{', '.join(loop)}, "
                    f"train.<field>, task.<field>, or a setting of planner "
                    f"{config.planner!r} (KEY or planner.KEY): {', '.join(sorted(p_rows))}"
                )
            name, _ = check_planner_item(config.planner, p_rows, key, text, value)
            out.append(f"planner.{name}={text}")
    return out


def _prepare(args) -> tuple[LoopConfig, Path, int, bool]:
    """The checked config, run folder, seed and resume flag of parsed ``args``."""
    config, out, seed, resume = _resolve(args)
    loop_items, other_items = _split_items(args.set)
    if not resume:  # the task's tuned loop settings, under the user's --set
        from vimpc.tasks import make_task

        _validate(config)
        from vimpc.tuning import tuned_loop_settings

        tuned = tuned_loop_settings(make_task(config.task))
        config = apply_overrides(config, tuned)
    if args.episodes is not None:
        config = apply_overrides(config, [f"episodes={args.episodes}"])
    config = apply_overrides(config, loop_items)
    _validate(config)
    config = apply_overrides(config, _planner_task_items(config, other_items))
    return config, out, seed, resume


def check(argv: list[str]) -> None:
    """Check ``vimpc train`` arguments as the command does, without running or writing.

    What :func:`main` refuses with exit status 2 before any work (used by ``vimpc
    sweep`` to check every trial before the first starts); ``--out`` is not
    checked, and an existing run there is not an error.

    Raises:
        ValueError: bad input (the one line).
        KeyError: an unknown name.
    """
    args = _parser().parse_args(argv)
    if args.planner == "sac":
        from vimpc.experiments import sac_train

        sac_train.check(args)
        return
    if args.planner == "smcp":
        from vimpc.experiments import smcp_train

        smcp_train.check(args)
        return
    config, _, _, _ = _prepare(args)
    from vimpc.rl.loop import setup

    try:
        setup(config)
    except TypeError as err:
        raise ValueError(str(err)) from None


def _error(message: str) -> int:
    from vimpc.cli import single_line

    print(f"vimpc train: error: {single_line(message)}", file=sys.stderr)
    return 2


def main(argv: list[str]) -> int:
    """Run ``vimpc train`` with the arguments after ``train``; the exit status.

    0: done; 1: no MPC episode had a finite return, or the run failed (one line);
    2: bad input (one line naming it).
    """
    from vimpc.cli import EXIT_BROKEN_PIPE, EXIT_INTERRUPTED, silence_stdout
    from vimpc.io import remove_empty_dirs

    created: list[Path] = []
    try:
        code = _main(argv, created)
    except BrokenPipeError:
        silence_stdout()
        code = EXIT_BROKEN_PIPE
    except KeyboardInterrupt:
        print("vimpc train: error: interrupted", file=sys.stderr)
        code = EXIT_INTERRUPTED
    except Exception as err:
        if os.environ.get("VIMPC_DEBUG"):
            raise
        code = 1
        from vimpc.cli import single_line

        message = f"failed: {one_line(err)} (VIMPC_DEBUG=1 shows the traceback)"
        if isinstance(err, _RunFailedError):
            message = str(err)
        print(f"vimpc train: error: {single_line(message)}", file=sys.stderr)
    finally:
        progress.configure()
    if code != 0:
        remove_empty_dirs(created)
    return code


def _main(argv: list[str], created: list[Path]) -> int:
    from vimpc.io import ensure_dir

    try:
        args = _parser().parse_args(argv)
        progress.configure(quiet=args.quiet)
        if args.planner == "sac" or (
            args.resume and not args.planner and _is_sac_run(args.resume)
        ):
            from vimpc.experiments import sac_train

            return sac_train.main(args)
        if args.planner == "smcp" or (
            args.resume and not args.planner and _is_smcp_run(args.resume)
        ):
            from vimpc.experiments import smcp_train

            return smcp_train.main(args)
        config, out, seed, resume = _prepare(args)
        ckpt.check_folder(out, resume=resume)  # before any work
        created.extend(ensure_dir(out, what="--resume" if resume else "--out"))
        from vimpc.rl.loop import setup

        setup(config)  # bad task or planner settings fail here, before any output
    except (ValueError, KeyError, TypeError) as err:
        message = err.args[0] if isinstance(err, KeyError) and err.args else str(err)
        return _error(message)

    from vimpc.experiments.bench import git_commit
    from vimpc.rl.loop import train

    started = time.perf_counter()
    total = config.random_episodes + config.episodes
    bar = progress.Bar(
        f"train {config.planner} on {config.task}",
        total=total,
        unit="episode",
        report_lines=False,
    )

    def on_event(event):
        if event["event"] == "step":
            if progress.is_terminal():
                bar.update(
                    bar.completed,
                    description=f"train: episode {event['episode']} step "
                    f"{event['t'] + 1}/{event['length']}",
                )
            return
        extra = (
            f" holdout_mse {event['holdout_mse']:.4g}" if "holdout_mse" in event else ""
        )
        progress.log(
            f"episode {event['episode']:3d} [{event['kind']}] return "
            f"{event['return']:9.2f}  ms/step "
            f"{event['ms_per_step_median']:7.1f}{extra}"
        )
        bar.update(event["episode"] + 1)

    try:
        with bar:
            state, metrics = train(
                jax.random.key(seed),
                config,
                out_dir=out,
                resume=resume,
                progress_fn=on_event,
                extra_config={"seed": seed, "commit": git_commit()},
            )
    except (ValueError, KeyError) as err:
        message = err.args[0] if isinstance(err, KeyError) and err.args else str(err)
        return _error(message)
    except _signals.Interrupted as stop:
        stop.hint = ckpt.resume_hint(out)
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
        from vimpc.cli import note_once

        note_once(
            "matplotlib is not installed (pip install 'vimpc[plot]'): no "
            "learning_curve.png; the run's data files are written"
        )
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
        print(dumps(summary))
    else:
        print(
            f"{config.task} / {config.planner}: final return "
            f"{summary['final_return']}, "
            f"run in {out}"
        )
    if returns.size and not np.isfinite(returns).any():
        raise _RunFailedError(
            f"no MPC episode had a finite return ({returns.size} NaN or infinite); "
            f"the run is in {out}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
