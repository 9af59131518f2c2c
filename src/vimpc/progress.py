"""Progress of long commands on stderr: a bar on a terminal, timestamped lines otherwise.

On a terminal, :class:`Bar` draws a ``rich`` progress bar that is rewritten in place
and removed when it ends, and :func:`log` prints its line above the bar. When stderr
is not a terminal (a file, a pipe, a CI log), both write plain lines that start with
a timestamp and never a carriage return, and a bar reports at most every tenth of its
total. :func:`configure` with ``quiet=True`` silences both (``--quiet``); warnings and
errors are not progress and are printed regardless.
"""

from __future__ import annotations

import sys
import time
from typing import IO, Any

from vimpc import _signals

_STATE: dict[str, Any] = {"quiet": False, "stream": None, "live": None, "bar": None}


def configure(*, quiet: bool = False, stream: IO[str] | None = None) -> None:
    """Set the process-wide progress mode.

    Args:
        quiet: print no progress at all.
        stream: where progress goes (default: ``sys.stderr`` at the time of writing).
    """
    _STATE["quiet"] = bool(quiet)
    _STATE["stream"] = stream


def is_quiet() -> bool:
    """Whether progress is silenced."""
    return bool(_STATE["quiet"])


def _stream() -> IO[str]:
    return _STATE["stream"] or sys.stderr


def is_terminal() -> bool:
    """Whether progress goes to a terminal (a bar) rather than a file (lines)."""
    isatty = getattr(_stream(), "isatty", None)
    try:
        return bool(isatty and isatty())
    except ValueError:  # a closed stream
        return False


def timestamp() -> str:
    """The local time as ``YYYY-MM-DD HH:MM:SS``."""
    return time.strftime("%Y-%m-%d %H:%M:%S")


def log(message: str) -> None:
    """One line of progress: above the bar on a terminal, timestamped otherwise.

    Args:
        message: the line (without a newline).
    """
    if _STATE["quiet"]:
        return
    live = _STATE["live"]
    if live is not None:
        live.console.print(message, markup=False, highlight=False)
        return
    stream = _stream()
    if is_terminal():
        stream.write(message + "\n")
    else:
        stream.write(f"{timestamp()} {message}\n")
    stream.flush()


def _rich_available() -> bool:
    # rich is the optional extra vimpc[cli]; without it a terminal gets lines.
    try:
        import rich.progress  # noqa: F401
    except ImportError:
        return False
    return True


class Bar:
    """A progress bar over ``total`` units (a spinner with the elapsed time if None).

    Use it as a context manager and call :meth:`update`; on a terminal it is a
    ``rich`` bar, otherwise it writes a timestamped line when it starts, at every
    tenth of ``total`` and when it ends.

    Args:
        description: what is being done, e.g. ``"episodes"``.
        total: the number of units, or None when unknown.
        unit: the unit's name in the plain lines, e.g. ``"step"``.
        report_lines: whether plain lines report every tenth (the caller may log
            its own line per unit instead); the start and end are always written.
    """

    def __init__(
        self,
        description: str,
        total: int | None = None,
        *,
        unit: str = "",
        report_lines: bool = True,
    ):
        self.description = description
        self.total = total
        self.unit = unit
        self.report_lines = report_lines
        self.completed = 0
        self._progress: Any = None
        self._task: Any = None
        self._next_report = 0
        self._outer: Bar | None = None
        self._start = 0.0

    def set_total(self, total: int) -> None:
        """Give the bar its total once it is known (e.g. a reproduction's runs)."""
        self.total = int(total)
        if self._progress is not None:
            self._progress.update(self._task, total=self.total)
        else:
            self._next_report = max(self._step(), self.completed + 1)

    def __enter__(self) -> Bar:
        self._start = time.perf_counter()
        self._outer = _STATE["bar"]
        _STATE["bar"] = self
        if _STATE["quiet"]:
            return self
        if is_terminal() and _STATE["live"] is None and _rich_available():
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                SpinnerColumn,
                TextColumn,
                TimeElapsedColumn,
            )

            # The bar and count columns are there from the start: a total may come
            # later (set_total); until then the bar pulses.
            columns: list[Any] = [
                SpinnerColumn(),
                TextColumn("{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TimeElapsedColumn(),
            ]
            self._progress = Progress(
                *columns,
                console=Console(file=_stream()),
                transient=True,
                redirect_stdout=False,
                redirect_stderr=False,
            )
            self._progress.start()
            self._task = self._progress.add_task(self.description, total=self.total)
            _STATE["live"] = self._progress
        else:
            log(self._line("started"))
            self._next_report = self._step()
        return self

    def _step(self) -> int:
        # Plain lines report at every tenth of the total.
        return max(1, -(-(self.total or 0) // 10)) if self.total else 0

    def _line(self, what: str) -> str:
        if self.total is None or what == "started":
            return f"{self.description}: {what}"
        unit = f" {self.unit}s" if self.unit else ""
        return (
            f"{self.description}: {self.completed}/{self.total}{unit} {what}".rstrip()
        )

    def update(
        self, completed: int | None = None, *, description: str | None = None
    ) -> None:
        """Report progress.

        Args:
            completed: units done so far (default: one more than before).
            description: a new description (shown on the bar; plain lines show it
                at the next report).
        """
        # A signal whose exception a GC callback swallowed ends the command here.
        _signals.check()
        self.completed = self.completed + 1 if completed is None else int(completed)
        if description is not None:
            self.description = description
        if _STATE["quiet"]:
            return
        if self._progress is not None:
            self._progress.update(
                self._task, completed=self.completed, description=self.description
            )
        elif self.report_lines and self.total and self.completed >= self._next_report:
            if self.completed < self.total:
                log(self._line(""))
            step = self._step()
            self._next_report = (self.completed // step + 1) * step

    def __exit__(self, exc_type, exc, tb) -> None:
        _STATE["bar"] = self._outer
        if self._progress is not None:
            self._progress.stop()
            _STATE["live"] = None
            self._progress = None
        elif not _STATE["quiet"]:
            elapsed = time.perf_counter() - self._start
            what = "done" if exc_type is None else "stopped"
            log(self._line(f"{what} ({elapsed:.1f} s)"))


def set_total(total: int) -> None:
    """Give the innermost running :class:`Bar` its total (nothing if none runs).

    Library code that runs under a bar it did not make (a reproduction under
    ``vimpc reproduce``'s) declares its units with this and :func:`advance`.
    """
    if _STATE["bar"] is not None:
        _STATE["bar"].set_total(total)


def advance(units: int = 1) -> None:
    """Count ``units`` more done on the innermost running :class:`Bar` (if any)."""
    bar = _STATE["bar"]
    if bar is not None:
        bar.update(bar.completed + units)


__all__ = [
    "Bar",
    "advance",
    "configure",
    "is_quiet",
    "is_terminal",
    "log",
    "set_total",
    "timestamp",
]
