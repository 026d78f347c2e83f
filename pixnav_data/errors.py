"""The dataset's errors (shards, manifests, generation, dataset specs, workers). They
derive from ``pixnav_data.sim.errors.PixNavDataError``, the root of the package's one
exception family, whose simulator errors (``ConfigError``, ``SceneError``,
``NavmeshError``) live beside it in ``pixnav_data.sim.errors``."""

from __future__ import annotations

from .sim.errors import PixNavDataError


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
