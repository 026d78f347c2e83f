"""The one exception family of ``pixnav_bench``: every error a user can cause
(a bad setting, a damaged result or benchmark file, a scene that no longer
matches its benchmark) is a ``PixNavBenchError`` whose constructor formats a
one-line message from the facts (file, field, episode, values). Each also takes
one branch of the toolkit's root (``pixnav_core.errors``), which sets the exit status."""

from __future__ import annotations

from pixnav_core.errors import DataError, FileError, PixNavError, UsageError


class PixNavBenchError(PixNavError):
    """Base of every error raised by pixnav_bench on user input."""


class BenchConfigError(PixNavBenchError, UsageError):
    """An impossible or inconsistent benchmark setting or option; names the field."""


class MetricError(PixNavBenchError, DataError, ValueError):
    """A per-episode quantity that no metric is defined for (NaN, negative, l <= 0); names the field."""

    def __init__(self, field: str, value: object, problem: str):
        self.field, self.value = field, value
        super().__init__(f"{field}: {problem}, got {value!r}")


class ResultError(PixNavBenchError, FileError):
    """A result file that is missing, damaged, edited or inconsistent; names the file."""


class ReportedError(PixNavBenchError, FileError):
    """A broken file of the paper's reported numbers (manifests/reported); names the file and entry."""

    def __init__(self, path: object, problem: str, entry: str | None = None):
        super().__init__(f"{path} entry {entry}" if entry is not None else path, problem)
        self.path, self.entry = str(path), entry


class BenchmarkFileError(PixNavBenchError, FileError):
    """A missing, edited or inconsistent benchmark file; names the file, and the episode when known."""

    def __init__(self, path: object, problem: str, episode: str | None = None):
        super().__init__(f"{path} episode {episode}" if episode is not None else path, problem)
        self.path, self.episode = str(path), episode


class GeodesicMismatchError(BenchmarkFileError):
    """An episode whose recomputed start-goal geodesic l differs from the stored one
    by more than the tolerance: the scene or the simulator changed since the benchmark was made."""

    def __init__(self, path: object, episode: str, scene: str, stored: float, recomputed: float, tol: float):
        self.scene, self.stored, self.recomputed, self.tol = scene, stored, recomputed, tol
        super().__init__(path, f"scene {scene}: recomputed l = {recomputed:.4f} m differs from the stored "
                               f"{stored:.4f} m by more than {tol} m (scene or simulator changed)", episode)


class CheckpointError(PixNavBenchError, FileError):
    """A model file that cannot be read, hashed or loaded; names the file."""


class AgentError(PixNavBenchError, DataError):
    """A user's agent (``--agent package.module:factory``) that failed or answered wrongly; names the
    agent, the episode and the step (None: before the first step, e.g. in its factory or ``start``)."""

    def __init__(self, agent: str, problem: str, episode: str | None = None, step: int | None = None):
        self.agent, self.episode, self.step = agent, episode, step
        where = f"agent {agent}"
        if episode is not None:
            where += f" episode {episode}"
        if step is not None:
            where += f" step {step}"
        super().__init__(f"{where}: {problem}")
