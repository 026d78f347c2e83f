"""The simulator's errors and ``PixNavDataError``, the base of ``pixnav_data``'s family (it
derives from the toolkit's root, ``pixnav_core.errors.PixNavError``): every error a user can
cause (bad file, bad setting, a point off the navmesh) names the file or field and the problem
in one line. The dataset's errors (``pixnav_data.errors``) derive from the same base."""

from __future__ import annotations

from pixnav_core.errors import FileError, PixNavError, UsageError


class PixNavDataError(PixNavError):
    """Base of every error raised by pixnav_data on user input."""


class ConfigError(PixNavDataError, UsageError):
    """An impossible or inconsistent setting; names the field."""


class SceneError(PixNavDataError, FileError):
    """A scene that cannot be loaded or used; names the file or spec."""

    def __init__(self, source: str, problem: str):
        super().__init__(source, problem)
        self.source = self.path


class NavmeshError(SceneError):
    """A scene whose navmesh cannot serve (no walkable floor, point off the mesh)."""
