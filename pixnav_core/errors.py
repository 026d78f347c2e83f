"""The toolkit's one exception root and its three branches, which set a command's exit status
(``pixnav_core.cli_run``). Each package derives its own family from them (``pixnav_data.errors``
and ``pixnav_data.sim.errors``, ``pixnav_models.errors``, ``pixnav_bench.errors``); a message is
one line naming the file or field and the problem.

=================  ====  ================================================================
``UsageError``     2     an impossible or inconsistent setting, flag or value; names the field
``FileError``      1     a file that is missing, unreadable, damaged or edited; names the file
``DataError``      1     data or a run that cannot serve (a quota no scene fills, a failed
                         worker, a metric of NaN)
=================  ====  ================================================================
"""

from __future__ import annotations


def _rebuild(cls: type, args: tuple, state: dict) -> "PixNavError":
    """An unpickled PixNavError: its message and attributes back, its ``__init__`` not called."""
    exc = cls.__new__(cls)
    Exception.__init__(exc, *args)
    exc.__dict__.update(state)
    return exc


class PixNavError(Exception):
    """Root of every error the toolkit raises on user input. Pickles whatever a subclass's
    ``__init__`` takes, so an error raised in a worker process reaches the caller as itself
    (pickle would call ``__init__`` with the message alone)."""

    def __reduce__(self):
        return _rebuild, (type(self), self.args, dict(self.__dict__))


class UsageError(PixNavError, ValueError):
    """An impossible or inconsistent setting; names the field (exit 2)."""

    def __init__(self, field: str, problem: str):
        self.field = field
        super().__init__(f"{field}: {problem}")


class FileError(PixNavError):
    """A file that cannot be used as it is; names the file (exit 1)."""

    def __init__(self, path: object, problem: str):
        self.path = str(path)
        super().__init__(f"{path}: {problem}")


class DataError(PixNavError):
    """Data or a run that cannot serve, though every setting and file is sound (exit 1)."""


class WorkerError(DataError):
    """A worker process or Ray task failed with an error that is not the toolkit's own."""


def one_line(exc: BaseException, limit: int = 160) -> str:
    """A foreign exception as one short line for a boundary error: "Type: message", whitespace
    collapsed, cut at ``limit`` characters (torch and mesh libraries raise paragraphs)."""
    text = " ".join(str(exc).split())
    if len(text) > limit:
        text = text[:limit - 1].rstrip() + "…"
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__
