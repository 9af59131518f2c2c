"""``vimpc train --planner smcp``: one run of Piché et al.'s fig. 4.2 comparison.

Piché, Thomas, Ibrahim, Bengio & Pal 2019 (https://arxiv.org/abs/1811.00353), sec.
4.2 and app. A.5, through :func:`vimpc.rl.smcp.train`:

    vimpc train --planner smcp (--env GYM_ID | --task T) [--seed S]
                [--set planner=smc_sir|smc_sis|cem|random_shooting] [--set key=value ...]
                [--out DIR] [--json]

``--set`` takes the fields of :class:`vimpc.rl.smcp.SMCPConfig` (``planner``,
``total_steps``, ``num_samples``, ``horizon``, ``temperature``, ...), ``sac.<field>``,
``train.<field>``, ``planner.<field>`` and ``task.<field>``; ``smc_sir``/``smc_sis``
plan with SAC as proposal and value (SMCP), ``cem``/``random_shooting`` in the same
learned model. This is the per-seed job that ``vimpc reproduce smcp-mujoco`` runs
for each method, seed and env, so that a sweep (``sweeps/smcp-fig4.2.yaml``) can
spread them over a cluster. The run folder holds ``config.json``, ``metrics.jsonl``
and a checkpoint after every episode; ``vimpc train --resume DIR`` continues a cut
run (no ``--planner`` needed: the folder says smcp). The JSON summary:
``task, planner, smc_planner, seed, episodes, returns`` (the MPC episodes'),
``random_return, final_return, late_return`` (the mean return of the episodes that
end in the last 40 % of the steps, app. A.7), ``total_steps, out, wall_s``.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import jax
import numpy as np

from vimpc import _signals, progress
from vimpc.rl import checkpoint as ckpt
from vimpc.rl import smcp

#: ``config.json``'s ``kind`` of an SMCP run folder.
KIND = "smcp"


def is_smcp_run(directory: str | Path) -> bool:
    """Whether ``directory/config.json`` is that of a ``--planner smcp`` run."""
    try:
        meta = json.loads((Path(directory) / "config.json").read_text())
    except (OSError, ValueError):
        return False
    return isinstance(meta, dict) and meta.get("kind") == KIND


def _resolve(args) -> tuple[smcp.SMCPConfig, Path, int, bool]:
    if args.resume:
        if args.set or args.task or args.env:
            raise ValueError(
                "--resume continues a run with its own settings: give no --set, "
                "--task or --env"
            )
        out = Path(args.resume)
        try:
            meta = json.loads((out / "config.json").read_text())
            config = smcp.SMCPConfig.from_dict(meta["config"])
        except (OSError, ValueError, KeyError, TypeError) as err:
            raise ValueError(
                f"--resume {args.resume!r}: not an SMCP run folder "
                f"({type(err).__name__})"
            ) from None
        return config, out, int(meta.get("seed", 0)), True
    if args.env is not None:
        if args.task:
            raise ValueError("--env and --task are mutually exclusive")
        args.task = f"gym:{args.env}"
    if not args.task:
        raise ValueError("--env or --task is required")
    if args.episodes is not None:
        raise ValueError("--planner smcp counts steps: use --set total_steps=N")
    config = smcp.apply_smcp_overrides(smcp.SMCPConfig(task=args.task), args.set)
    name = args.task.rpartition(":")[2]
    out = (
        Path(args.out)
        if args.out
        else Path("runs/train") / f"{name}-smcp-{config.planner}-s{args.seed}"
    )
    return config, out, args.seed, False


def check(args) -> None:
    """Check parsed ``vimpc train --planner smcp`` arguments as :func:`main` does.

    Raises:
        ValueError: bad input (the one line).
        KeyError: an unknown name.
    """
    config, _, _, _ = _resolve(args)
    smcp.setup(config, jax.random.key(0))


def main(args) -> int:
    """Run ``vimpc train --planner smcp`` with parsed ``args``; the exit status."""
    from vimpc.experiments.bench import git_commit
    from vimpc.experiments.smcp_mujoco import late_mean
    from vimpc.io import dumps

    try:
        config, out, seed, resume = _resolve(args)
        smcp.setup(config, jax.random.key(0))  # bad settings fail before any output
        ckpt.check_folder(out, resume=resume)  # before any work
    except (ValueError, KeyError, TypeError) as err:
        message = err.args[0] if isinstance(err, KeyError) and err.args else str(err)
        print(f"vimpc train: error: {message}", file=sys.stderr)
        return 2
    started = time.perf_counter()

    def on_event(event):
        if event["event"] == "episode":
            progress.log(
                f"episode {event['episode']:3d} [{event['kind']}] steps "
                f"{event['total_steps']:7d} return {event['return']:9.2f}"
            )

    try:
        _, rows = smcp.train(
            jax.random.key(seed),
            config,
            out_dir=out,
            resume=resume,
            progress_fn=on_event,
            extra_config={"kind": KIND, "seed": seed, "commit": git_commit()},
        )
    except _signals.Interrupted as stop:
        stop.hint = ckpt.resume_hint(out)
        raise
    mpc = [r for r in rows if r["kind"] == "mpc"]
    random = [r["return"] for r in rows if r["kind"] == "random"]
    returns = [float(r["return"]) for r in mpc]
    result = {
        "task": config.task,
        "planner": "smcp",
        "smc_planner": config.planner,
        "seed": seed,
        "episodes": len(returns),
        "returns": returns,
        "random_return": float(np.mean(random)) if random else None,
        "final_return": returns[-1] if returns else None,
        "late_return": late_mean(rows, config.total_steps) if mpc else None,
        "total_steps": int(rows[-1]["total_steps"]) if rows else 0,
        "out": str(out),
        "wall_s": time.perf_counter() - started,
    }
    if args.json:
        print(dumps(result))
    else:
        print(
            f"{config.task} / smcp ({config.planner}): late return "
            f"{result['late_return']}, run in {out}"
        )
    return 0
