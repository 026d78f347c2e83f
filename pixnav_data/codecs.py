"""The RGB codecs a dataset can store its frames with: one list for the settings, the
command line, the shard schema and the writer (no heavy imports, so planning can use it)."""

from __future__ import annotations

import enum

from .sim.errors import ConfigError


class RgbCodec(enum.StrEnum):
    """How RGB frames are compressed inside ``foxglove.CompressedImage``."""

    PNG = "png"
    JPEG = "jpeg"

    @classmethod
    def parse(cls, value: "str | RgbCodec") -> "RgbCodec":
        try:
            return cls(value)
        except ValueError:
            raise ConfigError("rgb_codec", f"{value!r} is not one of {list(RGB_CODECS)}") from None


#: the codec names, for a command line's choices
RGB_CODECS = tuple(c.value for c in RgbCodec)
