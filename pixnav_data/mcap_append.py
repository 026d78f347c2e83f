"""Appending many messages to an ``mcap.writer.Writer`` with one short Python step each: the
records, message indexes, chunk times and statistics mcap's own ``Writer.add_message`` makes,
byte for byte (``add_messages_reference`` is that call in a loop; a test holds the two together).

Why: mcap builds each message record in a dozen calls (a dataclass, five packs, a seek back for
the length) and each index entry in two; a shard has about nine messages a frame. This writes a
record's header in one pack and a chunk's index entries in one. It reads the writer's chunk
builder and statistics (mcap keeps them private), so it runs only on the mcap releases whose
layout the test held it to (``FAST_MCAP``); any other release, or a writer without them (no
chunking), gets the reference loop.
"""

from __future__ import annotations

import itertools
import struct
from collections.abc import Sequence

from importlib.metadata import version

from mcap.opcode import Opcode
from mcap.records import MessageIndex
from mcap.writer import Writer

#: the mcap releases (major.minor) whose Writer internals ``add_messages`` was held to byte for byte
FAST_MCAP = ("1.6",)
#: whether the installed mcap is one of them
MCAP_LAYOUT_KNOWN = ".".join(version("mcap").split(".")[:2]) in FAST_MCAP

#: a Message record's header: opcode, record length, channel id, sequence, log time, publish time
_HEADER = struct.Struct("<BQHIQQ")
_HEADER_TAIL = 2 + 4 + 8 + 8  # the header's bytes counted in the record length


class _MessageIndex(MessageIndex):
    """mcap's MessageIndex with its (log time, offset) entries written in one pack."""

    def write(self, stream) -> None:
        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write2(self.channel_id)
        stream.write4(len(self.records) * 16)
        stream.write(struct.pack(f"<{2 * len(self.records)}Q", *itertools.chain.from_iterable(self.records)))
        stream.finish_record()


def add_messages_reference(writer: Writer, messages: Sequence[tuple[int, int, bytes, int]]) -> None:
    """mcap's ``add_message`` for each (channel id, log time, data, sequence), publish time = log time."""
    for channel, t, data, seq in messages:
        writer.add_message(channel, log_time=t, data=data, publish_time=t, sequence=seq)


def add_messages(writer: Writer, messages: Sequence[tuple[int, int, bytes, int]]) -> None:
    """``add_messages_reference`` with less Python per message (the same bytes, see the module doc)."""
    stats = getattr(writer, "_Writer__statistics", None)
    chunk = getattr(writer, "_Writer__chunk_builder", None)
    limit = getattr(writer, "_Writer__chunk_size", None)
    finalize = getattr(writer, "_Writer__maybe_finalize_chunk", None)
    if not MCAP_LAYOUT_KNOWN or stats is None or chunk is None or limit is None or finalize is None \
            or not hasattr(chunk, "record_writer") or not hasattr(chunk.record_writer, "_buffer"):
        return add_messages_reference(writer, messages)
    counts, indices, pack = stats.channel_message_counts, chunk.message_indices, _HEADER.pack
    buf = chunk.record_writer._buffer
    for channel, t, data, seq in messages:
        # Writer.add_message's statistics
        stats.message_start_time = t if stats.message_count == 0 else min(t, stats.message_start_time)
        stats.message_end_time = max(t, stats.message_end_time)
        counts[channel] += 1
        stats.message_count += 1
        # ChunkBuilder.add_message
        chunk.message_start_time = t if chunk.num_messages == 0 else min(chunk.message_start_time, t)
        chunk.message_end_time = max(chunk.message_end_time, t)
        index = indices.get(channel)
        if index is None:
            index = indices[channel] = _MessageIndex(channel_id=channel, records=[])
        index.records.append((t, buf.tell()))
        chunk.num_messages += 1
        buf.write(pack(Opcode.MESSAGE, _HEADER_TAIL + len(data), channel, seq, t, t))
        buf.write(data)
        if buf.tell() > limit:  # Writer.__maybe_finalize_chunk's test: the chunk is closed ...
            finalize()
            buf = chunk.record_writer._buffer  # ... and the builder writes to a new buffer
