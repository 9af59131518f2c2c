"""Helpers shared by the reproductions of the SV-MPC paper (table 6, figs. 2 and 5).

Lambert et al., *Stein Variational Model Predictive Control*, CoRL 2020,
https://arxiv.org/abs/2011.07641.
"""

from __future__ import annotations

import json
import pathlib
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from vimpc import io, progress
from vimpc.control import Episode
from vimpc.experiments.provenance import code_version, distribution_version
from vimpc.planners import build_planner
from vimpc.tasks.base import Task
from vimpc.tuning import tuned_settings
from vimpc.types import Planner


def tuned_planner(
    task: Task, name: str, overrides: Mapping[str, Any] | None = None
) -> Planner:
    """Planner ``name`` tuned for ``task`` (:mod:`vimpc.tuning`), with ``overrides``.

    Args:
        task: the task (its horizon and action dimension shape the planner).
        name: a planner of the registry.
        overrides: settings on top of the tuned ones.

    Returns:
        The planner.
    """
    return build_planner(
        name,
        horizon=task.horizon,
        action_dim=task.action_dim,
        defaults=tuned_settings(task, name),
        overrides=dict(overrides or {}),
    )


def first_step_planner(
    task: Task, name: str, planner: Planner, overrides: Mapping[str, Any] | None = None
) -> Planner:
    """The planner of the first MPC step (table 3's warm start).

    A planner tuned with ``warmstart_iterations`` (SV-MPC) warm-starts itself and is
    returned as it is; any other gets, at the first step, as many iterations as
    SV-MPC's tuning for ``task`` gives its warm start.

    Args:
        task: the task.
        name: the planner's registry name.
        planner: ``tuned_planner(task, name, overrides)``, the planner of the steps
            after the first.
        overrides: the settings ``planner`` was built with.
    """
    if "warmstart_iterations" in tuned_settings(task, name):
        return planner
    count = tuned_settings(task, "svmpc")["warmstart_iterations"]
    return tuned_planner(task, name, {**(overrides or {}), "num_iterations": count})


def scalar_settings(settings: Mapping[str, Any]) -> dict[str, Any]:
    """The settings a result file records: those with a number, string or None value.

    Others (an optax optimiser) have no JSON form and are left out.
    """
    return {
        k: v
        for k, v in settings.items()
        if isinstance(v, int | float | str | bool) or v is None
    }


def trial_fields(
    episodes: Sequence[Any], trials: int, length: int, wall: float
) -> dict[str, Any]:
    """The row fields every MuJoCo reproduction reports of its host episodes.

    ``trials``, ``episode_length``, ``ms_per_step_median`` (over every step of every
    episode) and ``wall_s``.
    """
    return {
        "trials": int(trials),
        "episode_length": int(length),
        "ms_per_step_median": float(
            np.median(np.concatenate([ep.ms_per_step for ep in episodes]))
        ),
        "wall_s": float(wall),
    }


def trial_progress(label: str, trials: int, length: int) -> Callable[[int, int], None]:
    """A ``step_fn(trial, step)`` that counts and logs each finished trial."""

    def step_fn(trial: int, step: int) -> None:
        if step == length:
            progress.advance()
            progress.log(f"{label}: trial {trial + 1}/{trials} done")

    return step_fn


class TrialCache:
    """Finished closed-loop trials of one row, kept so that a rerun resumes the row.

    ``folder/manifest.json`` describes the run (the row, its planner and settings,
    the task, seed, trial count, episode length and the code's version);
    ``folder/trial_NNN.npz`` holds trial ``NNN``'s :class:`vimpc.control.Episode`,
    each written atomically once the trial has finished. A run with the same
    manifest loads the trials found there instead of running them again; a run with
    another manifest removes them and starts afresh.

    Args:
        folder: the row's folder (e.g. ``<out>/trials/<label>``).
        manifest: JSON-safe description of the run.
    """

    def __init__(self, folder: pathlib.Path | str, manifest: Mapping[str, Any]):
        self.folder = pathlib.Path(folder)
        self.manifest = json.loads(io.dumps(dict(manifest)))

    def _trial_path(self, trial: int) -> pathlib.Path:
        return self.folder / f"trial_{trial:03d}.npz"

    def prepare(self) -> None:
        """Keep the trials of a run with this manifest; remove any others."""
        path = self.folder / "manifest.json"
        if path.exists():
            try:
                stored = json.loads(path.read_text())
            except ValueError:
                stored = None
            if stored == self.manifest:
                return
            progress.log(f"trials in {self.folder}: other settings, not reused")
            for old in self.folder.glob("trial_*.npz"):
                old.unlink()
        self.folder.mkdir(parents=True, exist_ok=True)
        io.write_json(path, self.manifest)

    def load(self, trial: int) -> Episode | None:
        """Trial ``trial``'s Episode, or None where it is not there or unreadable."""
        path = self._trial_path(trial)
        if not path.exists():
            return None
        try:
            with np.load(path) as data:
                return Episode(
                    states=data["states"],
                    actions=data["actions"],
                    rewards=data["rewards"],
                    ms_per_step=data["ms_per_step"],
                    terminated=bool(data["terminated"]),
                    num_finite=data["num_finite"] if "num_finite" in data else None,
                )
        except (OSError, ValueError, KeyError) as err:
            progress.log(f"{path} not reused ({type(err).__name__}: {err})")
            return None

    def save(self, trial: int, episode: Episode) -> None:
        """Write trial ``trial``'s Episode (atomically)."""
        arrays = {
            "states": episode.states,
            "actions": episode.actions,
            "rewards": episode.rewards,
            "ms_per_step": episode.ms_per_step,
            "terminated": np.asarray(bool(episode.terminated)),
        }
        if episode.num_finite is not None:
            arrays["num_finite"] = episode.num_finite
        io.write_npz(self._trial_path(trial), arrays)


def row_cache(
    out_dir: pathlib.Path | str, reproduction: str, label: str, **run: Any
) -> TrialCache:
    """The :class:`TrialCache` of one row, in ``<out_dir>/trials/<label>``.

    Its manifest is ``run`` (JSON-safe: the planner, its settings, the task, seed,
    trial count and episode length) with the reproduction, the row, the running
    code's :func:`~vimpc.experiments.provenance.code_version` (the version and a
    hash of the package's source) and the installed MuJoCo's version, so that trials
    are reused only by the same code and simulator.
    """
    manifest = {
        "reproduction": reproduction,
        "row": label,
        **run,
        "code_version": code_version(),
        "mujoco_version": distribution_version("mujoco"),
    }
    return TrialCache(pathlib.Path(out_dir) / "trials" / label, manifest)
