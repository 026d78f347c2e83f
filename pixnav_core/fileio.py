"""Whole-or-nothing file writes, file hashes and JSON reads, shared by every package.

A file with its final name is always complete: writers go to ``.<name>.tmp`` in the
same folder, fsync, and rename; a crash or an exception leaves the old file (or none).
A write that fails (a full disk: ENOSPC) removes the temporary and raises an ``OSError``
naming the file (``named_os_error``), which ``cli_run`` prints as one line.
A writer that may run twice at once (a Ray task and its retry) takes a temporary of its own,
``.<name>.<pid>-<tag>.tmp``, so neither truncates the other's bytes.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import secrets
from collections.abc import Callable, Iterator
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


def named_os_error(exc: OSError, path: str | os.PathLike | None) -> OSError:
    """``exc`` with ``path`` as its file name when it names none (a failed ``write`` or
    ``fsync`` says only "No space left on device"); ``exc`` itself otherwise."""
    if path is None or exc.filename is not None or exc.errno is None:
        return exc
    return type(exc)(exc.errno, exc.strerror, os.fspath(path))


class HashingFile:
    """A write-only stream that hashes and counts what passes through (the mcap writer and
    ``torch.save`` need only write, tell and flush); a failed write names ``name``."""

    def __init__(self, f, name: str | os.PathLike | None = None):
        self._f, self._hash, self.size = f, hashlib.sha256(), 0
        self.name = name

    def write(self, data) -> int:
        try:
            self._f.write(data)
        except OSError as e:
            raise named_os_error(e, self.name) from None
        self._hash.update(data)
        self.size += len(data)
        return len(data)

    def tell(self) -> int:
        return self.size

    def flush(self) -> None:
        try:
            self._f.flush()
        except OSError as e:
            raise named_os_error(e, self.name) from None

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
        self.out = HashingFile(self._f, self.path)

    def commit(self) -> None:
        """Flush, fsync, close and rename; on an OSError (the disk full) the temporary is
        removed and the error names ``path``."""
        try:
            self._f.flush()
            os.fsync(self._f.fileno())
            self._f.close()
            _publish(self.tmp, self.path)
        except OSError as e:
            self.abort()
            raise named_os_error(e, self.path) from None

    def abort(self) -> None:
        """Remove the temporary. Closing it may fail again (the buffer it could not write on a
        full disk): that second error is dropped, the first is the one to report."""
        try:
            self._f.close()
        except OSError:
            pass
        finally:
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


def atomic_save(path: str | os.PathLike, save: Callable[[io.BytesIO], object]) -> None:
    """``save(stream)`` into memory, then the bytes to ``path`` atomically, for serialisers that
    take a file object (``torch.save``: given a file name it reports a full disk as a RuntimeError
    of its own, and given a stream that fails it masks the OSError with one). A full disk is an
    OSError naming ``path``."""
    buf = io.BytesIO()
    save(buf)
    atomic_write_bytes(path, buf.getbuffer())


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """For writers that want a path, not a stream (``savefig``, ``gzip.open``, ``onnx.save``):
    yields the temporary path; on success it is fsynced and renamed onto ``path``, on an
    exception removed (an OSError that names no file is given ``path``). The temporary ends
    in ``.tmp``: pass file formats explicitly."""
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
    except OSError as e:
        raise named_os_error(e, path) from None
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
