"""pixnav_core.lock: one writer per folder. A held lock refuses a second writer naming its holder;
a lock whose holder has ended (a real process that exited, a recycled pid, an earlier boot) is
taken over with a note; one held on another host, or unreadable, is never taken over; release
removes only the process's own lock, and the folder made for it when the run left it empty.
The refusal of a second ``pixnav-gen`` on a running one's folder is in test_interrupts.py."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys

import pytest

from pixnav_core.cli_run import run_command
from pixnav_core.lock import LOCK_NAME, LockedError, LockHolder, folder_lock, target_lock


def _ended_pid() -> int:
    """The pid of a process that has run and been reaped."""
    proc = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True,
                          check=True)
    return int(proc.stdout)


def _plant(folder, **changes) -> dict:
    """A lock file in ``folder`` as another process would have written it (this one's facts, changed)."""
    folder.mkdir(parents=True, exist_ok=True)
    doc = {**json.loads(LockHolder.me("pixnav-gen generate").text()), **changes}
    (folder / LOCK_NAME).write_text(json.dumps(doc))
    return doc


def test_a_held_lock_refuses_a_second_writer_naming_the_holder(tmp_path):
    out = tmp_path / "ds"
    with folder_lock(out, "pixnav-gen generate") as held:
        doc = json.loads((out / LOCK_NAME).read_text())
        assert doc["pid"] == os.getpid() and doc["host"] == socket.gethostname()
        assert doc["command"] == "pixnav-gen generate" and doc["started"].endswith("Z")
        with pytest.raises(LockedError) as e:
            folder_lock(out, "pixnav-gen generate").acquire()
        msg = str(e.value)
        assert msg.startswith(f"{out}: in use by pixnav-gen generate (pid {os.getpid()} on {socket.gethostname()}, "
                              f"since {doc['started']})")
        assert run_command("pixnav-gen", lambda: folder_lock(out, "x").acquire() and 0) == 1  # exit 1
        assert held.holder is not None
    assert not out.exists()  # made for the lock, left empty: removed with it
    assert [p.name for p in tmp_path.iterdir()] == []


def test_release_keeps_a_folder_the_run_wrote_in_and_a_folder_that_was_there(tmp_path):
    out = tmp_path / "ds"
    with folder_lock(out, "w"):
        (out / "manifest.json").write_text("{}")
    assert [p.name for p in out.iterdir()] == ["manifest.json"]
    with folder_lock(out, "w"):
        (out / "manifest.json").unlink()
    assert out.is_dir() and not any(out.iterdir())


def test_a_lock_of_an_ended_process_is_taken_over_with_a_note(tmp_path, capsys):
    out = tmp_path / "ds"
    stale = _plant(out, pid=_ended_pid(), pid_start=None)
    with folder_lock(out, "pixnav-gen generate"):
        assert json.loads((out / LOCK_NAME).read_text())["pid"] == os.getpid()
    err = capsys.readouterr().err
    assert err == (f"pixnav-gen generate: note: took over the lock of {out} from pixnav-gen generate "
                   f"(pid {stale['pid']}, since {stale['started']}), which has ended\n")
    assert not (out / LOCK_NAME).exists() and not list(out.glob(f"{LOCK_NAME}*"))


def test_a_recycled_pid_or_an_earlier_boot_is_not_taken_for_the_holder(tmp_path):
    me = LockHolder.me("x")
    assert not me.gone()  # this process, alive
    assert LockHolder(**{**me.__dict__, "pid_start": (me.pid_start or 0) + 1}).gone() == (me.pid_start is not None)
    assert LockHolder(**{**me.__dict__, "boot_id": "another-boot"}).gone() == (me.boot_id is not None)
    out = tmp_path / "ds"
    _plant(out, pid_start=(me.pid_start or 0) + 1)  # "this pid", but a process that started at another time
    if me.pid_start is not None:
        with folder_lock(out, "w"):
            pass


def test_a_lock_held_on_another_host_or_unreadable_is_never_taken_over(tmp_path):
    out = tmp_path / "ds"
    _plant(out, pid=_ended_pid(), host="node-17")
    with pytest.raises(LockedError, match=f"on node-17, since .*; if that run has ended, remove {out / LOCK_NAME}"):
        folder_lock(out, "w").acquire()
    (out / LOCK_NAME).write_text("")  # torn or damaged
    with pytest.raises(LockedError, match="cannot be read .damaged, or being written.; remove it if no run"):
        folder_lock(out, "w").acquire()
    assert (out / LOCK_NAME).read_text() == ""


def test_release_leaves_a_lock_that_is_no_longer_its_own(tmp_path):
    out = tmp_path / "ds"
    lock = folder_lock(out, "w").acquire()
    theirs = _plant(out, pid=12345, token="feedfacefeedface")  # taken over by another run meanwhile
    lock.release()
    assert json.loads((out / LOCK_NAME).read_text()) == theirs


def test_a_target_lock_sits_beside_a_folder_made_elsewhere(tmp_path):
    out = tmp_path / "lerobot"
    with target_lock(out, "pixnav-gen export"):
        assert (tmp_path / ".lerobot.lock").is_file() and not out.exists()
        with pytest.raises(LockedError, match=f"{out}: in use by pixnav-gen export"):
            target_lock(out, "pixnav-gen export").acquire()
    assert not any(tmp_path.iterdir())
    assert target_lock(tmp_path / "missing" / "out", "x") is None  # the writer names the missing folder itself
