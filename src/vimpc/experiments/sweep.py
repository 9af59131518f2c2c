"""``vimpc sweep CONFIG.yaml``: grids of ``run``, ``train`` and ``reproduce`` jobs on Ray.

A sweep is a YAML file (docs/sweep.md) that names one command and the values of its
options and ``--set`` settings: ``fixed`` ones, a ``grid`` whose cross product gives
the trials, and ``random`` draws crossed with the grid. :func:`load_config` reads
and checks it, :func:`expand` lists its trials (each one command line of
``vimpc``), :func:`check_trials` checks every trial's arguments as the command
itself would, before any work, and :func:`run_sweep` runs the trials as Ray core
tasks (a local Ray by default, a cluster with ``address``), each task running its
trial as a ``vimpc`` process (:mod:`vimpc.experiments._sweep_child`). The results
go to one SQLite table (:mod:`vimpc.experiments.sweep_results`), written by the
driver alone as each trial ends, so an interrupted sweep resumes without redoing a
finished trial. A failed trial is run again up to ``retries`` times; a worker that
dies takes its trial's process with it, and the trial is retried.
"""

from __future__ import annotations

import copy
import hashlib
import importlib.util
import itertools
import json
import math
import os
import socket
import subprocess
import sys
import time
import warnings
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

#: The commands a trial may run.
COMMANDS = ("run", "train", "reproduce")
#: The options of each command that a sweep may give (it sets --out, --json, --quiet).
OPTIONS: dict[str, tuple[str, ...]] = {
    "run": ("task", "env", "planner", "episodes", "seed", "format"),
    "train": ("task", "env", "planner", "episodes", "seed"),
    "reproduce": ("name", "quick", "seed"),
}
#: The top-level keys of a sweep file.
TOP_KEYS = (
    "name",
    "command",
    "fixed",
    "grid",
    "random",
    "resources",
    "retries",
    "timeout_s",
    "summary",
)
RANDOM_KEYS = ("samples", "seed", "params")
RESOURCE_KEYS = ("cpus", "gpus")
SUMMARY_KEYS = ("metrics", "tail", "curve", "compare")
#: Distributions of random search: ``{choice: [..]}``, ``{uniform: [lo, hi]}``,
#: ``{loguniform: [lo, hi]}``, ``{randint: [lo, hi]}`` (``hi`` excluded).
DISTRIBUTIONS = ("choice", "uniform", "loguniform", "randint")
#: The metrics summarised when the file names none.
DEFAULT_METRICS: dict[str, tuple[str, ...]] = {
    "run": ("success_rate", "mean_cost"),
    "train": ("final_return", "returns_tail"),
    "reproduce": (),
}
DEFAULT_RETRIES = 2
DEFAULT_TAIL = 10
#: What to install where Ray or the YAML reader is missing.
INSTALL_HINT = "vimpc sweep needs Ray and PyYAML: pip install 'vimpc[sweep]'"


class ConfigError(ValueError):
    """A bad sweep file or option: one line, exit status 2."""


@dataclass(frozen=True)
class Compare:
    """One Welch test of the summary: trials matching ``a`` against those matching ``b``.

    Attributes:
        a: parameter name -> value of the first group.
        b: the same of the second group.
    """

    a: dict[str, Any]
    b: dict[str, Any]


@dataclass(frozen=True)
class SweepConfig:
    """A checked sweep file.

    Attributes:
        name: the sweep's name (its results folder under ``runs/sweeps/``).
        command: ``run``, ``train`` or ``reproduce``.
        fixed: option or ``set.KEY`` -> the value of every trial.
        grid: option or ``set.KEY`` -> its values, over all of ``grids``.
        grids: the grids whose cross products, joined, give the trials.
        random_samples: random draws (0: none).
        random_seed: the seed of the draws.
        random_params: ``set.KEY`` or option -> ``(distribution, arguments)``.
        cpus: CPUs each trial declares to Ray.
        gpus: GPUs each trial declares to Ray.
        retries: runs of a failed trial after its first.
        timeout_s: a trial's time limit (None: none).
        metrics: the metrics of the summary.
        tail: values averaged by a curve's ``_tail`` metric.
        curve: the curve drawn with bands (None: none).
        compare: the Welch tests of the summary.
        path: the file it was read from.
    """

    name: str
    command: str
    fixed: dict[str, Any]
    grid: dict[str, list[Any]]
    grids: tuple[dict[str, list[Any]], ...] = ()
    random_samples: int = 0
    random_seed: int = 0
    random_params: dict[str, tuple[str, Any]] = field(default_factory=dict)
    cpus: float = 1.0
    gpus: float = 0.0
    retries: int = DEFAULT_RETRIES
    timeout_s: float | None = None
    metrics: tuple[str, ...] = ()
    tail: int = DEFAULT_TAIL
    curve: str | None = None
    compare: tuple[Compare, ...] = ()
    path: str = ""


@dataclass(frozen=True)
class Trial:
    """One job of a sweep.

    Attributes:
        index: its place in the grid (0-based).
        params: the grid and random values that make it (``set.KEY`` for settings).
        options: every option and setting (fixed and params), by name.
        argv: the ``vimpc`` arguments, without ``--out``, ``--json``, ``--quiet``.
        trial_id: a hash of the command line (stable across runs of the file).
    """

    index: int
    params: dict[str, Any]
    options: dict[str, Any]
    argv: tuple[str, ...]
    trial_id: str

    @property
    def seed(self) -> int | None:
        """The trial's ``--seed`` (None: the command's default)."""
        seed = self.options.get("seed")
        return seed if isinstance(seed, int) else None

    @property
    def label(self) -> str:
        """``key=value`` of its params, comma-separated."""
        return ", ".join(f"{k}={format_value(v)}" for k, v in self.params.items())


def extras_missing() -> bool:
    """Whether Ray or PyYAML is missing (``pip install 'vimpc[sweep]'``)."""
    return any(importlib.util.find_spec(name) is None for name in ("ray", "yaml"))


def format_value(value: Any) -> str:
    """A parameter value as it is written on a command line and in the tables."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "none"
    if isinstance(value, list | tuple):
        return "(" + ", ".join(format_value(v) for v in value) + ("," if len(value) == 1 else "") + ")"
    return str(value)


def _where(path: str, key: str) -> str:
    return f"{path}: {key}"


def read_yaml(path: str | os.PathLike) -> dict[str, Any]:
    """The mapping of a sweep file.

    Raises:
        ConfigError: the file cannot be read, is not YAML, or is not a mapping.
    """
    import yaml

    text_path = str(path)
    try:
        text = Path(path).read_text()
    except OSError as err:
        raise ConfigError(
            f"{text_path}: cannot read the sweep file ({err.strerror or err})"
        ) from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        problem = getattr(err, "problem", None) or str(err)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ConfigError(f"{text_path}: malformed YAML{where}: {problem}") from None
    if not isinstance(data, dict):
        kind = "an empty file" if data is None else type(data).__name__
        raise ConfigError(
            f"{text_path}: a sweep file is a mapping (name, command, grid, ...), got {kind}"
        )
    return data


def _unknown(path: str, where: str, keys: Sequence[Any], valid: Sequence[str]) -> None:
    for key in keys:
        if key not in valid:
            raise ConfigError(
                f"{path}: unknown key {key!r} in {where}; valid: {', '.join(valid)}"
            )


def _flatten(path: str, where: str, mapping: Any, command: str) -> dict[str, Any]:
    """``{option or set.KEY: value}`` of a ``fixed``/``grid``/``random.params`` mapping."""
    if mapping is None:
        return {}
    if not isinstance(mapping, dict):
        raise ConfigError(f"{path}: {where} must be a mapping, got {type(mapping).__name__}")
    out: dict[str, Any] = {}
    valid = OPTIONS[command]
    for key, value in mapping.items():
        if not isinstance(key, str):
            raise ConfigError(f"{path}: {where}: keys are names, got {key!r}")
        if key == "set":
            if not isinstance(value, dict) or not value:
                raise ConfigError(
                    f"{path}: {where}.set must be a mapping of settings (KEY: value)"
                )
            for name, item in value.items():
                out[f"set.{name}"] = item
        elif key.startswith("set.") and len(key) > 4:
            out[key] = value
        elif key in valid:
            out[key] = value
        else:
            raise ConfigError(
                f"{path}: unknown key {key!r} in {where}; the options of "
                f"'{command}' are {', '.join(valid)}, and settings go under 'set'"
            )
    return out


def _grid_values(path: str, key: str, value: Any) -> list[Any]:
    if isinstance(value, dict):
        if set(value) != {"range"}:
            raise ConfigError(
                f"{path}: grid.{key} must be a list of values or {{range: N}}, got "
                f"keys {', '.join(map(str, value))}"
            )
        spec = value["range"]
        bounds = spec if isinstance(spec, list) else [spec]
        if not 1 <= len(bounds) <= 3 or not all(
            isinstance(b, int) and not isinstance(b, bool) for b in bounds
        ):
            raise ConfigError(
                f"{path}: grid.{key}: range takes N, [start, stop] or "
                f"[start, stop, step] (integers), got {spec!r}"
            )
        try:
            values = list(range(*bounds))
        except ValueError as err:
            raise ConfigError(f"{path}: grid.{key}: {err}") from None
    elif isinstance(value, list):
        values = value
    else:
        raise ConfigError(
            f"{path}: grid.{key} must be a list of values (or {{range: N}}), got "
            f"{value!r}"
        )
    if not values:
        raise ConfigError(f"{path}: grid.{key} is empty: the grid has no trial")
    return values


def _number(path: str, where: str, value: Any, *, least: float, integer: bool) -> Any:
    ok = isinstance(value, int | float) and not isinstance(value, bool)
    if integer:
        ok = ok and isinstance(value, int)
    if not ok or not math.isfinite(value) or value < least:
        kind = "an integer" if integer else "a number"
        raise ConfigError(f"{path}: {where} must be {kind} >= {least}, got {value!r}")
    return value


def _distribution(path: str, key: str, spec: Any) -> tuple[str, Any]:
    if not isinstance(spec, dict) or len(spec) != 1:
        raise ConfigError(
            f"{path}: random.params.{key} must be one of {{choice: [...]}}, "
            "{uniform: [lo, hi]}, {loguniform: [lo, hi]}, {randint: [lo, hi]}"
        )
    (kind, args), = spec.items()
    if kind not in DISTRIBUTIONS:
        raise ConfigError(
            f"{path}: random.params.{key}: unknown distribution {kind!r}; valid: "
            f"{', '.join(DISTRIBUTIONS)}"
        )
    if kind == "choice":
        if not isinstance(args, list) or not args:
            raise ConfigError(f"{path}: random.params.{key}: choice needs a non-empty list")
        return kind, args
    numbers = isinstance(args, list) and len(args) == 2 and all(
        isinstance(a, int | float) and not isinstance(a, bool) and math.isfinite(a)
        for a in args
    )
    if not numbers or not args[0] < args[1]:
        raise ConfigError(
            f"{path}: random.params.{key}: {kind} needs [low, high] with low < high, "
            f"got {args!r}"
        )
    if kind == "loguniform" and args[0] <= 0:
        raise ConfigError(f"{path}: random.params.{key}: loguniform needs low > 0")
    if kind == "randint" and not all(isinstance(a, int) for a in args):
        raise ConfigError(f"{path}: random.params.{key}: randint needs integers")
    return kind, args


def _compare(
    path: str, index: int, spec: Any, grid: Mapping[str, list[Any]], random_keys
) -> Compare:
    where = f"summary.compare[{index}]"
    if isinstance(spec, list) and len(spec) == 2:
        a, b = {"planner": spec[0]}, {"planner": spec[1]}
    elif isinstance(spec, dict) and set(spec) == {"a", "b"}:
        a, b = spec["a"], spec["b"]
        if not isinstance(a, dict) or not isinstance(b, dict) or not a or not b:
            raise ConfigError(f"{path}: {where}: a and b must be mappings of values")
        a = _flatten_compare(a)
        b = _flatten_compare(b)
    else:
        raise ConfigError(
            f"{path}: {where} must be a pair of planners [A, B] or {{a: {{..}}, b: {{..}}}}"
        )
    for group in (a, b):
        for key, value in group.items():
            if key == "seed":
                raise ConfigError(f"{path}: {where}: seeds are what a test averages over")
            if key in random_keys:
                continue
            if key not in grid:
                raise ConfigError(
                    f"{path}: {where}: {key!r} is not a grid key; grid keys: "
                    f"{', '.join(grid) or '(none)'}"
                )
            if value not in grid[key]:
                raise ConfigError(
                    f"{path}: {where}: {key}={format_value(value)} is not in the grid "
                    f"({', '.join(format_value(v) for v in grid[key])})"
                )
    if a == b:
        raise ConfigError(f"{path}: {where}: a and b are the same group")
    return Compare(a=a, b=b)


def _flatten_compare(group: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in group.items():
        if key == "set" and isinstance(value, dict):
            out.update({f"set.{k}": v for k, v in value.items()})
        else:
            out[str(key)] = value
    return out


def load_config(path: str | os.PathLike, data: Mapping[str, Any] | None = None) -> SweepConfig:
    """Read and check a sweep file (docs/sweep.md).

    Args:
        path: the file.
        data: its mapping, when already read (tests); else read from ``path``.

    Returns:
        The checked config.

    Raises:
        ConfigError: the first problem, in one line that names the key and value.
    """
    where_path = str(path)
    data = dict(read_yaml(path) if data is None else data)
    _unknown(where_path, "the sweep file", list(data), TOP_KEYS)
    name = data.get("name", Path(path).stem)
    if not isinstance(name, str) or not name or not all(
        c.isalnum() or c in "-_." for c in name
    ) or name.startswith("."):
        raise ConfigError(
            f"{where_path}: name must be letters, digits, '-', '_' or '.', got {name!r}"
        )
    command = data.get("command", "run")
    if command not in COMMANDS:
        raise ConfigError(
            f"{where_path}: command must be one of {', '.join(COMMANDS)}, got {command!r}"
        )
    fixed = _flatten(where_path, "fixed", data.get("fixed"), command)
    raw = data.get("grid")
    if isinstance(raw, list):  # a union of grids
        if not raw:
            raise ConfigError(f"{where_path}: grid is an empty list: the grid has no trial")
        subgrids = [
            _flatten(where_path, f"grid[{i}]", sub, command) for i, sub in enumerate(raw)
        ]
    else:
        subgrids = [_flatten(where_path, "grid", raw, command)] if raw is not None else []
    grids = tuple(
        {key: _grid_values(where_path, key, value) for key, value in sub.items()}
        for sub in subgrids
    )
    if len(grids) > 1 and not all(grids):
        raise ConfigError(f"{where_path}: a grid in the list of grids is empty")
    grid: dict[str, list[Any]] = {}
    for sub in grids:
        for key, values in sub.items():
            grid.setdefault(key, [])
            grid[key] += [v for v in values if v not in grid[key]]
    random = data.get("random") or {}
    if not isinstance(random, dict):
        raise ConfigError(f"{where_path}: random must be a mapping (samples, seed, params)")
    _unknown(where_path, "random", list(random), RANDOM_KEYS)
    samples = 0
    random_params: dict[str, tuple[str, Any]] = {}
    if random:
        samples = _number(
            where_path, "random.samples", random.get("samples"), least=1, integer=True
        )
        params = _flatten(where_path, "random.params", random.get("params"), command)
        if not params:
            raise ConfigError(f"{where_path}: random.params is empty: nothing to draw")
        random_params = {k: _distribution(where_path, k, v) for k, v in params.items()}
    random_seed = _number(
        where_path, "random.seed", random.get("seed", 0), least=0, integer=True
    )
    for a, b, what in ((fixed, grid, "fixed and grid"), (fixed, random_params, "fixed and random"), (grid, random_params, "grid and random")):
        both = sorted(set(a) & set(b))
        if both:
            raise ConfigError(f"{where_path}: {both[0]!r} is in both {what}")
    if not grid and not random_params:
        raise ConfigError(
            f"{where_path}: the grid is empty: give grid (lists of values) or random"
        )
    resources = data.get("resources") or {}
    if not isinstance(resources, dict):
        raise ConfigError(f"{where_path}: resources must be a mapping (cpus, gpus)")
    _unknown(where_path, "resources", list(resources), RESOURCE_KEYS)
    cpus = _number(where_path, "resources.cpus", resources.get("cpus", 1), least=0, integer=False)
    gpus = _number(where_path, "resources.gpus", resources.get("gpus", 0), least=0, integer=False)
    retries = _number(
        where_path, "retries", data.get("retries", DEFAULT_RETRIES), least=0, integer=True
    )
    timeout = data.get("timeout_s")
    if timeout is not None:
        timeout = _number(where_path, "timeout_s", timeout, least=1, integer=False)
    summary = data.get("summary") or {}
    if not isinstance(summary, dict):
        raise ConfigError(f"{where_path}: summary must be a mapping ({', '.join(SUMMARY_KEYS)})")
    _unknown(where_path, "summary", list(summary), SUMMARY_KEYS)
    metrics = summary.get("metrics", list(DEFAULT_METRICS[command]))
    if isinstance(metrics, str):
        metrics = [metrics]
    if not isinstance(metrics, list) or not all(isinstance(m, str) and m for m in metrics):
        raise ConfigError(f"{where_path}: summary.metrics must be a list of names")
    tail = _number(where_path, "summary.tail", summary.get("tail", DEFAULT_TAIL), least=1, integer=True)
    curve = summary.get("curve", "returns" if command == "train" else None)
    if curve is not None and (not isinstance(curve, str) or not curve):
        raise ConfigError(f"{where_path}: summary.curve must be a metric name")
    compare_specs = summary.get("compare") or []
    if not isinstance(compare_specs, list):
        raise ConfigError(f"{where_path}: summary.compare must be a list")
    compare = tuple(
        _compare(where_path, i, spec, grid, random_params)
        for i, spec in enumerate(compare_specs)
    )
    return SweepConfig(
        name=name,
        command=command,
        fixed=fixed,
        grid=grid,
        grids=grids if any(grids) else (),
        random_samples=samples,
        random_seed=random_seed,
        random_params=random_params,
        cpus=float(cpus),
        gpus=float(gpus),
        retries=retries,
        timeout_s=None if timeout is None else float(timeout),
        metrics=tuple(metrics),
        tail=tail,
        curve=curve,
        compare=compare,
        path=where_path,
    )


def _draws(config: SweepConfig) -> list[dict[str, Any]]:
    if not config.random_samples:
        return [{}]
    import numpy as np

    rng = np.random.default_rng(config.random_seed)
    draws = []
    for _ in range(config.random_samples):
        draw: dict[str, Any] = {}
        for key, (kind, args) in config.random_params.items():
            if kind == "choice":
                draw[key] = copy.deepcopy(args[int(rng.integers(len(args)))])
            elif kind == "uniform":
                draw[key] = float(rng.uniform(args[0], args[1]))
            elif kind == "loguniform":
                draw[key] = float(math.exp(rng.uniform(math.log(args[0]), math.log(args[1]))))
            else:
                draw[key] = int(rng.integers(args[0], args[1]))
        draws.append(draw)
    return draws


def trial_argv(command: str, options: Mapping[str, Any]) -> tuple[str, ...]:
    """The ``vimpc`` arguments of a trial's options (``set.KEY`` -> ``--set KEY=V``).

    Raises:
        ConfigError: ``quick`` that is not a boolean, or ``reproduce`` without ``name``.
    """
    argv = [command]
    if command == "reproduce":
        if "name" not in options:
            raise ConfigError("a reproduce sweep needs name (fixed or grid)")
        argv.append(format_value(options["name"]))
    for key in OPTIONS[command]:
        if key == "name" or key not in options:
            continue
        value = options[key]
        if key == "quick":
            if not isinstance(value, bool):
                raise ConfigError(f"quick must be true or false, got {value!r}")
            if value:
                argv.append("--quick")
            continue
        argv += [f"--{key}", format_value(value)]
    for key, value in options.items():
        if key.startswith("set."):
            argv += ["--set", f"{key[4:]}={format_value(value)}"]
    return tuple(argv)


def expand(config: SweepConfig) -> list[Trial]:
    """The trials of a sweep: the grids' cross products, crossed with the random draws.

    A grid's keys vary in the order written, the last fastest; grids in a list
    follow each other; each random draw comes with every grid point. Trials with
    the same command line are one trial.

    Raises:
        ConfigError: options that make no command line.
    """
    trials: list[Trial] = []
    seen: set[str] = set()
    points = [
        dict(zip(sub, values, strict=True))
        for sub in (config.grids or ({},))
        for values in itertools.product(*sub.values())
    ]
    for draw in _draws(config):
        for point in points:
            params = point | draw
            options = dict(config.fixed) | params
            try:
                argv = trial_argv(config.command, options)
            except ConfigError as err:
                raise ConfigError(f"{config.path}: {err}") from None
            digest = hashlib.sha256(
                json.dumps([config.command, argv]).encode()
            ).hexdigest()[:12]
            if digest in seen:  # e.g. two random draws that agree
                continue
            seen.add(digest)
            trials.append(
                Trial(
                    index=len(trials),
                    params=params,
                    options=options,
                    argv=argv,
                    trial_id=digest,
                )
            )
    return trials


def _check_one(argv: list[str]) -> None:
    """Check one command line as the command would before its work; raises on bad input."""
    from vimpc import cli

    command = argv[0]
    if command == "train":
        from vimpc.experiments import train_cli

        train_cli.check(argv[1:])
        return
    args = cli.build_parser().parse_args([*argv, "--quiet"])
    if command == "reproduce":
        from vimpc.experiments import reproduce

        reproduce.get(args.name)
        return
    task_spec, settings = cli.resolve_settings(args.task, args.planner, args.set, args.env)
    task, _ = cli._make(task_spec, args.planner, settings)
    if not task.is_jax and args.env is None:
        raise ConfigError(
            f"task {task_spec!r} runs on a simulator with a learned model; use "
            "command: train"
        )


def check_trials(config: SweepConfig, trials: Sequence[Trial]) -> None:
    """Check every trial's arguments as its command would, before any trial starts.

    Trials that differ only in their seed are checked once.

    Raises:
        ConfigError: the first bad trial, with its parameters and the command's line.
    """
    from vimpc.cli import UsageError, _message

    seen: set[tuple[str, ...]] = set()
    for trial in trials:
        argv = list(trial.argv)
        if "--seed" in argv:
            at = argv.index("--seed")
            key = tuple(argv[:at] + argv[at + 2 :])
        else:
            key = tuple(argv)
        if key in seen:
            continue
        seen.add(key)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                _check_one(argv)
        except (UsageError, ValueError, KeyError, TypeError) as err:
            raise ConfigError(
                f"{config.path}: trial {trial.label or trial.index}: {_message(err)}"
            ) from None


def parse_address(address: str) -> tuple[str, int] | None:
    """``(host, port)`` of ``--address`` (``host:port`` or ``ray://host:port``).

    Returns:
        None for ``auto`` and ``local`` (Ray finds or starts the cluster).

    Raises:
        ConfigError: an address that is neither.
    """
    if address in ("auto", "local"):
        return None
    text = address.removeprefix("ray://")
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ConfigError(
            f"--address {address!r}: expected HOST:PORT, ray://HOST:PORT, auto or local"
        )
    return host.strip("[]"), int(port)


def check_address(address: str, timeout_s: float = 5.0) -> None:
    """Check that a cluster's address answers, before Ray tries (it would wait long).

    Raises:
        ConfigError: the address is malformed or nothing accepts a connection there.
    """
    target = parse_address(address)
    if target is None:
        return
    try:
        with socket.create_connection(target, timeout=timeout_s):
            pass
    except OSError as err:
        reason = err.strerror or type(err).__name__
        raise ConfigError(
            f"--address {address!r}: cannot reach {target[0]}:{target[1]} ({reason})"
        ) from None


def import_ray():
    """``ray``, imported without its import-time warnings and usage report."""
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import ray
    return ray


def start_ray(address: str | None, *, num_cpus: int | None = None) -> tuple[Any, bool]:
    """Connect to Ray: a new local instance by default, else the cluster at ``address``.

    A Ray already initialised in this process (tests) is used as it is.

    Returns:
        ``(ray, started)``: the module and whether this call started it (to shut down).

    Raises:
        ConfigError: Ray could not start or connect (one line).
    """
    import logging

    ray = import_ray()
    if ray.is_initialized():
        return ray, False
    kwargs: dict[str, Any] = {
        "address": address or "local",
        "logging_level": logging.ERROR,
        "log_to_driver": False,
        "configure_logging": True,
    }
    if kwargs["address"] == "local":
        kwargs |= {
            "num_cpus": num_cpus or os.cpu_count() or 1,
            "include_dashboard": False,
            # Results are small JSON; the default (30 % of memory) is far too much.
            "object_store_memory": 128 * 1024**2,
        }
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ray.init(**kwargs)
    except Exception as err:  # Ray raises ConnectionError, RuntimeError, ...
        from vimpc._loading import one_line

        where = f"at {address!r}" if address else "locally"
        raise ConfigError(f"could not start Ray {where}: {one_line(err)}") from None
    return ray, True


def trial_job(spec: dict[str, Any]) -> dict[str, Any]:
    """Run one trial as a ``vimpc`` process (the body of the Ray task).

    A ``train`` trial whose folder holds a checkpoint (an earlier attempt that was
    cut) continues it with ``vimpc train --resume``.

    Args:
        spec: ``argv``, ``command``, ``out`` (the trial's folder), ``timeout_s``,
            ``cwd`` (the driver's working directory, used where it exists) and
            ``cache_dir`` (XLA's persistent compilation cache, unless the
            environment sets ``JAX_COMPILATION_CACHE_DIR``).

    Returns:
        ``returncode``, ``result`` (the JSON the command printed, or None),
        ``stderr`` (its last lines), ``wall_s``, ``host``, ``pid``, ``worker_pid``,
        ``started``, ``finished``, ``timed_out``, ``resumed``, ``commit`` and
        ``code_version``.
    """
    from vimpc.experiments.provenance import code_version, package_commit

    out = Path(spec["out"])
    argv = list(spec["argv"])
    resumed = False
    if spec["command"] == "train" and (out / "config.json").is_file():
        from vimpc.rl import checkpoint as ckpt

        if ckpt.exists(out):
            argv, resumed = ["train", "--resume", str(out)], True
    if not resumed:
        argv += ["--out", str(out)]
    argv += ["--json", "--quiet"]
    if spec["command"] == "run":
        argv.append("--no-figures")  # the sweep draws its own
    cwd = spec.get("cwd")
    env = dict(os.environ)
    if spec.get("cache_dir") and "JAX_COMPILATION_CACHE_DIR" not in env:
        # Trials that differ only in seed compile the same programs: XLA's
        # persistent cache compiles them once per node.
        env["JAX_COMPILATION_CACHE_DIR"] = spec["cache_dir"]
    started = time.time()
    begin = time.perf_counter()
    proc = subprocess.Popen(
        [sys.executable, "-m", "vimpc.experiments._sweep_child", str(os.getpid()), *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        stdin=subprocess.DEVNULL,
        text=True,
        cwd=cwd if cwd and os.path.isdir(cwd) else None,
        env=env,
    )
    timed_out = False
    try:
        stdout, stderr = proc.communicate(timeout=spec.get("timeout_s"))
    except subprocess.TimeoutExpired:
        proc.kill()
        stdout, stderr = proc.communicate()
        timed_out = True
    result = None
    for line in reversed(stdout.splitlines()):
        if line.startswith("{"):
            try:
                result = json.loads(line)
            except ValueError:
                continue
            break
    return {
        "returncode": proc.returncode,
        "result": result if isinstance(result, dict) else None,
        "stderr": "\n".join(stderr.strip().splitlines()[-5:])[-2000:],
        "wall_s": time.perf_counter() - begin,
        "host": socket.gethostname(),
        "pid": proc.pid,
        "worker_pid": os.getpid(),
        "started": started,
        "finished": time.time(),
        "timed_out": timed_out,
        "resumed": resumed,
        "commit": package_commit(),
        "code_version": code_version(),
    }


def attempt_error(outcome: dict[str, Any], timeout_s: float | None) -> str | None:
    """Why an attempt failed (one line), or None when it succeeded."""
    from vimpc.cli import single_line

    if outcome.get("ray_error"):
        return outcome["ray_error"]
    code = outcome["returncode"]
    if outcome.get("timed_out"):
        return f"timed out after {timeout_s:g} s"
    if code == 0 and outcome["result"] is not None:
        return None
    lines = [line for line in outcome.get("stderr", "").splitlines() if line.strip()]
    last = single_line(lines[-1]) if lines else ""
    if code is not None and code < 0:
        return f"killed by signal {-code}" + (f": {last}" if last else "")
    if code == 0:
        return "printed no JSON result"
    return f"exit status {code}" + (f": {last}" if last else "")


@dataclass
class SweepOutcome:
    """What :func:`run_sweep` did.

    Attributes:
        trials: trials of the sweep.
        skipped: finished before this run (not run again).
        ran: trials run by this run.
        ok: trials finished (now or before).
        failed: trials failed after their retries.
        retried: attempts beyond the first, in this run.
        ray_start_s: seconds to start or connect to Ray.
        wall_s: seconds of the whole run.
    """

    trials: int = 0
    skipped: int = 0
    ran: int = 0
    ok: int = 0
    failed: int = 0
    retried: int = 0
    ray_start_s: float = 0.0
    wall_s: float = 0.0
    failures: list[str] = field(default_factory=list)


def run_sweep(
    config: SweepConfig,
    trials: Sequence[Trial],
    table,
    *,
    out_dir: Path,
    address: str | None = None,
    max_concurrent: int | None = None,
    on_event=None,
) -> SweepOutcome:
    """Run the trials not yet finished in ``table`` on Ray, recording each as it ends.

    Args:
        config: the sweep.
        trials: its trials (:func:`expand`).
        table: the :class:`~vimpc.experiments.sweep_results.ResultsTable`.
        out_dir: the sweep's folder (trial folders go under ``trials/``).
        address: a Ray cluster (None: a new local Ray).
        max_concurrent: trials in flight at most (None: as Ray's resources allow).
        on_event: called with ``(kind, trial, info)`` for ``start``, ``ok``,
            ``retry`` and ``failed`` (progress).

    Returns:
        The :class:`SweepOutcome`.

    Raises:
        ConfigError: Ray cannot start, or a trial needs more than the cluster has.
    """
    begin = time.perf_counter()
    outcome = SweepOutcome(trials=len(trials))
    done = table.finished_ids()
    todo = [t for t in trials if t.trial_id not in done]
    outcome.skipped = len(trials) - len(todo)
    if not todo:
        outcome.ok = len(trials)
        outcome.wall_s = time.perf_counter() - begin
        return outcome
    local_cpus = None
    if address in (None, "local"):
        local_cpus = max(os.cpu_count() or 1, math.ceil(config.cpus))
    from vimpc import _signals

    with _signals.deferred():  # not cut by Ctrl-C halfway through Ray's start
        ray, started = start_ray(address, num_cpus=local_cpus)
    outcome.ray_start_s = time.perf_counter() - begin
    try:
        total = ray.cluster_resources()
        for name, need in (("CPU", config.cpus), ("GPU", config.gpus)):
            if need > total.get(name, 0.0):
                raise ConfigError(
                    f"each trial declares {need:g} {name}s but the Ray cluster has "
                    f"{total.get(name, 0.0):g}"
                )
        remote = ray.remote(trial_job).options(
            num_cpus=config.cpus, num_gpus=config.gpus, max_retries=0
        )
        _drive(ray, remote, config, todo, table, out_dir, max_concurrent, outcome, on_event)
    except BaseException:
        if started:
            ray.shutdown()
        raise
    if started:
        ray.shutdown()
    outcome.ok = len(table.finished_ids() & {t.trial_id for t in trials})
    outcome.wall_s = time.perf_counter() - begin
    return outcome


def _drive(ray, remote, config, todo, table, out_dir, max_concurrent, outcome, on_event):
    """Submit, collect and retry until every trial is finished or out of retries."""
    from ray import exceptions as ray_exceptions

    from vimpc import _signals
    from vimpc._loading import one_line

    pending = deque(todo)
    attempts = {t.trial_id: table.attempts_of(t.trial_id) for t in todo}
    first_attempt = dict(attempts)
    inflight: dict[Any, Trial] = {}
    cwd = os.getcwd()
    try:
        while pending or inflight:
            # A signal (Ctrl-C) inside Ray's compiled calls would surface as a
            # SystemError: it is held until the iteration ends (at most ~1 s).
            with _signals.deferred():
                while pending and (max_concurrent is None or len(inflight) < max_concurrent):
                    trial = pending.popleft()
                    attempts[trial.trial_id] += 1
                    spec = {
                        "argv": list(trial.argv),
                        "command": config.command,
                        "out": str((out_dir / "trials" / trial.trial_id).resolve()),
                        "timeout_s": config.timeout_s,
                        "cwd": cwd,
                        "cache_dir": str((out_dir / "xla_cache").resolve()),
                    }
                    table.mark_running(trial.trial_id, attempts[trial.trial_id], spec["out"])
                    inflight[remote.remote(spec)] = trial
                    if on_event:
                        on_event("start", trial, {"attempt": attempts[trial.trial_id]})
                ready, _ = ray.wait(list(inflight), num_returns=1, timeout=1.0)
                for ref in ready:
                    trial = inflight.pop(ref)
                    attempt = attempts[trial.trial_id]
                    try:
                        result = ray.get(ref)
                    except ray_exceptions.RayError as err:
                        kind = type(err).__name__
                        why = (
                            "the worker running the trial died"
                            if "Crash" in kind or "WorkerCrashed" in kind or "ActorDied" in kind
                            else "Ray failed the trial"
                        )
                        result = {"ray_error": f"{why} ({kind}: {one_line(err)[:300]})"}
                    error = attempt_error(result, config.timeout_s)
                    table.record_attempt(trial, attempt, result, error)
                    if error is None:
                        table.record_result(trial, attempt, result, tail=config.tail)
                        outcome.ran += 1
                        if on_event:
                            on_event("ok", trial, result)
                        continue
                    # Bad input (exit 2) fails the same way every time: not retried.
                    retry = attempt - first_attempt[trial.trial_id] <= config.retries and (
                        result.get("returncode") != 2
                    )
                    if retry:
                        outcome.retried += 1
                        pending.appendleft(trial)
                        if on_event:
                            on_event("retry", trial, {"error": error, "attempt": attempt})
                    else:
                        table.record_failure(trial, attempt, error)
                        outcome.ran += 1
                        outcome.failed += 1
                        outcome.failures.append(f"{trial.label}: {error}")
                        if on_event:
                            on_event("failed", trial, {"error": error})
    except BaseException:
        for ref in inflight:
            try:
                ray.cancel(ref, force=True)
            except Exception:  # noqa: BLE001 (best effort while stopping)
                pass
        raise


__all__ = [
    "COMMANDS",
    "INSTALL_HINT",
    "OPTIONS",
    "Compare",
    "ConfigError",
    "SweepConfig",
    "SweepOutcome",
    "Trial",
    "attempt_error",
    "check_address",
    "check_trials",
    "expand",
    "extras_missing",
    "format_value",
    "load_config",
    "parse_address",
    "read_yaml",
    "run_sweep",
    "start_ray",
    "trial_argv",
    "trial_job",
]
