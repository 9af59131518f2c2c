"""Atomic checkpoints of the MBRL loop: model, optimiser, buffer, key, metrics.

A checkpoint is one pickle of NumPy arrays and plain Python values (no code objects),
written atomically (:func:`vimpc.io.atomic_write_bytes`: a temporary file in the same
directory, flushed and fsynced, then moved into place with ``os.replace``), so that a
run killed at any moment leaves either the previous checkpoint or the new one, never
half of one. Pytrees (model, optimiser
state) are stored as their leaves and rebuilt on a template built from the config,
which must match the stored one.
"""

from __future__ import annotations

import pickle
from pathlib import Path
from typing import Any

import jax
import numpy as np

from vimpc.io import atomic_write_bytes, json_safe
from vimpc.rl.config import upgrade_keys

CHECKPOINT = "checkpoint.pkl"
FORMAT_VERSION = 1
#: Config fields that may change between a run and its resumption.
RESUMABLE_FIELDS = ("episodes",)


def _leaves(tree: Any) -> list[np.ndarray]:
    out = []
    for leaf in jax.tree.leaves(tree):
        if jax.dtypes.issubdtype(getattr(leaf, "dtype", None), jax.dtypes.prng_key):
            leaf = jax.random.key_data(leaf)
        out.append(np.asarray(leaf))
    return out


def save(path: Path, payload: dict[str, Any]) -> None:
    """Save a checkpoint.

    Args:
        path: the directory (the file is ``path / CHECKPOINT``).
        payload: ``config`` (dict), ``episode`` (int), ``key`` (typed key), ``model``
            and ``opt_state`` (pytrees), ``buffer`` (dict of arrays), ``metrics``
            (list of dicts).
    """
    record = {
        "version": FORMAT_VERSION,
        "config": payload["config"],
        "episode": int(payload["episode"]),
        "key": np.asarray(jax.random.key_data(payload["key"])),
        "model": _leaves(payload["model"]),
        "opt_state": _leaves(payload["opt_state"]),
        "buffer": {k: np.asarray(v) for k, v in payload["buffer"].items()},
        "metrics": payload["metrics"],
    }
    atomic_write_bytes(Path(path) / CHECKPOINT, pickle.dumps(record, protocol=4))


def config_differences(stored: dict[str, Any], current: dict[str, Any]) -> list[str]:
    """Names of config fields (dotted) whose values differ, ignoring resumable ones."""
    stored, current = json_safe(stored), json_safe(current)
    diffs = []
    for name in sorted(set(stored) | set(current)):
        if name in RESUMABLE_FIELDS:
            continue
        a, b = stored.get(name), current.get(name)
        if isinstance(a, dict) and isinstance(b, dict):
            diffs += [f"{name}.{d}" for d in config_differences(a, b)]
        elif a != b:
            diffs.append(f"{name} ({a!r} in the checkpoint, {b!r} now)")
    return diffs


def load(path: Path, config: dict[str, Any], model_template: Any, opt_template: Any):
    """Load a checkpoint written by :func:`save` with the same configuration.

    Args:
        path: the run directory.
        config: the current config dict; it must equal the stored one (except
            ``RESUMABLE_FIELDS``).
        model_template: a model of the right structure (its leaves are replaced).
        opt_template: an optimiser state of the right structure.

    Returns:
        ``(episode, key, model, opt_state, buffer, metrics)``.

    Raises:
        ValueError: no checkpoint, another format, or another configuration.
    """
    file = Path(path) / CHECKPOINT
    if not file.is_file():
        raise ValueError(
            f"no checkpoint to resume in {str(path)!r} (missing {CHECKPOINT})"
        )
    with open(file, "rb") as handle:
        record = pickle.load(handle)
    if not isinstance(record, dict) or record.get("version") != FORMAT_VERSION:
        raise ValueError(
            f"{str(file)!r} is not a vimpc checkpoint of version {FORMAT_VERSION}"
        )
    diffs = config_differences(upgrade_keys(record["config"]), config)
    if diffs:
        raise ValueError(
            f"checkpoint in {str(path)!r} is from a different configuration: "
            + "; ".join(diffs)
        )

    def rebuild(template, leaves, what):
        treedef = jax.tree.structure(template)
        old = jax.tree.leaves(template)
        if len(old) != len(leaves) or any(
            np.shape(a) != np.shape(b) for a, b in zip(old, leaves, strict=True)
        ):
            raise ValueError(
                f"checkpoint {what} does not match the configuration's structure"
            )
        return jax.tree.unflatten(treedef, [jax.numpy.asarray(x) for x in leaves])

    model = rebuild(model_template, record["model"], "model")
    opt_state = rebuild(opt_template, record["opt_state"], "optimiser state")
    key = jax.random.wrap_key_data(record["key"])
    return record["episode"], key, model, opt_state, record["buffer"], record["metrics"]
