"""Configuration of the MBRL loop (PETS / PaETS), with ``key=value`` overrides.

Okada & Taniguchi 2019 (https://arxiv.org/abs/1907.04202), table 4: a nested frozen
dataclass (loop settings, the model, the training, planner and task overrides) that a
result directory stores as JSON; ``--set key=value`` edits it (``rollouts_per_sample=5``,
``train.max_epochs=20``, ``planner.num_samples=100``, ``task.episode_length=100``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping
from typing import Any

from vimpc.describe import dataclass_settings
from vimpc.io import as_tuples, parse_value
from vimpc.models.ensemble import MATMUL_DTYPES
from vimpc.models.train import TrainConfig
from vimpc.settings import SettingError, check_item, item_error, split_item

#: Keys renamed since run directories were first written: old name -> new name.
RENAMED_KEYS = {"num_particles": "rollouts_per_sample"}

#: Keys added since run directories were first written, with the value every run
#: had before them.
ADDED_KEYS = {"matmul_dtype": "float32"}


def upgrade_keys(data: Mapping[str, Any]) -> dict[str, Any]:
    """A stored LoopConfig dict with its renamed keys under their current names.

    Old run directories (``config.json``, ``result.json``, checkpoints) keep the
    names they were written with, so that they still resume and match. Keys added
    since are :func:`with_added_keys`'s.

    Args:
        data: a dict from :meth:`LoopConfig.to_dict`, old or new.

    Returns:
        A copy with every key of :data:`RENAMED_KEYS` renamed (a new key that is
        already there wins).
    """
    out = dict(data)
    for old, new in RENAMED_KEYS.items():
        if old in out:
            value = out.pop(old)
            out.setdefault(new, value)
    return out


def with_added_keys(stored: Mapping[str, Any], current: Mapping[str, Any]) -> dict:
    """``stored`` with each key of :data:`ADDED_KEYS` that ``current`` has and it lacks.

    A run written before such a key existed had its value of :data:`ADDED_KEYS`;
    configs without the key (a SAC or SMCP run's) are left as they are.
    """
    out = dict(stored)
    for key, value in ADDED_KEYS.items():
        if key in current and key not in out:
            out[key] = value
    return out


@dataclasses.dataclass(frozen=True)
class LoopConfig:
    """Settings of one MBRL run.

    Attributes:
        task: a key of ``vimpc.tasks.TASKS``.
        planner: a key of ``vimpc.planners.PLANNERS``.
        episodes: MPC episodes after the random ones.
        random_episodes: initial episodes of uniformly random actions.
        rollouts_per_sample: P, trajectory samples per sequence.
        num_members: E, ensemble members.
        hidden: hidden widths of every member.
        propagation: ``"ts1"``, ``"tsinf"`` or ``"expectation"``.
        matmul_dtype: ``"float32"`` or ``"bfloat16"`` for the ensemble's matmuls
            while planning (training stays float32; docs/speed.md).
        train: model training settings.
        planner_overrides: ``((name, value), ...)`` planner factory settings.
        task_overrides: ``((name, value), ...)`` task dataclass fields.
    """

    task: str = "cartpole_swingup"
    planner: str = "pets"
    episodes: int = 10
    random_episodes: int = 1
    rollouts_per_sample: int = 20
    num_members: int = 5
    hidden: tuple[int, ...] = (200, 200, 200, 200)
    propagation: str = "ts1"
    matmul_dtype: str = "float32"
    train: TrainConfig = TrainConfig()
    planner_overrides: tuple[tuple[str, Any], ...] = ()
    task_overrides: tuple[tuple[str, Any], ...] = ()

    def __post_init__(self):
        if self.episodes < 0:
            raise ValueError(f"episodes must be >= 0, got {self.episodes}")
        if self.random_episodes < 1:
            raise ValueError(
                f"random_episodes must be >= 1, got {self.random_episodes}"
            )
        if self.rollouts_per_sample < 1:
            raise ValueError(
                f"rollouts_per_sample must be >= 1, got {self.rollouts_per_sample}"
            )
        if self.matmul_dtype not in MATMUL_DTYPES:
            raise ValueError(
                f"matmul_dtype must be one of {MATMUL_DTYPES}, got {self.matmul_dtype!r}"
            )

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (tuples become lists)."""
        out = dataclasses.asdict(self)
        out["planner_overrides"] = dict(self.planner_overrides)
        out["task_overrides"] = dict(self.task_overrides)
        return _jsonable(out)

    @staticmethod
    def from_dict(data: Mapping[str, Any]) -> LoopConfig:
        """Inverse of :meth:`to_dict`; old key names are read too (:func:`upgrade_keys`)."""
        data = upgrade_keys(data)  # an added key missing here takes its default
        train = TrainConfig(
            **{
                k: tuple(v) if isinstance(v, list) else v
                for k, v in dict(data.pop("train", {})).items()
            }
        )
        return LoopConfig(
            train=train,
            hidden=tuple(data.pop("hidden", (200, 200, 200, 200))),
            planner_overrides=_pairs(data.pop("planner_overrides", {})),
            task_overrides=_pairs(data.pop("task_overrides", {})),
            **data,
        )


def _pairs(mapping: Mapping[str, Any]) -> tuple[tuple[str, Any], ...]:
    # Lists (from JSON) become tuples at every depth, as parse_assignment reads them.
    return tuple(sorted((k, as_tuples(v)) for k, v in mapping.items()))


def _jsonable(value):
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    return value


def apply_overrides(config: LoopConfig, settings: Iterable[str]) -> LoopConfig:
    """Apply ``key=value`` strings to a config.

    Args:
        config: the base config.
        settings: strings like ``rollouts_per_sample=5``, ``train.max_epochs=20``,
            ``planner.num_samples=100`` or ``task.episode_length=100``.

    Returns:
        The new config.

    Raises:
        ValueError: a malformed setting, an unknown or renamed key, or a loop or
            train value of the wrong type (the one-line message names the key and
            the value); planner and task values are checked where the planner and
            the task are known (``vimpc train``, :func:`vimpc.rl.loop.setup`).
    """
    loop_types = {
        row["name"]: row["type"]
        for row in dataclass_settings(LoopConfig)
        if row["name"] not in ("train", "planner_overrides", "task_overrides")
    }
    train_types = {row["name"]: row["type"] for row in dataclass_settings(TrainConfig)}
    updates: dict[str, Any] = {}
    train_updates: dict[str, Any] = {}
    planner = dict(config.planner_overrides)
    task = dict(config.task_overrides)
    for setting in settings:
        name, text = split_item(setting)
        value = parse_value(text)
        if name.startswith("planner."):
            planner[name[len("planner.") :]] = value
        elif name.startswith("task."):
            task[name[len("task.") :]] = value
        elif name.startswith("train."):
            field = name[len("train.") :]
            if field not in train_types:
                raise SettingError(
                    f"unknown setting {name!r}; train settings: "
                    f"{', '.join(sorted(train_types))}"
                )
            if field == "weight_decay" and not isinstance(value, tuple):
                value = (value,)
            train_updates[field] = check_item(name, text, value, train_types[field])
        elif name in loop_types:
            if name == "hidden" and not isinstance(value, tuple):
                value = (value,)
            updates[name] = check_item(name, text, value, loop_types[name])
        elif name in RENAMED_KEYS:
            raise item_error(
                name, text, f"this setting is now called {RENAMED_KEYS[name]!r}"
            )
        else:
            raise SettingError(
                f"unknown setting {name!r}; valid: "
                f"{', '.join(sorted(loop_types))}, train.<field>, planner.<field>, "
                "task.<field>"
            )
    return dataclasses.replace(
        config,
        **updates,
        train=dataclasses.replace(config.train, **train_updates),
        planner_overrides=_pairs(planner),
        task_overrides=_pairs(task),
    )
