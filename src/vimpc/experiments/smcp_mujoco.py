"""Reproduction ``smcp-mujoco``: fig. 4.2 of Piché et al. 2019 and its Welch test.

Piché, Thomas, Ibrahim, Bengio & Pal, *Probabilistic Planning with Sequential Monte
Carlo Methods*, ICLR 2019, https://arxiv.org/abs/1811.00353, sec. 4.2, app. A.5,
A.7 and A.8.

Five methods learn one environment from scratch: SMCP-SIR and SMCP-SIS (SAC as the
proposal and value, planning in a learned model, :mod:`vimpc.rl.smcp`), SAC alone
(:mod:`vimpc.rl.sac`), and CEM and random shooting planning in the same learned
model. Every method starts with 1000 random transitions and uses at most 2500
particles per step (app. A.5). Rows:

* one per method (``smc-sir``, ``smc-sis``, ``sac``, ``cem``, ``random-shooting``):
  ``mean_return``, the mean over seeds of each seed's mean episode return over the
  last 40 % of the steps (the paper's 150k-250k of 250k, app. A.7), the per-seed
  values, and the curve against environment steps: the mean over seeds with a 95 %
  bootstrap interval of the mean (resampling seeds, seaborn's default band);
* ``sir-vs-sac``: Welch's t-test of the late-training returns of SIR against SAC
  (unequal variances; ``p_value`` one-sided for "SIR > SAC" as in app. A.7, and the
  two-sided one), the paper's p-values beside it.

SMC rows also carry the normalised ESS of app. A.8 per episode (fig. A.1) and every
learned-model row the held-out NLL of the model (fig. A.2). ``--quick`` runs
Pendulum-v1 for a few thousand steps (small particle counts, so that it fits in an
hour on two CPU cores); the full run is the paper's: HalfCheetah, Hopper and
Walker2d (gymnasium's v5), 250k steps, 20 seeds, table A.3's temperatures and
horizons. Each run is cached as ``result.json`` in its own directory, keyed by its
config and the code version, so an interrupted reproduction continues where it
stopped (docs/smcp.md).
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import jax
import numpy as np

from vimpc import progress
from vimpc.experiments.bench import git_commit
from vimpc.experiments.provenance import code_version
from vimpc.io import write_json
from vimpc.rl import sac, smcp

#: Labels (the paper's curves, lower-case) and the planner each one uses.
METHODS = {
    "smc-sir": "smc_sir",
    "smc-sis": "smc_sis",
    "sac": "sac",
    "cem": "cem",
    "random-shooting": "random_shooting",
}
#: Share of the run's last steps whose returns are compared (150k-250k of 250k).
LATE_FRACTION = 0.4
BOOTSTRAP_RESAMPLES = 1000
#: App. A.7, one-sided Welch p-values of SIR > SAC on the paper's -v2 envs.
PAPER_P_VALUES = {"HalfCheetah": 0.003, "Hopper": 0.09, "Walker2d": 0.03}
#: Table A.3: SMC temperature and horizon per environment.
TABLE_A3 = {
    "HalfCheetah-v5": {"temperature": 10.0, "horizon": 20},
    "Hopper-v5": {"temperature": 1.0, "horizon": 10},
    "Walker2d-v5": {"temperature": 10.0, "horizon": 20},
}


@dataclasses.dataclass(frozen=True)
class Budget:
    """What one reproduction runs.

    Attributes:
        envs: gymnasium ids.
        seeds: runs per method and env (seeds ``seed .. seed + seeds - 1``).
        total_steps: environment steps per run (random ones included).
        num_samples: SMC particles and random-shooting sequences per step.
        cem_samples: CEM samples per iteration (``num_iterations`` of them).
        cem_iterations: CEM iterations per step.
        horizon: H where table A.3 has no entry.
        temperature: SMC's T where table A.3 has no entry (None: SAC's ``b / c``).
        settings: extra ``key=value`` settings of every learned-model run.
    """

    envs: tuple[str, ...]
    seeds: int
    total_steps: int
    num_samples: int
    cem_samples: int
    cem_iterations: int
    horizon: int
    temperature: float | None = None
    settings: tuple[str, ...] = ()


QUICK = Budget(
    envs=("Pendulum-v1",),
    seeds=3,
    total_steps=3000,
    num_samples=250,
    cem_samples=50,
    cem_iterations=5,
    horizon=5,
    settings=("num_members=3", "hidden=200,200,200"),
)
FULL = Budget(
    envs=("HalfCheetah-v5", "Hopper-v5", "Walker2d-v5"),
    seeds=20,
    total_steps=250_000,
    num_samples=2500,
    cem_samples=500,
    cem_iterations=5,
    horizon=20,
)


def run_settings(budget: Budget, env_id: str, method: str) -> tuple[str, ...]:
    """The ``key=value`` settings of one learned-model run (SMC, CEM, RS)."""
    planner = METHODS[method]
    table = TABLE_A3.get(env_id, {})
    settings = [
        f"task=gym:{env_id}",
        f"planner={planner}",
        f"total_steps={budget.total_steps}",
        f"horizon={table.get('horizon', budget.horizon)}",
    ]
    if planner == "cem":
        settings += [
            f"num_samples={budget.cem_samples}",
            f"planner.num_iterations={budget.cem_iterations}",
        ]
    else:
        settings.append(f"num_samples={budget.num_samples}")
    temperature = table.get("temperature", budget.temperature)
    if planner in smcp.SMC_PLANNERS and temperature is not None:
        settings.append(f"temperature={temperature}")
    return tuple(settings) + budget.settings


def _cached(result_file: Path, config: dict[str, Any]) -> dict[str, Any] | None:
    if not result_file.is_file():
        return None
    try:
        cached = json.loads(result_file.read_text())
    except ValueError:
        return None
    if cached.get("config") == config and cached.get("code_version") == code_version():
        return cached
    return None


def run_one(
    *, env_id: str, method: str, seed: int, budget: Budget, out_dir: Path
) -> dict[str, Any]:
    """One run of one method, cached as ``out_dir/result.json``.

    Returns:
        ``{"method", "env", "seed", "rows": [per-episode metrics], "wall_s",
        "config", "code_version"}``.
    """
    out_dir = Path(out_dir)
    if METHODS[method] == "sac":
        config = sac.SACLoopConfig(
            task=f"gym:{env_id}",
            total_steps=budget.total_steps,
            eval_episodes=0,
        )
    else:
        config = smcp.apply_smcp_overrides(
            smcp.SMCPConfig(), run_settings(budget, env_id, method)
        )
    config_dict = json.loads(json.dumps(config.to_dict()))
    cached = _cached(out_dir / "result.json", config_dict)
    if cached is not None:
        return cached
    start = time.perf_counter()

    def show(event):
        if event["event"] == "episode":
            # stderr: with --json, stdout holds the one JSON object.
            print(
                f"[{env_id} {method} seed {seed}] steps {event['total_steps']} "
                f"return {event['return']:.1f} ({time.perf_counter() - start:.0f} s)",
                file=sys.stderr,
                flush=True,
            )

    extra = {"seed": seed, "commit": git_commit(), "code_version": code_version()}
    key = jax.random.key(seed)
    if METHODS[method] == "sac":
        _, rows = sac.train(key, config, progress_fn=show, extra_config=extra)
    else:
        _, rows = smcp.train(key, config, progress_fn=show, extra_config=extra)
    result = {
        "method": method,
        "env": env_id,
        "seed": seed,
        "rows": rows,
        "wall_s": time.perf_counter() - start,
        "config": config_dict,
        "code_version": code_version(),
    }
    write_json(out_dir / "result.json", result)
    return result


def step_curve(
    rows: Sequence[dict[str, Any]], grid: np.ndarray, field: str
) -> np.ndarray:
    """A run's ``field`` at each step of ``grid``: that of the last episode ended.

    NaN before the first episode with the field ends.
    """
    ends = np.asarray([r["total_steps"] for r in rows if field in r], np.float64)
    values = np.asarray([r[field] for r in rows if field in r], np.float64)
    index = np.searchsorted(ends, grid, side="right") - 1
    out = np.full(grid.shape, np.nan)
    ok = index >= 0
    out[ok] = values[index[ok]]
    return out


def bootstrap_band(
    data: np.ndarray, *, resamples: int = BOOTSTRAP_RESAMPLES, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean over seeds and its 95 % bootstrap interval, per column.

    Args:
        data: ``[seeds, points]`` (NaN where a seed has no value yet).
        resamples: bootstrap resamples of the seeds (with replacement).
        seed: the resampling's seed.

    Returns:
        ``(mean, low, high)`` of shape ``[points]``: the nan-mean and the 2.5 and
        97.5 percentiles of the resampled nan-means (equal to the mean for one seed).
    """
    data = np.asarray(data, np.float64)
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, data.shape[0], size=(resamples, data.shape[0]))
    # Columns before any episode ended are all NaN: NumPy warns, the band is NaN.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = np.nanmean(data, axis=0)
        means = np.nanmean(data[picks], axis=1)  # [resamples, points]
        low, high = np.nanpercentile(means, [2.5, 97.5], axis=0)
    return mean, low, high


def late_mean(rows: Sequence[dict[str, Any]], total_steps: int) -> float:
    """Mean return of the episodes that end in the last 40 % of the steps."""
    start = (1.0 - LATE_FRACTION) * total_steps
    late = [r["return"] for r in rows if r["total_steps"] > start]
    return float(np.mean(late)) if late else float("nan")


def welch_sir_vs_sac(
    sir: Sequence[float], sac_values: Sequence[float]
) -> dict[str, Any]:
    """Welch's t-test of SIR's late returns against SAC's (app. A.7).

    Returns:
        ``t``, ``df``, ``p_value`` (one-sided, "SIR > SAC"), ``p_value_two_sided``,
        and the sample sizes; None values where a sample has fewer than 2 seeds.
    """
    from vimpc.stats import student_t_sf, welch_test

    out: dict[str, Any] = {"n_sir": len(sir), "n_sac": len(sac_values)}
    if len(sir) < 2 or len(sac_values) < 2:
        return {
            **out,
            "t": None,
            "df": None,
            "p_value": None,
            "p_value_two_sided": None,
        }
    test = welch_test(sir, sac_values)
    t, df = test["t"], test["df"]
    if np.isfinite(df):
        one_sided = student_t_sf(t, df)
    else:  # both samples constant: the sign of the difference decides
        one_sided = 0.0 if t > 0 else 1.0
    return {
        **out,
        "t": t,
        "df": df,
        "p_value": float(one_sided),
        "p_value_two_sided": test["p_value"],
    }


def summarize_env(
    env_id: str, results: dict[str, list[dict[str, Any]]], budget: Budget
) -> tuple[list[dict[str, Any]], dict[str, dict[str, Any]]]:
    """Rows and curves of one environment from the runs of every method.

    Returns:
        ``(rows, curves)``, curves keyed by figure (``"return"``, ``"ess"``,
        ``"nll"``) then by label.
    """
    # One point per (first) episode length: 200 steps on Pendulum, 1000 on MuJoCo.
    step = max(1, int(next(iter(results.values()))[0]["rows"][0]["steps"]))
    grid = np.arange(step, budget.total_steps + 1, step, dtype=np.float64)
    rows, curves = [], {"return": {}, "ess": {}, "nll": {}}
    late: dict[str, list[float]] = {}
    for method, runs in results.items():
        late[method] = [late_mean(r["rows"], budget.total_steps) for r in runs]
        returns = np.stack([step_curve(r["rows"], grid, "return") for r in runs])
        mean, low, high = bootstrap_band(returns)
        curves["return"][method] = _curve(grid, mean, low, high, len(runs))
        row = {
            "label": method,
            "env": env_id,
            "seeds": [r["seed"] for r in runs],
            "mean_return": float(np.mean(late[method])),
            "late_return_per_seed": late[method],
            "final_return": float(np.mean([r["rows"][-1]["return"] for r in runs])),
            "steps": grid.astype(int).tolist(),
            "return_mean": _listed(mean),
            "return_ci95": [_listed(low), _listed(high)],
            "wall_s": [r["wall_s"] for r in runs],
        }
        for field, figure in (("normalized_ess", "ess"), ("model_nll", "nll")):
            if any(field in e for r in runs for e in r["rows"]):
                data = np.stack([step_curve(r["rows"], grid, field) for r in runs])
                m, lo, hi = bootstrap_band(data)
                curves[figure][method] = _curve(grid, m, lo, hi, len(runs))
                row[f"{field}_mean"] = _listed(m)
        family = env_id.split("-")[0]
        if method == "smc-sir" and family in PAPER_P_VALUES:
            row["paper"] = {"welch_p_value": PAPER_P_VALUES[family]}
        rows.append(row)
    if "smc-sir" in late and "sac" in late:
        test = welch_sir_vs_sac(late["smc-sir"], late["sac"])
        family = env_id.split("-")[0]
        row = {"label": "sir-vs-sac", "env": env_id, **test}
        if family in PAPER_P_VALUES:
            row["paper"] = {"p_value": PAPER_P_VALUES[family]}
        rows.append(row)
    return rows, curves


def _listed(values: np.ndarray) -> list[float | None]:
    return [None if not np.isfinite(v) else float(v) for v in values]


def _curve(grid, mean, low, high, seeds) -> dict[str, Any]:
    return {
        "x": grid.tolist(),
        "mean": _listed(mean),
        "low": _listed(low),
        "high": _listed(high),
        "seeds": seeds,
    }


def run(*, quick: bool, out_dir: Path, seed: int) -> dict[str, Any]:
    """``vimpc reproduce smcp-mujoco``: the comparison of fig. 4.2, with figures.

    Args:
        quick: the :data:`QUICK` budget (Pendulum-v1) instead of :data:`FULL`.
        out_dir: where the runs, the figures and the result go.
        seed: the first seed.

    Returns:
        ``{"rows": [...], "figures": [...], "budget": {...}}``.
    """
    budget = QUICK if quick else FULL
    out_dir = Path(out_dir)
    rows, figures = [], []
    progress.set_total(len(budget.envs) * len(METHODS) * budget.seeds)
    for env_id in budget.envs:
        results: dict[str, list[dict[str, Any]]] = {}
        for method in METHODS:
            results[method] = [
                run_one(
                    env_id=env_id,
                    method=method,
                    seed=s,
                    budget=budget,
                    out_dir=out_dir / "runs" / env_id / method / f"s{s}",
                )
                for s in range(seed, seed + budget.seeds)
            ]
            progress.advance(budget.seeds)
        env_rows, curves = summarize_env(env_id, results, budget)
        rows += env_rows
        try:
            from vimpc.plotting.smcp import band_curves
        except ImportError:  # matplotlib is an extra
            continue
        titles = {
            "return": ("fig4_2", "episode return"),
            "ess": ("figA_1_ess", "normalised ESS (app. A.8)"),
            "nll": ("figA_2_nll", "model NLL of the new episode"),
        }
        for name, (stem, ylabel) in titles.items():
            if curves[name]:
                figures.append(
                    str(
                        band_curves(
                            curves[name],
                            out_dir / f"{stem}_{env_id}.png",
                            title=f"{env_id} (mean, 95 % bootstrap CI)",
                            ylabel=ylabel,
                            colors={m: f"C{i}" for i, m in enumerate(METHODS)},
                        )
                    )
                )
    return {
        "rows": rows,
        "figures": figures,
        "budget": dataclasses.asdict(budget),
    }


__all__ = [
    "FULL",
    "METHODS",
    "QUICK",
    "TABLE_A3",
    "Budget",
    "bootstrap_band",
    "late_mean",
    "run",
    "run_one",
    "run_settings",
    "step_curve",
    "summarize_env",
    "welch_sir_vs_sac",
]
