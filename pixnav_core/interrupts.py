"""SIGTERM handled as Ctrl-C is, and steps that a signal may not cut in two.

A cluster scheduler stops a job with SIGTERM (then SIGKILL after a grace period); a user with
Ctrl-C (SIGINT). ``sigterm_as_interrupt`` (installed by ``cli_run.run_command`` around every
command) raises a ``KeyboardInterrupt`` in the main thread on SIGTERM too (``signal_of`` tells
them apart), so both signals unwind the same way: work in flight is abandoned (temporary files removed or left under
temporary names, worker processes stopped: ``executor``), locks released, finished work kept,
and the command exits 130 (SIGINT) or 143 (SIGTERM, 128 + 15).

``deferred_signals`` holds both signals for the length of a block whose effects must land whole
or not at all (one optimiser step and its log rows in ``pixnav-train``): a signal arriving
inside is delivered when the block ends.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

EXIT_TERMINATED = 128 + signal.SIGTERM


def _raise_terminated(signum, frame) -> None:
    # a KeyboardInterrupt, not a class of our own: every handler of Ctrl-C handles it, and no
    # ``except Exception`` (nor the toolkit's PixNavError) swallows it
    exc = KeyboardInterrupt("SIGTERM")
    exc.signum = signal.SIGTERM
    raise exc


def signal_of(exc: KeyboardInterrupt) -> int:
    """The signal behind a KeyboardInterrupt: SIGTERM (from ``sigterm_as_interrupt``) or SIGINT."""
    return getattr(exc, "signum", signal.SIGINT)


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


@contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Within the block, SIGTERM raises a KeyboardInterrupt in the main thread; the previous handler
    is restored after. Left alone where SIGTERM is ignored (``nohup``-style launchers) or
    already handled by the program, and outside the main thread (signals are the main thread's)."""
    if not _main_thread() or signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL:
        yield
        return
    signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


@contextmanager
def deferred_signals() -> Iterator[None]:
    """Hold SIGINT and SIGTERM while the block runs and deliver the first that came when it ends
    (to the handler that was in place: a KeyboardInterrupt, or the default action). A block that raises is left to its own exception. No-op outside the main thread."""
    if not _main_thread():
        yield
        return
    pending: list[int] = []
    before = {}
    for s in (signal.SIGINT, signal.SIGTERM):
        h = signal.getsignal(s)
        if h not in (signal.SIG_IGN, None):
            before[s] = h
            signal.signal(s, lambda signum, frame: pending.append(signum))
    try:
        yield
    finally:
        for s, h in before.items():
            signal.signal(s, h)
    if pending:
        signal.raise_signal(pending[0])
