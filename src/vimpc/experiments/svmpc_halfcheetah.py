"""Reproduction ``svmpc-halfcheetah``: fig. 4 of Lambert et al. 2020.

Lambert et al., *Stein Variational Model Predictive Control*, CoRL 2020,
https://arxiv.org/abs/2011.07641, sec. 6 ("Stochastic Half-Cheetah"), fig. 4,
app. K.

Closed-loop trials of ``stochastic_halfcheetah`` (control noise sigma^2 = 0.25,
cost of eq. 96, 300 steps of 0.05 s) for SV-MPC with the EU and the PLC likelihood
(5 particles x 32 samples) against MPPI (fixed covariance, ``mppi_fixed_cov``) and
CEM (fixed spread), both with 160 samples: the same total samples per iteration.
Every planner has table 3's settings (``TUNING["stochastic_halfcheetah"]``): H =
30, 5 iterations per step and 20 at the first, sigma^2 = 1, epsilon = 1, alpha =
1, elites 10 %. The planners plan with the noisy simulator (the true dynamics,
:class:`vimpc.models.noise.ControlNoise` around
:class:`vimpc.models.mujoco.MujocoModel`); every trial runs through
:func:`vimpc.control.run_host_episode` and the rows share their trial keys.

Rows ``svmpc-eu``, ``svmpc-plc``, ``mppi``, ``cem`` carry the mean and standard
deviation of the episode returns (sum of ``-cost``), and each SV-MPC row Welch's
two-sided p-value against each baseline. The figure shows the return of every trial
per row (fig. 4). The paper gives its returns only in the figure.
"""

from __future__ import annotations

import pathlib
import time
from typing import Any

import jax
import numpy as np

from vimpc import progress, stats
from vimpc.experiments._lambert import (
    first_step_planner,
    row_cache,
    scalar_settings,
    trial_fields,
    trial_progress,
    tuned_planner,
)
from vimpc.experiments.svmpc_arm import run_trials
from vimpc.io import write_json
from vimpc.tasks import make_task
from vimpc.tuning import tuned_settings

#: ``(label, planner)`` of fig. 4's rows.
ROWS = (
    ("svmpc-eu", "svmpc"),
    ("svmpc-plc", "svmpc_plc"),
    ("mppi", "mppi_fixed_cov"),
    ("cem", "cem"),
)
BASELINES = ("mppi", "cem")
#: Table 2: 16 trials of 300 steps.
FULL_TRIALS, FULL_LENGTH = 16, 300
#: ``--quick`` (this 2-core CPU): 6 trials of 100 steps; the sample counts and
#: iterations stay those of table 3.
QUICK_TRIALS, QUICK_LENGTH = 6, 100
PAPER_NOTE = (
    "fig. 4: SV-MPC (EU and PLC) reaches higher returns than MPPI and CEM with the "
    "same total samples; the returns are given in the figure only"
)


def return_stats(returns: np.ndarray) -> dict[str, Any]:
    """``mean_return``, ``std_return`` (ddof 1; 0 for one trial) and ``returns``."""
    returns = np.asarray(returns, np.float64)
    return {
        "mean_return": float(returns.mean()),
        "std_return": float(returns.std(ddof=1)) if returns.size > 1 else 0.0,
        "returns": returns.tolist(),
    }


def add_welch_tests(rows: list[dict[str, Any]]) -> None:
    """Give each SV-MPC row ``p_value_vs``: baseline -> Welch's two-sided p-value.

    Rows with fewer than 2 trials get None.
    """
    by_label = {row["label"]: row for row in rows}
    for row in rows:
        if not row["label"].startswith("svmpc"):
            continue
        row["p_value_vs"] = {}
        for base in BASELINES:
            other = by_label.get(base)
            if other is None:
                continue
            row["p_value_vs"][base] = stats.welch_p_value(
                row["returns"], other["returns"]
            )


def run_halfcheetah(
    *,
    quick: bool = False,
    out_dir: pathlib.Path | str = "runs/reproduce/svmpc-halfcheetah",
    seed: int = 0,
    num_trials: int | None = None,
    episode_length: int | None = None,
    only: tuple[str, ...] | None = None,
) -> dict[str, Any]:
    """``vimpc reproduce svmpc-halfcheetah``: fig. 4 of Lambert et al. (16 trials).

    Args:
        quick: the reduced run of ``QUICK_*`` (6 trials of 100 steps); the
            sample counts and iterations are table 3's either way.
        out_dir: where ``results.json`` and the figure are written.
        seed: PRNG seed.
        num_trials: override the trial count.
        episode_length: override the episode length.
        only: run just these row labels.

    Returns:
        ``{"rows": [...], "figures": [...]}``.
    """
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    trials = num_trials or (QUICK_TRIALS if quick else FULL_TRIALS)
    length = episode_length or (QUICK_LENGTH if quick else FULL_LENGTH)
    task = make_task("stochastic_halfcheetah", episode_length=length)
    key = jax.random.key(seed)
    rows, returns = [], {}
    total_start = time.perf_counter()
    selected = [row for row in ROWS if only is None or row[0] in only]
    # The command's bar counts trials (rows x trials in all).
    progress.set_total(len(selected) * trials)
    for label, name in selected:
        planner = tuned_planner(task, name, {})
        warm = first_step_planner(task, name, planner)
        start = time.perf_counter()
        step_fn = trial_progress(label, trials, length)
        settings = scalar_settings(tuned_settings(task, name))
        cache = row_cache(
            out_dir,
            "svmpc-halfcheetah",
            label,
            planner=name,
            settings=settings,
            seed=seed,
            trials=trials,
            episode_length=length,
        )
        episodes = run_trials(
            key, task, planner, warm, trials, length, step_fn, cache=cache
        )
        wall = time.perf_counter() - start
        values = np.asarray([ep.total_return for ep in episodes])
        returns[label] = values
        row = {
            "label": label,
            "planner": name,
            **return_stats(values),
            **trial_fields(episodes, trials, length, wall),
            "settings": settings,
            "paper": {},
        }
        rows.append(row)
        progress.log(
            f"{label}: return {row['mean_return']:.1f} +- {row['std_return']:.1f} "
            f"({wall:.0f} s)"
        )
    add_welch_tests(rows)
    figures = []
    if returns:
        try:
            from vimpc.plotting.returns import returns_figure
        except ImportError:
            pass
        else:
            figures.append(
                str(
                    returns_figure(
                        returns,
                        out_dir / "fig4_returns.png",
                        title=f"stochastic HalfCheetah, {trials} trials of {length} "
                        "steps",
                    )
                )
            )
    total_wall = time.perf_counter() - total_start
    result = {
        "name": "svmpc-halfcheetah",
        "quick": quick,
        "rows": rows,
        "figures": figures,
        "paper_note": PAPER_NOTE,
        "wall_s": total_wall,
    }
    write_json(out_dir / "results.json", result)
    for row in rows:
        pvals = row.get("p_value_vs", {})
        progress.log(
            f"{row['label']:<10} {row['mean_return']:>9.1f} +- {row['std_return']:<8.1f}"
            + "".join(
                f" p(vs {k})={'-' if v is None else f'{v:.3g}'}"
                for k, v in pvals.items()
            )
        )
    progress.log(f"total {total_wall:.0f} s")
    return result
