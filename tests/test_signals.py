"""pixnav_core.interrupts and the runner: SIGTERM ends a command as Ctrl-C does, with exit 143; a
deferred block finishes before a signal is delivered; the executor stops its workers when the
caller stops taking results. Real signals sent to this process and real worker processes; the
commands' own SIGTERM runs are in test_interrupts.py."""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import pytest

from pixnav_core.cli_run import EXIT_INTERRUPTED, run_command
from pixnav_core.executor import Executor
from pixnav_core.interrupts import EXIT_TERMINATED, deferred_signals, sigterm_as_interrupt, signal_of


def _signal_soon(sig: int, delay: float = 0.05) -> None:
    threading.Timer(delay, os.kill, (os.getpid(), sig)).start()



@pytest.fixture(autouse=True)
def default_sigterm():
    """SIGTERM at its default action, as a command starts: a test before these in the same process
    may have left a handler (``ray.init`` installs one), which ``sigterm_as_interrupt`` respects."""
    before = signal.signal(signal.SIGTERM, signal.SIG_DFL)
    yield
    signal.signal(signal.SIGTERM, before)

def test_sigterm_ends_a_command_as_ctrl_c_does_with_exit_143(capsys):
    before = signal.getsignal(signal.SIGTERM)

    def command() -> int:
        _signal_soon(signal.SIGTERM)
        time.sleep(30)
        return 0

    assert EXIT_TERMINATED == 143
    assert run_command("prog", command, interrupted=lambda: "interrupted; rerun with --resume") == 143
    assert capsys.readouterr().err == "prog: interrupted by SIGTERM; rerun with --resume\n"
    assert signal.getsignal(signal.SIGTERM) is before  # restored

    def ctrl_c() -> int:
        _signal_soon(signal.SIGINT)
        time.sleep(30)
        return 0

    assert run_command("prog", ctrl_c) == EXIT_INTERRUPTED
    assert capsys.readouterr().err == "prog: interrupted\n"


def test_a_deferred_block_runs_whole_and_the_signal_comes_after():
    done = []
    with sigterm_as_interrupt():
        with pytest.raises(KeyboardInterrupt) as e:
            with deferred_signals():
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(0.2)  # the signal arrived; the block goes on
                done.append("step")
            done.append("after")  # never: delivered as the block ended
    assert done == ["step"] and signal_of(e.value) == signal.SIGTERM
    with pytest.raises(KeyboardInterrupt) as e:
        with deferred_signals():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.2)
            done.append("ctrl-c step")
    assert done[-1] == "ctrl-c step" and signal_of(e.value) == signal.SIGINT


def _sleepy(path: str, threads: int, progress=None) -> None:
    Path(path).write_text(str(os.getpid()))
    time.sleep(120)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def test_workers_are_stopped_when_the_caller_stops_taking_results(tmp_path):
    files = [tmp_path / "a", tmp_path / "b"]
    ex = Executor("local", 2, threads=1)

    def sigterm_once_both_run() -> None:
        while not all(f.is_file() for f in files):
            time.sleep(0.05)
        os.kill(os.getpid(), signal.SIGTERM)

    watcher = threading.Thread(target=sigterm_once_both_run, daemon=True)
    try:
        with sigterm_as_interrupt():
            watcher.start()
            with pytest.raises(KeyboardInterrupt):
                list(ex.map(_sleepy, [(str(f),) for f in files]))
        pids = [int(f.read_text()) for f in files]
        t0 = time.monotonic()
        while any(map(_alive, pids)) and time.monotonic() - t0 < 10:
            time.sleep(0.05)
        assert not any(map(_alive, pids)), "a worker outlived the stopped map"
        assert list(ex.map(_double, [(3,)])) == [(0, 6)]  # a fresh pool for the next map
    finally:
        ex.close()


def _double(x: int, threads: int, progress=None) -> int:
    return 2 * x


def test_starting_ray_keeps_the_commands_sigterm_handler():
    """ray.init installs its own SIGTERM handler (sys.exit(15), no 143, no interrupted line): the
    executor puts the command's back, so ``--executor ray`` ends on SIGTERM as the others do."""
    import importlib.util

    from conftest import require

    require(importlib.util.find_spec("ray") is not None, "ray (pip install '.[ray]')")
    with sigterm_as_interrupt():
        ours = signal.getsignal(signal.SIGTERM)
        assert ours is not signal.SIG_DFL
        ex = Executor("ray", 1, threads=1)
        try:
            assert signal.getsignal(signal.SIGTERM) is ours
        finally:
            ex.close()
