"""Damaged episode logs: cut files give their intact prefix, byte flips give only documented errors, crashes."""

import dataclasses
import io
import re
import threading
import warnings
import zlib

import numpy as np
import pytest
import torch

from gj_warp import EnvConfig, GroupJoinEnv
from gj_warp.episodes import (
    EpisodeRecorder,
    iter_episodes,
    read_episodes,
    read_metadata,
)
from gj_warp.episodes.reader import _records
from gj_warp.errors import EpisodeLogError

CHUNK = 0x06
FOOTER = 0x02
METADATA = 0x0C


def record(output, steps=50, env_ids=(0, 1)):
    """A small log: 2 envs, 20-step episodes under constant actions (finished episodes, then 2 unfinished)."""
    env = GroupJoinEnv(EnvConfig(num_envs=2, episode_steps=20), device="cpu")
    actions = torch.tensor([[0.6, -0.2], [-0.3, 0.8]])
    with EpisodeRecorder(output, env, env_ids=list(env_ids)) as rec:
        env.reset(seed=11)
        rec.start()
        for _ in range(steps):
            rec.record_step(actions, *env.step(actions)[1:])
        rec.flush()
        snapshot = output.getvalue() if isinstance(output, io.BytesIO) else None
    return rec, snapshot


@pytest.fixture(scope="module")
def log():
    buf = io.BytesIO()
    record(buf)
    data = buf.getvalue()
    return data, read_episodes(data)


def chunk_bounds(data):
    """(start, end) offsets of every chunk record, and the offset where the footer starts."""
    bounds, footer = [], None
    pos = 8
    for opcode, body, end in _records(data, 8):
        if opcode == CHUNK:
            bounds.append((pos, end))
        if opcode == FOOTER:
            footer = pos
            break
        pos = end
    return bounds, footer


def same_episode(a, b):
    return (a.env_id, a.episode, a.length, a.summary) == (b.env_id, b.episode, b.length, b.summary) and all(
        np.array_equal(a.states[k], b.states[k]) for k in a.states) and np.array_equal(a.actions, b.actions) and \
        np.array_equal(a.rewards, b.rewards)


def test_a_file_cut_anywhere_yields_the_episodes_of_its_complete_chunks(log):
    """Cut inside a chunk, after a chunk, and in the summary: the prefix's episodes, a warning, a pinned error."""
    data, episodes = log
    bounds, footer = chunk_bounds(data)
    ends = [end for _, end in bounds]
    assert len(ends) == len(episodes) == 6  # one chunk per episode
    cuts = [ends[0] - 10, ends[1], ends[2] + 5, ends[-1] + 3, footer + 4, len(data) - 1]
    for cut in cuts:
        complete = sum(end <= cut for end in ends)
        steps = sum(e.length for e in episodes[:complete])
        with pytest.warns(UserWarning) as warned, pytest.raises(EpisodeLogError) as raised:
            read_episodes(data[:cut])
        message = str(raised.value)
        assert re.fullmatch(
            r"episode log <bytes> is damaged: .*\(truncated\).*; recovered "
            + re.escape(f"{complete} complete episodes ({steps} steps) from the first ") + r"\d+" + re.escape(f" of {cut} bytes"),
            message), message
        assert str(warned[0].message) == message
        recovered = raised.value.episodes
        assert len(recovered) == complete
        assert all(same_episode(a, b) for a, b in zip(recovered, episodes))


def test_cut_messages_are_pinned(log):
    """The error for a cut inside the second chunk names the record, the recovery and the bytes."""
    data, episodes = log
    bounds, _ = chunk_bounds(data)
    start, end = bounds[1]
    cut = end - 7
    expected = (f"episode log <bytes> is damaged: a record at byte {start} runs past the end of the file "
                f"(truncated); recovered 1 complete episodes ({episodes[0].length} steps) from the first "
                f"{start} of {cut} bytes")
    with pytest.warns(UserWarning, match=re.escape(expected)), pytest.raises(EpisodeLogError, match=re.escape(expected)):
        read_episodes(data[:cut])
    with pytest.warns(UserWarning):
        assert len(read_episodes(data[:cut], on_error="warn")) == 1
    with pytest.raises(EpisodeLogError, match=re.escape("is damaged: it does not start with the MCAP magic bytes (not an MCAP file); recovered 0")):
        with pytest.warns(UserWarning):
            read_episodes(b"not an mcap file at all")


def test_iter_episodes_yields_before_it_raises(log):
    """The generator hands over each intact episode before the error of the damaged tail."""
    data, episodes = log
    bounds, _ = chunk_bounds(data)
    ends = [end for _, end in bounds]
    got = []
    with pytest.warns(UserWarning), pytest.raises(EpisodeLogError):
        for episode in iter_episodes(data[: ends[2] + 1]):
            got.append(episode)
    assert len(got) == 3


def test_random_byte_flips_give_an_episode_log_error_and_only_intact_episodes(log):
    """Flipped bytes anywhere: never a hang, never another exception, every recovered episode unchanged.

    Chunks, metadata records, the data section and the summary each carry a CRC-32, so a damaged complete
    file is always reported, and what is handed back is exactly what was written.
    """
    data, episodes = log
    rng = np.random.default_rng(0)
    recovered_counts = []
    failures = []

    def run():
        try:
            for trial in range(300):
                damaged = bytearray(data)
                for position in rng.integers(0, len(data), size=1 + trial % 3):
                    damaged[position] ^= int(rng.integers(1, 256))
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    with pytest.raises(EpisodeLogError) as raised:
                        read_episodes(bytes(damaged))
                recovered = raised.value.episodes
                assert all(any(same_episode(e, o) for o in episodes) for e in recovered)
                recovered_counts.append(len(recovered))
        except BaseException as exc:  # noqa: BLE001  (reported below with its type)
            failures.append(exc)

    worker = threading.Thread(target=run, daemon=True)
    worker.start()
    worker.join(timeout=120)  # a hang guard, not a speed check: 300 reads of a small file take about a second
    assert not worker.is_alive(), "reading a damaged log hung"
    assert not failures, repr(failures[0])
    assert min(recovered_counts) < len(episodes) and max(recovered_counts) == len(episodes)


def test_a_crash_leaves_the_finished_episodes_readable(log, tmp_path):
    """A log never closed (the process died) holds every finished episode; the .partial name marks it."""
    data, episodes = log
    buf = io.BytesIO()
    _, snapshot = record(buf)  # the bytes on 'disk' after the last finished episode, before close()
    finished = [e for e in episodes if e.summary.finished]
    expected = (f"without a footer (truncated); recovered {len(finished)} complete episodes "
                f"({sum(e.length for e in finished)} steps) from the first {len(snapshot)} of {len(snapshot)} bytes")
    with pytest.warns(UserWarning, match=re.escape(expected)):
        recovered = read_episodes(snapshot, on_error="warn")
    assert len(recovered) == len(finished) and all(same_episode(a, b) for a, b in zip(recovered, finished))
    assert read_metadata(snapshot[: len(snapshot) - 3])["gj_warp.log"]["env_ids"] == "[0, 1]"  # replay.py needs it
    path = tmp_path / "run" / "episodes.mcap"
    env = GroupJoinEnv(EnvConfig(num_envs=1, episode_steps=20), device="cpu")
    rec = EpisodeRecorder(path, env)
    assert (tmp_path / "run" / "episodes.mcap.partial").exists() and not path.exists()
    env.reset(seed=0)
    rec.start()
    rec.close()
    assert path.exists() and not (tmp_path / "run" / "episodes.mcap.partial").exists()
    assert read_episodes(path) == []  # an episode without steps is not logged


# ---- recovery through the summary: a damaged record costs only itself ---------------------------------

def identical(a, b):
    """Every field of two episodes equal, arrays bit for bit (dict key order aside)."""
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, dict):
            if x.keys() != y.keys() or not all(np.array_equal(x[k], y[k]) for k in x):
                return False
        elif isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            if x is None or y is None or not np.array_equal(x, y):
                return False
        elif x != y:
            return False
    return True


def metadata_bounds(data):
    """{name: (start, end)} of the metadata records in the data section."""
    bounds, pos = {}, 8
    for opcode, body, end in _records(data, 8):
        if opcode == FOOTER:
            break
        if opcode == METADATA:
            bounds[body[4:4 + int.from_bytes(body[:4], "little")].decode()] = (pos, end)
        pos = end
    return bounds


def flipped(data, position, bit=0x10):
    damaged = bytearray(data)
    damaged[position] ^= bit
    return bytes(damaged)


def recovered_from(damaged):
    """The episodes read_episodes hands back with its EpisodeLogError (after its warning), and the message."""
    with pytest.warns(UserWarning), pytest.raises(EpisodeLogError) as raised:
        read_episodes(damaged)
    return raised.value.episodes, str(raised.value)


@pytest.mark.parametrize("name", ["gj_warp.log", "gj_warp.config"])
def test_a_damaged_metadata_record_costs_no_episode(log, name):
    """A flipped bit in the gj_warp.log or gj_warp.config record (its value or its length): all 6 episodes."""
    data, episodes = log
    start, end = metadata_bounds(data)[name]
    for position in (start + 1, (start + end) // 2, end - 3):  # the record's length, a value, its crc32
        recovered, message = recovered_from(flipped(data, position))
        assert len(recovered) == len(episodes) == 6, message
        assert all(identical(a, b) for a, b in zip(recovered, episodes))


def test_a_rebuilt_log_record_is_reported_in_the_message(log):
    """The error names the damaged gj_warp.log record, the rebuild and the recovery through the index."""
    data, episodes = log
    start, end = metadata_bounds(data)["gj_warp.log"]
    expected = (f"episode log <bytes> is damaged: a metadata record ('gj_warp.log') fails its CRC check (and 1 more "
                f"problems); recovered 6 complete episodes ({sum(e.length for e in episodes)} steps) from the first "
                f"{start} of {len(data)} bytes, then from the records the summary indexes after it")
    with pytest.warns(UserWarning, match=re.escape(expected)), pytest.raises(EpisodeLogError, match=re.escape(expected)):
        read_episodes(flipped(data, (start + end) // 2))
    with pytest.warns(UserWarning):
        assert len(read_episodes(flipped(data, (start + end) // 2), on_error="warn")) == 6


def test_a_damaged_chunk_length_or_opcode_costs_no_episode(log):
    """A chunk's record length or opcode flipped (its body intact): all 6 episodes, found through the index."""
    data, episodes = log
    bounds, _ = chunk_bounds(data)
    for k in (0, 2, 5):
        start, _ = bounds[k]
        for position, bit in ((start + 1, 0x04), (start + 2, 0x01), (start, 0x01), (start, 0x20)):
            recovered, message = recovered_from(flipped(data, position, bit))
            assert len(recovered) == 6, message
            assert all(identical(a, b) for a, b in zip(recovered, episodes))
    start, end = bounds[2]  # the body of chunk 2 damaged as well: every other episode
    damaged = flipped(flipped(data, start + 1, 0x04), (start + end) // 2)
    recovered, message = recovered_from(damaged)
    assert len(recovered) == 5 and f"does not match its record at byte {start}" in message
    assert all(identical(a, b) for a, b in zip(recovered, episodes[:2] + episodes[3:]))


def test_a_cut_log_reads_past_a_damaged_metadata_value(log):
    """No summary (the file is cut): a metadata record damaged inside its framing is skipped, not fatal."""
    data, episodes = log
    bounds, _ = chunk_bounds(data)
    start, end = metadata_bounds(data)["gj_warp.config"]
    recovered, message = recovered_from(flipped(data, (start + end) // 2)[: bounds[3][1]])
    assert len(recovered) == 4, message
    assert all(identical(a, b) for a, b in zip(recovered, episodes))


def test_a_rebuilt_log_record_reads_frames_and_humans_off_the_episodes():
    """With frames logged and 3 humans, a damaged gj_warp.log record still gives the episodes, frames included."""
    buf = io.BytesIO()
    env = GroupJoinEnv(EnvConfig(num_envs=1, episode_steps=6, num_humans=3), device="cpu")
    actions = torch.tensor([[0.5, 0.1]])
    with EpisodeRecorder(buf, env, frames=True) as rec:
        env.reset(seed=5)
        rec.start()
        for _ in range(12):
            rec.record_step(actions, *env.step(actions)[1:])
    data = buf.getvalue()
    episodes = read_episodes(data)
    assert len(episodes) == 2 and episodes[0].frames is not None and episodes[0].states["human_pos"].shape[1] == 3
    start, end = metadata_bounds(data)["gj_warp.log"]
    recovered, message = recovered_from(flipped(data, (start + end) // 2))
    assert "('gj_warp.log') fails its CRC check (and 1 more problems)" in message
    assert len(recovered) == 2 and all(identical(a, b) for a, b in zip(recovered, episodes))


def test_read_metadata_goes_past_a_damaged_record(log):
    """A damaged config record's length: read_metadata still gives every other record, through the index."""
    data, _ = log
    start, _ = metadata_bounds(data)["gj_warp.config"]
    records = read_metadata(flipped(data, start + 1, 0x04))
    assert {"gj_warp.log", "gj_warp.config", "gj_warp.end"} <= records.keys()
    log_start, log_end = metadata_bounds(data)["gj_warp.log"]
    damaged_log = flipped(data, (log_start + log_end) // 2)
    with pytest.raises(EpisodeLogError, match=re.escape("is damaged: a metadata record ('gj_warp.log') fails its CRC check")):
        read_metadata(damaged_log)
    assert "gj_warp.config" in read_metadata(damaged_log, require_log=False)


def crashed(data):
    """What a writer that died after its last chunk leaves: the records up to there, no metadata end, no summary."""
    bounds, _ = chunk_bounds(data)
    return data[:bounds[-1][1]], bounds


def test_without_a_summary_the_walk_resyncs_after_a_zeroed_block(log):
    """A crashed writer's log with its second chunk zeroed: the other 5 episodes come back (the walk goes on at the
    next intact chunk; before, it stopped: 1 of 6), and the message names the skipped bytes."""
    data, episodes = log
    cut, bounds = crashed(data)
    (start, end), next_start = bounds[1], bounds[2][0]
    damaged = cut[:start] + bytes(end - start) + cut[end:]
    with pytest.warns(UserWarning), pytest.raises(EpisodeLogError) as raised:
        read_episodes(damaged)
    recovered = raised.value.episodes
    assert len(recovered) == 5 and all(same_episode(a, b) for a, b in zip(recovered, episodes[:1] + episodes[2:]))
    steps = sum(e.length for e in recovered)
    assert str(raised.value) == (
        f"episode log <bytes> is damaged: an unexpected record (opcode 0x00) sits at byte {start} (and 2 more "
        f"problems); recovered 5 complete episodes ({steps} steps) from the first {len(cut)} of {len(cut)} bytes, "
        f"skipping bytes {start}-{next_start}")


def test_a_crc_valid_chunk_with_a_bad_inner_length_is_named_and_read_past(log):
    """A chunk rewritten with its CRC made to match but its first inner record's length too long: called damage
    inside that chunk (not 'a truncated file'), and the walk reads on to the later chunks (5 of 6 episodes)."""
    from mcap.data_stream import RecordBuilder
    from mcap.records import Chunk

    from gj_warp.episodes.reader import _chunk_records, _parse

    data, episodes = log
    cut, bounds = crashed(data)
    start, end = bounds[1]
    chunk = _parse(Chunk, cut[start + 9:end])
    inner = bytearray(_chunk_records(chunk))
    inner[1:9] = (len(inner) * 2).to_bytes(8, "little")
    builder = RecordBuilder()
    Chunk(compression="", data=bytes(inner), message_start_time=chunk.message_start_time,
          message_end_time=chunk.message_end_time, uncompressed_crc=zlib.crc32(inner),
          uncompressed_size=len(inner)).write(builder)
    damaged = cut[:start] + builder.end() + cut[end:]
    with pytest.warns(UserWarning), pytest.raises(EpisodeLogError) as raised:
        read_episodes(damaged)
    assert len(raised.value.episodes) == 5
    assert str(raised.value).startswith(
        f"episode log <bytes> is damaged: a chunk at byte {start} passes its CRC check but the records inside it do "
        "not add up (a record at byte 0 runs past the chunk) (and 2 more problems); recovered 5 complete episodes")
