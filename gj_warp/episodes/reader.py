"""Reading episode logs back: ``read_episodes(path)`` → a list of Episode with numpy arrays.

The reader walks the file's records itself (with mcap's record parsers, each on exactly its record's
bytes), so that damage is contained: every chunk is checked against its CRC-32 before a message in it is
trusted, every metadata record against the CRC-32 the recorder added, and a record that cannot be parsed
ends the walk. Each step consumes at least one record header, so the walk ends (no hang), and nothing is
read or decompressed beyond what the file holds. A damaged file yields every episode whose chunks are
intact, warns, then raises EpisodeLogError saying what was wrong and how much was recovered (the
recovered episodes ride on the exception as ``.episodes``).
"""

from __future__ import annotations

import io
import os
import struct
import warnings
import zlib
from collections.abc import Iterator
from pathlib import Path

from mcap.data_stream import ReadDataStream, RecordBuilder
from mcap.opcode import Opcode
from mcap.records import Chunk, Message, Metadata

from gj_warp.episodes.episode_builder import EpisodeAssembler
from gj_warp.episodes.schema import END_METADATA, FORMAT_VERSION, LOG_METADATA, metadata_crc
from gj_warp.errors import EpisodeLogError

MAGIC = b"\x89MCAP0\r\n"
RECORD_HEADER = struct.Struct("<BQ")
KNOWN_UNUSED = {Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE_INDEX, Opcode.CHUNK_INDEX, Opcode.ATTACHMENT_INDEX,
                Opcode.STATISTICS, Opcode.METADATA_INDEX, Opcode.SUMMARY_OFFSET}
"""Records a gj_warp log holds that the episodes do not need (indexes, summary repeats)."""
MAX_CHUNK_BYTES = 1 << 32
DECOMPRESS_PIECE = 1 << 20


class LogDamage(Exception):
    """Internal: one problem found in the file (collected, then reported by EpisodeLogError)."""


def _load_bytes(source) -> tuple[bytes, str]:
    if isinstance(source, (bytes, bytearray, memoryview)):
        return bytes(source), "<bytes>"
    if hasattr(source, "read"):
        return source.read(), getattr(source, "name", "<file>")
    path = Path(os.fspath(source))
    try:
        return path.read_bytes(), str(path)
    except OSError as exc:
        raise EpisodeLogError(f"cannot read episode log {path}: {exc.strerror or exc}") from exc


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


def _records(data: bytes, start: int):
    """(opcode, body, end offset) of each record from ``start``; LogDamage where a header overruns the data."""
    pos = start
    while pos < len(data):
        if pos + RECORD_HEADER.size > len(data):
            raise LogDamage(f"the file ends inside a record header at byte {pos} (truncated)")
        opcode, length = RECORD_HEADER.unpack_from(data, pos)
        end = pos + RECORD_HEADER.size + length
        if end > len(data):
            raise LogDamage(f"a record at byte {pos} runs past the end of the file (truncated)")
        yield opcode, data[pos + RECORD_HEADER.size:end], end
        pos = end


class _LogWalk:
    """One pass over a log's bytes, yielding episodes and collecting problems."""

    def __init__(self, data: bytes, name: str):
        self.data, self.name = data, name
        self.problems: list[str] = []
        self.good_bytes = 0
        self.assembler: EpisodeAssembler | None = None
        self.metadata: dict[str, list[dict[str, str]]] = {}
        self.recovered: list = []
        self.footer_seen = False
        self.data_end_seen = False

    def episodes(self) -> Iterator:
        try:
            yield from self._walk()
        except LogDamage as exc:
            self.problems.append(str(exc))
        if not self.problems:
            self._check_end()
        if self.problems:
            message = self.error_message()
            warnings.warn(message, stacklevel=3)
            error = EpisodeLogError(message)
            error.episodes = list(self.recovered)
            raise error

    def _walk(self) -> Iterator:
        data = self.data
        if data[: len(MAGIC)] != MAGIC:
            raise LogDamage("it does not start with the MCAP magic bytes (not an MCAP file)")
        self.good_bytes = len(MAGIC)
        for opcode, body, end in _records(data, len(MAGIC)):
            start = self.good_bytes
            if opcode == Opcode.FOOTER:
                self._check_footer(body, start)
                if len(data) - end < len(MAGIC):
                    raise LogDamage("the file ends inside its closing magic bytes (truncated)")
                if data[end:] != MAGIC:
                    raise LogDamage("the footer is not followed by the closing magic bytes")
                self.footer_seen = True
                self.good_bytes = len(data)
                return
            if opcode == Opcode.HEADER:
                pass
            elif opcode == Opcode.DATA_END:
                self._check_data_section(body, start)
            elif opcode == Opcode.METADATA:
                self._metadata(_parse_metadata(body))
            elif opcode == Opcode.CHUNK:
                yield from self._chunk(_parse(Chunk, body), body)
            elif opcode not in KNOWN_UNUSED:
                raise LogDamage(f"an unexpected record (opcode {opcode:#04x}) sits at byte {self.good_bytes}")
            self.good_bytes = end
        raise LogDamage(f"the file ends after {len(data)} bytes without a footer (truncated)")

    def _check_data_section(self, body: bytes, start: int) -> None:
        """The data section (magic to DataEnd) against its CRC-32: catches damage no other check sees."""
        if len(body) != 4:
            raise LogDamage("the DataEnd record has the wrong size")
        (crc,) = struct.unpack("<I", body)
        self.data_end_seen = True
        if crc == 0 or zlib.crc32(self.data[:start]) != crc:
            self.problems.append("the data section fails its CRC check")

    def _check_footer(self, body: bytes, start: int) -> None:
        """The summary section and the footer against the footer's CRC-32."""
        if len(body) != 20:
            raise LogDamage("the footer record has the wrong size")
        summary_start, _, crc = struct.unpack("<QQI", body)
        if not self.data_end_seen:
            self.problems.append("the file has no DataEnd record before its footer")
        if not 0 <= summary_start <= start:
            raise LogDamage("the footer points outside the file")
        covered = self.data[(summary_start or start):start + RECORD_HEADER.size + 16]
        if crc == 0 or zlib.crc32(covered) != crc:
            self.problems.append("the summary section fails its CRC check")

    def _metadata(self, record: Metadata) -> None:
        values = dict(record.metadata)
        if values.get("crc32") != metadata_crc(record.name, values):
            raise LogDamage(f"a metadata record ({record.name[:40]!r}) fails its CRC check")
        self.metadata.setdefault(record.name, []).append(values)
        if record.name == LOG_METADATA:
            if self.assembler is not None:
                raise LogDamage(f"the file holds two {LOG_METADATA} records")
            try:
                version = int(values["format_version"])
                if version > FORMAT_VERSION:
                    raise LogDamage(f"it was written in format version {version}; "
                                    f"this gj_warp reads up to {FORMAT_VERSION}")
                self.assembler = EpisodeAssembler(values)
            except (KeyError, ValueError, TypeError) as exc:
                raise LogDamage(f"the {LOG_METADATA} record is incomplete ({type(exc).__name__})") from exc

    def _chunk(self, chunk: Chunk, body: bytes) -> Iterator:
        if self.assembler is None:
            raise LogDamage(f"a chunk comes before the {LOG_METADATA} record (not a gj_warp episode log)")
        try:
            _check_chunk_framing(chunk, body)
            records = _chunk_records(chunk)
        except LogDamage as exc:  # the framing around it is intact: note it and read on
            self.problems.append(f"{exc} at byte {self.good_bytes}")
            return
        for opcode, body, _ in _records(records, 0):
            if opcode == Opcode.MESSAGE:
                message = _parse(Message, body, len(body))
                try:
                    episode = self.assembler.add(message.channel_id, message.log_time, message.data)
                except Exception as exc:  # noqa: BLE001  (a CRC-valid chunk that is not gj_warp's)
                    raise LogDamage(f"a message does not decode ({type(exc).__name__})") from exc
                if episode is not None:
                    self.recovered.append(episode)
                    yield episode
        self.problems.extend(self.assembler.take_problems())

    def _check_end(self) -> None:
        if self.assembler is None:
            self.problems.append(f"it has no {LOG_METADATA} record (not a gj_warp episode log)")
            return
        ends = self.metadata.get(END_METADATA, [])
        if not ends:
            self.problems.append(f"it has no {END_METADATA} record (the recorder was not closed)")
            return
        expected = int(ends[-1]["episodes"])
        if expected != len(self.recovered):
            self.problems.append(f"it should hold {expected} episodes but {len(self.recovered)} were found")

    def error_message(self) -> str:
        steps = sum(e.length for e in self.recovered)
        more = f" (and {len(self.problems) - 1} more problems)" if len(self.problems) > 1 else ""
        return (f"episode log {self.name} is damaged: {self.problems[0]}{more}; recovered {len(self.recovered)} "
                f"complete episodes ({steps} steps) from the first {self.good_bytes} of {len(self.data)} bytes")


def iter_episodes(source) -> Iterator:
    """Yield the episodes of a log (a path, bytes or a binary file) in file order.

    On a damaged file, every intact episode is yielded first; then a warning, then EpisodeLogError.
    """
    data, name = _load_bytes(source)
    yield from _LogWalk(data, name).episodes()


def read_episodes(source, on_error: str = "raise") -> list:
    """Every episode of a log, as Episode objects with numpy arrays.

    ``on_error="raise"`` (default): a damaged file warns, then raises EpisodeLogError (whose ``.episodes``
    holds what was recovered). ``on_error="warn"``: it warns and returns what was recovered.
    """
    if on_error not in ("raise", "warn"):
        raise ValueError(f"on_error must be 'raise' or 'warn'; got {on_error!r}")
    episodes: list = []
    try:
        for episode in iter_episodes(source):
            episodes.append(episode)
    except EpisodeLogError as exc:
        if on_error == "raise" or not hasattr(exc, "episodes"):
            raise
    return episodes


def read_metadata(source) -> dict[str, dict[str, str]]:
    """The log's intact metadata records by name (the last of each name), without decoding episodes.

    A damaged or unfinished log gives the records before the damage (the format and config records come
    first); EpisodeLogError if not even the gj_warp.log record is readable.
    """
    data, name = _load_bytes(source)
    walk = _LogWalk(data, name)
    try:
        if data[: len(MAGIC)] != MAGIC:
            raise LogDamage("it does not start with the MCAP magic bytes (not an MCAP file)")
        for opcode, body, _ in _records(data, len(MAGIC)):
            if opcode == Opcode.METADATA:
                walk._metadata(_parse_metadata(body))
            elif opcode == Opcode.FOOTER:
                break
    except LogDamage as exc:
        if LOG_METADATA not in walk.metadata:
            raise EpisodeLogError(f"episode log {name} is damaged: {exc}") from None
    if LOG_METADATA not in walk.metadata:
        raise EpisodeLogError(f"episode log {name} has no {LOG_METADATA} record (not a gj_warp episode log)")
    return {key: values[-1] for key, values in walk.metadata.items()}
