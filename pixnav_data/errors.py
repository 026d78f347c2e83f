"""The dataset's errors (shards, manifests, generation, dataset specs). They derive from
``pixnav_data.sim.errors.PixNavDataError``, the base of the package's family, whose simulator
errors (``ConfigError``, ``SceneError``, ``NavmeshError``) live beside it in
``pixnav_data.sim.errors``; the branches they take (file, data) are ``pixnav_core.errors``'."""

from __future__ import annotations

from pixnav_core.errors import DataError, FileError

from .sim.errors import PixNavDataError


class ShardError(PixNavDataError, FileError):
    """A damaged or unreadable shard; names the shard, and the episode and offset when known."""

    def __init__(self, shard: str, problem: str, episode: str | None = None, offset: int | None = None):
        where = str(shard)
        if episode is not None:
            where += f" episode {episode}"
        if offset is not None:
            where += f" offset {offset}"
        super().__init__(where, problem)
        self.shard, self.episode, self.offset, self.problem = str(shard), episode, offset, problem
        self.path = self.shard

    def of_episode(self, episode: str) -> "ShardError":
        """This error as one of ``episode`` (a damaged summary or a missing file harms every
        episode of the shard; the reader names the one it was asked for)."""
        return self if self.episode is not None else ShardError(self.shard, self.problem, episode, self.offset)


class ManifestError(PixNavDataError, FileError):
    """A missing, edited or inconsistent manifest; names the file and field."""


class GenerationError(PixNavDataError, DataError):
    """A generation job that cannot be planned or completed (no capacity, no disk)."""


class SpecError(PixNavDataError, FileError):
    """A dataset spec (manifests/datasets) that cannot be run; names the file and the field."""
