"""Reproduction ``paets-table2``: W against W' (Okada & Taniguchi 2019, app. B).

Okada & Taniguchi, *Variational Inference MPC for Bayesian Model-based
Reinforcement Learning*, CoRL 2019, https://arxiv.org/abs/1907.04202, sec. 2.2
(eq. 4 and the paragraph after it) and app. B, table 2.

Vanilla CEM and MPPI (the VI-MPC presets ``cem`` and ``mppi``) plan on HalfCheetah
with one common, trained probabilistic ensemble (TS1, P trajectory samples per
sequence), each with the two aggregations of the P returns: W = E[f(r)]
(``aggregation="mean_likelihood"``) and W' = f(E[r]) (``"mean_cost"``, the
default). Rows ``cem-w``, ``cem-w-prime``, ``mppi-w``, ``mppi-w-prime`` carry the
mean and standard deviation of the episode returns over the trials, beside table
2's numbers (the paper's torque range [-5, 5] and 1000-step episodes); each W' row
also carries Welch's two-sided p-value against the W row of its optimiser
(``p_value_vs_w``).

The ensemble is trained once, before any row, on transitions that cover good
behaviour: random episodes and episodes planned by CEM with the simulator itself
(the oracle, :meth:`vimpc.tasks.locomotion.Locomotion.oracle_model`). It is cached
in ``<out>/model`` as a checkpoint (:mod:`vimpc.rl.checkpoint`, NumPy arrays and a
manifest) together with its data, and reused by a later run with the same
settings; training is part of the command. Every trial runs through
:func:`vimpc.control.run_host_episode`; all rows share the trial keys.

The full setting (table 4's budget: K = 500, U = 5, P = 20, H = 30, members 5 x
4 x 200, 10 trials of 1000 steps) needs a machine with many cores (the oracle
data alone is tens of millions of MuJoCo steps); ``--quick`` is a tiny version for
this CPU, see :data:`QUICK`.
"""

from __future__ import annotations

import dataclasses
import pathlib
import time
from typing import Any

import equinox as eqx
import jax
import numpy as np

from vimpc import control, progress, stats
from vimpc.experiments._lambert import trial_fields
from vimpc.experiments.svmpc_halfcheetah import return_stats
from vimpc.io import write_json
from vimpc.models.train import fit
from vimpc.rl import checkpoint as ckpt
from vimpc.rl.config import LoopConfig, apply_overrides
from vimpc.rl.host import make_env
from vimpc.rl.loop import oracle_episodes, setup

#: ``(label, planner, aggregation)`` of table 2's columns.
ROWS = (
    ("cem-w", "cem", "mean_likelihood"),
    ("cem-w-prime", "cem", "mean_cost"),
    ("mppi-w", "mppi", "mean_likelihood"),
    ("mppi-w-prime", "mppi", "mean_cost"),
)
#: Table 2 (episode reward, mean +- spread of ten trials).
PAPER_TABLE2 = {
    "cem-w": {"mean_return": 5603.24, "std_return": 541.31},
    "cem-w-prime": {"mean_return": 11843.05, "std_return": 295.80},
    "mppi-w": {"mean_return": 2789.03, "std_return": 647.82},
    "mppi-w-prime": {"mean_return": 9765.27, "std_return": 231.04},
}


@dataclasses.dataclass(frozen=True)
class Table2Setting:
    """The sizes of one run of ``paets-table2``.

    Attributes:
        loop: ``LoopConfig`` settings (``--set`` form) of the task, the ensemble,
            its training and the planner used by every row.
        random_episodes: random-action episodes of the training data.
        oracle_episodes: oracle-planned episodes of the training data.
        oracle_planner: settings (``--set`` form) of the oracle's CEM.
        data_length: steps of each data episode.
        trials: evaluation episodes per row.
    """

    loop: tuple[str, ...]
    random_episodes: int
    oracle_episodes: int
    oracle_planner: tuple[str, ...]
    data_length: int
    trials: int


#: Table 2 at table 4's budget (HalfCheetah of table 3, torque range [-5, 5]).
FULL = Table2Setting(
    loop=(
        "rollouts_per_sample=20",
        "num_members=5",
        "hidden=200,200,200,200",
        "planner.num_samples=500",
        "planner.num_iterations=5",
        "planner.horizon=30",
        "task.episode_length=1000",
        "train.normalize_targets=true",
        "train.fixed_holdout=true",
        "train.max_epochs=200",
    ),
    random_episodes=5,
    oracle_episodes=10,
    oracle_planner=(
        "planner.num_samples=500",
        "planner.num_iterations=5",
        "planner.horizon=30",
    ),
    data_length=1000,
    trials=10,
)
#: A tiny version for a 2-core CPU: gym's torque range [-1, 1] (as the quick
#: ``paets-locomotion``), 100-step episodes, 64 samples x 2 iterations, P = 4,
#: H = 10, members 5 x 3 x 200 trained for 100 epochs on 2 random and 4 oracle
#: episodes of 250 steps, and the paper's 10 trials per row.
QUICK = Table2Setting(
    loop=(
        "rollouts_per_sample=4",
        "num_members=5",
        "hidden=200,200,200",
        "planner.num_samples=64",
        "planner.num_iterations=2",
        "planner.horizon=10",
        "task.episode_length=100",
        "task.action_scale=1.0",
        "train.max_epochs=100",
        "train.holdout_fraction=0",
        "train.normalize_targets=true",
    ),
    random_episodes=2,
    oracle_episodes=4,
    oracle_planner=(
        "planner.num_samples=64",
        "planner.num_iterations=2",
        "planner.horizon=10",
    ),
    data_length=250,
    trials=10,
)


def _config(setting: Table2Setting, planner: str, aggregation: str) -> LoopConfig:
    return apply_overrides(
        LoopConfig(task="halfcheetah", planner=planner),
        setting.loop + (f"planner.aggregation={aggregation}",),
    )


def _model_config(setting: Table2Setting) -> dict[str, Any]:
    # What the cached model depends on: the loop settings and the data.
    base = _config(setting, "cem", "mean_cost").to_dict()
    return {
        "loop": base,
        "random_episodes": setting.random_episodes,
        "oracle_episodes": setting.oracle_episodes,
        "oracle_planner": list(setting.oracle_planner),
        "data_length": setting.data_length,
    }


def collect_data(key, setting: Table2Setting) -> dict[str, np.ndarray]:
    """Transitions of random and oracle-planned (CEM with the simulator) episodes.

    Returns:
        ``{"states", "actions", "next_states"}`` arrays ``[B, ...]``.
    """
    config = apply_overrides(
        _config(setting, "cem", "mean_cost"),
        setting.oracle_planner + (f"task.episode_length={setting.data_length}",),
    )
    built = setup(config)
    env = make_env(built.task)
    key_random, key_oracle = jax.random.split(key)
    episodes = [
        control.run_host_episode(k, built.task, env, length=setting.data_length)
        for k in jax.random.split(key_random, setting.random_episodes)
    ]
    if setting.oracle_episodes:
        episodes += oracle_episodes(
            key_oracle, config, num_episodes=setting.oracle_episodes
        )
    for index, episode in enumerate(episodes):
        kind = "random" if index < setting.random_episodes else "oracle"
        progress.log(f"data: {kind} episode return {episode.total_return:.1f}")
    return {
        "states": np.concatenate([ep.states[:-1] for ep in episodes]),
        "actions": np.concatenate([ep.actions for ep in episodes]),
        "next_states": np.concatenate([ep.states[1:] for ep in episodes]),
    }


def trained_model(key, setting: Table2Setting, cache: pathlib.Path):
    """The common ensemble: loaded from ``cache`` if it matches, else trained there.

    Returns:
        ``(model, info)`` with ``info`` ``{"cached", "transitions", "fit_s"}``.
    """
    built = setup(_config(setting, "cem", "mean_cost"), key=jax.random.key(0))
    stored = _model_config(setting)
    if ckpt.exists(cache):
        try:
            _, _, model, _, buffer, metrics = ckpt.load(
                cache, stored, built.model, built.opt_state
            )
        except ValueError as err:
            progress.log(f"model cache not used: {err}")
        else:
            progress.log(f"model: reused the ensemble in {cache}")
            return model, {
                "cached": True,
                "transitions": int(buffer["states"].shape[0]),
                "fit_s": metrics[0].get("fit_s") if metrics else None,
            }
    key_data, key_init, key_fit, key_save = jax.random.split(key, 4)
    start = time.perf_counter()
    data = collect_data(key_data, setting)
    data_s = time.perf_counter() - start
    built = setup(_config(setting, "cem", "mean_cost"), key=key_init)
    start = time.perf_counter()
    model, opt_state, info = fit(
        key_fit,
        built.model,
        built.opt_state,
        data["states"],
        data["actions"],
        data["next_states"],
        config=_config(setting, "cem", "mean_cost").train,
        compile_fn=eqx.filter_jit,
    )
    fit_s = time.perf_counter() - start
    metrics = [
        {
            "fit_s": fit_s,
            "data_s": data_s,
            "epochs": int(info.epochs),
            "final_loss": float(info.train_loss[-1]),
        }
    ]
    ckpt.save(
        cache,
        {
            "config": stored,
            "episode": 0,
            "key": key_save,
            "model": model,
            "opt_state": opt_state,
            "buffer": data,
            "metrics": metrics,
        },
    )
    progress.log(
        f"model: trained on {data['states'].shape[0]} transitions, {info.epochs} "
        f"epochs ({fit_s:.0f} s), cached in {cache}"
    )
    return model, {
        "cached": False,
        "transitions": int(data["states"].shape[0]),
        "fit_s": fit_s,
    }


def add_w_tests(rows: list[dict[str, Any]]) -> None:
    """Give each W' row ``p_value_vs_w``: Welch's two-sided p-value against its W row.

    None where either row has fewer than 2 trials or the W row was not run.
    """
    by_label = {row["label"]: row for row in rows}
    for row in rows:
        if not row["label"].endswith("-w-prime"):
            continue
        other = by_label.get(row["label"].removesuffix("-prime"))
        row["p_value_vs_w"] = stats.welch_p_value(
            row["returns"], None if other is None else other["returns"]
        )


def run_table2(
    *,
    quick: bool = False,
    out_dir: pathlib.Path | str = "runs/reproduce/paets-table2",
    seed: int = 0,
    only: tuple[str, ...] | None = None,
    setting: Table2Setting | None = None,
) -> dict[str, Any]:
    """``vimpc reproduce paets-table2``: table 2 of Okada & Taniguchi 2019.

    Args:
        quick: the tiny :data:`QUICK` setting instead of :data:`FULL`.
        out_dir: results, figures and the cached model (``model/``).
        seed: PRNG seed (data, training and trials).
        only: run just these row labels.
        setting: sizes of one's own (e.g. ``dataclasses.replace(QUICK, ...)``);
            None: :data:`QUICK` or :data:`FULL` as ``quick`` says.

    Returns:
        ``{"rows": [...], "figures": [...]}``.
    """
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if setting is None:
        setting = QUICK if quick else FULL
    key_model, key_trials = jax.random.split(jax.random.key(seed))
    total_start = time.perf_counter()
    selected = [row for row in ROWS if only is None or row[0] in only]
    # The command's bar counts the ensemble (trained or reused) as one unit and
    # then the trials.
    progress.set_total(1 + len(selected) * setting.trials)
    model, model_info = trained_model(key_model, setting, out_dir / "model")
    progress.advance()
    rows, returns = [], {}
    for label, planner, aggregation in selected:
        built = setup(_config(setting, planner, aggregation))
        env = make_env(built.task)
        act = eqx.filter_jit(built.controller.act)
        start = time.perf_counter()
        episodes = []
        for trial, key in enumerate(jax.random.split(key_trials, setting.trials)):
            episodes.append(
                control.run_host_episode(
                    key,
                    built.task,
                    env,
                    length=built.length,
                    controller=built.controller,
                    act_fn=act,
                    model=model,
                )
            )
            progress.advance()
            progress.log(
                f"{label}: trial {trial + 1}/{setting.trials} return "
                f"{episodes[-1].total_return:.1f}"
            )
        values = np.asarray([ep.total_return for ep in episodes])
        returns[label] = values
        rows.append(
            {
                "label": label,
                "planner": planner,
                "aggregation": aggregation,
                **return_stats(values),
                **trial_fields(
                    episodes, setting.trials, built.length, time.perf_counter() - start
                ),
                "paper": PAPER_TABLE2[label],
            }
        )
    add_w_tests(rows)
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
                        out_dir / "table2_returns.png",
                        title="HalfCheetah, W against W' on one ensemble",
                    )
                )
            )
    result = {
        "name": "paets-table2",
        "quick": quick,
        "rows": rows,
        "figures": figures,
        "model": model_info,
        "setting": dataclasses.asdict(setting),
        "wall_s": time.perf_counter() - total_start,
    }
    write_json(out_dir / "results.json", result)
    for row in rows:
        paper = row["paper"]
        pvalue = row.get("p_value_vs_w")
        progress.log(
            f"{row['label']:<13} {row['mean_return']:>9.1f} +- {row['std_return']:<8.1f}"
            f" (paper {paper['mean_return']:.0f} +- {paper['std_return']:.0f})"
            + ("" if pvalue is None else f" p(vs W)={pvalue:.3g}")
        )
    return result
