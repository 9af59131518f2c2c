"""SIGINT and SIGTERM end a ``vimpc`` command: one line on stderr, exit 128 + N.

:func:`run` runs a command under :func:`handled`, whose handlers raise
:class:`Interrupted` in the main thread. It is a ``BaseException``, like
``KeyboardInterrupt``, so ``except Exception`` does not swallow it, and it unwinds
the command, so every ``finally`` runs: an atomic write in progress removes its
temporary file and the last checkpoint stays as it was. :func:`exit_interrupted`
then prints one line and leaves with ``os._exit``. Skipping the interpreter's
shutdown is deliberate: shutting down while XLA's and MuJoCo's threads still run
can crash (the segmentation fault reported after Ctrl-C), and nothing is left to
clean up once the exception has unwound.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from typing import Any, NoReturn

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


class _State:
    installed = False  # inside handled()
    received: int | None = None  # the first signal since handled() began
    deferring = 0  # depth of deferred() blocks


def _handle(signum: int, frame) -> None:
    del frame
    if _State.received is not None:
        # A second signal while the first unwinds: leave at once.
        os._exit(128 + _State.received)
    _State.received = signum
    if not _State.deferring:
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
    _State.received = None
    for signum in SIGNALS:
        signal.signal(signum, _handle)
    _State.installed = True
    try:
        yield
    finally:
        _State.installed = False
        for signum, handler in previous.items():
            signal.signal(signum, handler)


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """A block that a handled signal does not cut: it raises when the block ends.

    For writes that belong together (a checkpoint and its metrics file), so that an
    interrupted run leaves both of the same episode. A no-op outside
    :func:`handled`; a second signal still ends the process at once.
    """
    _State.deferring += 1
    try:
        yield
    finally:
        _State.deferring -= 1
    check()


def check() -> None:
    """Raise :class:`Interrupted` if a handled signal arrived and nothing raised it.

    A handler that runs while Python is inside a garbage-collection callback (JAX
    registers one) or a ``__del__`` has its exception printed as "Exception ignored"
    and dropped, so the command would go on. Loops call this between units of work
    (:meth:`vimpc.progress.Bar.update` does), so that such a signal still ends the
    command at the next unit. A no-op outside :func:`handled` and inside
    :func:`deferred`.
    """
    if _State.installed and not _State.deferring and _State.received is not None:
        raise Interrupted(_State.received)


def run(main_fn: Callable[..., int], *args: Any) -> int:
    """``main_fn(*args)`` under :func:`handled`; a signal ends it with one line.

    Code that a signal interrupts inside a callback from compiled code (a
    ``jax.pure_callback``) may see the exception wrapped in another, or swallowed;
    so whenever a signal arrived, the command ends as interrupted, whatever
    ``main_fn`` raised or returned.

    Args:
        main_fn: the command; returns its exit status.
        *args: its arguments.

    Returns:
        ``main_fn``'s exit status when no signal arrived.
    """
    try:
        with handled():
            status = main_fn(*args)
    except Interrupted as stop:
        exit_interrupted(stop)
    except BaseException:
        if _State.received is not None:
            exit_interrupted(Interrupted(_State.received))
        raise
    if _State.received is not None:
        exit_interrupted(Interrupted(_State.received))
    return status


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
