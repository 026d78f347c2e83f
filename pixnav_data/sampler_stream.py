"""The goal sampler's random streams (issue 29): the same distribution of episodes, different
bytes for a seed, so a dataset or benchmark records which one drew it.

``full-view`` casts every pixel of a start view, then permutes the pixels in the height band
(``episodes.draw_candidate``): the stream of pixnav-gen/0.2.0, which every shipped spec and
benchmark pins so that each regenerates byte for byte. ``lazy`` permutes all H x W pixels and
casts them in that order, a batch at a time, until one is a candidate (``lazy_draw``): uniform
over exactly the same candidates, a few dozen rays for most rejected views; the default for
new datasets and benchmarks.

Records written by the full-view stream say nothing of it (their bytes are those of
pixnav-gen/0.2.0, which predates the choice); ``stream_of`` reads a record's stream, the
full-view one where it is absent.
"""

from __future__ import annotations

import enum

from . import GENERATOR_VERSION
from .sim.errors import ConfigError


class SamplerStream(enum.StrEnum):
    """Which random stream draws a start view's goal pixel."""

    FULL_VIEW = "full-view"
    LAZY = "lazy"


SAMPLER_STREAMS = tuple(s.value for s in SamplerStream)
#: the stream of new datasets and benchmarks
DEFAULT_STREAM = SamplerStream.LAZY
#: the stream of a record (settings, manifest split, benchmark sampler) that names none
UNRECORDED = SamplerStream.FULL_VIEW
#: the key that names the stream in settings, a manifest split's generation entry and a benchmark's sampler
STREAM_KEY = "sampler_stream"
#: the generator whose bytes the full-view stream reproduces (the version its datasets and benchmarks record)
FULL_VIEW_GENERATOR = "pixnav-gen/0.2.0"


def parse_stream(value, field: str = "--sampler-stream") -> SamplerStream:
    """A stream from its name (or itself); ConfigError naming ``field`` for anything else."""
    try:
        return SamplerStream(value)
    except ValueError:
        raise ConfigError(field, f"must be {' or '.join(SAMPLER_STREAMS)}, got {value!r}") from None


def generator_version(stream) -> str:
    """The generator version a record drawn with ``stream`` carries: pixnav-gen/0.2.0 for the
    full-view stream (its bytes are that version's), this generator's for the lazy one."""
    return FULL_VIEW_GENERATOR if parse_stream(stream) is SamplerStream.FULL_VIEW else GENERATOR_VERSION


def stream_of(record: dict) -> SamplerStream:
    """The stream a record names under STREAM_KEY, UNRECORDED (full-view) where it names none."""
    return parse_stream(record.get(STREAM_KEY, UNRECORDED.value), STREAM_KEY)


def stream_entry(stream) -> dict:
    """What a record adds for ``stream``: {STREAM_KEY: name} for the lazy stream, nothing for the
    full-view one (so its records keep pixnav-gen/0.2.0's bytes)."""
    s = parse_stream(stream)
    return {} if s is SamplerStream.FULL_VIEW else {STREAM_KEY: s.value}
