"""A trained run from its directory: the learned model or policy, ready to act.

``vimpc.load(RUN_DIR)`` reads what ``vimpc train`` (or ``vimpc reproduce`` for the
MBRL reproductions) left in ``RUN_DIR``: ``config.json`` gives the configuration,
and the checkpoint (:mod:`vimpc.rl.checkpoint`) the trained arrays, the replay
buffer and the metrics.

* An MBRL run (``vimpc train --planner cem|pets|paets|...``) gives a
  :class:`LoadedRun`: the task, planner and controller are built as in training
  (:func:`vimpc.rl.loop.setup`) around the ensemble that the last episode planned
  with, so the planner sees only the learned model, as in the loop of Okada &
  Taniguchi 2019 (https://arxiv.org/abs/1907.04202, alg. 1).
* A SAC run (``vimpc train --planner sac``) gives a :class:`LoadedSAC`: the policy,
  the twin soft Q functions and the soft value after the last episode, with the
  policy as a controller and, for the SMC planners, the policy as a proposal and the
  value as the backward message (SMCP, Piché et al. 2019,
  https://arxiv.org/abs/1811.00353, sec. 3.4).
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

#: The scheme of a SAC run reference in the SMC planners' ``proposal`` and ``value``
#: settings: ``sac:RUN_DIR``.
SAC_SCHEME = "sac:"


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


@dataclasses.dataclass(frozen=True, eq=False)
class LoadedSAC:
    """A trained SAC run: its config, networks and the policy as a controller.

    Actions are normalised to ``[-1, 1]`` per axis, as ``task.dynamics`` and the
    buffer hold them.

    Attributes:
        run_dir: the directory it was read from.
        config: the run's settings (:class:`vimpc.rl.sac.SACLoopConfig`).
        seed: the run's seed (None if ``config.json`` has none).
        episode: episodes completed (random ones included).
        networks: the policy, the twin Q functions, ``V_psi`` and ``log b``.
        task: the task (``vimpc.rl.sac.make_rl_task`` of the config).
        buffer: every transition of the run.
        metrics: per-episode metric arrays (``kind``, ``return``, ``eval_return``).
    """

    run_dir: Path
    config: Any
    seed: int | None
    episode: int
    networks: Any
    task: Any
    buffer: Any
    metrics: dict[str, np.ndarray]

    @property
    def policy(self) -> Any:
        """The squashed Gaussian policy (:class:`vimpc.rl.sac.TanhGaussianPolicy`)."""
        return self.networks.policy

    @property
    def returns(self) -> np.ndarray:
        """Returns ``[episodes]`` of the policy episodes (random ones left out)."""
        return self.metrics["return"][self.metrics["kind"] == "sac"]

    def value(self, state: Array) -> Array:
        """SAC's soft value ``V_psi(s)`` of one ``state[nx]`` (scaled-reward units)."""
        return self.networks.value(jax.numpy.asarray(state, jax.numpy.float32))

    def controller(self, *, deterministic: bool = True) -> Controller:
        """The policy as a controller (``act(key, state, obs, model=self.policy)``)."""
        from vimpc.rl.sac import policy_controller

        return policy_controller(self.task, deterministic=deterministic)

    def act(self, key: Key, observation: Array, *, deterministic: bool = True) -> Array:
        """One normalised action ``[nu]``: ``tanh(mean)``, or a draw of the policy."""
        from vimpc.rl.sac import policy_action

        return policy_action(
            key,
            self.policy,
            jax.numpy.asarray(observation, jax.numpy.float32),
            deterministic=deterministic,
        )

    def proposal(self) -> Any:
        """The policy as an SMC proposal (:class:`TanhGaussianProposal`)."""
        from vimpc.planners.proposals import TanhGaussianProposal

        return TanhGaussianProposal(self.policy)

    def smc_value(self, temperature: float) -> Any:
        """The value as an SMC backward message for the planner's ``temperature``.

        SAC's value is that of the scaled reward ``c r`` with entropy weight ``b``,
        while eq. (3.3) divides the reward by the SMC temperature ``T``; the message
        is ``V_psi(s) / (c T)`` (:class:`vimpc.rl.smcp.ScaledValue`, as SMCP's loop
        uses it). With ``T = b / c`` it is ``V_psi / b``, the log backward message
        of SAC's own soft-optimal policy.

        Raises:
            ValueError: a temperature that is not > 0.
        """
        import jax.numpy as jnp

        from vimpc.planners.proposals import FunctionValue
        from vimpc.rl.smcp import ScaledValue

        if not temperature > 0:
            raise ValueError(f"temperature must be > 0, got {temperature}")
        scale = 1.0 / (self.config.sac.reward_scale * float(temperature))
        return FunctionValue(
            ScaledValue(self.networks.value, jnp.asarray(scale, jnp.float32))
        )

    def run_episode(self, key: Key, *, length: int | None = None, deterministic=True):
        """One closed-loop episode of the policy in the run's environment.

        Args:
            key: randomness of the reset, the policy and the environment.
            length: steps (None: the task's ``episode_length``).
            deterministic: act with ``tanh(mean)`` (the run's evaluation episodes).

        Returns:
            The :class:`~vimpc.control.Episode`.
        """
        controller = self.controller(deterministic=deterministic)
        return run_host_episode(
            key,
            self.task,
            make_env(self.task),
            length=self.task.episode_length if length is None else length,
            controller=controller,
            act_fn=eqx.filter_jit(controller.act),
            model=self.policy,
        )


def _read_meta(run_dir: Path) -> dict[str, Any]:
    meta_file = run_dir / CONFIG_FILE
    try:
        meta = json.loads(meta_file.read_text(encoding="utf-8"))
        if not isinstance(meta, dict) or not isinstance(meta.get("config"), dict):
            raise ValueError("no 'config' object")
    except FileNotFoundError:
        raise ValueError(
            f"{str(run_dir)!r} is not a vimpc run directory (no {CONFIG_FILE})"
        ) from None
    except (OSError, UnicodeDecodeError, ValueError) as err:
        raise ValueError(
            f"{str(meta_file)!r} is not a vimpc run config ({type(err).__name__})"
        ) from None
    return meta


def _load_sac(run_dir: Path, meta: dict[str, Any]) -> LoadedSAC:
    from vimpc.rl import sac

    try:
        config = sac.SACLoopConfig.from_dict(meta["config"])
    except (ValueError, KeyError, TypeError) as err:
        raise ValueError(
            f"{str(run_dir / CONFIG_FILE)!r} is not a SAC run config "
            f"({type(err).__name__})"
        ) from None
    task = sac.make_rl_task(config.task, dict(config.task_overrides))
    template = sac.init(
        jax.random.key(0),
        state_dim=task.state_dim,
        action_dim=task.action_dim,
        config=config.sac,
    )
    state = sac.load_state(run_dir, config, template)
    seed: Any = meta.get("seed")
    return LoadedSAC(
        run_dir=run_dir,
        config=config,
        seed=seed if isinstance(seed, int) else None,
        episode=state.episode,
        networks=state.learner.networks,
        task=task,
        buffer=state.buffer,
        metrics=metrics_arrays(state.metrics),
    )


@functools.lru_cache(maxsize=8)
def _cached_sac(run_dir: str, stamp: tuple[int, int]) -> LoadedSAC:
    del stamp  # part of the cache key only: a newer checkpoint is read again
    return load(run_dir)  # type: ignore[return-value]


def load_sac_reference(spec: str) -> LoadedSAC:
    """The SAC run that a ``sac:RUN_DIR`` reference names (read once per file state).

    Raises:
        ValueError: not a ``sac:`` reference, no run there, or a run that is not
            SAC's (one line naming the directory).
    """
    if not spec.startswith(SAC_SCHEME):
        raise ValueError(f"{spec!r} is not a '{SAC_SCHEME}RUN_DIR' reference")
    run_dir = Path(spec[len(SAC_SCHEME) :])
    if not run_dir.is_dir():
        raise ValueError(f"{spec!r}: no run directory {str(run_dir)!r}")
    manifest = run_dir / ckpt.CHECKPOINT
    stamp = manifest.stat() if manifest.exists() else None
    loaded = _cached_sac(
        str(run_dir.resolve()),
        (stamp.st_mtime_ns, stamp.st_size) if stamp else (0, 0),
    )
    if not isinstance(loaded, LoadedSAC):
        raise ValueError(
            f"{spec!r}: {str(run_dir)!r} is a {loaded.config.planner} run, not a SAC "
            "run (vimpc train --planner sac)"
        )
    return loaded


def load(run_dir: str | Path) -> LoadedRun | LoadedSAC:
    """The trained run in ``run_dir`` (written by ``vimpc train``).

    Args:
        run_dir: a run directory holding ``config.json`` and a checkpoint.

    Returns:
        A :class:`LoadedSAC` for a SAC run (``vimpc train --planner sac``), else a
        :class:`LoadedRun` with a controller ready for new states.

    Raises:
        ValueError: no run there, or a damaged, foreign or old-format checkpoint
            (one line naming the file).
    """
    run_dir = Path(run_dir)
    meta = _read_meta(run_dir)
    if meta["config"].get("planner") == "sac":
        return _load_sac(run_dir, meta)
    try:
        config = LoopConfig.from_dict(meta["config"])
    except (ValueError, KeyError, TypeError) as err:
        raise ValueError(
            f"{str(run_dir / CONFIG_FILE)!r} is not a vimpc run config "
            f"({type(err).__name__})"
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
