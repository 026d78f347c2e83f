"""The simulator's errors, the root of ``pixnav_data``'s one exception family: every
error a user can cause (bad file, bad setting, a point off the navmesh) is a
``PixNavDataError`` whose message names the file or field and the problem in one
line. The dataset's errors (``pixnav_data.errors``) derive from the same base."""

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
