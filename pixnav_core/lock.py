"""One writer per output folder: a lock file naming its holder, as git's ``index.lock``.

A writing command (``pixnav-gen generate|spec|export``, ``pixnav-train`` and its ``dagger``,
``pixnav-bench eval``) holds a lock for as long as it writes; a second one on the same folder
refuses with one line naming the holder (``LockedError``, exit 1). Readers (``verify``,
``info``, the loader, the leaderboard) take no lock.

The lock file holds one JSON object: the holder's pid, host, the kernel's boot id and the pid's
start tick (so a recycled pid is not taken for the holder), its start time (UTC), its command
and a random token. It is created whole or not at all: written under a name of its own, fsynced,
then hard-linked to the lock's name, which fails when a lock is there (``O_CREAT | O_EXCL`` where
the file system has no hard links). A lock whose holder is gone (same host and boot, pid not
alive or alive as another process) is taken over with a note on stderr; one held on another host
is never taken over (its liveness cannot be seen from here). The lock is released on every exit
the process lives through (an exception, Ctrl-C, SIGTERM: ``pixnav_core.interrupts``); after a
SIGKILL the next run takes it over.

    folder/.pixnav.lock           ``folder_lock``: a folder written in place (a dataset, a run, results)
    parent/.<name>.lock           ``target_lock``: a folder or file made elsewhere and renamed to <name>
"""

from __future__ import annotations

import datetime as _dt
import errno
import json
import os
import secrets
import socket
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

from .errors import FileError
from .fileio import named_os_error

LOCK_NAME = ".pixnav.lock"
#: errors of ``os.link`` on a file system without hard links (then O_CREAT | O_EXCL)
_NO_LINKS = {errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EXDEV, errno.EMLINK}


class LockedError(FileError):
    """The output folder is held by another writer (exit 1); names the lock's holder."""

    def __init__(self, folder: Path, lock: Path, holder: "LockHolder | None"):
        if holder is None:
            why = (f"in use: its lock {lock} cannot be read (damaged, or being written); "
                   f"remove it if no run is writing there")
        else:
            why = f"in use by {holder.command} (pid {holder.pid} on {holder.host}, since {holder.started})"
            if holder.host != socket.gethostname():
                why += f"; if that run has ended, remove {lock}"
        super().__init__(folder, why)
        self.holder = holder


@dataclass(frozen=True)
class LockHolder:
    """Who holds a lock: what its file says."""

    pid: int
    host: str
    boot_id: str | None
    """the kernel's boot id (Linux), so a pid of an earlier boot is not taken for a live holder"""
    pid_start: int | None
    """the pid's start time in clock ticks since boot (Linux), so a recycled pid is not either"""
    started: str
    """when the lock was taken, UTC"""
    command: str
    token: str

    @classmethod
    def me(cls, command: str) -> "LockHolder":
        started = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
        return cls(pid=os.getpid(), host=socket.gethostname(), boot_id=_boot_id(), pid_start=_pid_start(os.getpid()),
                   started=started, command=command, token=secrets.token_hex(8))

    @classmethod
    def read(cls, path: Path) -> "LockHolder | None":
        """The holder ``path`` names; None when it is unreadable or not a lock; FileNotFoundError when gone."""
        try:
            d = json.loads(path.read_text(encoding="utf-8"))
            return cls(pid=int(d["pid"]), host=str(d["host"]), boot_id=d.get("boot_id"),
                       pid_start=d.get("pid_start"), started=str(d["started"]), command=str(d["command"]),
                       token=str(d["token"]))
        except FileNotFoundError:
            raise
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            return None

    def gone(self) -> bool:
        """The holder has ended: on this host and boot, its pid is not alive or is another process."""
        if self.host != socket.gethostname():
            return False
        if self.boot_id is not None and _boot_id() is not None and self.boot_id != _boot_id():
            return True
        try:
            os.kill(self.pid, 0)
        except ProcessLookupError:
            return True
        except PermissionError:  # alive, under another user
            pass
        start = _pid_start(self.pid)
        return self.pid_start is not None and start is not None and start != self.pid_start

    def text(self) -> bytes:
        return (json.dumps(asdict(self), sort_keys=True) + "\n").encode()


def _boot_id() -> str | None:
    try:
        return Path("/proc/sys/kernel/random/boot_id").read_text().strip()
    except OSError:
        return None


def _pid_start(pid: int) -> int | None:
    """Field 22 of /proc/PID/stat (start time, ticks since boot), or None off Linux."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        return int(stat[stat.rindex(")") + 2:].split()[19])
    except (OSError, ValueError, IndexError):
        return None


class WriterLock:
    """The lock file ``path``, held by this process between ``acquire`` and ``release`` (or as a
    with-block). ``folder``: what the lock guards, for messages. ``made``: a folder the caller
    created for the lock, removed on release when nothing else was put there."""

    def __init__(self, path: Path, command: str, folder: Path | None = None, made: Path | None = None):
        self.path, self.command = Path(path), command
        self.folder = Path(folder) if folder is not None else self.path.parent
        self.made = made
        self.holder: LockHolder | None = None

    def acquire(self) -> "WriterLock":
        """Take the lock, taking over one whose holder is gone; LockedError when it is held."""
        me = LockHolder.me(self.command)
        for _ in range(3):  # a holder that released, or a takeover beside ours, between two looks
            if _create(self.path, me.text()):
                self.holder = me
                return self
            try:
                other = LockHolder.read(self.path)
            except FileNotFoundError:
                continue
            if other is None or not other.gone():
                raise LockedError(self.folder, self.path, other)
            if _take_over(self.path, other, me):
                print(f"{self.command}: note: took over the lock of {self.folder} from {other.command} "
                      f"(pid {other.pid}, since {other.started}), which has ended", file=sys.stderr, flush=True)
                self.holder = me
                return self
        raise LockedError(self.folder, self.path, _read_quietly(self.path))

    def release(self) -> None:
        """Remove the lock if it is still this process's own (and the folder made for it, if empty)."""
        if self.holder is None:
            return
        try:
            if _read_quietly(self.path) == self.holder:
                self.path.unlink()
        except OSError:
            pass
        self.holder = None
        if self.made is not None:
            try:
                self.made.rmdir()
            except OSError:  # not empty: the run wrote there
                pass

    def __enter__(self) -> "WriterLock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def _read_quietly(path: Path) -> LockHolder | None:
    try:
        return LockHolder.read(path)
    except FileNotFoundError:
        return None


def _create(path: Path, text: bytes) -> bool:
    """Create ``path`` holding ``text`` whole, if no file has that name; returns whether it did."""
    tmp = path.with_name(f"{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
    try:
        os.write(fd, text)
        os.fsync(fd)
    except OSError as exc:  # a full disk: the one line names the lock file
        os.close(fd)
        tmp.unlink(missing_ok=True)
        raise named_os_error(exc, path) from None
    os.close(fd)
    try:
        os.link(tmp, path)
        return True
    except FileExistsError:
        return False
    except OSError as exc:
        if exc.errno not in _NO_LINKS:
            raise
        return _create_exclusive(path, text)
    finally:
        tmp.unlink(missing_ok=True)


def _create_exclusive(path: Path, text: bytes) -> bool:
    """O_CREAT | O_EXCL, then the text (a reader may see it empty for a moment: ``LockedError`` says so)."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
    except FileExistsError:
        return False
    try:
        os.write(fd, text)
        os.fsync(fd)
    finally:
        os.close(fd)
    return True


def _take_over(path: Path, stale: LockHolder, me: LockHolder) -> bool:
    """Replace the lock of ``stale`` (a holder that has ended) with ours; False when another run
    is taking it over too (one at a time, through a second lock file), or took it already."""
    guard = path.with_name(f"{path.name}.takeover")
    if not _create(guard, me.text()):
        try:
            holder = LockHolder.read(guard)
        except FileNotFoundError:
            return False
        if holder is not None and holder.gone():  # a taker that died in these few lines
            guard.unlink(missing_ok=True)
        return False
    try:
        if _read_quietly(path) != stale:
            return False
        path.unlink(missing_ok=True)
        return _create(path, me.text())
    finally:
        guard.unlink(missing_ok=True)


def folder_lock(folder: str | os.PathLike, command: str) -> WriterLock:
    """The lock of a folder written in place, ``folder/.pixnav.lock`` (not yet taken: use it as a
    with-block). The folder is created (with its parents) if missing, and removed on release
    when the run left nothing in it, so a refused run leaves no empty folder behind."""
    folder = Path(folder)
    made = None
    if not folder.is_dir():
        parent_there = folder.parent.is_dir()
        folder.mkdir(parents=True, exist_ok=True)
        made = folder if parent_there else None  # parents made too: left, as mkdir -p leaves them
    return WriterLock(folder / LOCK_NAME, command, folder=folder, made=made)


def target_lock(target: str | os.PathLike, command: str) -> WriterLock | None:
    """The lock of a folder or file made under another name and renamed to ``target`` at the end:
    ``parent/.<name>.lock`` beside it. None when the parent folder does not exist (the writer
    refuses that itself, naming it)."""
    target = Path(target)
    if not target.parent.is_dir():
        return None
    return WriterLock(target.parent / f".{target.name}.lock", command, folder=target)


def run_folder_lock(folder: str | os.PathLike, command: str):
    """``folder_lock`` for a training run folder, taken by the process of rank 0 only (a context
    manager either way): under torchrun every process runs the command on the same folder, and
    only rank 0 writes there."""
    from contextlib import nullcontext

    return folder_lock(folder, command) if int(os.environ.get("RANK", 0)) == 0 else nullcontext()
