"""Turning a log's decoded messages back into Episode objects (used by the reader).

The recorder writes each episode's messages as one unit: EpisodeStart (and the initial camera frame), then
per step the Step message (and the frame of the state it reached), then EpisodeSummary. Logs of format 1
have no frame of the last state: T frames instead of T + 1, both read. The assembler keeps one open episode per env and emits it
when its summary arrives and everything adds up (step numbers 1..T, T = summary length, frames).
A log metadata record rebuilt from the summary (recovery.py) has no "num_humans" or "frame_shape": they are
then read off the first episode start and the first frame.
"""

from __future__ import annotations

import json

import cv2
import numpy as np
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage

from gj_warp.episodes.episode import Episode, EpisodeSummary
from gj_warp.episodes.schema import STATE_FIELDS, episode_messages, state_shapes


def _state(message, shapes) -> dict[str, np.ndarray]:
    return {name: np.asarray(getattr(message, name), dtype=np.float32).reshape(shapes[name]) for name in STATE_FIELDS}


class _Open:
    """An episode whose summary has not arrived yet."""

    def __init__(self, start, start_time_ns: int):
        self.start = start
        self.start_time_ns = start_time_ns
        self.steps: list = []
        self.frames: list[bytes] = []


class EpisodeAssembler:
    """Feeds on (channel id, log time, bytes) of a gj_warp log and returns each Episode as it completes."""

    def __init__(self, log_metadata: dict[str, str]):
        self.term_names = tuple(json.loads(log_metadata["reward_terms"]))
        self.messages = episode_messages(self.term_names)
        humans = log_metadata.get("num_humans")
        self.shapes = None if humans is None else state_shapes(int(humans))
        self.infer_frame_shape = "frame_shape" not in log_metadata
        frame_shape = json.loads(log_metadata.get("frame_shape", "null"))
        self.frame_shape = None if frame_shape is None else tuple(frame_shape)
        self.topics: dict[int, tuple[int, str]] = {}
        for topic, channel_id in json.loads(log_metadata["channels"]).items():
            env, name = topic.strip("/").split("/", 1)
            self.topics[int(channel_id)] = (int(env.removeprefix("env")), name)
        self.open: dict[int, _Open] = {}
        self.serial = 0
        self._problems: list[str] = []

    def take_problems(self) -> list[str]:
        problems, self._problems = self._problems, []
        return problems

    def add(self, channel_id: int, log_time: int, data: bytes) -> Episode | None:
        if channel_id not in self.topics:
            self._problems.append(f"a message on unknown channel {channel_id}")
            return None
        env_id, name = self.topics[channel_id]
        m = self.messages
        if name == "episode_start":
            start = m.EpisodeStart.FromString(data)
            if self.shapes is None:
                self.shapes = state_shapes(len(start.initial_state.human_heading))
            if env_id in self.open:
                self._problems.append(f"env {env_id} episode {self.open[env_id].start.episode} has no summary")
            self.open[env_id] = _Open(start, log_time)
        elif name == "step" and env_id in self.open:
            self.open[env_id].steps.append(m.Step.FromString(data))
        elif name == "camera" and env_id in self.open:
            self.open[env_id].frames.append(CompressedImage.FromString(data).data)
        elif name == "episode_summary":
            summary = m.EpisodeSummary.FromString(data)
            episode = self.open.pop(env_id, None)
            if summary.serial != self.serial:
                self._problems.append(f"episode {self.serial} of the file is missing (next found: {summary.serial})")
            self.serial = summary.serial + 1
            if episode is None:
                self._problems.append(f"env {env_id} episode {summary.episode} lost its beginning")
                return None
            return self._build(env_id, episode, summary)
        return None

    def _build(self, env_id: int, episode: _Open, summary) -> Episode | None:
        start, steps = episode.start, episode.steps
        numbers = [s.step for s in steps]
        first = start.first_step
        if (summary.episode != start.episode or len(steps) != summary.length
                or numbers != list(range(first + 1, first + 1 + len(steps)))
                or any(s.episode != start.episode for s in steps)):
            self._problems.append(f"env {env_id} episode {start.episode} is incomplete")
            return None
        frames = self._frames(env_id, start.episode, episode.frames, summary.frames, len(steps))
        if frames is False:
            return None
        final_frame = None
        if frames is not None and len(frames) == len(steps) + 1:  # format 2: the last state's frame too
            frames, final_frame = frames[:-1], frames[-1]
        shapes = self.shapes
        states = {name: np.empty((len(steps), *shapes[name]), dtype=np.float32) for name in STATE_FIELDS}
        for i, step in enumerate(steps):
            for name in STATE_FIELDS:
                states[name][i] = np.asarray(getattr(step.state, name), dtype=np.float32).reshape(shapes[name])
        terms = {name: np.array([getattr(s.terms, name) for s in steps], dtype=np.float32) for name in self.term_names}
        return Episode(
            env_id=env_id, episode=start.episode, seed=start.seed, first_step=first,
            initial_return=float(np.float32(start.initial_return)), start_time_ns=episode.start_time_ns,
            initial_state=_state(start.initial_state, shapes), states=states,
            actions=np.array([list(s.action) for s in steps], dtype=np.float32).reshape(len(steps), 2),
            rewards=np.array([s.reward for s in steps], dtype=np.float32),
            reward_terms=terms,
            terminated=np.array([s.terminated for s in steps], dtype=bool),
            truncated=np.array([s.truncated for s in steps], dtype=bool),
            summary=EpisodeSummary(
                length=int(summary.length), episode_return=float(np.float32(summary.episode_return)),
                success=bool(summary.success), finished=bool(summary.finished),
                term_returns={name: float(getattr(summary.term_returns, name)) for name in self.term_names}),
            frames=frames, final_frame=final_frame,
        )

    def _frames(self, env_id, episode, jpegs: list[bytes], expected: int, length: int):
        """Decoded (T or T + 1, H, W, 3) RGB frames, None when not logged, False (with a problem) when
        inconsistent."""
        if self.frame_shape is None and not jpegs:
            return None
        if self.frame_shape is None and self.infer_frame_shape:
            first = cv2.imdecode(np.frombuffer(jpegs[0], dtype=np.uint8), cv2.IMREAD_COLOR)
            self.frame_shape = None if first is None else first.shape
        if self.frame_shape is None:
            self._problems.append(f"env {env_id} episode {episode} has frames, but the log logs none")
            return False
        if len(jpegs) != expected or expected not in (length, length + 1):
            self._problems.append(f"env {env_id} episode {episode} has {len(jpegs)} of {expected} frames")
            return False
        frames = np.empty((len(jpegs), *self.frame_shape), dtype=np.uint8)
        for i, jpeg in enumerate(jpegs):
            bgr = cv2.imdecode(np.frombuffer(jpeg, dtype=np.uint8), cv2.IMREAD_COLOR)
            if bgr is None or bgr.shape != self.frame_shape:
                self._problems.append(f"env {env_id} episode {episode} frame {i} does not decode as a JPEG")
                return False
            frames[i] = bgr[..., ::-1]
        return frames
