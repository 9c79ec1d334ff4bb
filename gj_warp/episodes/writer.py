"""The MCAP side of the recorder: episodes are buffered per env and written as a unit when they end.

Runs in the recorder's writer thread. Each step's messages are serialized as the step arrives (so the
work is spread evenly), kept with the episode, and written when the episode ends as one MCAP chunk,
then flushed: a finished episode is on disk in one complete, checksummed chunk, and a crash loses at
most the episodes in progress.

Log time is simulation time: step i of the recorder (its i-th record_step) is logged at i·dt, with the
camera frame of the state it reached. An episode's initial state (and its frame) is logged half a step
after the recorder step it begins at, so that it never shares a time with the previous episode's last
state: at an auto-reset the terminal state is at i·dt and the new spawn at (i + ½)·dt, where Foxglove
shows a cut between episodes instead of two transforms of one frame at one time. Within a chunk, and so
within each env (whose episodes are written in order), messages are in log-time order: a reader that
streams the file without its index sees each env's time run forward. The chunks of different envs
overlap in time (each is one env's episode, written when it ends), so such a reader that merges envs
must order them itself; indexed readers (Foxglove, mcap's make_reader on a seekable file) do.

Counts are in env-steps: every step of a logged env is eventually written (with its episode) or dropped.
A step is dropped when its packet was dropped at a full queue (non-lossless mode) or when it belongs to
an episode that lost another step that way: a logged episode is never missing a step.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import cv2
import numpy as np
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap_protobuf.schema import build_file_descriptor_set

from gj_warp.episodes.capture import RowLayout
from gj_warp.episodes.foxglove import FOXGLOVE_TOPICS, TRAIL_EVERY, EnvScene
from gj_warp.episodes.mcap_file import McapFile
from gj_warp.episodes.schema import (
    END_METADATA,
    LOG_METADATA,
    START_METADATA,
    episode_messages,
    metadata_crc,
    topic,
)
from gj_warp.errors import EpisodeLogError

OWN_TOPICS = ("episode_start", "step", "episode_summary")


def topics_of_env(frames: bool) -> tuple[str, ...]:
    """The per-env topic names (the camera only when frames are logged)."""
    names = OWN_TOPICS + ("scene", "trail", "tf", "tf_static")
    return names + ("camera",) if frames else names


def classes_of_topic(name: str) -> str:
    """The message class key of a per-env topic (both transform topics carry FrameTransforms)."""
    return "tf" if name == "tf_static" else name


def signed_metadata(name: str, values: dict[str, str]) -> dict[str, str]:
    """A metadata record's values with its crc32 key."""
    record = dict(values)
    record["crc32"] = metadata_crc(name, record)
    return record


@dataclass
class EpisodeBuffer:
    """One episode in progress: its header fields, running sums and its serialized messages."""

    env_id: int
    episode: int
    seed: int
    first_step: int
    messages: list = field(default_factory=list)
    steps: int = 0
    frames: int = 0
    reward_sum: np.float32 = np.float32(0.0)
    term_sums: dict = field(default_factory=dict)


class EpisodeWriter:
    """Writes episodes of the logged envs to an MCAP stream (seekable, binary, opened by the caller)."""

    def __init__(self, stream, env_ids: list[int], layout: RowLayout, dt: float, room_half_size: float,
                 ospace_radius: float, metadata: dict[str, dict[str, str]], jpeg_quality: int = 90,
                 compression: str = "zstd"):
        self.env_ids = list(env_ids)
        self.layout = layout
        self.dt = dt
        self.ospace_radius = ospace_radius
        self.frames = layout.frame_shape is not None
        self.jpeg_params = [int(cv2.IMWRITE_JPEG_QUALITY), int(jpeg_quality)]
        self.messages = episode_messages(layout.term_names)
        self.written = 0
        self.dropped = 0
        self.episodes_written = 0
        self._mcap = McapFile(stream, library="gj_warp episodes", compression=compression)
        self.channels = self._register_channels()
        self.env_channels = {e: {name: self.channels[topic(e, name)] for name in topics_of_env(self.frames)}
                             for e in env_ids}
        metadata = {name: dict(values) for name, values in metadata.items()}
        metadata[LOG_METADATA]["channels"] = json.dumps(self.channels, sort_keys=True)
        for name, values in metadata.items():
            self._mcap.add_metadata(name, signed_metadata(name, values))
        stream.flush()
        self.scenes = {e: EnvScene(e, slot, layout.num_humans, room_half_size) for slot, e in enumerate(env_ids)}
        self.current: dict[int, EpisodeBuffer | None] = {e: None for e in env_ids}
        self.broken = {e: False for e in env_ids}
        self.seeds: dict[int, int] = {}
        self.last_seq = -1

    def _register_channels(self) -> dict[str, int]:
        classes = {"episode_start": self.messages.EpisodeStart, "step": self.messages.Step,
                   "episode_summary": self.messages.EpisodeSummary, **FOXGLOVE_TOPICS}
        # One schema per message type, not per topic: scene and trail both carry foxglove.SceneUpdate, and a
        # second identical schema record makes readers see two types of one name.
        schema_ids: dict[str, int] = {}
        for cls in classes.values():
            type_name = cls.DESCRIPTOR.full_name
            if type_name not in schema_ids:
                data = build_file_descriptor_set(cls).SerializeToString()  # mcap-protobuf-support's encoding
                schema_ids[type_name] = self._mcap.add_schema(type_name, SchemaEncoding.Protobuf, data)
        channels = {}
        for env_id in self.env_ids:
            for name in topics_of_env(self.frames):
                type_name = classes[classes_of_topic(name)].DESCRIPTOR.full_name
                channels[topic(env_id, name)] = self._mcap.add_channel(
                    topic(env_id, name), MessageEncoding.Protobuf, schema_ids[type_name])
        return channels

    def time_ns(self, recorder_step: float) -> int:
        """Log time of a recorder step (the state after its step), in ns."""
        return int(round(recorder_step * self.dt * 1e9))

    def start_time_ns(self, recorder_step: int) -> int:
        """Log time of an episode's initial state when it begins at ``recorder_step``: half a step later."""
        return self.time_ns(recorder_step + 0.5)

    # ---- the stream of packets ------------------------------------------------------------------
    def start(self, seq: int, snap: dict) -> None:
        """(Re)start every logged env's episode from the snapshot taken by EpisodeRecorder.start()."""
        for env_id in self.env_ids:
            if self.current[env_id] is not None:
                self._finish(env_id, seq, finished=False, success=False, episode_return=None)
        self._mcap.add_metadata(START_METADATA, signed_metadata(START_METADATA, {
            "recorder_step": str(seq), "seed": snap["seed_metadata"],
            "env_seeds": json.dumps([int(s) for s in snap["seed"]])}))
        for j, env_id in enumerate(self.env_ids):
            self.broken[env_id] = False
            self._begin(env_id, seq, snap["states"][j], int(snap["episode"][j]), int(snap["seed"][j]),
                        int(snap["step"][j]), float(snap["episode_return"][j]),
                        None if snap["frames"] is None else snap["frames"][j])
        self.last_seq = seq

    def gap(self, seq: int) -> None:
        """Packets before ``seq`` were dropped: the episodes in progress lost a step, so drop them whole."""
        for env_id in self.env_ids:
            buffer = self.current[env_id]
            if buffer is not None:
                self.dropped += buffer.steps
                self.current[env_id] = None
            self.broken[env_id] = True

    def step(self, seq: int, host_rows: np.ndarray) -> None:
        """One step of every logged env (its packed rows on the host)."""
        if seq != self.last_seq + 1:
            self.gap(seq)
        self.last_seq = seq
        rows = StepColumns(self.layout, host_rows)
        for j, env_id in enumerate(self.env_ids):
            done = bool(rows.value("terminated", j) or rows.value("truncated", j))
            after, terminal = (None, None) if rows.frames is None else rows.frames[j]
            if self.broken[env_id]:
                self.dropped += 1
            else:
                # The frame of the state this step reached: the terminal one if the episode ended here.
                self._add_step(env_id, seq, rows, j, done, terminal if done else after)
            if done:
                if not self.broken[env_id]:
                    self._finish(env_id, seq, finished=True, success=bool(rows.value("episode_success", j)),
                                 episode_return=rows.value("episode_return", j))
                self.broken[env_id] = False
                self._begin(env_id, seq, rows.state("state", j), rows.value("episode", j), self.seeds[env_id],
                            rows.value("step", j), 0.0, after)

    def close(self, counts: dict[str, int]) -> None:
        """Write the episodes still in progress (finished=False), the end record, the summary and footer."""
        for env_id in self.env_ids:
            if self.current[env_id] is not None:
                self._finish(env_id, self.last_seq, finished=False, success=False, episode_return=None)
        counts = dict(counts, written=self.written)
        end = {"episodes": str(self.episodes_written), "counts": json.dumps(counts, sort_keys=True)}
        self._mcap.add_metadata(END_METADATA, signed_metadata(END_METADATA, end))
        self._mcap.finish()

    # ---- episodes -------------------------------------------------------------------------------
    def _image(self, env_id: int, time_ns: int, frame: np.ndarray) -> tuple[int, int, bytes]:
        """The camera message of a (H, W, 3) RGB frame, JPEG-encoded."""
        ok, jpeg = cv2.imencode(".jpg", np.ascontiguousarray(frame[..., ::-1]), self.jpeg_params)
        if not ok:
            raise EpisodeLogError(f"OpenCV could not JPEG-encode a frame of shape {frame.shape}")
        return self.env_channels[env_id]["camera"], time_ns, self.scenes[env_id].image(time_ns, jpeg.tobytes())

    def _begin(self, env_id, seq, state, episode, seed, first_step, initial_return, frame) -> None:
        self.seeds[env_id] = seed
        m = self.messages
        state = {name: np.asarray(value, dtype=np.float32).reshape(-1).tolist() for name, value in state.items()}
        buffer = EpisodeBuffer(env_id, episode, seed, first_step, reward_sum=np.float32(initial_return),
                               term_sums={name: 0.0 for name in self.layout.term_names})
        t = self.start_time_ns(seq)
        start = m.EpisodeStart(env_id=env_id, episode=episode, seed=seed, first_step=first_step,
                               recorder_step=seq, initial_return=initial_return, initial_state=m.AgentState(**state))
        scene, ch = self.scenes[env_id], self.env_channels[env_id]
        buffer.messages += [
            (ch["episode_start"], t, start.SerializeToString()),
            (ch["scene"], t, scene.scene(t, state["center"], self.ospace_radius)),
            (ch["trail"], t, scene.trail(t, state["robot_pos"], restart=True)),
            (ch["tf_static"], t, scene.static_transforms(t)),
            (ch["tf"], t, scene.transforms(t, state)),
        ]
        if frame is not None:
            buffer.messages.append(self._image(env_id, t, frame))
            buffer.frames += 1
        self.current[env_id] = buffer

    def _add_step(self, env_id: int, seq: int, rows: "StepColumns", j: int, done: bool, frame) -> None:
        buffer = self.current[env_id]
        m = self.messages
        step_in_episode = buffer.first_step + buffer.steps + 1
        reported = rows.value("episode_length", j) if done else rows.value("step", j)
        episode = rows.value("episode", j) - (1 if done else 0)
        if reported != step_in_episode or (not done and episode != buffer.episode):
            raise EpisodeLogError(
                f"record_step() must follow every env.step() after start(): env {env_id} reports step "
                f"{reported} of episode {episode}, but the log expected step {step_in_episode} of episode "
                f"{buffer.episode} (after env.reset(), call rec.start() again)")
        state = rows.state("final" if done else "state", j)
        terms = rows.terms(j)
        reward = rows.value("reward", j)
        msg = m.Step(env_id=env_id, episode=buffer.episode, step=step_in_episode, state=m.AgentState(**state),
                     action=rows.vector("action", j), reward=reward, terms=m.RewardTerms(**terms),
                     terminated=bool(rows.value("terminated", j)), truncated=bool(rows.value("truncated", j)))
        for name, value in terms.items():
            buffer.term_sums[name] += value
        buffer.reward_sum = np.float32(buffer.reward_sum + np.float32(reward))
        t = self.time_ns(seq)
        scene, ch = self.scenes[env_id], self.env_channels[env_id]
        buffer.messages += [(ch["step"], t, msg.SerializeToString()),
                            (ch["tf"], t, scene.transforms(t, state))]
        if buffer.steps % TRAIL_EVERY == TRAIL_EVERY - 1 or done:
            buffer.messages.append((ch["trail"], t, scene.trail(t, state["robot_pos"], restart=False)))
        if frame is not None:
            buffer.messages.append(self._image(env_id, t, frame))
            buffer.frames += 1
        buffer.steps += 1

    def _finish(self, env_id: int, seq: int, finished: bool, success: bool, episode_return: float | None) -> None:
        buffer = self.current[env_id]
        self.current[env_id] = None
        if buffer.steps == 0:  # stopped (or restarted) right after it began: nothing to log
            return
        m = self.messages
        if episode_return is None:  # not ended: the env's running return, accumulated the same way
            episode_return = float(buffer.reward_sum)
        summary = m.EpisodeSummary(env_id=env_id, episode=buffer.episode, seed=buffer.seed, length=buffer.steps,
                                   episode_return=episode_return, success=success, finished=finished,
                                   serial=self.episodes_written, frames=buffer.frames)
        for name, value in buffer.term_sums.items():
            setattr(summary.term_returns, name, value)
        channel = self.env_channels[env_id]["episode_summary"]
        buffer.messages.append((channel, self.time_ns(seq), summary.SerializeToString()))
        # One chunk per episode, flushed: the episode is on disk, checksummed, independent of the others.
        self._mcap.write_chunk(buffer.messages)
        self.written += buffer.steps
        self.episodes_written += 1


class StepColumns:
    """One step's rows as Python values per logged env (one tolist() per type group, then slicing)."""

    def __init__(self, layout: RowLayout, rows: np.ndarray):
        (self._floats, self._ints, self._flags), self.frames = layout.unpack(rows)
        self._where = layout.where
        self._groups = (self._floats, self._ints, self._flags)
        self._state_slices, self._terms = layout.state_slices, layout.term_positions

    def value(self, name: str, j: int):
        """A scalar field of logged env j (a bool field reads as 0/1)."""
        group, start, _ = self._where[name]
        return self._groups[group][j][start]

    def vector(self, name: str, j: int) -> list:
        group, start, end = self._where[name]
        return self._groups[group][j][start:end]

    def terms(self, j: int) -> dict[str, float]:
        row = self._floats[j]
        return {name: row[i] for name, i in self._terms}

    def state(self, which: str, j: int) -> dict[str, list[float]]:
        """The 'final' (true post-step) or 'state' (after auto-reset) state of logged env j, flat lists."""
        row = self._floats[j]
        return {name: row[a:b] for name, (a, b) in self._state_slices[which]}
