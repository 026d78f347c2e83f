"""The RGB codecs a dataset can store its frames with: one list for the settings, the
command line, the shard schema and the writer (no heavy imports, so planning can use it)."""

from __future__ import annotations

import enum

from .sim.errors import ConfigError


class RgbCodec(enum.StrEnum):
    """How RGB frames are stored: ``raw`` as ``foxglove.RawImage`` rgb8 (lossless; the chunk's zstd
    compresses it to within 12 % of PNG level 1's size, at a quarter to a half of PNG's encode time
    and no decode), ``png`` / ``jpeg`` inside ``foxglove.CompressedImage``."""

    PNG = "png"
    JPEG = "jpeg"
    RAW = "raw"

    @classmethod
    def parse(cls, value: "str | RgbCodec") -> "RgbCodec":
        try:
            return cls(value)
        except ValueError:
            raise ConfigError("rgb_codec", f"{value!r} is not one of {list(RGB_CODECS)}") from None

    @property
    def schema(self) -> str:
        """The Foxglove schema of the RGB topics (/goal/rgb, /camera/rgb) under this codec."""
        return "foxglove.RawImage" if self is RgbCodec.RAW else "foxglove.CompressedImage"


#: the codec names, for a command line's choices (in this order: format 2's schema lists the first two)
RGB_CODECS = tuple(c.value for c in RgbCodec)
#: the codec a dataset gets unless it asks for another: PNG, DESIGN §5's contract (raw is on request;
#: the shipped specs pin ``png`` as well, their bytes)
DEFAULT_RGB_CODEC = RgbCodec.PNG
