"""EpisodeRecorder: logs chosen envs' episodes to an MCAP file while the caller keeps stepping.

    with EpisodeRecorder("run/episodes.mcap", env, env_ids=[0, 1]) as rec:
        obs, info = env.reset(seed=0); rec.start()
        for _ in range(steps):
            obs, reward, terminated, truncated, info = env.step(policy(obs))
            rec.record_step(actions, reward, terminated, truncated, info)
    rec.counts  # {"produced": ..., "written": ..., "dropped": ...}

The caller's side of record_step is a gather of the logged envs' tensors into one device tensor and one
asynchronous device→host copy; everything else (JPEG encoding, protobuf, MCAP, compression, disk) runs in
a writer thread behind a bounded queue. Lossless mode (the default) blocks the caller when the queue is
full; otherwise the step is dropped and counted, and so is the rest of its episode.

A path is written as ``<path>.partial`` and renamed to ``<path>`` by close(), so a finished log appears
atomically; after a hard crash the ``.partial`` file holds every episode that had ended.
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import queue
import threading
import time
from importlib import metadata as importlib_metadata
from pathlib import Path

from gj_warp.episodes.capture import RowLayout, StepCapture
from gj_warp.episodes.schema import (
    CONFIG_METADATA,
    FORMAT_VERSION,
    LOG_METADATA,
    USER_METADATA,
    VERSIONS_METADATA,
)
from gj_warp.episodes.writer import EpisodeWriter
from gj_warp.atomic import storing
from gj_warp.errors import ConfigError, EpisodeLogError, StorageError

PACKAGES = ("gj_warp", "warp-lang", "torch", "numpy", "gymnasium", "opencv-python-headless", "mcap",
            "mcap-protobuf-support", "foxglove-schemas-protobuf", "protobuf")
WRITER_POLL_S = (0.001, 0.02)
"""When the queue is empty the writer thread looks again after 1 ms, backing off to 20 ms while idle."""
PUT_POLL_S = 0.5
"""How often a blocked put checks that the writer thread is still alive (never a silent hang)."""


def package_versions() -> dict[str, str]:
    """Installed versions of the packages a log depends on, plus Python's and the git commit."""
    from gj_warp.results import git_commit

    versions = {"python": platform.python_version(), "git_commit": git_commit()}
    for name in PACKAGES:
        try:
            versions[name] = importlib_metadata.version(name)
        except importlib_metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def config_json(config) -> str:
    """The env config as JSON (a dataclass's fields; anything else by repr)."""
    if dataclasses.is_dataclass(config):
        return json.dumps(dataclasses.asdict(config), sort_keys=True)
    return json.dumps({"repr": repr(config)})


def _check_env_ids(env_ids, num_envs: int) -> list[int]:
    if isinstance(env_ids, (str, bytes)):  # a string iterates over its characters: "01" is not [0, 1]
        raise ConfigError(
            f"EpisodeRecorder env_ids must be a sequence of ints in [0, {num_envs}); got {env_ids!r}")
    try:
        ids = [int(i) for i in env_ids]
    except (TypeError, ValueError):
        raise ConfigError(
            f"EpisodeRecorder env_ids must be a sequence of ints in [0, {num_envs}); got {env_ids!r}") from None
    if not ids or len(set(ids)) != len(ids) or min(ids) < 0 or max(ids) >= num_envs:
        raise ConfigError(
            f"EpisodeRecorder env_ids must be distinct ints in [0, {num_envs}), at least one; got {list(env_ids)!r}")
    return ids


class EpisodeRecorder:
    """Records the episodes of ``env_ids`` of ``env`` to ``output`` (a path, or a seekable binary file)."""

    def __init__(self, output, env, env_ids=(0,), frames: bool = False, lossless: bool = True,
                 queue_size: int = 64, metadata: dict | None = None, jpeg_quality: int = 90):
        self.env_ids = _check_env_ids(env_ids, env.num_envs)
        if not hasattr(output, "write") and Path(output).is_dir():  # close() could never rename .partial onto it
            raise EpisodeLogError(f"EpisodeRecorder output must be a file path; {output} is a directory")
        if isinstance(queue_size, bool) or not isinstance(queue_size, int) or queue_size < 1:
            raise ConfigError(f"EpisodeRecorder queue_size must be an int >= 1; got {queue_size!r}")
        if isinstance(jpeg_quality, bool) or not isinstance(jpeg_quality, int) or not 1 <= jpeg_quality <= 100:
            raise ConfigError(f"EpisodeRecorder jpeg_quality must be an int in [1, 100]; got {jpeg_quality!r}")
        if frames and not callable(getattr(env, "render_camera", None)):
            raise ConfigError("EpisodeRecorder frames=True needs env.render_camera(env_ids); this env has none")
        from gj_warp.config import REWARD_TERMS

        self.env = env
        self.lossless = bool(lossless)
        config = env.config
        frame_shape = (config.camera_height, config.camera_width, 3) if frames else None
        self.term_names = tuple(REWARD_TERMS)
        self.layout = RowLayout(env.num_humans, self.term_names, frame_shape)
        self._capture = StepCapture(env, self.env_ids, self.layout, bool(frames), pool_size=queue_size + 2)

        self._path = None if hasattr(output, "write") else Path(output)
        if self._path is not None:
            self._partial = self._path.with_name(self._path.name + ".partial")
            with storing(self._partial):  # an unwritable folder: one line naming the file
                self._path.parent.mkdir(parents=True, exist_ok=True)
                self._stream = open(self._partial, "wb")
        else:
            self._stream = output
        try:
            self._writer = EpisodeWriter(
                self._stream, self.env_ids, self.layout, dt=config.dt, room_half_size=config.room_half_size,
                ospace_radius=config.ospace_radius, metadata=self._metadata(metadata, frame_shape, jpeg_quality),
                jpeg_quality=jpeg_quality)
        except BaseException:
            if self._path is not None:
                self._stream.close()
            raise
        self._queue: queue.Queue = queue.Queue(maxsize=queue_size)
        self._seq = 0
        self._started = False
        self._closed = False
        self._produced = 0
        self._queue_dropped = 0
        self._error: BaseException | None = None
        self._file_complete = False
        self._thread = threading.Thread(target=self._run, name="gj_warp-episode-writer", daemon=True)
        self._capture.writer_alive = self._thread.is_alive
        self._thread.start()

    def _metadata(self, user: dict | None, frame_shape, jpeg_quality: int) -> dict[str, dict[str, str]]:
        env, config = self.env, self.env.config
        log = {  # the writer adds "channels" (topic → channel id) once it has registered them
            "format_version": str(FORMAT_VERSION),
            "dt": repr(float(config.dt)),
            "num_humans": str(env.num_humans),
            "env_ids": json.dumps(self.env_ids),
            "reward_terms": json.dumps(list(self.term_names)),
            "frame_shape": json.dumps(list(frame_shape) if frame_shape else None),
            "jpeg_quality": str(jpeg_quality),
            "lossless": json.dumps(self.lossless),
        }
        # The seed goes in the gj_warp.start record of each start(): it is the reset's, not known yet here.
        run = {"config": config_json(config), "num_envs": str(env.num_envs), "device": str(env.device)}
        user = {str(k): v if isinstance(v, str) else json.dumps(v, sort_keys=True, default=str)
                for k, v in (user or {}).items()}
        return {LOG_METADATA: log, CONFIG_METADATA: run, VERSIONS_METADATA: package_versions(), USER_METADATA: user}

    # ---- the API --------------------------------------------------------------------------------
    def start(self) -> None:
        """Snapshot the logged envs' current state as the initial state of the episodes logged from here.

        Call it right after env.reset(). Called mid-episode, the episode in progress is logged from its
        current step on (Episode.first_step > 0, still re-simulated exactly). Called again (say after another
        reset), it writes the episodes in progress as unfinished and starts anew.
        """
        self._check_open()
        snap = self._capture.snapshot()
        snap["seed_metadata"] = json.dumps(getattr(self.env, "seed", None))
        self._put(("start", self._seq, snap))
        self._started = True

    def record_step(self, actions, reward, terminated, truncated, info) -> None:
        """Log one env.step() of the logged envs (pass exactly what step() took and returned)."""
        self._check_open()
        if not self._started:
            raise EpisodeLogError(
                "EpisodeRecorder.record_step() before start(): call rec.start() right after env.reset()")
        terms = info.get("reward_terms", {}) if isinstance(info, dict) else {}
        if set(terms) != set(self.term_names):
            raise EpisodeLogError(
                f"info['reward_terms'] must hold the terms {list(self.term_names)}; got {sorted(terms)}")
        rows = self._capture.gather(actions, reward, terminated, truncated, info)
        self._seq += 1
        self._produced += len(self.env_ids)
        host = self._capture.to_host(rows, block=self.lossless)
        if host is None:
            self._queue_dropped += len(self.env_ids)
            return
        item = ("step", self._seq, host)
        if self.lossless:
            self._put(item)
            return
        try:
            self._queue.put_nowait(item)
        except queue.Full:
            host.release()
            self._queue_dropped += len(self.env_ids)

    def flush(self) -> None:
        """Block until the writer has handled every step recorded so far (finished episodes are on disk)."""
        self._check_open()
        done = threading.Event()
        self._put(("sync", done))
        while not done.wait(PUT_POLL_S):
            if not self._thread.is_alive():
                break
        self._raise_error()

    @property
    def counts(self) -> dict[str, int]:
        """Env-steps produced (handed to record_step), written to the file, and dropped.

        After close(), produced = written + dropped; while recording, the difference is in flight.
        """
        written = self._writer.written
        dropped = self._queue_dropped + self._writer.dropped
        if self._error is not None and self._closed:
            dropped = self._produced - written
        return {"produced": self._produced, "written": written, "dropped": dropped}

    def close(self) -> None:
        """Write the episodes in progress as unfinished, finish the MCAP file and stop the writer thread."""
        if self._closed:
            return
        self._closed = True
        try:
            self._put(("close", dict(produced=self._produced, dropped=self._queue_dropped)), checked=False)
        finally:
            self._thread.join()
            if self._path is not None:
                with storing(self._partial):
                    self._stream.close()
                if self._file_complete:
                    os.replace(self._partial, self._path)
        self._raise_error()

    def __enter__(self) -> "EpisodeRecorder":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
            return
        try:
            self.close()
        except EpisodeLogError:
            pass  # the body's exception is the one to see

    # ---- the queue and the writer thread --------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise EpisodeLogError("the EpisodeRecorder is closed")
        self._raise_error()

    def _raise_error(self) -> None:
        error = self._error
        if error is None:
            return
        if isinstance(error, EpisodeLogError):  # a misuse the writer detected: its message says what to do
            raise EpisodeLogError(str(error)) from error
        if isinstance(error, OSError):  # a full disk: the episodes finished before it are on disk, checksummed
            where = self._partial if self._path is not None else getattr(self._stream, "name", "the episode log")
            raise StorageError(where, error, "the episodes finished before it stay readable there") from error
        raise EpisodeLogError(f"the episode writer failed: {error!r}") from error

    def _put(self, item, checked: bool = True) -> None:
        while True:
            try:
                self._queue.put(item, timeout=PUT_POLL_S)
                return
            except queue.Full:
                if not self._thread.is_alive():
                    raise EpisodeLogError("the episode writer thread has stopped") from self._error
                if checked:
                    self._raise_error()

    def _run(self) -> None:
        writer = self._writer
        idle = WRITER_POLL_S[0]
        while True:
            try:
                item = self._queue.get_nowait()
                idle = WRITER_POLL_S[0]
            except queue.Empty:
                # Poll rather than block: a blocked get() is woken by every put(), a thread switch per step
                # that costs the stepping thread more than the writing does; a sleep lets it run instead.
                time.sleep(idle)
                idle = min(2 * idle, WRITER_POLL_S[1])
                continue
            kind = item[0]
            if kind == "close":
                # After a misuse (EpisodeLogError) the file is still consistent, so it is finished too.
                if self._error is None or isinstance(self._error, EpisodeLogError):
                    try:
                        counts = dict(item[1])
                        counts["dropped"] += writer.dropped
                        writer.close(counts)
                        self._file_complete = True
                    except BaseException as exc:  # noqa: BLE001  (reported by close())
                        self._error = self._error or exc
                return
            if kind == "sync":
                item[1].set()
                continue
            if self._error is not None:
                if kind == "step":
                    item[2].release()
                continue
            try:
                if kind == "start":
                    writer.start(item[1], item[2])
                else:
                    try:
                        writer.step(item[1], item[2].wait())
                    finally:
                        item[2].release()
            except BaseException as exc:  # noqa: BLE001  (re-raised in the caller's thread)
                self._error = exc
