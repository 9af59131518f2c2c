"""Atomic checkpoints of the MBRL loop: model, optimiser, buffer, key, metrics.

A checkpoint is two files in the run directory, neither of which can run code when
it is read:

- the data, ``checkpoint-<digest>.npz``: a NumPy ``.npz`` of plain arrays (the
  leaves of the model and optimiser pytrees, the replay buffer, the key data, and the
  config and metrics as UTF-8 JSON bytes), read with ``allow_pickle=False``;
- the manifest, ``checkpoint.json``: the format name and version, the data file's
  name, size and SHA-256, and the episode count.

:func:`save` writes the data under a new name (its digest), then the manifest, each
atomically (:func:`vimpc.io.atomic_write_bytes`: a temporary file, fsync,
``os.replace``), and only then removes the previous data file. The manifest is the
commit point, so a run killed at any moment leaves a manifest that names a complete
data file of the previous checkpoint or of the new one; at worst an unreferenced
data file stays behind until the next save removes it.

:func:`load` checks the manifest, the checksum and every array's name, shape and
dtype against templates built from the config, and refuses anything else with a
one-line :class:`ValueError` naming the file; it never writes. Pytrees are rebuilt
on those templates. Checkpoints of format 1 (``checkpoint.pkl``, a pickle) are
refused without being read, since loading a pickle can execute arbitrary code.
"""

from __future__ import annotations

import hashlib
import io
import json
import re
import zipfile
from pathlib import Path
from typing import Any

import jax
import numpy as np

from vimpc.io import atomic_write_bytes, json_safe, write_json
from vimpc.rl.config import upgrade_keys, with_added_keys

#: The manifest, the file that makes a directory hold a checkpoint.
CHECKPOINT = "checkpoint.json"
#: The pickle of format 1, refused (never unpickled).
LEGACY_CHECKPOINT = "checkpoint.pkl"
FORMAT = "vimpc-checkpoint"
FORMAT_VERSION = 2
#: Config fields that may change between a run and its resumption.
RESUMABLE_FIELDS = ("episodes",)
_DATA_NAME = re.compile(r"checkpoint-[0-9a-f]{16}\.npz")
_DATA_GLOB = "checkpoint-*.npz"
#: A manifest is a few hundred bytes; anything far larger is not one.
_MAX_MANIFEST_BYTES = 1 << 16


def _leaves(tree: Any) -> list[np.ndarray]:
    out = []
    for leaf in jax.tree.leaves(tree):
        if jax.dtypes.issubdtype(getattr(leaf, "dtype", None), jax.dtypes.prng_key):
            leaf = jax.random.key_data(leaf)
        out.append(np.asarray(leaf))
    return out


def _json_bytes(value: Any) -> np.ndarray:
    # Metrics may hold NaN (holdout_mse without a hold-out split): Python's JSON
    # writes and reads it back as NaN, so the rows round-trip exactly. This text
    # lives inside the data file and is never shown as a result.
    def plain(obj):
        if isinstance(obj, np.generic):
            return obj.item()
        raise TypeError(f"not JSON serialisable: {type(obj).__name__}")

    text = json.dumps(value, default=plain, allow_nan=True)
    return np.frombuffer(text.encode("utf-8"), np.uint8)


def data_files(path: str | Path) -> list[Path]:
    """The checkpoint data files in a run directory (normally one)."""
    return sorted(Path(path).glob(_DATA_GLOB))


def exists(path: str | Path) -> bool:
    """Whether ``path`` holds a checkpoint (of the current format or format 1)."""
    path = Path(path)
    return (path / CHECKPOINT).exists() or (path / LEGACY_CHECKPOINT).exists()


def remove(path: str | Path) -> None:
    """Delete the checkpoint in ``path`` (manifest first, then its data files)."""
    path = Path(path)
    # Without the manifest the data files are never read, so a kill during the
    # removal leaves no checkpoint rather than a broken one.
    (path / CHECKPOINT).unlink(missing_ok=True)
    (path / LEGACY_CHECKPOINT).unlink(missing_ok=True)
    for file in data_files(path):
        file.unlink(missing_ok=True)


def save(path: str | Path, payload: dict[str, Any]) -> Path:
    """Save a checkpoint (data file, then manifest, then the old data removed).

    Args:
        path: the run directory.
        payload: ``config`` (dict), ``episode`` (int), ``key`` (typed key), ``model``
            and ``opt_state`` (pytrees of arrays), ``buffer`` (dict of arrays),
            ``metrics`` (list of dicts of numbers, strings and booleans).

    Returns:
        The data file's path.
    """
    path = Path(path)
    arrays = {
        "episode": np.asarray(int(payload["episode"]), np.int64),
        "key": np.asarray(jax.random.key_data(payload["key"])),
        "config": _json_bytes(json_safe(payload["config"])),
        "metrics": _json_bytes(payload["metrics"]),
    }
    for group in ("model", "opt_state"):
        for i, leaf in enumerate(_leaves(payload[group])):
            arrays[f"{group}/{i:05d}"] = leaf
    for name, value in payload["buffer"].items():
        arrays[f"buffer/{name}"] = np.asarray(value)
    handle = io.BytesIO()
    np.savez(handle, **arrays)
    data = handle.getvalue()
    digest = hashlib.sha256(data).hexdigest()
    data_file = path / f"checkpoint-{digest[:16]}.npz"
    atomic_write_bytes(data_file, data)
    write_json(
        path / CHECKPOINT,
        {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "data": data_file.name,
            "bytes": len(data),
            "sha256": digest,
            "episode": int(payload["episode"]),
        },
    )
    for old in data_files(path):
        if old.name != data_file.name:
            old.unlink(missing_ok=True)
    return data_file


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


def _read_manifest(path: Path) -> tuple[Path, dict[str, Any]]:
    file = path / CHECKPOINT
    if not file.is_file():
        if (path / LEGACY_CHECKPOINT).exists():
            raise ValueError(
                f"{str(path / LEGACY_CHECKPOINT)!r} is a checkpoint of format 1 (a "
                "pickle), which is no longer loaded because reading a pickle can run "
                "code; start a new run, or convert a file you trust (docs/mbrl.md)"
            )
        raise ValueError(
            f"no checkpoint to resume in {str(path)!r} (missing {CHECKPOINT})"
        )
    where = repr(str(file))
    try:
        with open(file, "rb") as handle:
            raw = handle.read(_MAX_MANIFEST_BYTES + 1)
    except OSError as err:
        raise ValueError(f"cannot read {where}: {err.strerror}") from None
    try:
        if len(raw) > _MAX_MANIFEST_BYTES:
            raise ValueError
        manifest = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError):
        raise ValueError(
            f"{where} is not a vimpc checkpoint manifest (not JSON)"
        ) from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise ValueError(f"{where} is not a vimpc checkpoint manifest")
    if manifest.get("version") != FORMAT_VERSION:
        raise ValueError(
            f"{where} is a checkpoint of format version "
            f"{manifest.get('version')!r}; this vimpc reads version {FORMAT_VERSION}"
        )
    name, digest = manifest.get("data"), manifest.get("sha256")
    # The data name is matched exactly, so a manifest cannot point outside the run
    # directory.
    if (
        not isinstance(name, str)
        or not _DATA_NAME.fullmatch(name)
        or not isinstance(digest, str)
        or not re.fullmatch(r"[0-9a-f]{64}", digest)
        or not isinstance(manifest.get("bytes"), int)
        or not isinstance(manifest.get("episode"), int)
    ):
        raise ValueError(f"{where} is a damaged checkpoint manifest (bad fields)")
    return file, manifest


def _read_data(path: Path, manifest_file: Path, manifest: dict[str, Any]):
    file = path / manifest["data"]
    where = repr(str(file))
    if not file.is_file():
        raise ValueError(
            f"{where}, named by {str(manifest_file)!r}, is missing: the checkpoint "
            "is incomplete"
        )
    try:
        data = file.read_bytes()
    except OSError as err:
        raise ValueError(f"cannot read {where}: {err.strerror}") from None
    digest = hashlib.sha256(data).hexdigest()
    if len(data) != manifest["bytes"] or digest != manifest["sha256"]:
        raise ValueError(
            f"{where} does not match its manifest {str(manifest_file)!r} (sha256 "
            f"{digest[:16]}..., {len(data)} bytes; expected "
            f"{manifest['sha256'][:16]}..., {manifest['bytes']} bytes): it is damaged"
        )
    # The bytes just checked are parsed, not the file again.
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as archive:
            arrays = {name: archive[name] for name in archive.files}
        record = {
            "episode": int(arrays.pop("episode")),
            "key": arrays.pop("key"),
            "config": json.loads(arrays.pop("config").tobytes().decode("utf-8")),
            "metrics": json.loads(arrays.pop("metrics").tobytes().decode("utf-8")),
        }
    except (
        OSError,
        EOFError,
        KeyError,
        TypeError,
        ValueError,
        UnicodeDecodeError,
        RecursionError,
        zipfile.BadZipFile,
    ):
        raise ValueError(
            f"{where} is not a vimpc checkpoint data file (unreadable)"
        ) from None
    groups: dict[str, dict[str, np.ndarray]] = {
        "model": {},
        "opt_state": {},
        "buffer": {},
    }
    for name, value in arrays.items():
        group, _, rest = name.partition("/")
        if group not in groups or not rest:
            raise ValueError(f"{where} holds an unexpected array {name!r}")
        groups[group][rest] = value
    record["model"] = [groups["model"][k] for k in sorted(groups["model"])]
    record["opt_state"] = [groups["opt_state"][k] for k in sorted(groups["opt_state"])]
    record["buffer"] = groups["buffer"]
    if (
        record["episode"] != manifest["episode"]
        or not isinstance(record["config"], dict)
        or not isinstance(record["metrics"], list)
        or not all(isinstance(row, dict) for row in record["metrics"])
    ):
        raise ValueError(f"{where} does not hold a consistent checkpoint")
    return file, record


def verify(path: str | Path) -> int:
    """Check a run's checkpoint (manifest, checksum, data) without building a model.

    ``vimpc train --resume`` calls it before any work, so that a damaged file is
    refused before the run starts; :func:`load` checks the same and the structure.

    Args:
        path: the run directory.

    Returns:
        The number of completed episodes it holds.

    Raises:
        ValueError: no checkpoint, format 1, or a damaged or foreign file (one line
            naming the file).
    """
    path = Path(path)
    manifest_file, manifest = _read_manifest(path)
    _, record = _read_data(path, manifest_file, manifest)
    return record["episode"]


def _check_like(where: str, what: str, template: Any, value: np.ndarray) -> None:
    if np.shape(template) != value.shape or np.dtype(template.dtype) != value.dtype:
        raise ValueError(
            f"{where}: {what} has shape {value.shape} and dtype {value.dtype}, the "
            f"configuration's has {np.shape(template)} and {np.dtype(template.dtype)}"
        )



def check_folder(path: str | Path, *, resume: bool) -> None:
    """Check a run folder before any work: a sound checkpoint to resume, or none.

    A resume needs a sound checkpoint there; a new run needs none.

    Raises:
        ValueError: a damaged checkpoint (on resume) or an existing run (without
            resume), in one line naming the folder.
    """
    if resume:
        verify(path)
    elif exists(path):
        raise ValueError(
            f"{str(path)!r} already holds a run; use --resume {path} or another --out"
        )


def resume_hint(path: str | Path) -> str:
    """What an interrupted ``vimpc train`` says of its run folder."""
    import shlex

    if exists(path):
        return (
            "the completed episodes are kept: continue with "
            f"'vimpc train --resume {shlex.quote(str(path))}'"
        )
    return "no episode was completed"

def load(
    path: str | Path,
    config: dict[str, Any],
    model_template: Any,
    opt_template: Any,
    buffer_template: dict[str, np.ndarray] | None = None,
):
    """Load a checkpoint written by :func:`save` with the same configuration.

    Nothing is written: a refused checkpoint is left as it was.

    Args:
        path: the run directory.
        config: the current config dict; it must equal the stored one (except
            ``RESUMABLE_FIELDS``).
        model_template: a model of the right structure (its leaves are replaced).
        opt_template: an optimiser state of the right structure.
        buffer_template: ``{name: array}`` of the buffer's fields; the stored ones
            must have the same names, dtypes and trailing shapes (None: any arrays).

    Returns:
        ``(episode, key, model, opt_state, buffer, metrics)``.

    Raises:
        ValueError: no checkpoint, format 1, a damaged or foreign file, another
            configuration or another structure (one line naming the file).
    """
    path = Path(path)
    manifest_file, manifest = _read_manifest(path)
    file, record = _read_data(path, manifest_file, manifest)
    where = repr(str(file))
    diffs = config_differences(
        with_added_keys(upgrade_keys(record["config"]), config), config
    )
    if diffs:
        raise ValueError(
            f"checkpoint in {str(path)!r} is from a different configuration: "
            + "; ".join(diffs)
        )

    def rebuild(template, leaves, what):
        old = jax.tree.leaves(template)
        if len(old) != len(leaves):
            raise ValueError(
                f"{where}: the {what} has {len(leaves)} arrays, the configuration's "
                f"has {len(old)}"
            )
        new = []
        for i, (a, b) in enumerate(zip(old, leaves, strict=True)):
            is_key = jax.dtypes.issubdtype(
                getattr(a, "dtype", None), jax.dtypes.prng_key
            )
            _check_like(where, f"{what} array {i}", _leaves(a)[0], b)
            new.append(jax.random.wrap_key_data(b) if is_key else jax.numpy.asarray(b))
        return jax.tree.unflatten(jax.tree.structure(template), new)

    model = rebuild(model_template, record["model"], "model")
    opt_state = rebuild(opt_template, record["opt_state"], "optimiser state")
    _check_like(where, "the key", jax.random.key_data(jax.random.key(0)), record["key"])
    buffer = record["buffer"]
    if buffer_template is not None:
        if set(buffer) != set(buffer_template):
            raise ValueError(
                f"{where}: the buffer has fields {sorted(buffer)}, expected "
                f"{sorted(buffer_template)}"
            )
        sizes = {value.shape[:1] for value in buffer.values()}
        for name, template in buffer_template.items():
            value = buffer[name]
            if (
                value.ndim != np.ndim(template)
                or value.shape[1:] != np.shape(template)[1:]
                or value.dtype != np.dtype(template.dtype)
                or len(sizes) != 1
            ):
                raise ValueError(
                    f"{where}: the buffer's {name!r} has shape {value.shape} and "
                    f"dtype {value.dtype}, which the configuration does not fit"
                )
    key = jax.random.wrap_key_data(record["key"])
    return record["episode"], key, model, opt_state, buffer, record["metrics"]
