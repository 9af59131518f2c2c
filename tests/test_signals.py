"""vimpc._signals: a signal ends the command as interrupted, whatever it does then."""

import os
import signal
import time

import pytest

from vimpc import _signals


@pytest.fixture
def exits(monkeypatch):
    # os._exit would end pytest: it raises SystemExit(status) here instead, and the
    # handlers that exit_interrupted leaves (SIG_IGN) are put back afterwards.
    previous = {signum: signal.getsignal(signum) for signum in _signals.SIGNALS}

    def fake_exit(status):
        raise SystemExit(status)

    monkeypatch.setattr(_signals.os, "_exit", fake_exit)
    yield
    for signum, handler in previous.items():
        signal.signal(signum, handler)


def signalled(signum):
    os.kill(os.getpid(), signum)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:  # the handler runs between bytecodes
        time.sleep(0.001)
    raise AssertionError("the signal was not handled")


def plain(signum):
    signalled(signum)
    return 0


def swallowed(signum):
    try:
        signalled(signum)
    except BaseException:
        return 2  # as a careless `except` would
    return 0


def wrapped(signum):
    # As a callback from compiled code may report it.
    try:
        signalled(signum)
    except BaseException as err:
        raise RuntimeError("callback failed") from err


@pytest.mark.parametrize("command", [plain, swallowed, wrapped])
@pytest.mark.parametrize(
    ("signum", "status", "name"),
    [(signal.SIGINT, 130, "SIGINT"), (signal.SIGTERM, 143, "SIGTERM")],
)
def test_a_signal_ends_the_command_with_one_line(
    exits, capsys, command, signum, status, name
):
    with pytest.raises(SystemExit) as stop:
        _signals.run(command, signum)
    assert stop.value.code == status
    assert capsys.readouterr().err == f"vimpc: interrupted by {name}\n"


def test_without_a_signal_the_status_is_returned_and_handlers_restored(exits):
    before = signal.getsignal(signal.SIGINT)
    assert _signals.run(lambda: 7) == 7
    with pytest.raises(ValueError, match="bad"):
        _signals.run(lambda: (_ for _ in ()).throw(ValueError("bad")))
    assert signal.getsignal(signal.SIGINT) is before


def test_the_hint_and_an_open_line(exits, capsys):
    def command():
        try:
            signalled(signal.SIGINT)
        except _signals.Interrupted as stop:
            stop.hint, stop.line_open = "continue with X", True
            raise

    with pytest.raises(SystemExit):
        _signals.run(command)
    assert (
        capsys.readouterr().err == "\nvimpc: interrupted by SIGINT; continue with X\n"
    )


def test_a_deferred_block_finishes_before_the_signal_ends_the_command(exits, capsys):
    done = []

    def command():
        with _signals.deferred():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.05)  # the handler has run by now, and returned
            done.append("both files written")
        done.append("after the block")  # never reached
        return 0

    with pytest.raises(SystemExit) as stop:
        _signals.run(command)
    assert stop.value.code == 143 and done == ["both files written"]
    assert capsys.readouterr().err == "vimpc: interrupted by SIGTERM\n"
    # Outside a command, deferred() is a plain block.
    with _signals.deferred():
        done.append("library use")
    assert done[-1] == "library use"


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_a_signal_swallowed_by_a_gc_callback_ends_the_command_at_the_next_unit(
    exits, capsys
):
    # The handler's exception, raised while Python runs a garbage-collection callback
    # (JAX registers one), is printed as "Exception ignored" and dropped; the
    # command must still end at its next progress update, not run to its end.
    import gc

    from vimpc import progress

    units = []

    def callback(phase, info):
        if phase == "start" and len(units) == 1:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.05)  # the handler runs in here; its exception is lost

    def command():
        with progress.Bar("work", total=5) as bar:
            for unit in range(5):
                units.append(unit)
                gc.callbacks.append(callback)
                try:
                    gc.collect()
                finally:
                    gc.callbacks.remove(callback)
                bar.update()
        return 0

    with pytest.raises(SystemExit) as stop:
        _signals.run(command)
    assert stop.value.code == 143 and units == [0]
    assert capsys.readouterr().err.endswith("vimpc: interrupted by SIGTERM\n")
