"""The records of an MCAP episode log, framed and checked one at a time: what the reader (reader.py) walks with,
and how a walk without a summary finds its feet again after damage (resync).

Every parser here reads exactly its record's bytes; every failure is a LogDamage naming what was wrong.
"""

from __future__ import annotations

import io
import struct
import zlib

from mcap.data_stream import ReadDataStream, RecordBuilder
from mcap.opcode import Opcode
from mcap.records import Chunk, Metadata

from gj_warp.episodes.schema import metadata_crc

MAGIC = b"\x89MCAP0\r\n"
RECORD_HEADER = struct.Struct("<BQ")
KNOWN_UNUSED = {Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE_INDEX, Opcode.CHUNK_INDEX, Opcode.ATTACHMENT_INDEX,
                Opcode.STATISTICS, Opcode.METADATA_INDEX, Opcode.SUMMARY_OFFSET}
"""Records a gj_warp log holds that the episodes do not need (indexes, summary repeats)."""
MAX_CHUNK_BYTES = 1 << 32
DECOMPRESS_PIECE = 1 << 20
CHUNK_FIXED = 8 + 8 + 8 + 4 + 4
"""A chunk body's bytes before its compression name: start and end times, uncompressed size and CRC, name length."""


class LogDamage(Exception):
    """Internal: one problem found in the file (collected, then reported by EpisodeLogError)."""


class ContainedDamage(LogDamage):
    """Internal: a record is damaged inside intact framing (a bad CRC, say): the walk can read on."""


def _parse(record_type, body: bytes, *args):
    """Parse a record body with mcap's parser, turning every parser failure into LogDamage."""
    try:
        return record_type.read(ReadDataStream(io.BytesIO(body)), *args)
    except Exception as exc:  # noqa: BLE001  (struct.error, UnicodeDecodeError, EndOfFile, ...)
        raise LogDamage(f"a {record_type.__name__} record cannot be parsed ({type(exc).__name__})") from exc


def _parse_metadata(body: bytes) -> Metadata:
    """A metadata record, which must serialize back to exactly its bytes (the parser reads strings 'up to')."""
    record = _parse(Metadata, body)
    builder = RecordBuilder()
    record.write(builder)
    if builder.end()[RECORD_HEADER.size:] != body:
        raise LogDamage("a metadata record's lengths do not match its bytes")
    return record


def _chunk_records(chunk: Chunk) -> bytes:
    """The chunk's records, decompressed and checked against its CRC-32 (bounded by uncompressed_size)."""
    if chunk.uncompressed_crc == 0:
        raise LogDamage("a chunk has no CRC")
    size = chunk.uncompressed_size
    if size > MAX_CHUNK_BYTES:
        raise LogDamage(f"a chunk claims {size} bytes uncompressed")
    if chunk.compression == "zstd":
        import zstandard

        # In pieces: a damaged size field must not make us allocate it; memory follows the real output.
        reader = zstandard.ZstdDecompressor().stream_reader(io.BytesIO(chunk.data))
        pieces, total = [], 0
        try:
            while total <= size:
                piece = reader.read(min(DECOMPRESS_PIECE, size + 1 - total))
                if not piece:
                    break
                pieces.append(piece)
                total += len(piece)
        except zstandard.ZstdError as exc:
            raise LogDamage(f"a chunk does not decompress ({exc})") from exc
        data = b"".join(pieces)
    elif chunk.compression == "":
        data = chunk.data
    else:
        raise LogDamage(f"a chunk has unknown compression {chunk.compression!r}")
    if len(data) != size or zlib.crc32(data) != chunk.uncompressed_crc:
        raise LogDamage("a chunk fails its CRC check")
    return data


def _check_chunk_framing(chunk: Chunk, body: bytes) -> None:
    """The chunk's declared data length must be exactly what its record holds (the parser reads 'up to')."""
    offset = 8 + 8 + 8 + 4 + 4 + len(chunk.compression.encode())
    (declared,) = struct.unpack_from("<Q", body, offset)
    if declared != len(body) - offset - 8 or declared != len(chunk.data):
        raise LogDamage("a chunk's data length does not match its record")


def _records(data: bytes, start: int, stop: int | None = None):
    """(opcode, body, end offset) of each record from ``start`` to ``stop`` (default: the end of the data);
    LogDamage where a header overruns it."""
    pos, stop = start, len(data) if stop is None else stop
    while pos < stop:
        if pos + RECORD_HEADER.size > stop:
            raise LogDamage(f"the file ends inside a record header at byte {pos} (truncated)")
        opcode, length = RECORD_HEADER.unpack_from(data, pos)
        end = pos + RECORD_HEADER.size + length
        if end > stop:
            raise LogDamage(f"a record at byte {pos} runs past the end of the file (truncated)")
        yield opcode, data[pos + RECORD_HEADER.size:end], end
        pos = end


def resync(data: bytes, after: int) -> int | None:
    """The offset of the first record after ``after`` that is a whole chunk or gj_warp metadata record passing
    its own CRC, or None. Candidates are the offsets holding a chunk's or metadata's opcode whose framing adds
    up (cheap tests first), so a search through compressed bytes stays linear in practice."""
    pos = after + 1
    while True:
        found = [i for i in (data.find(bytes([Opcode.CHUNK]), pos), data.find(bytes([Opcode.METADATA]), pos))
                 if i >= 0]
        if not found:
            return None
        candidate = min(found)
        if intact_at(data, candidate):
            return candidate
        pos = candidate + 1


def intact_at(data: bytes, pos: int) -> bool:
    """Whether a whole chunk or gj_warp metadata record, passing its CRC, starts at ``pos``."""
    if pos + RECORD_HEADER.size > len(data):
        return False
    opcode, length = RECORD_HEADER.unpack_from(data, pos)
    start, end = pos + RECORD_HEADER.size, pos + RECORD_HEADER.size + length
    if end > len(data):
        return False
    try:
        if opcode == Opcode.CHUNK:
            if length < CHUNK_FIXED + 8:
                return False
            (name_length,) = struct.unpack_from("<I", data, start + CHUNK_FIXED - 4)
            if name_length > 8 or start + CHUNK_FIXED + name_length + 8 > end:
                return False
            (declared,) = struct.unpack_from("<Q", data, start + CHUNK_FIXED + name_length)
            if declared != length - CHUNK_FIXED - name_length - 8:
                return False
            body = data[start:end]
            chunk = _parse(Chunk, body)
            _check_chunk_framing(chunk, body)
            _chunk_records(chunk)
            return True
        if opcode == Opcode.METADATA:
            if length < 4 or data[start + 4:start + 11] != b"gj_warp":
                return False
            record = _parse_metadata(data[start:end])
            values = dict(record.metadata)
            return values.get("crc32") == metadata_crc(record.name, values)
    except (LogDamage, struct.error):
        return False
    return False
