"""SIGINT, SIGTERM and SIGHUP in the hil commands: every one ends a run the way Ctrl-C does.

Python turns SIGINT into KeyboardInterrupt wherever the main thread happens to be, and SIGTERM
(what `kill`, systemd, CI runners and `timeout` send) kills it on the spot: the bus log's
temporary file stays, the firmware's summary and summary.json are lost. Under `handled()` (the
command line, hil/__main__.py) one handler takes all three signals:

- inside `deferred()` (a whole HIL run: hil/run.py) it is only remembered; the run's tick loop
  calls `check()` at every tick boundary, which raises `Interrupted(signum)` (a
  KeyboardInterrupt), so the run ends between two whole ticks (the bus log agrees with the
  counters) and its clean-up and outputs are never cut short;
- inside `armed()` (the demo between its runs: plots, open-loop comparisons) the first signal
  raises at once, and a signal remembered meanwhile is raised on entering it;
- a second signal while the first is handled is only remembered.

The command then exits 128 + the signal number: 130 (SIGINT), 143 (SIGTERM), 129 (SIGHUP), the
codes a shell reports for a process the signal killed. Without `handled()` (library use, tests
calling run_hil) nothing changes: armed() and deferred() do nothing, SIGINT is KeyboardInterrupt.
"""
from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from typing import Any, Optional

SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class Interrupted(KeyboardInterrupt):
    """A signal ended the run; `signum` says which."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal_name(signum))
        self.signum = int(signum)


def signal_name(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def signum_of(exc: BaseException) -> int:
    """The signal behind a KeyboardInterrupt (a plain one is Python's SIGINT)."""
    return int(getattr(exc, "signum", signal.SIGINT))


def exit_status(signum: int) -> int:
    """What the command exits with after the signal: 128 + its number, as a shell reports it."""
    return 128 + int(signum)


class _State:
    def __init__(self) -> None:
        self.installed = False
        self.armed = False
        self.pending: Optional[int] = None


_state = _State()


def _handler(signum: int, frame: Any) -> None:
    first = _state.pending is None
    if first:
        _state.pending = signum
    if first and _state.armed:
        raise Interrupted(signum)


def pending() -> Optional[int]:
    """The signal that arrived under handled(), if any (raised or not yet)."""
    return _state.pending


def check() -> None:
    """Raise Interrupted if a signal arrived while deferred."""
    if _state.installed and _state.pending is not None:
        raise Interrupted(_state.pending)


@contextlib.contextmanager
def handled() -> Iterator[None]:
    """Install the handler for SIGNALS (main thread only) for the duration; restore the old ones."""
    if _state.installed or threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.getsignal(s) for s in SIGNALS}
    _state.installed, _state.armed, _state.pending = True, False, None
    try:
        for s in SIGNALS:
            signal.signal(s, _handler)
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        _state.installed, _state.armed = False, False


@contextlib.contextmanager
def armed() -> Iterator[None]:
    """A signal raises Interrupted here (at once, also if one came while deferred)."""
    if not _state.installed:
        yield
        return
    before = _state.armed
    _state.armed = True
    try:
        check()
        yield
    finally:
        _state.armed = before


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """A signal is only remembered here; the next armed() or check() raises it."""
    if not _state.installed:
        yield
        return
    before = _state.armed
    _state.armed = False
    try:
        yield
    except BaseException:
        _state.armed = before
        raise
    _state.armed = before
    if before:
        check()   # back in an armed part: a signal that came meanwhile is raised now
