"""SIGINT and SIGTERM end a ``vimpc`` command: one line on stderr, exit 128 + N.

:func:`handled` installs handlers that raise :class:`Interrupted` (a
``BaseException``, like ``KeyboardInterrupt``, so ``except Exception`` does not
swallow it) in the main thread. The exception unwinds the command, so every
``finally`` runs: an atomic write in progress removes its temporary file, and the
last checkpoint stays as it was. :func:`exit_interrupted` then prints one line and
leaves with ``os._exit``. Leaving without the interpreter's shutdown is deliberate:
a normal exit while XLA's and MuJoCo's threads are still running is where the
segmentation fault after Ctrl-C came from, and nothing is left to clean up once the
exception has unwound.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from collections.abc import Iterator
from typing import NoReturn

#: The signals handled and their names in the message.
SIGNALS = {signal.SIGINT: "SIGINT", signal.SIGTERM: "SIGTERM"}


class Interrupted(BaseException):  # noqa: N818 (named like KeyboardInterrupt)
    """A handled signal arrived.

    Attributes:
        signum: the signal number.
        hint: what to do next (one sentence, may be empty), set by the command.
        line_open: whether the command left a partial line on stderr.
    """

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum
        self.hint = ""
        self.line_open = False

    @property
    def exit_status(self) -> int:
        """``128 + signum``: 130 for SIGINT, 143 for SIGTERM (the shell's convention)."""
        return 128 + self.signum


_first: list[int] = []


def _raise(signum: int, frame) -> None:
    del frame
    if _first:
        # A second signal while the first unwinds: leave at once.
        os._exit(128 + _first[0])
    _first.append(signum)
    raise Interrupted(signum)


@contextlib.contextmanager
def handled() -> Iterator[None]:
    """Within the block, SIGINT and SIGTERM raise :class:`Interrupted`.

    The previous handlers come back on leaving. Outside the main thread (where
    Python cannot set handlers) this does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {signum: signal.getsignal(signum) for signum in SIGNALS}
    _first.clear()
    for signum in SIGNALS:
        signal.signal(signum, _raise)
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def message(stop: Interrupted, prog: str = "vimpc") -> str:
    """The one line that reports ``stop`` (without a newline)."""
    text = f"{prog}: interrupted by {SIGNALS.get(stop.signum, stop.signum)}"
    return f"{text}; {stop.hint}" if stop.hint else text


def exit_interrupted(stop: Interrupted, prog: str = "vimpc") -> NoReturn:
    """Print :func:`message` on stderr, flush, and exit with ``stop.exit_status``."""
    for signum in SIGNALS:
        signal.signal(signum, signal.SIG_IGN)
    # On a terminal the shell echoed "^C" after the last output, so the message
    # starts a line of its own there too.
    try:
        line_open = stop.line_open or sys.stderr.isatty()
    except (AttributeError, ValueError):
        line_open = stop.line_open
    for stream, text in (
        (sys.stdout, ""),
        (sys.stderr, ("\n" if line_open else "") + message(stop, prog) + "\n"),
    ):
        with contextlib.suppress(Exception):
            stream.write(text)
            stream.flush()
    os._exit(stop.exit_status)
