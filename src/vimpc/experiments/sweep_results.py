"""The results of a sweep: one SQLite table, its summary and its figures.

``runs/sweeps/NAME/results.sqlite`` holds one row per trial (``trials``: its
parameters, resolved config, command line, seed, status, attempts, metrics,
curves, the JSON its command printed, commit, code version, host, wall time) and
one per attempt (``attempts``). Only the sweep's driver writes it, one transaction
per event, so a sweep killed at any moment leaves every finished trial recorded.
:func:`summarize` groups the finished trials into cells (every parameter but the
seed), gives each metric's mean and 95 % Student-t interval over seeds
(:func:`vimpc.stats.mean_interval`) and Welch's t-test between the chosen groups
(:func:`vimpc.stats.welch_test`, as PaETS fig. 5 and SMCP app. A.7);
:func:`write_report` writes ``summary.md``, ``summary.json`` and the figures.
"""

from __future__ import annotations

import json
import math
import sqlite3
import time
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from vimpc.io import atomic_write_text, dumps, json_safe, write_json

SCHEMA = """
CREATE TABLE IF NOT EXISTS trials (
    trial_id TEXT PRIMARY KEY,
    idx INTEGER,
    label TEXT,
    params TEXT,
    config TEXT,
    argv TEXT,
    seed INTEGER,
    status TEXT NOT NULL,
    attempts INTEGER NOT NULL DEFAULT 0,
    error TEXT,
    metrics TEXT,
    curves TEXT,
    result TEXT,
    git_commit TEXT,
    code_version TEXT,
    host TEXT,
    pid INTEGER,
    wall_s REAL,
    started REAL,
    finished REAL,
    out TEXT
);
CREATE TABLE IF NOT EXISTS attempts (
    trial_id TEXT NOT NULL,
    attempt INTEGER NOT NULL,
    status TEXT NOT NULL,
    error TEXT,
    returncode INTEGER,
    host TEXT,
    pid INTEGER,
    worker_pid INTEGER,
    resumed INTEGER,
    wall_s REAL,
    started REAL,
    finished REAL,
    PRIMARY KEY (trial_id, attempt)
);
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT);
"""

#: Significance marks of the Welch tests (PaETS fig. 5: '**' p < 0.01, 'n.s.').
MARKS = ((0.01, "**"), (0.05, "*"))


def _json(value: Any) -> str:
    return dumps(json_safe(value))


def extract_metrics(
    result: Mapping[str, Any], *, tail: int
) -> tuple[dict[str, float], dict[str, list[float]]]:
    """The scalar metrics and the curves of one trial's JSON result.

    Top-level numbers are metrics; a list of numbers is a curve ``NAME`` with the
    metric ``NAME_tail``, the mean of its last ``tail`` values (PaETS fig. 5's
    "last 10 test steps"); the ``rows`` of a reproduction give ``LABEL/METRIC``.

    Args:
        result: the JSON object the command printed.
        tail: how many of a curve's last values ``NAME_tail`` averages.

    Returns:
        ``(metrics, curves)``; non-finite values are left out of both.
    """
    metrics: dict[str, float] = {}
    curves: dict[str, list[float]] = {}

    def number(value: Any) -> bool:
        return (
            isinstance(value, int | float)
            and not isinstance(value, bool)
            and math.isfinite(value)
        )

    def take(prefix: str, mapping: Mapping[str, Any]) -> None:
        for key, value in mapping.items():
            if number(value):
                metrics[prefix + key] = float(value)
            elif (
                isinstance(value, list)
                and value
                and all(number(v) or v is None for v in value)
            ):
                values = [float(v) for v in value if v is not None]
                if values:
                    curves[prefix + key] = values
                    metrics[prefix + key + "_tail"] = sum(values[-tail:]) / len(
                        values[-tail:]
                    )

    take("", result)
    for row in result.get("rows", []) or []:
        if isinstance(row, dict) and isinstance(row.get("label"), str):
            take(row["label"] + "/", {k: v for k, v in row.items() if k != "paper"})
    return metrics, curves


class ResultsTable:
    """The SQLite table of one sweep (written by the driver only).

    Args:
        path: the ``results.sqlite`` file (created with its folder).
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(self.path, timeout=30.0)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.executescript(SCHEMA)
        self._db.commit()

    def close(self) -> None:
        """Close the connection."""
        self._db.close()

    def __enter__(self) -> ResultsTable:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def set_meta(self, **values: Any) -> None:
        """Store sweep-level facts (config, commit) as JSON."""
        with self._db:
            self._db.executemany(
                "INSERT OR REPLACE INTO meta (key, value) VALUES (?, ?)",
                [(k, _json(v)) for k, v in values.items()],
            )

    def meta(self) -> dict[str, Any]:
        """The stored sweep-level facts."""
        return {
            k: json.loads(v) for k, v in self._db.execute("SELECT key, value FROM meta")
        }

    def count(self) -> int:
        """Trials in the table (any status)."""
        return self._db.execute("SELECT COUNT(*) FROM trials").fetchone()[0]

    def register(self, trials: Iterable[Any], config: Mapping[str, Any]) -> None:
        """Add the sweep's trials as pending (kept as they are where present).

        Args:
            trials: :class:`~vimpc.experiments.sweep.Trial` objects.
            config: what every trial shares (command, resources), stored with each.
        """
        with self._db:
            for trial in trials:
                resolved = {**config, "options": trial.options, "argv": list(trial.argv)}
                self._db.execute(
                    "INSERT INTO trials (trial_id, idx, label, params, config, argv, "
                    "seed, status) VALUES (?, ?, ?, ?, ?, ?, ?, 'pending') "
                    "ON CONFLICT(trial_id) DO UPDATE SET idx=excluded.idx, "
                    "label=excluded.label, params=excluded.params, "
                    "config=excluded.config",
                    (
                        trial.trial_id,
                        trial.index,
                        trial.label,
                        _json(trial.params),
                        _json(resolved),
                        _json(list(trial.argv)),
                        trial.seed,
                    ),
                )

    def finished_ids(self) -> set[str]:
        """The trials that finished (status ``ok``)."""
        rows = self._db.execute("SELECT trial_id FROM trials WHERE status = 'ok'")
        return {row[0] for row in rows}

    def attempts_of(self, trial_id: str) -> int:
        """Attempts recorded for a trial so far."""
        row = self._db.execute(
            "SELECT COUNT(*) FROM attempts WHERE trial_id = ?", (trial_id,)
        ).fetchone()
        return int(row[0])

    def mark_running(self, trial_id: str, attempt: int, out: str) -> None:
        """A trial was handed to Ray."""
        with self._db:
            self._db.execute(
                "UPDATE trials SET status = 'running', attempts = ?, out = ? "
                "WHERE trial_id = ?",
                (attempt, out, trial_id),
            )

    def record_attempt(
        self, trial, attempt: int, outcome: Mapping[str, Any], error: str | None
    ) -> None:
        """One attempt ended (``error`` None: it succeeded)."""
        with self._db:
            self._db.execute(
                "INSERT OR REPLACE INTO attempts (trial_id, attempt, status, error, "
                "returncode, host, pid, worker_pid, resumed, wall_s, started, "
                "finished) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    trial.trial_id,
                    attempt,
                    "ok" if error is None else "failed",
                    error,
                    outcome.get("returncode"),
                    outcome.get("host"),
                    outcome.get("pid"),
                    outcome.get("worker_pid"),
                    int(bool(outcome.get("resumed"))),
                    outcome.get("wall_s"),
                    outcome.get("started"),
                    outcome.get("finished", time.time()),
                ),
            )

    def record_result(
        self, trial, attempt: int, outcome: Mapping[str, Any], *, tail: int
    ) -> None:
        """A trial finished: its metrics, curves, result and provenance."""
        metrics, curves = extract_metrics(outcome["result"], tail=tail)
        with self._db:
            self._db.execute(
                "UPDATE trials SET status = 'ok', attempts = ?, error = NULL, "
                "metrics = ?, curves = ?, result = ?, git_commit = ?, "
                "code_version = ?, host = ?, pid = ?, wall_s = ?, started = ?, "
                "finished = ? WHERE trial_id = ?",
                (
                    attempt,
                    _json(metrics),
                    _json(curves),
                    _json(outcome["result"]),
                    outcome.get("commit"),
                    outcome.get("code_version"),
                    outcome.get("host"),
                    outcome.get("pid"),
                    outcome.get("wall_s"),
                    outcome.get("started"),
                    outcome.get("finished"),
                    trial.trial_id,
                ),
            )

    def record_failure(self, trial, attempt: int, error: str) -> None:
        """A trial failed after its retries."""
        with self._db:
            self._db.execute(
                "UPDATE trials SET status = 'failed', attempts = ?, error = ? "
                "WHERE trial_id = ?",
                (attempt, error, trial.trial_id),
            )

    def rows(self, trial_ids: Iterable[str] | None = None) -> list[dict[str, Any]]:
        """Rows of ``trials`` as dicts (JSON columns decoded), in grid order."""
        cursor = self._db.execute("SELECT * FROM trials ORDER BY idx")
        names = [d[0] for d in cursor.description]
        wanted = None if trial_ids is None else set(trial_ids)
        out = []
        for values in cursor:
            row = dict(zip(names, values, strict=True))
            if wanted is not None and row["trial_id"] not in wanted:
                continue
            for key in ("params", "config", "argv", "metrics", "curves", "result"):
                if row[key] is not None:
                    row[key] = json.loads(row[key])
            out.append(row)
        return out

    def attempt_rows(self) -> list[dict[str, Any]]:
        """Rows of ``attempts`` as dicts."""
        cursor = self._db.execute("SELECT * FROM attempts ORDER BY trial_id, attempt")
        names = [d[0] for d in cursor.description]
        return [dict(zip(names, values, strict=True)) for values in cursor]


def _key(value: Any) -> str:
    return json.dumps(value, sort_keys=True)


def _cells(rows: Sequence[Mapping[str, Any]]) -> dict[str, list[Mapping[str, Any]]]:
    """Finished rows grouped by every parameter but the seed."""
    cells: dict[str, list[Mapping[str, Any]]] = {}
    for row in rows:
        params = {k: v for k, v in row["params"].items() if k != "seed"}
        cells.setdefault(_key(params), []).append(row)
    return cells


def _matches(params: Mapping[str, Any], group: Mapping[str, Any]) -> bool:
    return all(k in params and params[k] == v for k, v in group.items())


def _mark(p_value: float | None) -> str:
    if p_value is None or not math.isfinite(p_value):
        return ""
    for level, mark in MARKS:
        if p_value < level:
            return mark
    return "n.s."


def summarize(
    config, rows: Sequence[Mapping[str, Any]]
) -> dict[str, Any]:
    """Per-cell means with 95 % intervals over seeds, and the Welch tests.

    Args:
        config: the :class:`~vimpc.experiments.sweep.SweepConfig`.
        rows: :meth:`ResultsTable.rows` of the sweep's trials.

    Returns:
        ``{"cells": [{params, n, metrics: {name: mean_interval}}], "tests": [...],
        "varying": [param names that differ between cells], "metrics": [...]}``.
    """
    from vimpc import stats

    done = [r for r in rows if r["status"] == "ok"]
    metrics = list(config.metrics) or sorted(
        {m for r in done for m in (r["metrics"] or {})}
    )
    cells_by_key = _cells(done)
    all_params = [json.loads(k) for k in cells_by_key]
    varying = [
        name
        for name in dict.fromkeys(n for p in all_params for n in p)
        if len({_key(p.get(name)) for p in all_params}) > 1
    ]
    cells = []
    for key, members in cells_by_key.items():
        entry: dict[str, Any] = {
            "params": json.loads(key),
            "n": len(members),
            "seeds": [m["seed"] for m in members],
            "metrics": {},
        }
        for metric in metrics:
            values = [m["metrics"][metric] for m in members if metric in (m["metrics"] or {})]
            if values:
                entry["metrics"][metric] = {
                    **stats.mean_interval(values),
                    "values": values,
                }
        if config.curve:
            curves = [m["curves"][config.curve] for m in members if config.curve in (m["curves"] or {})]
            if curves:
                entry["curve"] = curves
        cells.append(entry)
    tests = []
    for compare in config.compare:
        groups = [
            [r for r in done if _matches(r["params"], g)] for g in (compare.a, compare.b)
        ]
        # Within every combination of the parameters that both groups' trials
        # have (the task, say), apart from the groups' own and the seed.
        both = groups[0] + groups[1]
        common = set.intersection(*(set(r["params"]) for r in both)) if both else set()
        common -= set(compare.a) | set(compare.b) | {"seed"}
        contexts: dict[str, dict[str, Any]] = {}
        for row in both:
            context = {k: v for k, v in row["params"].items() if k in common}
            contexts.setdefault(_key(context), context)
        for context in contexts.values():
            for metric in metrics:
                samples = [
                    [
                        r["metrics"][metric]
                        for r in group
                        if _matches(r["params"], context)
                        and metric in (r["metrics"] or {})
                    ]
                    for group in groups
                ]
                test: dict[str, Any] = {
                    "context": context,
                    "a": compare.a,
                    "b": compare.b,
                    "metric": metric,
                    "n_a": len(samples[0]),
                    "n_b": len(samples[1]),
                    "mean_a": sum(samples[0]) / len(samples[0]) if samples[0] else None,
                    "mean_b": sum(samples[1]) / len(samples[1]) if samples[1] else None,
                    "t": None,
                    "df": None,
                    "p_value": None,
                }
                if len(samples[0]) >= 2 and len(samples[1]) >= 2:
                    test |= stats.welch_test(samples[0], samples[1])
                test["mark"] = _mark(test["p_value"])
                tests.append(test)
    return {"cells": cells, "tests": tests, "varying": varying, "metrics": metrics}


def _fmt(value: Any, spec: str = ".4g") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    return format(value, spec) if isinstance(value, float) else str(value)


def _group(group: Mapping[str, Any]) -> str:
    from vimpc.experiments.sweep import format_value

    return ", ".join(f"{k}={format_value(v)}" for k, v in group.items()) or "(all)"


def cell_label(params: Mapping[str, Any], varying: Sequence[str]) -> str:
    """A cell's name from the parameters that differ between cells."""
    from vimpc.experiments.sweep import format_value

    shown = [k for k in varying if k in params]
    return ", ".join(f"{k.removeprefix('set.')}={format_value(params[k])}" for k in shown) or "all"


def markdown(config, summary: Mapping[str, Any], rows: Sequence[Mapping[str, Any]], figures: Sequence[str]) -> str:
    """``summary.md``: the sweep's trials, per-cell means with intervals, the tests."""
    from vimpc.experiments.sweep import format_value

    ok = [r for r in rows if r["status"] == "ok"]
    failed = [r for r in rows if r["status"] == "failed"]
    commits = sorted({r["git_commit"] or "unknown" for r in ok})
    hosts = sorted({r["host"] or "?" for r in ok})
    wall = sum(r["wall_s"] or 0.0 for r in ok)
    lines = [
        f"# Sweep `{config.name}`",
        "",
        f"`vimpc sweep {config.path}`: {len(rows)} trials of `vimpc {config.command}`, "
        f"{len(ok)} finished, {len(failed)} failed, "
        f"{len(rows) - len(ok) - len(failed)} not run; "
        f"{wall:.1f} s of trial time on {', '.join(hosts) or '-'}; "
        f"commit {', '.join(commits) or '-'}.",
        "",
        "Each cell: the mean over its seeds and the 95 % Student-t interval of the mean.",
        "",
    ]
    varying = summary["varying"]
    keys = varying or []
    for metric in summary["metrics"]:
        lines += [f"## {metric}", ""]
        header = [k.removeprefix("set.") for k in keys] + ["n", "mean", "95 % CI"]
        lines.append("| " + " | ".join(header) + " |")
        lines.append("|" + "---|" * len(header))
        for cell in summary["cells"]:
            stat = cell["metrics"].get(metric)
            if stat is None:
                continue
            values = [
                format_value(cell["params"][k]) if k in cell["params"] else "-"
                for k in keys
            ]
            ci = (
                "n/a"
                if not math.isfinite(stat["half_width"])
                else f"[{_fmt(stat['low'])}, {_fmt(stat['high'])}]"
            )
            lines.append(
                "| " + " | ".join(values + [str(stat["n"]), _fmt(stat["mean"]), ci]) + " |"
            )
        lines.append("")
    if summary["tests"]:
        lines += [
            "## Welch's t-test",
            "",
            "Two-sided, unequal variances, over seeds; `**` p < 0.01, `*` p < 0.05, "
            "`n.s.` otherwise.",
            "",
            "| within | a | b | metric | mean a (n) | mean b (n) | t | df | p | |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for test in summary["tests"]:
            lines.append(
                f"| {_group(test['context'])} | {_group(test['a'])} | {_group(test['b'])} "
                f"| {test['metric']} | {_fmt(test['mean_a'])} ({test['n_a']}) "
                f"| {_fmt(test['mean_b'])} ({test['n_b']}) | {_fmt(test['t'], '.3f')} "
                f"| {_fmt(test['df'], '.1f')} | {_fmt(test['p_value'], '.3g')} | {test['mark']} |"
            )
        lines.append("")
    if failed:
        lines += ["## Failed trials", ""]
        lines += [f"- {r['label']}: {r['error']}" for r in failed]
        lines.append("")
    if figures:
        lines += ["## Figures", ""] + [f"- `{Path(f).name}`" for f in figures] + [""]
    return "\n".join(lines)


def write_report(config, table: ResultsTable, trial_ids: Sequence[str], out_dir: Path) -> dict[str, Any]:
    """Write ``summary.md``, ``summary.json`` and the figures of a sweep.

    Returns:
        ``{"summary": path of summary.md, "figures": [paths], "data": summary}``.
    """
    rows = table.rows(trial_ids)
    summary = summarize(config, rows)
    figures: list[str] = []
    try:
        from vimpc.plotting import sweep as sweep_plots
    except ImportError:
        from vimpc.cli import note_once

        note_once(
            "matplotlib is not installed (pip install 'vimpc[plot]'): the sweep's "
            "figures are not drawn; the table and summary are written"
        )
        sweep_plots = None
    if sweep_plots is not None:
        for metric in summary["metrics"]:
            bars = [
                (cell_label(c["params"], summary["varying"]), c["metrics"][metric])
                for c in summary["cells"]
                if metric in c["metrics"]
            ]
            if bars:
                name = metric.replace("/", "_")
                figures.append(
                    str(
                        sweep_plots.bar_chart(
                            bars,
                            out_dir / f"bars_{name}.png",
                            title=f"{config.name}: {metric}",
                            ylabel=metric,
                        )
                    )
                )
        curves = {
            cell_label(c["params"], summary["varying"]): c["curve"]
            for c in summary["cells"]
            if c.get("curve")
        }
        if curves:
            figures.append(
                str(
                    sweep_plots.curve_bands(
                        curves,
                        out_dir / f"curves_{config.curve}.png",
                        title=f"{config.name}: {config.curve}",
                        ylabel=config.curve,
                    )
                )
            )
    write_json(out_dir / "summary.json", summary)
    path = atomic_write_text(out_dir / "summary.md", markdown(config, summary, rows, figures))
    return {"summary": str(path), "figures": figures, "data": summary}


__all__ = [
    "ResultsTable",
    "cell_label",
    "extract_metrics",
    "markdown",
    "summarize",
    "write_report",
]
