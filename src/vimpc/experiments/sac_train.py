"""``vimpc train --planner sac``: Soft Actor-Critic alone, with a run directory.

Haarnoja et al. 2018 (https://arxiv.org/abs/1801.01290) as set up by Piché et al.
2019 (https://arxiv.org/abs/1811.00353, app. A.5), :mod:`vimpc.rl.sac`:

    vimpc train --planner sac (--env GYM_ID | --task T) [--episodes N] [--seed S]
                [--set key=value ...] [--out DIR] [--resume DIR] [--json]

``--set`` takes the fields of :class:`vimpc.rl.sac.SACLoopConfig` (``total_steps``,
``random_steps``, ``eval_episodes``), ``sac.<field>`` (``sac.reward_scale=5``,
``sac.learn_entropy_weight=true``) and ``task.<field>``. ``--episodes`` caps the
policy episodes. The run directory holds ``config.json``, the checkpoint
(:mod:`vimpc.rl.checkpoint`, after every episode, atomically), ``metrics.jsonl`` and
``learning_curve.png``; the JSON
summary has the fields of ``vimpc train`` (``returns`` are the policy episodes'
returns) plus ``eval_returns`` (the deterministic policy after each episode) and
``total_steps``. Bad input prints one line on stderr and returns 2.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import jax
import numpy as np

from vimpc import _signals
from vimpc import progress as progress_lines
from vimpc.rl import checkpoint as ckpt
from vimpc.rl.sac import SACLoopConfig, apply_sac_overrides, make_rl_task


def is_sac_run(directory: str | Path) -> bool:
    """Whether ``directory/config.json`` is that of a SAC run."""
    try:
        meta = json.loads((Path(directory) / "config.json").read_text())
    except (OSError, ValueError):
        return False
    return isinstance(meta, dict) and meta.get("config", {}).get("planner") == "sac"


def _resolve(args) -> tuple[SACLoopConfig, Path, int, bool]:
    if args.env is not None:
        if args.task:
            raise ValueError("--env and --task are mutually exclusive")
        args.task = f"gym:{args.env}"
    if args.resume:
        out = Path(args.resume)
        meta = json.loads((out / "config.json").read_text())
        config = SACLoopConfig.from_dict(meta["config"])
        if args.task and args.task != config.task:
            raise ValueError(
                f"--task {args.task!r} differs from the run's task {config.task!r}"
            )
        return config, out, int(meta.get("seed", args.seed)), True
    if not args.task:
        raise ValueError("--env or --task is required (or --resume DIR)")
    config = SACLoopConfig(task=args.task)
    name = args.task.rpartition(":")[2]
    out = (
        Path(args.out) if args.out else Path("runs/train") / f"{name}-sac-s{args.seed}"
    )
    return config, out, args.seed, False


def summary(
    config: SACLoopConfig, rows: list[dict[str, Any]], seed: int, out: Path
) -> dict[str, Any]:
    """The JSON summary of a SAC run from its metric rows."""
    from vimpc.experiments.smcp_mujoco import late_mean

    policy = [r for r in rows if r["kind"] == "sac"]
    random = [r["return"] for r in rows if r["kind"] == "random"]
    returns = [float(r["return"]) for r in policy]
    times = [r["ms_per_step_median"] for r in policy if "ms_per_step_median" in r]
    return {
        "task": config.task,
        "planner": "sac",
        "seed": seed,
        "episodes": len(returns),
        "returns": returns,
        "eval_returns": [r.get("eval_return") for r in policy],
        "random_return": float(np.mean(random)) if random else None,
        "final_return": returns[-1] if returns else None,
        "total_steps": int(rows[-1]["total_steps"]) if rows else 0,
        # Piché et al. app. A.7: the episodes that end in the last 40 % of the steps.
        "late_return": late_mean(rows, config.total_steps) if policy else None,
        "ms_per_step_median": float(np.median(times)) if times else None,
        "out": str(out),
    }


def check(args) -> None:
    """Check parsed ``vimpc train --planner sac`` arguments as :func:`main` does.

    Raises:
        ValueError: bad input (the one line).
        KeyError: an unknown name.
    """
    config, _, _, _ = _resolve(args)
    if args.episodes is not None:
        config = apply_sac_overrides(config, [f"episodes={args.episodes}"])
    config = apply_sac_overrides(config, args.set)
    make_rl_task(config.task, dict(config.task_overrides))


def main(args) -> int:
    """Run ``vimpc train --planner sac`` with parsed ``args``; the exit status."""
    try:
        config, out, seed, resume = _resolve(args)
        if args.episodes is not None:
            config = apply_sac_overrides(config, [f"episodes={args.episodes}"])
        config = apply_sac_overrides(config, args.set)
        make_rl_task(config.task, dict(config.task_overrides))  # fails before output
        ckpt.check_folder(out, resume=resume)  # before any work
    except (ValueError, KeyError, TypeError) as err:
        message = err.args[0] if isinstance(err, KeyError) and err.args else str(err)
        print(f"vimpc train: error: {message}", file=sys.stderr)
        return 2

    from vimpc.experiments.bench import git_commit
    from vimpc.rl.sac import train

    started = time.perf_counter()

    def progress(event):
        if event["event"] != "episode":
            return
        extra = f" eval {event['eval_return']:9.2f}" if "eval_return" in event else ""
        # Timestamped when stderr is not a terminal; silenced by --quiet.
        progress_lines.log(
            f"episode {event['episode']:3d} [{event['kind']}] steps "
            f"{event['total_steps']:7d} return {event['return']:9.2f}{extra}"
        )

    try:
        _, rows = train(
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
        stop.hint = ckpt.resume_hint(out)
        raise
    result = summary(config, rows, seed, out)
    figure = None
    try:
        from vimpc.plotting.mbrl import learning_curves

        figure = str(
            learning_curves(
                {"sac": [result["returns"]]},
                out / "learning_curve.png",
                title=config.task,
            )
        )
    except ImportError:  # matplotlib is an extra
        pass
    result["figure"] = figure
    result["wall_s"] = time.perf_counter() - started
    if args.json:
        from vimpc.io import dumps

        print(dumps(result))
    else:
        print(
            f"{config.task} / sac: final return {result['final_return']}, run in {out}"
        )
    return 0
