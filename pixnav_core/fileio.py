"""Whole-or-nothing file writes, file hashes and JSON reads, shared by every package.

A file with its final name is always complete: writers go to ``.<name>.tmp`` in the
same folder, fsync, and rename; a crash or an exception leaves the old file (or none).
A writer that may run twice at once (a Ray task and its retry) takes a temporary of its own,
``.<name>.<pid>-<tag>.tmp``, so neither truncates the other's bytes.
"""

from __future__ import annotations

import hashlib
import json
import os
import secrets
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

HASH_BLOCK = 1 << 20


def file_sha256(path: str | os.PathLike) -> str:
    """SHA-256 hex of a file's bytes, streamed in 1 MiB blocks (uncached: it reads the file)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(HASH_BLOCK):
            h.update(block)
    return h.hexdigest()


class HashingFile:
    """A write-only stream that hashes and counts what passes through (the mcap writer
    needs only write, tell and flush)."""

    def __init__(self, f):
        self._f, self._hash, self.size = f, hashlib.sha256(), 0

    def write(self, data) -> int:
        self._f.write(data)
        self._hash.update(data)
        self.size += len(data)
        return len(data)

    def tell(self) -> int:
        return self.size

    def flush(self) -> None:
        self._f.flush()

    def hexdigest(self) -> str:
        return self._hash.hexdigest()


def temp_path(path: str | os.PathLike, unique: bool = False) -> Path:
    """The temporary name a file is written under before it is renamed to ``path``; with
    ``unique``, one no other writer of ``path`` has (this process's pid and a random tag)."""
    path = Path(path)
    tag = f".{os.getpid()}-{secrets.token_hex(4)}" if unique else ""
    return path.with_name(f".{path.name}{tag}.tmp")


def _publish(tmp: Path, path: Path) -> None:
    """Rename a complete, fsynced ``tmp`` onto ``path`` and fsync the folder."""
    os.replace(tmp, path)
    dfd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)


class AtomicFile:
    """A file written under ``temp_path(path, unique)`` and renamed to ``path`` by ``commit``
    (after fsync); ``abort`` removes the temporary. ``out`` hashes and counts what is written."""

    def __init__(self, path: str | os.PathLike, unique: bool = False):
        self.path = Path(path)
        self.tmp = temp_path(self.path, unique)
        self._f = open(self.tmp, "wb")
        self.out = HashingFile(self._f)

    def commit(self) -> None:
        self._f.flush()
        os.fsync(self._f.fileno())
        self._f.close()
        _publish(self.tmp, self.path)

    def abort(self) -> None:
        self._f.close()
        self.tmp.unlink(missing_ok=True)


@contextmanager
def atomic_output(path: str | os.PathLike) -> Iterator[HashingFile]:
    """``with atomic_output(path) as out: out.write(...)``: see AtomicFile."""
    f = AtomicFile(path)
    try:
        yield f.out
        f.commit()
    except BaseException:
        f.abort()
        raise


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (see ``atomic_output``)."""
    with atomic_output(path) as out:
        out.write(data)


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """For writers that want a path, not a stream (``torch.save``, ``savefig``, ``gzip.open``):
    yields the temporary path; on success it is fsynced and renamed onto ``path``, on an
    exception removed. The temporary ends in ``.tmp``: pass file formats explicitly."""
    path = Path(path)
    tmp = temp_path(path)
    try:
        yield tmp
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        _publish(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def _reject_constant(name: str) -> None:
    raise ValueError(f"non-standard JSON constant {name}")


def read_json(path: Path, error: type, what: str = "file") -> object:
    """The JSON document of ``path`` (NaN and Infinity refused); ``error(path, problem)`` when
    it is missing ("no such <what>"), unreadable or not JSON."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise error(path, f"no such {what}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise error(path, f"unreadable: {exc}") from None
    try:
        return json.loads(text, parse_constant=_reject_constant)
    except ValueError as exc:
        raise error(path, f"not valid JSON ({exc})") from None
