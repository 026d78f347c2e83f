"""The one exception family of ``pixnav_models``: a bad model or training setting
(``ConfigError``, exit 2), a model file that cannot be read back (``ModelFileError``) and a
training run that cannot start or continue (``TrainError``). They derive from
``PixNavModelsError`` and the branches of the toolkit's root (``pixnav_core.errors``)."""

from __future__ import annotations

from pixnav_core.errors import DataError, FileError, PixNavError, UsageError


class PixNavModelsError(PixNavError):
    """Base of every error raised by pixnav_models on user input."""


class ConfigError(PixNavModelsError, UsageError):
    """An impossible or inconsistent model or training setting; names the field."""


class ModelFileError(PixNavModelsError, FileError):
    """A model file that cannot be read back as a registry model; names the file."""


class TrainError(PixNavModelsError, DataError):
    """A training run that cannot start or continue (missing data, a state that does
    not match the run, no GPU); the message is one line naming the file or setting."""
