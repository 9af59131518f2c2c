"""Helpers shared by the MBRL reproductions ``pets-cartpole`` and ``paets-locomotion``.

Okada & Taniguchi 2019 (https://arxiv.org/abs/1907.04202), sec. 5 and fig. 4-5: PaETS
= VIMPC('CEM', 'GMM(M=5)', True), PETS = VIMPC('CEM', 'GMM(M=1)', False) and MPPI =
VIMPC('MPPI', 'GMM(M=1)', False), all planning with the same probabilistic ensemble
and TS1, learning curves against the oracle planner (the same planner with the true
dynamics).

:func:`run_one` runs (or reuses) one MBRL run and its oracle episode;
:func:`summarize` turns the runs of one planner into a row: ``returns_by_episode``
(``[seed][episode]``, MPC episodes only), ``random_return`` per seed and
``oracle_return``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import jax
import numpy as np

from vimpc.experiments.bench import git_commit
from vimpc.experiments.provenance import code_version
from vimpc.io import write_json
from vimpc.progress import advance, log
from vimpc.rl import checkpoint as ckpt
from vimpc.rl.config import LoopConfig, apply_overrides
from vimpc.rl.loop import CONFIG_FILE, oracle_episodes, train

PLANNERS = ("pets", "paets", "mppi")


def _run_code_version(out_dir: Path) -> str | None:
    """The code version stored in a run directory's ``config.json`` (None if none)."""
    try:
        meta = json.loads((out_dir / CONFIG_FILE).read_text())
    except (OSError, ValueError):
        return None
    return meta.get("code_version") if isinstance(meta, dict) else None


def _resolved(config: dict[str, Any]) -> dict[str, Any] | None:
    try:
        return LoopConfig.from_dict(config).to_dict()
    except (TypeError, ValueError):
        return None


def run_one(
    *,
    task: str,
    planner: str,
    seed: int,
    settings: tuple[str, ...],
    out_dir: Path,
    oracle: bool = True,
    progress: bool = True,
) -> dict[str, Any]:
    """One MBRL run (and its oracle episode), cached as ``result.json`` in ``out_dir``.

    The cached result is returned when its config and its ``code_version``
    (:func:`vimpc.experiments.provenance.code_version`) match the current ones; a
    checkpoint is resumed only if ``config.json`` names the current code version,
    and otherwise the run starts afresh.

    Returns:
        ``{"planner", "seed", "returns", "random_return", "oracle_return",
        "code_version", ...}``.
    """
    out_dir = Path(out_dir)
    result_file = out_dir / "result.json"
    config = apply_overrides(LoopConfig(task=task, planner=planner), settings)
    version = code_version()
    if result_file.is_file():
        cached = json.loads(result_file.read_text())
        # Through from_dict, so that settings added since (at their defaults) match.
        stored = cached.get("config")
        if (
            stored is not None
            and _resolved(stored) == config.to_dict()
            and cached.get("code_version") == version
        ):
            advance()  # one run of the reproduction's bar
            return cached

    def show(event):
        if progress and event["event"] == "episode":
            log(
                f"[{task} {planner} seed {seed}] episode {event['episode']} "
                f"return {event['return']:.1f} ({event['time_s']:.0f} s)"
            )

    key = jax.random.key(seed)
    resume = ckpt.exists(out_dir) and _run_code_version(out_dir) == version
    if ckpt.exists(out_dir) and not resume:
        # Episodes of other code must not be continued (nor survive a kill).
        ckpt.remove(out_dir)
    _, metrics = train(
        key,
        config,
        out_dir=out_dir,
        resume=resume,
        progress_fn=show,
        extra_config={"seed": seed, "commit": git_commit(), "code_version": version},
    )
    kinds = metrics["kind"]
    returns = metrics["return"][kinds == "mpc"].tolist()
    oracle_return = None
    if oracle:
        episodes = oracle_episodes(jax.random.fold_in(key, 7), config, num_episodes=1)
        oracle_return = float(np.mean([e.total_return for e in episodes]))
    result = {
        "task": task,
        "planner": planner,
        "seed": seed,
        "returns": returns,
        "random_return": float(metrics["return"][kinds == "random"].mean()),
        "oracle_return": oracle_return,
        "ms_per_step_median": float(
            np.nanmedian(metrics["ms_per_step_median"][kinds == "mpc"])
        )
        if returns
        else None,
        "config": config.to_dict(),
        "code_version": version,
    }

    write_json(result_file, result)
    advance()  # one run of the reproduction's bar
    return result


def summarize(
    results: list[dict[str, Any]], label: str, threshold: float = 0.9
) -> dict[str, Any]:
    """One reproduction row from the runs of one planner (several seeds).

    ``episodes_to_90pct_oracle`` is, per seed, the first MPC episode (1-based) whose
    return is at least ``oracle - (1 - threshold) * |oracle|``, with ``oracle`` the
    mean oracle return over seeds (``threshold * oracle`` when it is positive, and
    still below the oracle when it is negative); None where no episode gets there.

    Args:
        results: :func:`run_one` results of one planner, one per seed.
        label: the row's label.
        threshold: the fraction of the oracle's return to reach.

    Returns:
        The row (``returns_by_episode``, ``oracle_return``, ``mean_return`` of the
        last episodes, ``episodes_to_90pct_oracle``, ...).
    """
    returns = [r["returns"] for r in results]
    oracles = [r["oracle_return"] for r in results if r["oracle_return"] is not None]
    oracle = float(np.mean(oracles)) if oracles else None
    row: dict[str, Any] = {
        "label": label,
        "seeds": [r["seed"] for r in results],
        "returns_by_episode": returns,
        "random_return": [r["random_return"] for r in results],
        "oracle_return": oracle,
        "oracle_returns": oracles,
        "mean_return": float(np.mean([r[-1] for r in returns]))
        if returns and all(returns)
        else None,
        "best_return": [float(max(r)) if r else None for r in returns],
        "ms_per_step_median": float(
            np.median(
                [
                    r["ms_per_step_median"]
                    for r in results
                    if r["ms_per_step_median"] is not None
                ]
            )
        )
        if any(r["ms_per_step_median"] is not None for r in results)
        else None,
    }
    if oracle is not None:
        # For a negative oracle, threshold * oracle would lie above the oracle.
        target = oracle - (1.0 - threshold) * abs(oracle)
        reached = []
        for r in returns:
            hits = [i + 1 for i, v in enumerate(r) if v >= target]
            reached.append(hits[0] if hits else None)
        row["episodes_to_90pct_oracle"] = reached
        row["all_seeds_reach_90pct"] = all(x is not None for x in reached)
    return row


def learning_curve_figure(rows: list[dict[str, Any]], path: Path, title: str) -> str:
    """The learning curves of reproduction rows (random episode first), one per row."""
    from vimpc.plotting.mbrl import learning_curves

    return str(
        learning_curves(
            {
                row["label"]: [
                    [first, *returns]
                    for first, returns in zip(
                        row["random_return"], row["returns_by_episode"], strict=True
                    )
                ]
                for row in rows
            },
            path,
            oracle={row["label"]: row["oracle_return"] for row in rows},
            title=title,
            first_episode=0,
        )
    )
