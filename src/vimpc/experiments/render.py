"""``vimpc render``: one closed-loop episode of a MuJoCo task, rendered to a video.

The planner plans with the task's oracle model, the episode runs through
:func:`vimpc.control.run_host_episode`, and after the reset and every step the
environment's MuJoCo state is rendered offscreen
(:class:`vimpc.models.mujoco.FrameRenderer`, ``MUJOCO_GL=egl`` unless set) and the
frames are written as a ``.gif`` or ``.mp4`` (:mod:`vimpc.plotting.video`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import equinox as eqx
import jax
import numpy as np

from vimpc import control
from vimpc.experiments.planning import make


def simulator_handles(env: Any) -> tuple[Any, Any] | None:
    """``(mujoco.MjModel, mujoco.MjData)`` of a host env, or None if it has none."""
    model, data = getattr(env, "model", None), getattr(env, "data", None)
    if model is None or data is None or not hasattr(data, "qpos"):
        return None
    return model, data


def check_renderable(task: Any) -> None:
    """Raise a one-line ValueError unless ``task`` runs in MuJoCo.

    Raises:
        ValueError: a JAX task or a host task whose env has no MuJoCo model.
    """
    maker = getattr(task, "make_env", None)
    if task.is_jax or maker is None:
        raise ValueError(
            f"task {task.name!r} does not run in MuJoCo; vimpc render needs a MuJoCo "
            "task (e.g. arm7_reach, halfcheetah, stochastic_halfcheetah)"
        )


def render_episode(
    task_name: str,
    planner_name: str,
    out: str | Path,
    *,
    seed: int = 0,
    overrides: Mapping[str, Any] | None = None,
    width: int = 480,
    height: int = 360,
    camera: str | None = None,
    fps: float | None = None,
    progress_fn: Callable[[int], None] | None = None,
) -> dict[str, Any]:
    """Run one episode with the oracle planner and write it as a video.

    Args:
        task_name: a MuJoCo task of the registry or ``MODULE:NAME``.
        planner_name: a planner of the registry.
        out: the ``.gif`` or ``.mp4`` file.
        seed: PRNG seed of the episode.
        overrides: planner settings (task fields as ``task.<field>``).
        width: frame width in pixels.
        height: frame height in pixels.
        camera: a camera of the model (default: its first).
        fps: frames per second (default: real time, ``1 / dt``).
        progress_fn: called with the number of steps done.

    Returns:
        ``task, planner, seed, out, frames, episode_return, steps, mujoco_gl,
        wall_s``.

    Raises:
        ValueError: a task that is not a MuJoCo task, a bad camera or size.
        RuntimeError: no OpenGL context (the message names the package).
    """
    from vimpc.models.mujoco import FrameRenderer, gl_backend
    from vimpc.plotting.video import check_video_path, write_video

    check_video_path(out)
    start = time.perf_counter()
    task, planner = make(task_name, planner_name, overrides)
    check_renderable(task)
    env = task.make_env()
    handles = simulator_handles(env)
    if handles is None:
        raise ValueError(f"task {task.name!r}: its environment has no MuJoCo model")
    model, data = handles
    goal = getattr(task, "goal", None)
    markers = () if goal is None else ((tuple(goal), 0.03, (0.1, 0.8, 0.1, 0.7)),)
    # The renderer first: a missing OpenGL library fails before the episode runs.
    renderer = FrameRenderer(
        model, width=width, height=height, camera=camera, markers=markers
    )
    frames: list[np.ndarray] = []
    try:
        controller = control.make_controller(planner, task)
        oracle = task.oracle_model()
        act = eqx.filter_jit(controller.act)

        class _Recorder:
            # Renders the state the env reached after its reset and every step.
            def reset(self, key):
                state = env.reset(key)
                frames.append(renderer.frame(data))
                return state

            def step(self, key, action):
                state = env.step(key, action)
                frames.append(renderer.frame(data))
                return state

        def step_fn(t, _):
            if progress_fn is not None:
                progress_fn(t + 1)

        episode = control.run_host_episode(
            jax.random.key(seed),
            task,
            _Recorder(),
            length=task.episode_length,
            controller=controller,
            act_fn=act,
            model=oracle,
            step_fn=step_fn,
        )
    finally:
        renderer.close()
    if fps is None:
        # Real time: one frame per control period.
        fps = 1.0 / (float(model.opt.timestep) * int(getattr(env, "frame_skip", 1)))
    path = write_video(np.stack(frames), out, fps=fps)
    return {
        "task": task.name,
        "planner": planner_name,
        "seed": seed,
        "out": str(path),
        "frames": len(frames),
        "steps": int(episode.actions.shape[0]),
        "episode_return": episode.total_return,
        "fps": fps,
        "mujoco_gl": gl_backend(),
        "wall_s": time.perf_counter() - start,
    }
