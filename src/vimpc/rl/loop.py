"""The model-based RL loop of PETS and PaETS: fit the ensemble, plan with it, act.

Okada & Taniguchi 2019 (https://arxiv.org/abs/1907.04202), alg. 1 and sec. 5 (after
Chua et al. 2018, https://arxiv.org/abs/1805.12114): collect ``random_episodes`` of
uniformly random actions, then for every episode fit the probabilistic ensemble on
all data, run one MPC episode in the true environment whose planner sees only the
learned model (``task.problem(state, model=ensemble, rollouts_per_sample=P)``), and add the
transitions. Any planner of the registry can be used (``pets``, ``paets``, ``mppi``,
``cem``, ...); the oracle baseline is the same planner with the true dynamics.

The loop state is checkpointed atomically after every episode; ``resume=True``
continues from the last checkpoint and, since every random draw derives from the
stored key, reproduces the uninterrupted run exactly. Metrics are returned as arrays
and written as JSON lines.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import equinox as eqx
import jax
import numpy as np

from vimpc._signals import deferred as deferred_signals
from vimpc.control import Episode, make_controller, run_host_episode
from vimpc.io import write_json, write_json_lines
from vimpc.models.ensemble import ProbabilisticEnsemble, ensemble
from vimpc.models.train import fit, init_optimizer
from vimpc.planners import build_planner
from vimpc.rl import checkpoint as ckpt
from vimpc.rl.buffer import ReplayBuffer
from vimpc.rl.config import LoopConfig
from vimpc.rl.host import make_env
from vimpc.tasks import make_task
from vimpc.tasks.base import Task
from vimpc.tuning import tuned_settings
from vimpc.types import Key

METRICS_FILE = "metrics.jsonl"
CONFIG_FILE = "config.json"
#: Metric fields that measure wall time and so differ between otherwise equal runs.
TIMING_FIELDS = ("time_s", "fit_s", "ms_per_step_median")

ProgressFn = Callable[[dict[str, Any]], None]


class LoopState(NamedTuple):
    """State of the MBRL loop after some episodes.

    Attributes:
        episode: episodes completed (random ones included).
        key: the loop's key, split once per episode.
        model: the ensemble (last fitted).
        opt_state: Adam state of the members.
        buffer: every transition so far.
        metrics: one dict per completed episode.
    """

    episode: int
    key: Key
    model: ProbabilisticEnsemble
    opt_state: Any
    buffer: ReplayBuffer
    metrics: list[dict[str, Any]]


class Setup(NamedTuple):
    """Everything a run builds from its config (static, no state)."""

    task: Task
    planner: Any
    controller: Any
    model: ProbabilisticEnsemble
    opt_state: Any
    length: int


def setup(config: LoopConfig, *, key: Key | None = None) -> Setup:
    """Task, planner, controller and a fresh model/optimiser of a config.

    Raises:
        KeyError: unknown task or planner.
        ValueError: settings the task or planner does not accept.
    """
    try:
        task = make_task(config.task, **dict(config.task_overrides))
    except TypeError as err:
        raise ValueError(f"bad task setting for {config.task!r}: {err}") from None
    overrides = dict(config.planner_overrides)
    horizon = int(overrides.pop("horizon", task.horizon))
    planner = build_planner(
        config.planner,
        horizon=horizon,
        action_dim=task.action_dim,
        defaults=tuned_settings(task, config.planner),
        overrides=overrides,
    )
    controller = make_controller(
        planner, task, rollouts_per_sample=config.rollouts_per_sample
    )
    model = ensemble(
        key=jax.random.key(0) if key is None else key,
        state_dim=task.state_dim,
        action_dim=task.action_dim,
        num_members=config.num_members,
        hidden=config.hidden,
        propagation=config.propagation,
        feature_fn=getattr(task, "model_features", None),
        matmul_dtype=config.matmul_dtype,
    )
    opt_state = init_optimizer(config.train, model)
    return Setup(task, planner, controller, model, opt_state, task.episode_length)


def _summary(episode: Episode) -> dict[str, Any]:
    return {
        "return": episode.total_return,
        "steps": int(episode.actions.shape[0]),
        "ms_per_step_median": float(np.median(episode.ms_per_step)),
    }


def _write_outputs(out_dir: Path, state: LoopState, config: LoopConfig) -> None:
    # A SIGINT/SIGTERM of the CLI waits for both files, so that an interrupted run
    # leaves the checkpoint and metrics.jsonl of the same episode.
    with deferred_signals():
        ckpt.save(
            out_dir,
            {
                "config": config.to_dict(),
                "episode": state.episode,
                "key": state.key,
                "model": state.model,
                "opt_state": state.opt_state,
                "buffer": state.buffer._asdict(),
                "metrics": state.metrics,
            },
        )
        write_json_lines(out_dir / METRICS_FILE, state.metrics)


@functools.lru_cache(maxsize=32)
def _success_fn(task: Task) -> Callable:
    return jax.jit(task.success)


def metrics_arrays(rows: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    """Per-episode metric rows as a dict of arrays (missing values as NaN)."""
    names = sorted({k for row in rows for k in row})
    out = {}
    for name in names:
        values = [row.get(name) for row in rows]
        if all(isinstance(v, str) for v in values):
            out[name] = np.asarray(values)
        else:
            out[name] = np.asarray(
                [np.nan if v is None else v for v in values], np.float64
            )
    return out


def train(
    key: Key,
    config: LoopConfig,
    *,
    out_dir: str | Path | None = None,
    resume: bool = False,
    progress_fn: ProgressFn | None = None,
    extra_config: dict[str, Any] | None = None,
) -> tuple[LoopState, dict[str, np.ndarray]]:
    """Run (or resume) the MBRL loop.

    Args:
        key: the run's key (ignored when resuming: the checkpoint's key is used).
        config: the run's settings.
        out_dir: where checkpoints, ``metrics.jsonl`` and ``config.json`` go (None:
            nothing is written).
        resume: continue from ``out_dir``'s checkpoint (which must match ``config``).
        progress_fn: called with ``{"event": "step", "episode", "t", "length"}``
            after every step and ``{"event": "episode", **metrics}`` after every
            episode; an exception it raises stops the run (the last checkpoint stays).
        extra_config: fields stored beside the config in ``config.json`` (seed,
            commit).

    Returns:
        ``(state, metrics)``: the final loop state and per-episode metric arrays.

    Raises:
        ValueError: bad settings, a missing checkpoint or one from another config.
    """
    out = Path(out_dir) if out_dir is not None else None
    if resume and out is None:
        raise ValueError("resume needs out_dir")
    key_model, key_loop = jax.random.split(key)
    built = setup(config, key=key_model)
    task, controller = built.task, built.controller
    if resume:
        episode, key_loop, model, opt_state, buffer, metrics = ckpt.load(
            out,
            config.to_dict(),
            built.model,
            built.opt_state,
            ReplayBuffer.empty(task.state_dim, task.action_dim)._asdict(),
        )
        state = LoopState(
            episode, key_loop, model, opt_state, ReplayBuffer(**buffer), list(metrics)
        )
    else:
        state = LoopState(
            0,
            key_loop,
            built.model,
            built.opt_state,
            ReplayBuffer.empty(task.state_dim, task.action_dim),
            [],
        )
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        meta = {"config": config.to_dict(), **(extra_config or {})}
        write_json(out / CONFIG_FILE, meta)
    env = make_env(task)
    act_fn = eqx.filter_jit(controller.act)
    total = config.random_episodes + config.episodes
    while state.episode < total:
        index = state.episode
        start = time.perf_counter()
        key_next, key_fit, key_episode = jax.random.split(state.key, 3)

        def step_fn(t, _, index=index):
            if progress_fn is not None:
                progress_fn(
                    {"event": "step", "episode": index, "t": t, "length": built.length}
                )

        row: dict[str, Any] = {"episode": index}
        model, opt_state = state.model, state.opt_state
        if index < config.random_episodes:
            episode = run_host_episode(
                key_episode, task, env, length=built.length, step_fn=step_fn
            )
            row["kind"] = "random"
        else:
            state.buffer.require_data()
            fit_start = time.perf_counter()
            model, opt_state, info = fit(
                key_fit,
                model,
                opt_state,
                state.buffer.states,
                state.buffer.actions,
                state.buffer.next_states,
                config=config.train,
                compile_fn=eqx.filter_jit,
            )
            row.update(
                kind="mpc",
                fit_epochs=int(info.epochs),
                fit_loss=float(info.train_loss[-1]),
                # NaN without a hold-out split (holdout_fraction = 0).
                holdout_mse=float(np.nanmean(info.holdout_mse))
                if np.isfinite(info.holdout_mse).any()
                else float("nan"),
                fit_s=time.perf_counter() - fit_start,
            )
            episode = run_host_episode(
                key_episode,
                task,
                env,
                length=built.length,
                controller=controller,
                act_fn=act_fn,
                model=model,
                step_fn=step_fn,
            )
        buffer = state.buffer.add(
            episode.states[:-1], episode.actions, episode.states[1:]
        )
        row.update(
            _summary(episode), data=buffer.size, time_s=time.perf_counter() - start
        )
        if task.is_jax and task.has_success:
            row["success"] = bool(_success_fn(task)(jax.numpy.asarray(episode.states)))
        state = LoopState(
            index + 1, key_next, model, opt_state, buffer, state.metrics + [row]
        )
        if out is not None:
            _write_outputs(out, state, config)
        if progress_fn is not None:
            progress_fn({"event": "episode", **row})
    return state, metrics_arrays(state.metrics)


def oracle_episodes(
    key: Key, config: LoopConfig, *, num_episodes: int = 1
) -> list[Episode]:
    """The oracle baseline: the same planner with the true dynamics (P = 1).

    For JAX tasks the oracle model is the task's own dynamics; simulator tasks supply
    theirs through ``task.oracle_model()``.
    """
    built = setup(dataclasses.replace(config, rollouts_per_sample=1))
    env = make_env(built.task)
    act_fn = eqx.filter_jit(built.controller.act)
    return [
        run_host_episode(
            k,
            built.task,
            env,
            length=built.length,
            controller=built.controller,
            act_fn=act_fn,
            model=None,
        )
        for k in jax.random.split(key, num_episodes)
    ]
