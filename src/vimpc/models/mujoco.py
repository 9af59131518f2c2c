"""MuJoCo simulator backend: gymnasium's MuJoCo models behind a host adapter.

The true environments of Okada & Taniguchi 2019 (https://arxiv.org/abs/1907.04202,
app. H, table 3) are OpenAI Gym's MuJoCo tasks without early termination and with the
torque range widened from [-1, 1] to [-5, 5]. This module is the only place outside
``tasks/`` that imports mujoco or gymnasium. It provides

* :class:`MujocoEnv`: the host environment, ``reset(key) -> state`` and ``step(key,
  action) -> next_state`` on NumPy arrays; ``state = (qpos[drop:], qvel)`` (the
  leading root coordinates that the dynamics do not depend on are dropped), and a
  normalised action ``u`` in [-1, 1] applies the torque ``action_scale * u``;
* :class:`MujocoModel`: the same simulator as a batched :class:`vimpc.types.Model`
  (oracle planner), through ``jax.pure_callback``: each planning step's rows are
  simulated in one call of ``mujoco.rollout`` (native, multithreaded).
"""

from __future__ import annotations

import functools
import os

import equinox as eqx
import jax
import numpy as np

from vimpc.types import Array, Key


@functools.lru_cache(maxsize=8)
def _load(env_id: str):
    import gymnasium as gym

    return gym.make(env_id).unwrapped


def _widen(model, action_scale: float) -> None:
    model.actuator_ctrlrange[:, 0] = -action_scale
    model.actuator_ctrlrange[:, 1] = action_scale


class MujocoEnv:
    """A gymnasium MuJoCo environment as a host environment (no termination).

    Args:
        env_id: a gymnasium id, e.g. ``"HalfCheetah-v5"``.
        action_scale: torque at ``|u| = 1`` (the paper: 5).
        qpos_drop: leading ``qpos`` entries left out of the state (root x; x, y).
    """

    def __init__(self, env_id: str, *, action_scale: float = 5.0, qpos_drop: int = 1):
        import gymnasium as gym

        self.env = gym.make(env_id).unwrapped
        self.action_scale = float(action_scale)
        self.qpos_drop = int(qpos_drop)
        _widen(self.env.model, self.action_scale)

    @property
    def state_dim(self) -> int:
        """Nx = nq - qpos_drop + nv."""
        return self.env.model.nq - self.qpos_drop + self.env.model.nv

    def state(self) -> np.ndarray:
        """The current state ``[nx]`` float32."""
        data = self.env.data
        return np.concatenate([data.qpos[self.qpos_drop :], data.qvel]).astype(
            np.float32
        )

    def reset(self, key: Key) -> np.ndarray:
        """Gymnasium's noisy initial pose, seeded from ``key``."""
        seed = int(np.asarray(jax.random.randint(key, (), 0, 2**31 - 1)))
        self.env.reset(seed=seed)
        return self.state()

    def step(self, key: Key, action: np.ndarray) -> np.ndarray:
        """Apply ``action_scale * clip(u)`` for one control period; next state."""
        del key
        ctrl = self.action_scale * np.clip(np.asarray(action, np.float64), -1.0, 1.0)
        self.env.do_simulation(ctrl, self.env.frame_skip)
        return self.state()


@functools.lru_cache(maxsize=8)
def _rollout_workspace(env_id: str, num_threads: int):
    # One MjData per thread for mujoco.rollout, and a reset state as the template of
    # the full-physics state vectors (time, qpos, qvel, act, ...).
    import mujoco

    model = _load(env_id).model
    datas = [mujoco.MjData(model) for _ in range(num_threads)]
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    template = np.empty(mujoco.mj_stateSize(model, spec), np.float64)
    mujoco.mj_getState(model, mujoco.MjData(model), template, spec)
    qpos_at = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_TIME)
    return datas, template, qpos_at


def _num_threads() -> int:
    return max(1, min(8, os.cpu_count() or 1))


def simulate_batch(
    env_id: str,
    action_scale: float,
    qpos_drop: int,
    states: np.ndarray,
    actions: np.ndarray,
    *,
    num_threads: int | None = None,
) -> np.ndarray:
    """Next states ``[R, nx]`` of ``states[R, nx]`` under ``actions[R, nu]`` (host).

    All rows are simulated in one call of ``mujoco.rollout`` (MuJoCo's native,
    multithreaded batch simulator), ``frame_skip`` physics steps each with the
    control held, from ``qpos = (0, ..., state[:nq - drop])`` (the dropped root
    coordinates set to 0) and ``qvel = state[nq - drop:]``.

    Raises:
        ValueError: states or actions of the wrong shape.
    """
    from mujoco import rollout

    env = _load(env_id)
    model = env.model
    _widen(model, action_scale)
    nq, nv, nu = model.nq, model.nv, model.nu
    kept = nq - qpos_drop
    states = np.asarray(states, np.float64)
    if states.ndim != 2 or states.shape[1] != kept + nv:
        raise ValueError(
            f"states must have shape [R, {kept + nv}] for {env_id}, got {states.shape}"
        )
    actions = np.asarray(actions, np.float64)
    if actions.shape != (states.shape[0], nu):
        raise ValueError(
            f"actions must have shape [{states.shape[0]}, {nu}] for {env_id}, got "
            f"{actions.shape}"
        )
    num = states.shape[0]
    if num == 0:
        return np.zeros((0, kept + nv), np.float32)
    threads = _num_threads() if num_threads is None else max(1, int(num_threads))
    datas, template, qpos_at = _rollout_workspace(env_id, threads)
    initial = np.tile(template, (num, 1))
    initial[:, qpos_at : qpos_at + qpos_drop] = 0.0
    initial[:, qpos_at + qpos_drop : qpos_at + nq] = states[:, :kept]
    initial[:, qpos_at + nq : qpos_at + nq + nv] = states[:, kept:]
    ctrl = action_scale * np.clip(actions, -1.0, 1.0)
    control = np.repeat(ctrl[:, None, :], env.frame_skip, axis=1)
    out, _ = rollout.rollout(
        model, datas[: min(threads, num)], initial, control, nstep=env.frame_skip
    )
    final = out[:, -1]
    return np.concatenate(
        [
            final[:, qpos_at + qpos_drop : qpos_at + nq],
            final[:, qpos_at + nq : qpos_at + nq + nv],
        ],
        axis=1,
    ).astype(np.float32)


class MujocoModel(eqx.Module):
    """The MuJoCo simulator as a batched model (the oracle of the locomotion tasks).

    Attributes:
        env_id: static gymnasium id.
        action_scale: static torque at ``|u| = 1``.
        qpos_drop: static dropped root coordinates (set to 0 before simulating;
            the tasks' dynamics are invariant to them).
    """

    env_id: str = eqx.field(static=True)
    action_scale: float = eqx.field(static=True, default=5.0)
    qpos_drop: int = eqx.field(static=True, default=1)

    def init_rollout(self, key: Key, num_rows: int) -> None:
        """Deterministic simulator: nothing to fix along a rollout."""
        del key, num_rows
        return None

    # Nothing per row either, for sequential steps.
    init_step = init_rollout

    def step(
        self, key: Key, rollout_state: None, states: Array, actions: Array
    ) -> Array:
        """Next states ``[R, nx]`` simulated on the host."""
        del key, rollout_state
        fn = functools.partial(
            simulate_batch, self.env_id, self.action_scale, self.qpos_drop
        )
        return jax.pure_callback(
            fn,
            jax.ShapeDtypeStruct(states.shape, states.dtype),
            states,
            actions,
            vmap_method="sequential",
        )
