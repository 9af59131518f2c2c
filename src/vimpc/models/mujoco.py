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
  (oracle planner), through ``jax.pure_callback``: ``step`` simulates one control
  step of all rows in one call of ``mujoco.rollout`` (native, multithreaded), and
  ``simulate`` (the whole-horizon hook of :mod:`vimpc.models.horizon`, which the
  planners' rollout uses) all rows over the whole horizon in one call;
* :class:`MjcfEnv` and :class:`MjcfModel`: the same pair for a model read from an
  MJCF file (the arm of ``arm7_reach``), with ``state = (qpos, qvel)`` and the
  normalised action mapped affinely onto each actuator's ``ctrlrange``.
"""

from __future__ import annotations

import contextlib
import functools
import os
import pathlib
import sys
from typing import Any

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
    def model(self):
        """The ``mujoco.MjModel`` (for rendering)."""
        return self.env.model

    @property
    def data(self):
        """The ``mujoco.MjData`` of the current state (for rendering)."""
        return self.env.data

    @property
    def frame_skip(self) -> int:
        """Physics steps per control period."""
        return int(self.env.frame_skip)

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
    env = _load(env_id)
    nu = env.model.nu
    states, actions = _checked_batch(
        states, actions, env.model.nq - qpos_drop + env.model.nv, nu, env_id
    )
    return simulate_batch_horizon(
        env_id,
        action_scale,
        qpos_drop,
        states,
        actions[:, None, :],
        num_threads=num_threads,
    )[:, 0]


def simulate_batch_horizon(
    env_id: str,
    action_scale: float,
    qpos_drop: int,
    states: np.ndarray,
    actions: np.ndarray,
    *,
    num_threads: int | None = None,
) -> np.ndarray:
    """The states ``[R, H, nx]`` after each of ``actions[R, H, nu]``'s steps (host).

    All rows and all H control steps in one call of ``mujoco.rollout``
    (``H * frame_skip`` physics steps per row, each control held for
    ``frame_skip`` of them), from the start state as in :func:`simulate_batch`.
    With ``H = 1`` this is :func:`simulate_batch`. Over several steps the physics
    runs on in float64 with its constraint warm start, where H calls of
    :func:`simulate_batch` start each step from the float32 state with the
    root coordinates reset to 0; the two agree to that rounding.

    Raises:
        ValueError: states or actions of the wrong shape.
    """
    from mujoco import rollout

    env = _load(env_id)
    model = env.model
    _widen(model, action_scale)
    nq, nv, nu = model.nq, model.nv, model.nu
    kept = nq - qpos_drop
    states, actions = _checked_batch(
        states, actions, kept + nv, nu, env_id, horizon=True
    )
    num, horizon = actions.shape[:2]
    if num == 0 or horizon == 0:
        return np.zeros((num, horizon, kept + nv), np.float32)
    threads = _num_threads() if num_threads is None else max(1, int(num_threads))
    datas, template, qpos_at = _rollout_workspace(env_id, threads)
    initial = np.tile(template, (num, 1))
    initial[:, qpos_at : qpos_at + qpos_drop] = 0.0
    initial[:, qpos_at + qpos_drop : qpos_at + nq] = states[:, :kept]
    initial[:, qpos_at + nq : qpos_at + nq + nv] = states[:, kept:]
    ctrl = action_scale * np.clip(actions, -1.0, 1.0)
    skip = env.frame_skip
    out, _ = rollout.rollout(
        model,
        datas[: min(threads, num)],
        initial,
        np.repeat(ctrl, skip, axis=1),
        nstep=horizon * skip,
        persistent_pool=True,
    )
    ends = out[:, skip - 1 :: skip]  # [R, H, state] at the end of each control step
    return np.concatenate(
        [
            ends[..., qpos_at + qpos_drop : qpos_at + nq],
            ends[..., qpos_at + nq : qpos_at + nq + nv],
        ],
        axis=-1,
    ).astype(np.float32)


#: Raised when a planner differentiates through the host simulator.
NO_GRADIENT = (
    "the MuJoCo simulator model has no gradients (it runs on the host through "
    "mujoco.rollout); use a sampling planner, not svtrajopt or gradient='autodiff'"
)


@functools.partial(jax.custom_jvp, nondiff_argnums=(0,))
def host_step(fn, states: Array, actions: Array) -> Array:
    """``fn(states, actions)`` on the host (``jax.pure_callback``), same shape as states.

    Differentiating it raises a ValueError (:data:`NO_GRADIENT`) at trace time
    rather than JAX's generic callback error.
    """
    return jax.pure_callback(
        fn,
        jax.ShapeDtypeStruct(states.shape, states.dtype),
        states,
        actions,
        vmap_method="sequential",
    )


@host_step.defjvp
def _host_step_jvp(fn, primals, tangents):
    del fn, primals, tangents
    raise ValueError(NO_GRADIENT)


@functools.partial(jax.custom_jvp, nondiff_argnums=(0,))
def host_simulate(fn, states: Array, actions: Array) -> Array:
    """``fn(states[R, nx], actions[R, H, nu]) -> [R, H, nx]`` in one host call.

    The whole-horizon counterpart of :func:`host_step` (``jax.pure_callback``,
    batched sequentially under ``vmap``); differentiating it raises a ValueError
    (:data:`NO_GRADIENT`).
    """
    shape = (states.shape[0], actions.shape[1]) + states.shape[1:]
    return jax.pure_callback(
        fn,
        jax.ShapeDtypeStruct(shape, states.dtype),
        states,
        actions,
        vmap_method="sequential",
    )


@host_simulate.defjvp
def _host_simulate_jvp(fn, primals, tangents):
    del fn, primals, tangents
    raise ValueError(NO_GRADIENT)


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
        return host_step(fn, states, actions)

    def simulate(
        self, keys: Array, rollout_state: None, states: Array, actions: Array
    ) -> Array:
        """States ``[R, H, nx]`` after each step, in one host call.

        The whole batch and horizon in one ``mujoco.rollout`` call
        (:func:`simulate_batch_horizon`): the hook of :mod:`vimpc.models.horizon`.
        """
        del keys, rollout_state
        fn = functools.partial(
            simulate_batch_horizon, self.env_id, self.action_scale, self.qpos_drop
        )
        return host_simulate(fn, states, actions)


#: MUJOCO_GL backends and the system package that provides each one's library.
GL_PACKAGES = {
    "egl": "libegl1 (EGL)",
    "osmesa": "libosmesa6 (OSMesa)",
    "glfw": "libglfw3 and a display (GLFW)",
}


def _checked_batch(
    states: Any,
    actions: Any,
    state_dim: int,
    nu: int,
    where: Any,
    note: str = "",
    *,
    horizon: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """``states[R, state_dim]`` and ``actions[R, nu]`` as float64, or a one-line error.

    With ``horizon``, ``actions[R, H, nu]``.
    """
    states = np.asarray(states, np.float64)
    if states.ndim != 2 or states.shape[1] != state_dim:
        raise ValueError(
            f"states must have shape [R, {state_dim}] for {where}, got {states.shape}"
        )
    actions = np.asarray(actions, np.float64)
    rows = states.shape[0]
    if horizon:
        if actions.ndim != 3 or actions.shape[0] != rows or actions.shape[2] != nu:
            raise ValueError(
                f"actions must have shape [{rows}, H, {nu}] for {where}{note}, "
                f"got {actions.shape}"
            )
    elif actions.shape != (rows, nu):
        raise ValueError(
            f"actions must have shape [{rows}, {nu}] for {where}{note}, "
            f"got {actions.shape}"
        )
    return states, actions


class RenderBackendError(RuntimeError):
    """The OpenGL backend of ``MUJOCO_GL`` is missing or cannot render offscreen."""


def load_mjcf(path: str):
    """The compiled ``mujoco.MjModel`` of the MJCF file ``path`` (cached per path).

    Raises:
        ValueError: the file does not exist, MuJoCo cannot compile it or the
            mujoco package is missing (one line naming the file).
    """
    resolved = pathlib.Path(path).expanduser()
    if not resolved.is_file():
        raise ValueError(f"MuJoCo model file {str(path)!r} does not exist")
    return _compile_mjcf(str(resolved.resolve()))


def import_mujoco(what: str):
    """``import mujoco``, with a one-line ValueError naming what is missing.

    Args:
        what: what needs it, for the message (e.g. the model file).

    Raises:
        ValueError: the mujoco package is not installed, or importing it fails
            because the OpenGL library that ``MUJOCO_GL`` names is missing (mujoco
            loads it at import).
    """
    try:
        import mujoco
    except ImportError:
        raise ValueError(
            f"{what} needs the mujoco package; pip install 'vimpc[mujoco]'"
        ) from None
    except Exception as err:
        backend = os.environ.get("MUJOCO_GL", "")
        package = GL_PACKAGES.get(
            backend.lower(), f"the library of MUJOCO_GL={backend}"
        )
        first = (str(err).strip().splitlines() or [""])[0]
        raise ValueError(
            f"importing mujoco failed with MUJOCO_GL={backend} ({type(err).__name__}: "
            f"{first}); install {package} or set MUJOCO_GL=egl"
        ) from None
    return mujoco


@functools.lru_cache(maxsize=8)
def _compile_mjcf(path: str):
    mujoco = import_mujoco(f"MuJoCo model file {path!r}")
    try:
        return mujoco.MjModel.from_xml_path(path)
    except ValueError as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else "error"
        raise ValueError(
            f"MuJoCo model file {path!r} could not be loaded: {first}"
        ) from None


@functools.lru_cache(maxsize=8)
def _mjcf_workspace(path: str, num_threads: int):
    # As _rollout_workspace, for a model read from a file.
    import mujoco

    model = load_mjcf(path)
    datas = [mujoco.MjData(model) for _ in range(num_threads)]
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    template = np.empty(mujoco.mj_stateSize(model, spec), np.float64)
    mujoco.mj_getState(model, mujoco.MjData(model), template, spec)
    qpos_at = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_TIME)
    return datas, template, qpos_at


def mjcf_controls(model, actions: np.ndarray) -> np.ndarray:
    """Actuator controls of normalised ``actions[..., nu]``: [-1, 1] onto ``ctrlrange``.

    ``low (1 - t) + high t`` with ``t = (clip(u) + 1) / 2``, exact at both ends.
    """
    low, high = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
    fraction = 0.5 * (np.clip(np.asarray(actions, np.float64), -1.0, 1.0) + 1.0)
    return low * (1.0 - fraction) + high * fraction


def simulate_mjcf(
    path: str,
    frame_skip: int,
    states: np.ndarray,
    actions: np.ndarray,
    *,
    num_threads: int | None = None,
) -> np.ndarray:
    """Next states ``[R, nq + nv]`` of ``states[R, nq + nv]`` under ``actions[R, nu]``.

    One call of ``mujoco.rollout`` for all rows, ``frame_skip`` physics steps each
    with the control held, from ``(qpos, qvel) = state``. Every row starts with a
    zero constraint warm start, so a row's result does not depend on which row the
    same thread simulated before it: the same batch gives the same states.

    Raises:
        ValueError: states or actions of the wrong shape (the model file named).
    """
    model = load_mjcf(path)
    states, actions = _checked_batch(
        states, actions, model.nq + model.nv, model.nu, path, f" ({model.nu} actuators)"
    )
    return simulate_mjcf_horizon(
        path, frame_skip, states, actions[:, None, :], num_threads=num_threads
    )[:, 0]


def simulate_mjcf_horizon(
    path: str,
    frame_skip: int,
    states: np.ndarray,
    actions: np.ndarray,
    *,
    num_threads: int | None = None,
) -> np.ndarray:
    """The states ``[R, H, nq + nv]`` after each of ``actions[R, H, nu]``'s steps.

    All rows and all H control steps in one call of ``mujoco.rollout``
    (``H * frame_skip`` physics steps per row, each control held for
    ``frame_skip`` of them), from ``(qpos, qvel) = state`` with a zero constraint
    warm start per row (deterministic, whatever thread simulates a row). With
    ``H = 1`` this is :func:`simulate_mjcf`. Over several steps the physics runs
    on in float64 with its warm start, where H calls of :func:`simulate_mjcf`
    start each step from the float32 state with a zero warm start; the two agree
    to that rounding and the solver's tolerance.

    Raises:
        ValueError: states or actions of the wrong shape (the model file named).
    """
    from mujoco import rollout

    model = load_mjcf(path)
    nq, nv, nu = model.nq, model.nv, model.nu
    states, actions = _checked_batch(
        states, actions, nq + nv, nu, path, f" ({nu} actuators)", horizon=True
    )
    num, horizon = actions.shape[:2]
    if num == 0 or horizon == 0:
        return np.zeros((num, horizon, nq + nv), np.float32)
    threads = _num_threads() if num_threads is None else max(1, int(num_threads))
    datas, template, qpos_at = _mjcf_workspace(
        str(pathlib.Path(path).expanduser().resolve()), threads
    )
    initial = np.tile(template, (num, 1))
    initial[:, qpos_at : qpos_at + nq + nv] = states
    out, _ = rollout.rollout(
        model,
        datas[: min(threads, num)],
        initial,
        np.repeat(mjcf_controls(model, actions), frame_skip, axis=1),
        nstep=horizon * frame_skip,
        initial_warmstart=np.zeros((num, nv)),
        # A pool kept between calls: starting threads at each call costs more
        # than the simulation on a busy machine.
        persistent_pool=True,
    )
    ends = out[:, frame_skip - 1 :: frame_skip]  # the end of each control step
    return ends[..., qpos_at : qpos_at + nq + nv].astype(np.float32)


class MjcfEnv:
    """A MuJoCo model from an MJCF file as a host environment (no termination).

    Each step holds the control for ``frame_skip`` physics steps from a zero
    constraint warm start, exactly as :func:`simulate_mjcf` does for one row.

    Args:
        path: the MJCF file.
        frame_skip: physics steps per control period.
        initial_qpos: the start configuration ``[nq]`` (at rest); None: the
            model's ``qpos0``.
    """

    def __init__(
        self,
        path: str,
        *,
        frame_skip: int,
        initial_qpos: tuple[float, ...] | None = None,
    ):
        import mujoco

        self.model = load_mjcf(path)
        self.data = mujoco.MjData(self.model)
        self.frame_skip = int(frame_skip)
        self.initial_qpos = (
            self.model.qpos0.copy()
            if initial_qpos is None
            else np.asarray(initial_qpos, np.float64)
        )
        if self.initial_qpos.shape != (self.model.nq,):
            raise ValueError(
                f"initial_qpos must have {self.model.nq} entries for {path}, got "
                f"{self.initial_qpos.shape}"
            )

    def state(self) -> np.ndarray:
        """The current state ``(qpos, qvel)``, float32."""
        return np.concatenate([self.data.qpos, self.data.qvel]).astype(np.float32)

    def reset(self, key: Key) -> np.ndarray:
        """The start configuration at rest (deterministic: ``key`` is unused)."""
        import mujoco

        del key
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = self.initial_qpos
        mujoco.mj_forward(self.model, self.data)
        return self.state()

    def step(self, key: Key, action: np.ndarray) -> np.ndarray:
        """Hold the control of the normalised ``action`` for one period; next state."""
        import mujoco

        del key
        self.data.ctrl[:] = mjcf_controls(self.model, action)
        self.data.qacc_warmstart[:] = 0.0
        for _ in range(self.frame_skip):
            mujoco.mj_step(self.model, self.data)
        return self.state()


class MjcfModel(eqx.Module):
    """An MJCF model as a batched simulator model on the host.

    ``step`` is :func:`simulate_mjcf` (one control step, one host call);
    ``simulate`` is :func:`simulate_mjcf_horizon` (every step of a rollout in one
    host call and one ``mujoco.rollout`` call), which
    :meth:`vimpc.rollout.ModelProblem.rollout` uses.

    Attributes:
        path: static MJCF file.
        frame_skip: static physics steps per control period.
    """

    path: str = eqx.field(static=True)
    frame_skip: int = eqx.field(static=True, default=1)

    def init_rollout(self, key: Key, num_rows: int) -> None:
        """Deterministic simulator: nothing to fix along a rollout."""
        del key, num_rows
        return None

    # Nothing per row either, for sequential steps.
    init_step = init_rollout

    def step(
        self, key: Key, rollout_state: None, states: Array, actions: Array
    ) -> Array:
        """Next states ``[R, nq + nv]`` simulated on the host."""
        del key, rollout_state
        fn = functools.partial(simulate_mjcf, self.path, self.frame_skip)
        return host_step(fn, states, actions)

    def simulate(
        self, keys: Array, rollout_state: None, states: Array, actions: Array
    ) -> Array:
        """States ``[R, H, nq + nv]`` after each step, in one host call.

        The whole batch and horizon in one ``mujoco.rollout`` call
        (:func:`simulate_mjcf_horizon`): the hook of :mod:`vimpc.models.horizon`.
        """
        del keys, rollout_state
        fn = functools.partial(simulate_mjcf_horizon, self.path, self.frame_skip)
        return host_simulate(fn, states, actions)


def gl_backend() -> str:
    """The OpenGL backend MuJoCo renders with: ``MUJOCO_GL``, else ``egl``.

    This module sets ``MUJOCO_GL=egl`` before mujoco is first imported for
    rendering when the variable is unset, so that offscreen rendering needs no
    display.
    """
    return os.environ.get("MUJOCO_GL", "egl").lower()


class FrameRenderer:
    """Offscreen frames of a MuJoCo model (``mujoco.Renderer``).

    Args:
        model: the ``mujoco.MjModel``.
        width: frame width in pixels (at most the model's offscreen width).
        height: frame height in pixels.
        camera: a camera name of the model, or None for its first camera (the
            free camera if it has none).
        markers: ``((x, y, z), radius, (r, g, b, a))`` spheres drawn into every
            frame (a goal).

    Raises:
        RenderBackendError: MuJoCo cannot create an OpenGL context; the one-line
            message names ``MUJOCO_GL`` and the system package it needs.
        ValueError: an unknown camera, or a frame larger than the model allows.
    """

    def __init__(
        self,
        model,
        *,
        width: int = 480,
        height: int = 360,
        camera: str | None = None,
        markers: tuple = (),
    ):
        os.environ.setdefault("MUJOCO_GL", "egl")
        import mujoco

        if camera is not None and (
            mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera) < 0
        ):
            names = [model.camera(i).name for i in range(model.ncam)]
            raise ValueError(
                f"unknown camera {camera!r}; the model has: {', '.join(names) or '(none)'}"
            )
        self.camera = camera if camera is not None else (0 if model.ncam else -1)
        self.markers = tuple(markers)
        backend = gl_backend()
        try:
            self._renderer = mujoco.Renderer(model, height=height, width=width)
        except ValueError:
            # A frame larger than the model's offscreen buffer: MuJoCo's own line.
            raise
        except Exception as err:
            package = GL_PACKAGES.get(backend, f"the library of MUJOCO_GL={backend}")
            first = (str(err).strip().splitlines() or [type(err).__name__])[0]
            raise RenderBackendError(
                f"MuJoCo could not render offscreen with MUJOCO_GL={backend} "
                f"({type(err).__name__}: {first}); install {package} or set "
                "MUJOCO_GL to another of egl, osmesa"
            ) from None

    def frame(self, data) -> np.ndarray:
        """The current frame ``[height, width, 3]`` uint8 of ``data``."""
        import mujoco

        self._renderer.update_scene(data, camera=self.camera)
        scene = self._renderer.scene
        for pos, radius, rgba in self.markers:
            if scene.ngeom >= scene.maxgeom:
                break
            mujoco.mjv_initGeom(
                scene.geoms[scene.ngeom],
                mujoco.mjtGeom.mjGEOM_SPHERE,
                np.array([radius, 0.0, 0.0]),
                np.asarray(pos, np.float64),
                np.eye(3).reshape(-1),
                np.asarray(rgba, np.float32),
            )
            scene.ngeom += 1
        return self._renderer.render().copy()

    def close(self) -> None:
        """Free the OpenGL context."""
        self._renderer.close()


def check_gl_backend() -> None:
    """Raise :class:`RenderBackendError` unless ``MUJOCO_GL`` can render offscreen.

    Opens and closes an 8 x 8 context on an empty model, so that a missing OpenGL
    library is reported before an episode starts.
    """
    import mujoco

    FrameRenderer(
        mujoco.MjModel.from_xml_string("<mujoco/>"), width=8, height=8
    ).close()


#: The simulator backends of an MJCF model (:func:`mjcf_model`).
BACKENDS = ("native", "mjx")
#: Raised when ``backend="mjx"`` is asked for without the package.
NO_MJX = (
    "backend='mjx' needs the mujoco-mjx package (MuJoCo's JAX backend), at the "
    "version of the installed mujoco; pip install 'vimpc[mjx]'"
)


def import_mjx():
    """``from mujoco import mjx``, with a one-line ValueError when it is missing.

    Raises:
        ValueError: the mujoco-mjx package is not installed or does not import
            (:data:`NO_MJX`, with the import error's first line).
    """
    import_mujoco("backend='mjx'")
    try:
        # mujoco-mjx prints on stdout when its optional Warp backend is missing
        # ("Failed to import warp: ..."); stdout carries the CLI's --json output,
        # so that goes to stderr.
        with contextlib.redirect_stdout(sys.stderr):
            from mujoco import mjx
    except Exception as err:  # ImportError, or a version that does not import
        first = (str(err).strip().splitlines() or [type(err).__name__])[0]
        raise ValueError(f"{NO_MJX} ({type(err).__name__}: {first})") from None
    return mjx


@functools.lru_cache(maxsize=8)
def _mjx_model(path: str):
    # The MJX model of a compiled MJCF file (device arrays), put once per file.
    mjx = import_mjx()
    model = load_mjcf(path)
    try:
        return mjx.put_model(model)
    except NotImplementedError as err:
        first = (str(err).strip().splitlines() or ["a feature"])[0]
        raise ValueError(
            f"MuJoCo model file {path!r} uses what MJX does not support: {first}"
        ) from None


def mjx_step_fn(path: str, frame_skip: int):
    """``(state[nq + nv], action[nu]) -> next_state`` of one row, in MJX (pure JAX).

    The same transition as :func:`simulate_mjcf` for one row: ``(qpos, qvel) =
    state`` from a fresh ``mjx.Data`` (its constraint warm start zero), the
    normalised action mapped onto each actuator's ``ctrlrange`` and held for
    ``frame_skip`` physics steps. MJX computes in the dtype of its model and data
    (float32 unless ``jax_enable_x64``); the state comes back in the input's dtype.

    Raises:
        ValueError: no mujoco-mjx, or a model MJX cannot simulate (one line).
    """
    mjx = import_mjx()
    model = load_mjcf(path)
    mx = _mjx_model(str(pathlib.Path(path).expanduser().resolve()))
    nq, nv = model.nq, model.nv
    low = np.asarray(model.actuator_ctrlrange[:, 0], np.float32)
    high = np.asarray(model.actuator_ctrlrange[:, 1], np.float32)

    def step(state: Array, action: Array) -> Array:
        import jax.numpy as jnp

        dtype = state.dtype
        data = mjx.make_data(mx)
        fraction = 0.5 * (jnp.clip(action, -1.0, 1.0) + 1.0)
        ctrl = low * (1.0 - fraction) + high * fraction
        data = data.replace(
            qpos=state[:nq].astype(data.qpos.dtype),
            qvel=state[nq : nq + nv].astype(data.qvel.dtype),
            ctrl=ctrl.astype(data.ctrl.dtype),
        )
        data = jax.lax.fori_loop(0, frame_skip, lambda _, d: mjx.step(mx, d), data)
        return jnp.concatenate([data.qpos, data.qvel]).astype(dtype)

    return step


class MjxModel(eqx.Module):
    """An MJCF model as a batched model on MuJoCo's JAX backend (MJX).

    The contract of :class:`MjcfModel` (same state, action mapping and transition),
    but the rows are stepped by ``jax.vmap`` of ``mjx.step`` inside the planner's
    compiled program rather than on the host: on a GPU the whole batch runs on the
    device. The model is read from ``path`` (cached per file), not carried as a
    leaf, so a planner's pytree holds only the two static fields.

    Attributes:
        path: static MJCF file.
        frame_skip: static physics steps per control period.
    """

    path: str = eqx.field(static=True)
    frame_skip: int = eqx.field(static=True, default=1)

    def __check_init__(self):
        # Fails here, at construction, with one line when mjx or the model is bad.
        mjx_step_fn(self.path, self.frame_skip)

    def init_rollout(self, key: Key, num_rows: int) -> None:
        """Deterministic simulator: nothing to fix along a rollout."""
        del key, num_rows
        return None

    # Nothing per row either, for sequential steps.
    init_step = init_rollout

    def step(
        self, key: Key, rollout_state: None, states: Array, actions: Array
    ) -> Array:
        """Next states ``[R, nq + nv]`` of every row, in MJX."""
        del key, rollout_state
        # MJX relies on implicit rank and dtype promotion internally; allowed here
        # even where the caller made them errors (this project's tests do).
        with jax.numpy_rank_promotion("allow"), jax.numpy_dtype_promotion("standard"):
            return jax.vmap(mjx_step_fn(self.path, self.frame_skip))(states, actions)


def mjcf_model(path: str, frame_skip: int, backend: str = "native"):
    """The batched model of an MJCF file on ``backend`` (one of :data:`BACKENDS`).

    ``"native"``: :class:`MjcfModel` (``mujoco.rollout`` on the host);
    ``"mjx"``: :class:`MjxModel` (MuJoCo's JAX backend).

    Raises:
        ValueError: an unknown backend, or ``"mjx"`` without mujoco-mjx.
    """
    if backend == "native":
        return MjcfModel(path, frame_skip)
    if backend == "mjx":
        return MjxModel(path, frame_skip)
    raise ValueError(
        f"unknown MuJoCo backend {backend!r}; expected one of {', '.join(BACKENDS)}"
    )
