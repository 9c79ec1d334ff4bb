"""A small MCAP writer that writes one chunk per call: the episode-at-a-time shape of gj_warp logs.

mcap's own Writer builds a Python record object per message, which costs more than the protobuf
message itself at the rates a simulator produces; here a message record is one ``struct.pack``, and
everything else (header, schemas, channels, metadata, chunk, indexes, summary, footer) is written with
mcap's record classes, so the file is standard MCAP: indexed, with the summary section, the data-section
CRC, the chunk CRCs and the summary CRC. Schemas and channels go at the top of the data section (not in
a chunk), so each chunk stands on its own.
"""

from __future__ import annotations

import struct
import zlib
from collections import defaultdict

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

MAGIC = b"\x89MCAP0\r\n"
_MESSAGE = struct.Struct("<BQHIQQ")  # opcode, record length, channel id, sequence, log time, publish time
_MESSAGE_FIXED = 2 + 4 + 8 + 8


def _record_bytes(record) -> bytes:
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()


class McapFile:
    """Writes an MCAP file to a binary stream; ``write_chunk`` puts a list of messages on disk as one chunk."""

    def __init__(self, stream, library: str, compression: str = "zstd"):
        if compression not in ("zstd", ""):
            raise ValueError(f"compression must be 'zstd' or '' (none); got {compression!r}")
        self.stream = stream
        self.compression = compression
        if compression == "zstd":
            import zstandard

            self._compressor = zstandard.ZstdCompressor()
        self._pos = 0
        self._data_crc = 0
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._sequence: dict[int, int] = defaultdict(int)
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._message_counts: dict[int, int] = defaultdict(int)
        self._time_range: list[int] | None = None
        self._finished = False
        self._write(MAGIC)
        self._write(_record_bytes(Header(profile="", library=library)))

    def _write(self, data: bytes) -> None:
        self.stream.write(data)
        self._data_crc = zlib.crc32(data, self._data_crc)
        self._pos += len(data)

    # ---- definitions ----------------------------------------------------------------------------
    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas.append(schema)
        self._write(_record_bytes(schema))
        return schema.id

    def add_channel(self, topic: str, message_encoding: str, schema_id: int) -> int:
        channel = Channel(id=len(self._channels) + 1, topic=topic, message_encoding=message_encoding,
                          metadata={}, schema_id=schema_id)
        self._channels.append(channel)
        self._write(_record_bytes(channel))
        return channel.id

    def add_metadata(self, name: str, values: dict[str, str]) -> None:
        data = _record_bytes(Metadata(name=name, metadata=values))
        self._metadata_indexes.append(MetadataIndex(offset=self._pos, length=len(data), name=name))
        self._write(data)

    # ---- data -----------------------------------------------------------------------------------
    def write_chunk(self, messages: list[tuple[int, int, bytes]]) -> None:
        """Write (channel id, log time, data) messages as one chunk with its message indexes, then flush."""
        if not messages:
            return
        parts, offset = [], 0
        indexes: dict[int, list[tuple[int, int]]] = defaultdict(list)
        sequence, counts = self._sequence, self._message_counts
        for channel_id, log_time, data in messages:
            header = _MESSAGE.pack(Opcode.MESSAGE, _MESSAGE_FIXED + len(data), channel_id, sequence[channel_id],
                                   log_time, log_time)
            sequence[channel_id] += 1
            counts[channel_id] += 1
            indexes[channel_id].append((log_time, offset))
            parts += (header, data)
            offset += len(header) + len(data)
        records = b"".join(parts)
        start, end = min(m[1] for m in messages), max(m[1] for m in messages)
        compressed = self._compressor.compress(records) if self.compression == "zstd" else records
        chunk = _record_bytes(Chunk(compression=self.compression, data=compressed, message_start_time=start,
                                    message_end_time=end, uncompressed_crc=zlib.crc32(records),
                                    uncompressed_size=len(records)))
        chunk_start = self._pos
        self._write(chunk)
        index_offsets, index_start = {}, self._pos
        for channel_id in sorted(indexes):
            index_offsets[channel_id] = self._pos
            self._write(_record_bytes(MessageIndex(channel_id=channel_id, records=indexes[channel_id])))
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=start, message_end_time=end, chunk_start_offset=chunk_start, chunk_length=len(chunk),
            message_index_offsets=index_offsets, message_index_length=self._pos - index_start,
            compression=self.compression, compressed_size=len(compressed), uncompressed_size=len(records)))
        low, high = self._time_range or (start, end)
        self._time_range = [min(low, start), max(high, end)]
        self.stream.flush()

    def finish(self) -> None:
        """Write DataEnd, the summary section (with offsets) and the footer; the stream stays open."""
        if self._finished:
            return
        self._finished = True
        self._write(_record_bytes(DataEnd(data_section_crc=self._data_crc)))
        summary_start = self._pos
        low, high = self._time_range or (0, 0)
        statistics = Statistics(
            message_count=sum(self._message_counts.values()), schema_count=len(self._schemas),
            channel_count=len(self._channels), attachment_count=0, metadata_count=len(self._metadata_indexes),
            chunk_count=len(self._chunk_indexes), message_start_time=low, message_end_time=high,
            channel_message_counts=dict(self._message_counts))
        groups = [(Opcode.SCHEMA, self._schemas), (Opcode.CHANNEL, self._channels), (Opcode.STATISTICS, [statistics]),
                  (Opcode.CHUNK_INDEX, self._chunk_indexes), (Opcode.METADATA_INDEX, self._metadata_indexes)]
        summary, offsets, pos = [], [], summary_start
        for opcode, records in groups:
            data = b"".join(_record_bytes(r) for r in records)
            if data:
                offsets.append(SummaryOffset(group_opcode=opcode, group_start=pos, group_length=len(data)))
                summary.append(data)
                pos += len(data)
        summary_offset_start = pos
        summary.extend(_record_bytes(o) for o in offsets)
        summary_data = b"".join(summary)
        footer_fields = struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start, summary_offset_start)
        crc = zlib.crc32(footer_fields, zlib.crc32(summary_data))
        footer = _record_bytes(Footer(summary_start=summary_start, summary_offset_start=summary_offset_start,
                                      summary_crc=crc))
        self.stream.write(summary_data + footer + MAGIC)
        self.stream.flush()
