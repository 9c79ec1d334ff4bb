"""What the reader falls back on when a log's linear walk breaks: the MCAP summary at the end of the file.

The summary repeats the schemas and channels and indexes every chunk and metadata record (offset and
length); the footer's CRC-32 covers all of it. With it, a record damaged in its header (a length or an
opcode) costs only itself: every later record is found at its indexed offset and checked by its own CRC.
If the gj_warp.log record itself is damaged, what decoding needs from it is rebuilt from the summary: the
reward terms from the protobuf schemas (accepted only if they are byte for byte the schemas this gj_warp
writes for those terms), the channels from the channel records; the number of humans and the frame size
are then taken from the episodes themselves (see EpisodeAssembler).
"""

from __future__ import annotations

import io
import json
import re
import struct
import zlib
from dataclasses import dataclass, field

from google.protobuf import descriptor_pb2
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, ChunkIndex, MetadataIndex, Schema
from mcap_protobuf.schema import build_file_descriptor_set

from gj_warp.episodes.schema import FILE_NAME, FORMAT_VERSION, PACKAGE, episode_messages

MAGIC = b"\x89MCAP0\r\n"
FOOTER_RECORD = struct.Struct("<BQQQI")  # opcode, length (20), summary start, summary offset start, summary CRC
_TOPIC = re.compile(r"/env[0-9]+/[a-z_]+")


@dataclass
class Summary:
    """The parts of an intact summary section the reader uses."""

    start: int
    """Where the summary section starts (the data section ends before it)."""
    schemas: list[Schema] = field(default_factory=list)
    channels: list[Channel] = field(default_factory=list)
    entries: list[tuple[int, int, int]] = field(default_factory=list)
    """(offset, length, opcode) of every indexed chunk and metadata record, in file order."""
    opcodes: dict[int, int] = field(default_factory=dict)
    """Offset → opcode of the same records."""

    def opcode_at(self, offset: int) -> int | None:
        """The opcode of the record the summary indexes at ``offset`` (None if it indexes none there)."""
        return self.opcodes.get(offset)

    def entries_from(self, offset: int) -> list[tuple[int, int, int]]:
        """The indexed records that start at or after ``offset``."""
        return [entry for entry in self.entries if entry[0] >= offset]


def _parse(record_type, body: bytes):
    return record_type.read(ReadDataStream(io.BytesIO(body)))


def read_summary(data: bytes) -> Summary | None:
    """The file's summary if its footer and summary are intact (CRC-checked), else None."""
    footer_start = len(data) - len(MAGIC) - FOOTER_RECORD.size
    if footer_start < len(MAGIC) or data[-len(MAGIC):] != MAGIC:
        return None
    opcode, length, summary_start, _, crc = FOOTER_RECORD.unpack_from(data, footer_start)
    if opcode != Opcode.FOOTER or length != 20 or not len(MAGIC) < summary_start <= footer_start:
        return None
    if crc == 0 or zlib.crc32(data[summary_start:footer_start + FOOTER_RECORD.size - 4]) != crc:
        return None
    summary = Summary(start=summary_start)
    pos = summary_start
    try:
        while pos < footer_start:
            opcode, length = struct.unpack_from("<BQ", data, pos)
            end = pos + 9 + length
            if end > footer_start:
                return None
            body = data[pos + 9:end]
            if opcode == Opcode.SCHEMA:
                summary.schemas.append(_parse(Schema, body))
            elif opcode == Opcode.CHANNEL:
                summary.channels.append(_parse(Channel, body))
            elif opcode == Opcode.CHUNK_INDEX:
                index = _parse(ChunkIndex, body)
                summary.entries.append((index.chunk_start_offset, index.chunk_length, Opcode.CHUNK))
            elif opcode == Opcode.METADATA_INDEX:
                index = _parse(MetadataIndex, body)
                summary.entries.append((index.offset, index.length, Opcode.METADATA))
            pos = end
    except Exception:  # noqa: BLE001  (a CRC-valid summary that is not one this reader understands)
        return None
    summary.entries = sorted({e for e in summary.entries if len(MAGIC) <= e[0] and 9 <= e[1]
                              and e[0] + e[1] <= summary_start})
    summary.opcodes = {position: opcode for position, _, opcode in summary.entries}
    return summary


def _term_names(schema_data: bytes) -> tuple[str, ...]:
    """The reward terms named by a gj_warp schema (the fields of RewardTerms, in field-number order)."""
    files = descriptor_pb2.FileDescriptorSet.FromString(schema_data).file
    for file in files:
        if file.name == FILE_NAME:
            for message in file.message_type:
                if message.name == "RewardTerms":
                    return tuple(f.name for f in sorted(message.field, key=lambda f: f.number))
    raise ValueError("no RewardTerms message")


def rebuilt_log_metadata(summary: Summary) -> dict[str, str] | None:
    """What EpisodeAssembler needs of a gj_warp.log record, from the summary; None if it does not verify."""
    schemas = {schema.name: schema for schema in summary.schemas}
    step = schemas.get(f"{PACKAGE}.Step")
    if step is None:
        return None
    try:
        messages = episode_messages(_term_names(step.data))
    except Exception:  # noqa: BLE001  (not a descriptor, bad term names: not a log this gj_warp wrote)
        return None
    for name in ("Step", "EpisodeStart", "EpisodeSummary"):
        expected = build_file_descriptor_set(getattr(messages, name)).SerializeToString()
        schema = schemas.get(f"{PACKAGE}.{name}")
        if schema is None or schema.data != expected:
            return None
    channels = {channel.topic: channel.id for channel in summary.channels if _TOPIC.fullmatch(channel.topic)}
    return {"format_version": str(FORMAT_VERSION), "reward_terms": json.dumps(list(messages.term_names)),
            "channels": json.dumps(channels, sort_keys=True)}
