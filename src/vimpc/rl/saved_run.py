"""A trained MBRL run from its directory: the learned model and a ready controller.

``vimpc.load(RUN_DIR)`` reads what ``vimpc train`` (or ``vimpc reproduce`` for the
MBRL reproductions) left in ``RUN_DIR``: ``config.json`` gives the configuration,
from which the task, planner and controller are built as in training
(:func:`vimpc.rl.loop.setup`), and the checkpoint (:mod:`vimpc.rl.checkpoint`) gives
the ensemble that the last episode planned with, the replay buffer and the metrics.
The planner then sees only the learned model, as in the loop of Okada & Taniguchi
2019 (https://arxiv.org/abs/1907.04202, alg. 1).
"""

from __future__ import annotations

import dataclasses
import functools
import json
from pathlib import Path
from typing import Any

import equinox as eqx
import jax
import numpy as np

from vimpc.control import Controller, ControllerState, Episode, run_host_episode
from vimpc.models.ensemble import ProbabilisticEnsemble
from vimpc.rl import checkpoint as ckpt
from vimpc.rl.buffer import ReplayBuffer
from vimpc.rl.config import LoopConfig
from vimpc.rl.host import make_env
from vimpc.rl.loop import CONFIG_FILE, metrics_arrays, setup
from vimpc.tasks.base import Task
from vimpc.types import Array, Key, PlanInfo, Planner


@dataclasses.dataclass(frozen=True, eq=False)
class LoadedRun:
    """A trained run: its config, learned model and a controller that plans with it.

    Actions are in the normalised units of the loop (``[-1, 1]`` per axis, what
    ``task.dynamics`` and the replay buffer hold).

    Attributes:
        run_dir: the directory it was read from.
        config: the run's settings.
        seed: the run's seed (None if ``config.json`` has none).
        episode: episodes completed (random ones included).
        model: the learned ensemble (the one the last episode planned with).
        task: the task.
        planner: the planner.
        controller: the closed-loop controller (``init``, ``act`` with ``model``).
        buffer: every transition of the run.
        metrics: per-episode metric arrays (``kind``, ``return``, ...).
    """

    run_dir: Path
    config: LoopConfig
    seed: int | None
    episode: int
    model: ProbabilisticEnsemble
    task: Task
    planner: Planner
    controller: Controller
    buffer: ReplayBuffer
    metrics: dict[str, np.ndarray]

    @property
    def returns(self) -> np.ndarray:
        """Returns ``[episodes]`` of the MPC episodes (random ones left out)."""
        return self.metrics["return"][self.metrics["kind"] == "mpc"]

    @functools.cached_property
    def _act(self):
        return eqx.filter_jit(self.controller.act)

    def init(self, key: Key) -> ControllerState:
        """A fresh controller state (the planner's initial distribution).

        Args:
            key: randomness of the planner's initialisation.

        Returns:
            The state to pass to the first :meth:`act`.
        """
        return self.controller.init(key)

    def act(
        self,
        key: Key,
        observation: Array,
        ctrl_state: ControllerState | None = None,
    ) -> tuple[Array, ControllerState, PlanInfo]:
        """One MPC step from ``observation``, planned with the learned model.

        The same key, state and observation give the action that training's
        controller chose (``act`` is the loop's own, jitted once per run).

        Args:
            key: randomness of the plan.
            observation: ``[nx]`` the current state.
            ctrl_state: the state returned by the previous call (a warm start);
                None starts afresh with ``init(key_init)``, where
                ``key_init, key = split(key)``.

        Returns:
            ``(action[nu], ctrl_state, info)``: the first planned control, the
            shifted state for the next call, and the plan's diagnostics.
        """
        if ctrl_state is None:
            key_init, key = jax.random.split(key)
            ctrl_state = self.init(key_init)
        observation = jax.numpy.asarray(observation, jax.numpy.float32)
        return self._act(key, ctrl_state, observation, self.model)

    def run_episode(self, key: Key, *, length: int | None = None) -> Episode:
        """One closed-loop episode in the true environment, planned with the model.

        Args:
            key: randomness of the reset, the planner and the environment (split as
                in :func:`vimpc.control.run_host_episode`).
            length: steps (None: the task's ``episode_length``).

        Returns:
            The episode (states, normalised actions, rewards, step times).
        """
        return run_host_episode(
            key,
            self.task,
            make_env(self.task),
            length=self.task.episode_length if length is None else length,
            controller=self.controller,
            act_fn=self._act,
            model=self.model,
        )


def load(run_dir: str | Path) -> LoadedRun:
    """The trained run in ``run_dir`` (written by ``vimpc train``).

    Args:
        run_dir: a run directory holding ``config.json`` and a checkpoint.

    Returns:
        The run, with a controller ready for new states.

    Raises:
        ValueError: no run there, or a damaged, foreign or old-format checkpoint
            (one line naming the file).
    """
    run_dir = Path(run_dir)
    meta_file = run_dir / CONFIG_FILE
    try:
        meta = json.loads(meta_file.read_text(encoding="utf-8"))
        config = LoopConfig.from_dict(meta["config"])
    except FileNotFoundError:
        raise ValueError(
            f"{str(run_dir)!r} is not a vimpc run directory (no {CONFIG_FILE})"
        ) from None
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError) as err:
        raise ValueError(
            f"{str(meta_file)!r} is not a vimpc run config ({type(err).__name__})"
        ) from None
    built = setup(config)
    buffer_template = ReplayBuffer.empty(built.task.state_dim, built.task.action_dim)
    episode, _, model, _, buffer, rows = ckpt.load(
        run_dir,
        config.to_dict(),
        built.model,
        built.opt_state,
        buffer_template._asdict(),
    )
    seed: Any = meta.get("seed")
    return LoadedRun(
        run_dir=run_dir,
        config=config,
        seed=seed if isinstance(seed, int) else None,
        episode=episode,
        model=model,
        task=built.task,
        planner=built.planner,
        controller=built.controller,
        buffer=ReplayBuffer(**buffer),
        metrics=metrics_arrays(rows),
    )
