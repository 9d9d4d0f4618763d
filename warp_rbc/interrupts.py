"""Interrupts (SIGINT) and terminations (SIGTERM) that always stop a command, and blocks they
never cut in half.

Python raises the exception of a signal between two bytecodes of whatever runs at that moment; if
that is a destructor (Warp frees every array in ``array.__del__``) the exception is printed as
"Exception ignored" and dropped, and the run goes on. So the command line's handlers
(:func:`handling_interrupts`) note each signal as well as raise it, and the run calls
:func:`raise_pending` at its safe points (every check of a relaxation, every history row): a
dropped interrupt is raised again there, within one check interval. :func:`deferred_signals`
holds both signals back while a block that changes several files runs."""

from __future__ import annotations

import contextlib
import signal
import threading

SIGNALS = (signal.SIGINT, signal.SIGTERM)
_pending: list[int] = []  # signals noted by the handlers and not yet handled by the command


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the run is, so that it writes its partial summary like an interrupt."""


def _exception(signum: int) -> KeyboardInterrupt:
    return Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()


def _on_signal(signum, frame):
    _pending.append(signum)
    raise _exception(signum)


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


@contextlib.contextmanager
def _signal_handlers(handler):
    """``handler`` for SIGINT and SIGTERM while the block runs, the old handlers after it."""
    old = {sig: signal.signal(sig, handler) for sig in SIGNALS}
    try:
        yield
    finally:
        for sig, previous in old.items():
            signal.signal(sig, previous)


@contextlib.contextmanager
def handling_interrupts():
    """The command line's handlers for SIGINT and SIGTERM while the block runs (main thread only;
    elsewhere the block runs as it is); the old handlers and no pending signal after it."""
    if not _main_thread():
        yield
        return
    try:
        with _signal_handlers(_on_signal):
            yield
    finally:
        _pending.clear()


def raise_pending() -> None:
    """Raise the exception of a signal whose first raise was dropped (see above)."""
    if _pending:
        raise _exception(_pending[-1])


@contextlib.contextmanager
def deferred_signals():
    """SIGINT and SIGTERM held back while the block runs and delivered after it: a block that
    changes several files (or a recorder's history and its USD frame) is never cut in half.

    The hold is at the Python level — the block's handlers only note a signal, and the old
    handlers get it once the block is done — because a signal mask holds for one thread alone:
    the USD library's worker threads would take a process signal the main thread masks, and
    Python would still raise it in the main thread mid-block. Outside the main thread (where no
    handler can be set) the block runs as it is."""
    if not _main_thread():
        yield
        return
    held: list[int] = []
    try:
        with _signal_handlers(lambda signum, frame: held.append(signum)):
            yield
    finally:
        for sig in dict.fromkeys(held):  # each held signal once, to the handler that was in place
            signal.raise_signal(sig)
