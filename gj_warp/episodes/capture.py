"""Getting the logged envs' data off the device: one gather, one device→host copy per step.

Every quantity the log needs for a step (the true post-step state, the auto-reset state, the action, the
reward and its terms, the flags, the counters, the frame) is packed on the device into one row per logged
env, so the host receives the step with a single copy. On CUDA the copy goes into a pinned buffer from a
small pool, without blocking the caller (non_blocking + an event the writer thread waits on); on the CPU
the gathered tensor is already a fresh copy the writer can read.

Integer counters travel bit-cast inside the float32 row (``int32.view(float32)``), so they stay exact.
"""

from __future__ import annotations

import queue
from dataclasses import dataclass

import numpy as np
import torch

from gj_warp.episodes.schema import STATE_FIELDS, state_shapes

INT_FIELDS = ("episode", "step", "episode_length")


class RowLayout:
    """Where each quantity sits in a logged env's packed row of float32 words (then the frame's bytes)."""

    def __init__(self, num_humans: int, term_names: tuple[str, ...], frame_shape: tuple[int, int, int] | None):
        self.num_humans = num_humans
        self.term_names = term_names
        self.frame_shape = frame_shape
        self.shapes = state_shapes(num_humans)
        widths: list[tuple[str, int]] = []
        widths += [(f"final.{name}", int(np.prod(self.shapes[name]))) for name in STATE_FIELDS]
        widths += [(f"state.{name}", int(np.prod(self.shapes[name]))) for name in STATE_FIELDS]
        widths += [("action", 2), ("reward", 1)]
        widths += [(f"term.{name}", 1) for name in term_names]
        widths += [("terminated", 1), ("truncated", 1), ("episode_return", 1), ("episode_success", 1)]
        widths += [(name, 1) for name in INT_FIELDS]
        self.slices: dict[str, slice] = {}
        start = 0
        for name, width in widths:
            self.slices[name] = slice(start, start + width)
            start += width
        self.num_words = start
        self.frame_bytes = int(np.prod(frame_shape)) if frame_shape is not None else 0
        self.row_bytes = 4 * self.num_words + self.frame_bytes

    def unpack(self, rows: np.ndarray) -> "StepRows":
        """Split host rows (K, row_bytes) uint8 into named numpy views (no copies)."""
        words = rows[:, : 4 * self.num_words].view(np.float32)
        ints = words.view(np.int32)
        frames = None
        if self.frame_bytes:
            frames = rows[:, 4 * self.num_words:].reshape((rows.shape[0], *self.frame_shape))
        return StepRows(self, words, ints, frames)


@dataclass
class StepRows:
    """Named access to the unpacked rows of one step (row j = the j-th logged env)."""

    layout: RowLayout
    words: np.ndarray
    ints: np.ndarray
    frames: np.ndarray | None

    def state(self, which: str, j: int) -> dict[str, np.ndarray]:
        """The 'final' (true post-step) or 'state' (after auto-reset) state of logged env j, copied."""
        shapes = self.layout.shapes
        return {name: self.words[j, self.layout.slices[f"{which}.{name}"]].reshape(shapes[name]).copy()
                for name in STATE_FIELDS}

    def value(self, name: str, j: int):
        sl = self.layout.slices[name]
        return self.ints[j, sl.start] if name in INT_FIELDS else self.words[j, sl]


def _words(t: torch.Tensor, n: int) -> torch.Tensor:
    """(N, ...) tensor → (N, w) float32 words (ints bit-cast, bools as 0/1)."""
    t = t.reshape(n, -1)
    if t.dtype == torch.float32:
        return t
    if t.dtype == torch.int32:
        return t.contiguous().view(torch.float32)
    return t.to(torch.float32)


class StepCapture:
    """Packs the logged envs' step on the device and brings it to the host with one copy."""

    def __init__(self, env, env_ids: list[int], layout: RowLayout, frames: bool, pool_size: int):
        self.env = env
        self.device = env.device
        self.num_envs = env.num_envs
        self.layout = layout
        self.frames = frames
        self.ids = torch.as_tensor(env_ids, dtype=torch.long, device=self.device)
        self.env_ids = list(env_ids)
        self._pool: queue.Queue | None = None
        self._pool_size = pool_size

    # ---- per step -------------------------------------------------------------------------------
    def gather(self, actions, reward, terminated, truncated, info) -> torch.Tensor:
        """The (K, row_bytes) uint8 rows of this step, on the device (new memory: the env may overwrite its own)."""
        n, state, final = self.num_envs, self.env.state, info["final_state"]
        terms = info["reward_terms"]
        parts = [_words(final[name], n) for name in STATE_FIELDS]
        parts += [_words(state[name], n) for name in STATE_FIELDS]
        parts += [_words(actions, n), _words(reward, n)]
        parts += [_words(terms[name], n) for name in self.layout.term_names]
        parts += [_words(terminated, n), _words(truncated, n)]
        parts += [_words(info["episode_return"], n), _words(info["episode_success"], n)]
        parts += [_words(state["episode"], n), _words(state["step"], n), _words(info["episode_length"], n)]
        rows = torch.cat(parts, dim=1).index_select(0, self.ids)
        return self._with_frames(rows)

    def _with_frames(self, rows: torch.Tensor) -> torch.Tensor:
        rows = rows.view(torch.uint8)
        if not self.frames:
            return rows
        images = self.env.render_camera(self.env_ids).reshape(len(self.env_ids), -1)
        return torch.cat([rows, images.to(torch.uint8)], dim=1)

    def to_host(self, rows: torch.Tensor, block: bool):
        """Start the one device→host copy; returns a HostRows, or None when no buffer is free and not block."""
        if self.device.type != "cuda":
            return HostRows(rows, None, None)
        if self._pool is None:
            self._pool = queue.Queue()
            for _ in range(self._pool_size):
                self._pool.put(torch.empty(rows.shape, dtype=torch.uint8, pin_memory=True))
        try:
            host = self._pool.get(block=block)
        except queue.Empty:
            return None
        host.copy_(rows, non_blocking=True)
        event = torch.cuda.Event()
        event.record(torch.cuda.current_stream(self.device))
        return HostRows(host, event, self._pool)

    # ---- at start() -----------------------------------------------------------------------------
    def snapshot(self) -> dict:
        """The logged envs' current state and counters on the host (one synchronous copy; start() is rare)."""
        state, n = self.env.state, self.num_envs
        parts = [_words(state[name], n) for name in STATE_FIELDS]
        parts += [_words(state["episode_return"], n)]
        parts += [_words(state[name], n) for name in ("episode", "step", "seed")]
        words = torch.cat(parts, dim=1).index_select(0, self.ids).cpu().numpy()
        ints = words.view(np.int32)
        shapes, states, offset = self.layout.shapes, [], 0
        for j in range(len(self.env_ids)):
            offset, one = 0, {}
            for name in STATE_FIELDS:
                width = int(np.prod(shapes[name]))
                one[name] = words[j, offset:offset + width].reshape(shapes[name]).copy()
                offset += width
            states.append(one)
        snap = {
            "states": states,
            "episode_return": words[:, offset].copy(),
            "episode": ints[:, offset + 1].copy(),
            "step": ints[:, offset + 2].copy(),
            "seed": ints[:, offset + 3].copy(),
            "frames": None,
        }
        if self.frames:
            snap["frames"] = self.env.render_camera(self.env_ids).cpu().numpy()
        return snap


class HostRows:
    """A step's rows on the way to the host: wait() returns them as numpy, release() recycles the buffer."""

    def __init__(self, tensor: torch.Tensor, event, pool):
        self.tensor, self.event, self.pool = tensor, event, pool

    def wait(self) -> np.ndarray:
        if self.event is not None:
            self.event.synchronize()
        return self.tensor.numpy()

    def release(self) -> None:
        if self.pool is not None:
            self.pool.put(self.tensor)
            self.pool = None
