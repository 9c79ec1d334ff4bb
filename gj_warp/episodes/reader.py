"""Reading episode logs back: ``read_episodes(path)`` → a list of Episode with numpy arrays.

The reader walks the file's records itself (with mcap's record parsers, each on exactly its record's
bytes), so that damage is contained: every chunk is checked against its CRC-32 before a message in it is
trusted, and every metadata record against the CRC-32 the recorder added. At the first record that is
damaged, the walk goes on through the summary (recovery.py) when the file has an intact one: its chunk and
metadata indexes give every later record's offset and length, so a damaged record costs only itself (and a
damaged gj_warp.log record is rebuilt from the summary's schemas and channels). Without a summary (a cut
file, a crashed writer's), a damaged chunk or metadata record is skipped, and where a record cannot be framed
(a zeroed block, say) the walk resyncs: it goes on at the next offset that holds a whole chunk or metadata
record passing its own CRC (before, it stopped there: after a zeroed 64 KB block 8 of 14 intact episodes came
back). A chunk that passes its CRC but holds a record running past the chunk's end is damage inside the chunk,
named as such (not "a truncated file"), and the walk reads on.
Each step consumes at least one record header, so the walk ends (no hang), and nothing is read or
decompressed beyond what the file holds. A damaged file yields every episode whose chunks are
intact, warns, then raises EpisodeLogError saying what was wrong and how much was recovered (the
recovered episodes ride on the exception as ``.episodes``).
"""

from __future__ import annotations

import os
import struct
import warnings
import zlib
from collections.abc import Iterator
from pathlib import Path

from mcap.opcode import Opcode
from mcap.records import Chunk, Message, Metadata

from gj_warp.episodes.episode_builder import EpisodeAssembler
from gj_warp.episodes.records import (  # noqa: F401  (_records: tests frame logs with it)
    KNOWN_UNUSED, MAGIC, RECORD_HEADER, ContainedDamage, LogDamage, _check_chunk_framing, _chunk_records, _parse,
    _parse_metadata, _records, resync,
)
from gj_warp.episodes.recovery import read_summary, rebuilt_log_metadata
from gj_warp.episodes.schema import (
    END_METADATA,
    FORMAT_VERSION,
    LOG_METADATA,
    metadata_crc,
)
from gj_warp.errors import EpisodeLogError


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
        self.summary = read_summary(data)
        self.indexed = False
        """True once the walk went on through the summary's indexes."""
        self.skipped: list[tuple[int, int]] = []
        """(from, to) byte ranges a walk without a summary resynced across."""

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
        records = _records(data, len(MAGIC))
        while True:
            start = self.good_bytes
            try:
                record = next(records, None)
                if record is None:
                    raise LogDamage(f"the file ends after {len(data)} bytes without a footer (truncated)")
                opcode, body, end = record
                if opcode == Opcode.FOOTER:
                    self._footer(body, start, end)
                    return
                yield from self._record(opcode, body, start)
            except LogDamage as exc:
                if self.summary is None or start >= self.summary.start:
                    resume = None if isinstance(exc, ContainedDamage) or self.summary else resync(data, start)
                    if resume is not None:  # no summary: go on at the next intact record
                        self.problems.append(str(exc))
                        self.skipped.append((start, resume))
                        records, self.good_bytes = _records(data, resume), resume
                        continue
                    if not isinstance(exc, ContainedDamage):
                        raise
                    self.problems.append(str(exc))
                else:  # the summary knows where every later chunk and metadata record is
                    self.problems.append(str(exc))
                    yield from self._walk_index(start)
                    return
            self.good_bytes = end

    def _record(self, opcode: int, body: bytes, start: int) -> Iterator:
        expected = self.summary.opcode_at(start) if self.summary is not None else None
        if expected is not None and opcode != expected:  # say, a chunk's opcode turned into an index's
            raise LogDamage(f"the record at byte {start} has opcode {opcode:#04x}, but the summary indexes a "
                            f"{Opcode(expected).name.lower()} record there")
        if opcode == Opcode.HEADER:
            pass
        elif opcode == Opcode.DATA_END:
            self._check_data_section(body, start)
        elif opcode == Opcode.METADATA:
            self._metadata(_parse_metadata(body))
        elif opcode == Opcode.CHUNK:
            yield from self._chunk(_parse(Chunk, body), body, start)
        elif opcode not in KNOWN_UNUSED:
            raise LogDamage(f"an unexpected record (opcode {opcode:#04x}) sits at byte {start}")

    def _walk_index(self, offset: int) -> Iterator:
        """From ``offset`` on, every indexed chunk and metadata record, framed by the index, not the file."""
        self.indexed = True
        for position, length, opcode in self.summary.entries_from(offset):
            body = self.data[position + RECORD_HEADER.size:position + length]
            try:
                if opcode == Opcode.METADATA:
                    self._metadata(_parse_metadata(body))
                else:
                    yield from self._chunk(_parse(Chunk, body), body, position)
            except LogDamage as exc:
                if position != offset:  # the record the walk broke at is reported already
                    self.problems.append(f"{exc} (at byte {position}, found through the summary's index)")

    def _footer(self, body: bytes, start: int, end: int) -> None:
        self._check_footer(body, start)
        if len(self.data) - end < len(MAGIC):
            raise LogDamage("the file ends inside its closing magic bytes (truncated)")
        if self.data[end:] != MAGIC:
            raise LogDamage("the footer is not followed by the closing magic bytes")
        self.footer_seen = True
        self.good_bytes = len(self.data)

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
            raise ContainedDamage(f"a metadata record ({record.name[:40]!r}) fails its CRC check")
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

    def _chunk(self, chunk: Chunk, body: bytes, start: int) -> Iterator:
        if self.assembler is None:
            self._rebuild_assembler()
        try:
            _check_chunk_framing(chunk, body)
            records = _chunk_records(chunk)
        except LogDamage as exc:  # the framing around it is intact: the walk can read on
            raise ContainedDamage(f"{exc} at byte {start}") from exc
        try:
            inner = list(_records(records, 0))
        except LogDamage as exc:  # its CRC held, so the chunk was written so: damage inside it, not a cut file
            raise ContainedDamage(f"a chunk at byte {start} passes its CRC check but the records inside it do not "
                                  f"add up ({str(exc).replace('the end of the file (truncated)', 'the chunk')})") from exc
        for opcode, body, _ in inner:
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

    def _rebuild_assembler(self) -> None:
        """A damaged gj_warp.log record is rebuilt from the summary (recovery.py), if the file has one."""
        rebuilt = None if not self.problems or self.summary is None else rebuilt_log_metadata(self.summary)
        if rebuilt is None:
            raise LogDamage(f"a chunk comes before the {LOG_METADATA} record (not a gj_warp episode log)")
        self.assembler = EpisodeAssembler(rebuilt)
        self.problems.append(f"the {LOG_METADATA} record was rebuilt from the summary's schemas and channels")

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
        indexed = ", then from the records the summary indexes after it" if self.indexed else ""
        skipped = "".join(f", skipping bytes {a}-{b}" for a, b in self.skipped[:3])
        skipped += f" and {len(self.skipped) - 3} more damaged ranges" if len(self.skipped) > 3 else ""
        return (f"episode log {self.name} is damaged: {self.problems[0]}{more}; recovered {len(self.recovered)} "
                f"complete episodes ({steps} steps) from the first {self.good_bytes} of {len(self.data)} bytes"
                f"{skipped}{indexed}")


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


def read_metadata(source, require_log: bool = True) -> dict[str, dict[str, str]]:
    """The log's intact metadata records by name (the last of each name), without decoding episodes.

    A damaged record is skipped; where the walk breaks, an intact summary's metadata index gives the later
    records, and without one (an unfinished log) the records before the damage are given (the format and
    config records come first). EpisodeLogError if the gj_warp.log record is not readable (with
    ``require_log=False``: only if no metadata record is).
    """
    data, name = _load_bytes(source)
    walk = _LogWalk(data, name)
    damage = []

    def read(body: bytes, framed_by_index: bool = False) -> None:
        try:
            walk._metadata(_parse_metadata(body))
        except LogDamage as exc:  # in the walk, only damage inside intact framing lets it read on
            if not (framed_by_index or isinstance(exc, ContainedDamage)):
                raise
            damage.append(str(exc))

    if data[: len(MAGIC)] != MAGIC:
        damage.append("it does not start with the MCAP magic bytes (not an MCAP file)")
    else:
        start, records = len(MAGIC), _records(data, len(MAGIC))
        try:
            for opcode, body, end in records:
                if walk.summary is not None and walk.summary.opcode_at(start) not in (None, opcode):
                    raise LogDamage(f"the record at byte {start} has opcode {opcode:#04x}")
                if opcode == Opcode.METADATA:
                    read(body)
                elif opcode == Opcode.FOOTER:
                    break
                start = end
        except LogDamage as exc:
            damage.append(str(exc))
            if walk.summary is not None:
                for position, length, opcode in walk.summary.entries_from(start):
                    if opcode == Opcode.METADATA:
                        read(data[position + RECORD_HEADER.size:position + length], framed_by_index=True)
    if LOG_METADATA not in walk.metadata and (require_log or not walk.metadata):
        if damage:
            raise EpisodeLogError(f"episode log {name} is damaged: {damage[0]}")
        raise EpisodeLogError(f"episode log {name} has no {LOG_METADATA} record (not a gj_warp episode log)")
    return {key: values[-1] for key, values in walk.metadata.items()}
