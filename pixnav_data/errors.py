"""The one exception family of ``pixnav_data``: every error a user can cause
(bad file, bad setting, damaged shard) is a ``PixNavDataError`` whose message
names the file or field and the problem in one line."""

from __future__ import annotations


class PixNavDataError(Exception):
    """Base of every error raised by pixnav_data on user input."""


def one_line(exc: BaseException, limit: int = 160) -> str:
    """A foreign exception as one short line for a boundary error: "Type: message", whitespace
    collapsed, cut at ``limit`` characters (torch and mesh libraries raise paragraphs)."""
    text = " ".join(str(exc).split())
    if len(text) > limit:
        text = text[:limit - 1].rstrip() + "…"
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


class ConfigError(PixNavDataError, ValueError):
    """An impossible or inconsistent setting; names the field."""

    def __init__(self, field: str, problem: str):
        self.field = field
        super().__init__(f"{field}: {problem}")


class SceneError(PixNavDataError):
    """A scene that cannot be loaded or used; names the file or spec."""

    def __init__(self, source: str, problem: str):
        self.source = str(source)
        super().__init__(f"{source}: {problem}")


class NavmeshError(SceneError):
    """A scene whose navmesh cannot serve (no walkable floor, point off the mesh)."""


class ShardError(PixNavDataError):
    """A damaged or unreadable shard; names the shard, and the episode and offset when known."""

    def __init__(self, shard: str, problem: str, episode: str | None = None, offset: int | None = None):
        self.shard, self.episode, self.offset = str(shard), episode, offset
        where = str(shard)
        if episode is not None:
            where += f" episode {episode}"
        if offset is not None:
            where += f" offset {offset}"
        super().__init__(f"{where}: {problem}")


class ManifestError(PixNavDataError):
    """A missing, edited or inconsistent manifest; names the file and field."""

    def __init__(self, path: str, problem: str):
        self.path = str(path)
        super().__init__(f"{path}: {problem}")


class GenerationError(PixNavDataError):
    """A generation job that cannot be planned or completed (no capacity, no disk)."""


class SpecError(PixNavDataError):
    """A dataset spec (manifests/datasets) that cannot be run; names the file and the field."""

    def __init__(self, path: object, problem: str):
        self.path = str(path)
        super().__init__(f"{path}: {problem}")


class WorkerError(PixNavDataError):
    """A worker process or Ray task failed with an error that is not the package's own."""
