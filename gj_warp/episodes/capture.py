"""Getting the logged envs' data off the device: one gather, one device→host copy per step.

Everything the log needs from a step (the true post-step state, the auto-reset state, the action, the
reward and its terms, the flags, the counters, the frames) is packed on the device into one byte row per
logged env by a single ``torch.cat`` of uint8 views, so the host receives the step with one copy and no
dtype conversion kernels. The views of the env's own (preallocated) buffers are made once and reused
while the env hands back the same tensors, so the per-step host work is a few calls, not dozens.

On CUDA the copy goes into a pinned buffer from a small pool without blocking the caller (non_blocking
and an event the writer thread waits on); on the CPU the views are NumPy views of the env's tensors and
their concatenation is already the one fresh copy.
On the host each row is read back as Python lists, one per type group (see RowLayout).
"""

from __future__ import annotations

import queue

import numpy as np
import torch

from gj_warp.episodes.schema import STATE_FIELDS, state_shapes
from gj_warp.errors import EpisodeLogError

POOL_POLL_S = 0.5
_GROUPS = ((torch.float32, np.float32), (torch.int32, np.int32), (torch.bool, np.uint8))
"""Fields are laid out by type, float32 words first, then int32, then bools (a byte each), then the frame,
so that the host reads each group with one view and one tolist()."""


class RowLayout:
    """The fields of a logged env's step row: name, source, dtype and shape, in byte order."""

    def __init__(self, num_humans: int, term_names: tuple[str, ...], frame_shape: tuple[int, int, int] | None):
        self.num_humans = num_humans
        self.term_names = term_names
        self.frame_shape = frame_shape
        self.shapes = state_shapes(num_humans)
        f32, i32, flag = torch.float32, torch.int32, torch.bool
        fields = [(f"final.{n}", ("final_state", n), f32, self.shapes[n]) for n in STATE_FIELDS]
        fields += [(f"state.{n}", ("state", n), f32, self.shapes[n]) for n in STATE_FIELDS]
        fields += [("action", ("actions",), f32, (2,)), ("reward", ("reward",), f32, ())]
        fields += [(f"term.{n}", ("reward_terms", n), f32, ()) for n in term_names]
        fields += [("episode_return", ("info", "episode_return"), f32, ()),
                   ("episode", ("state", "episode"), i32, ()), ("step", ("state", "step"), i32, ()),
                   ("episode_length", ("info", "episode_length"), i32, ()),
                   ("terminated", ("terminated",), flag, ()), ("truncated", ("truncated",), flag, ()),
                   ("episode_success", ("info", "episode_success"), flag, ())]
        self.fields = fields
        # Per type group: (byte offset, element count); per field: (group index, first element, end element).
        self.groups, self.where = [], {}
        offset = 0
        for g, (torch_type, numpy_type) in enumerate(_GROUPS):
            count = 0
            for name, _, dtype, shape in fields:
                if dtype == torch_type:
                    width = int(np.prod(shape))
                    self.where[name] = (g, count, count + width)
                    count += width
            self.groups.append((offset, count, numpy_type))
            offset += count * np.dtype(numpy_type).itemsize
        if [self.where[name][0] for name, *_ in fields] != sorted(self.where[name][0] for name, *_ in fields):
            raise AssertionError("RowLayout fields must be listed grouped by dtype, in the order of _GROUPS")
        self.frame_offset = offset
        # Two frames when frames are logged: the state after the step (after auto-reset), then the true
        # terminal state (rendered only for envs whose episode ended at the step; stale bytes elsewhere).
        self.state_slices = {which: [(name, self.where[f"{which}.{name}"][1:]) for name in STATE_FIELDS]
                             for which in ("final", "state")}
        self.term_positions = [(name, self.where[f"term.{name}"][1]) for name in term_names]
        self.row_bytes = offset + (2 * int(np.prod(frame_shape)) if frame_shape is not None else 0)

    def unpack(self, rows: np.ndarray) -> tuple[list[list], np.ndarray | None]:
        """Host rows (K, row_bytes) uint8 → per type group a list of K Python lists, and the (K, 2, H, W, 3)
        frames: [:, 0] of the state after the step, [:, 1] of the terminal state (valid where the episode ended)."""
        groups = [rows[:, start:start + count * np.dtype(t).itemsize].view(t).tolist()
                  for start, count, t in self.groups]
        frames = None
        if self.frame_shape is not None:
            frames = rows[:, self.frame_offset:].reshape((rows.shape[0], 2, *self.frame_shape))
        return groups, frames

    def sources(self, actions, reward, terminated, truncated, info, state) -> list[torch.Tensor]:
        """The tensors of one step, in field order."""
        groups = {"actions": actions, "reward": reward, "terminated": terminated, "truncated": truncated}
        out = []
        for _, source, _, _ in self.fields:
            if source[0] in groups:
                out.append(groups[source[0]])
            elif source[0] == "final_state":
                out.append(info["final_state"][source[1]])
            elif source[0] == "reward_terms":
                out.append(info["reward_terms"][source[1]])
            elif source[0] == "info":
                out.append(info[source[1]])
            else:
                out.append(state[source[1]])
        return out


class StepCapture:
    """Packs the logged envs' step on the device and brings it to the host with one copy."""

    def __init__(self, env, env_ids: list[int], layout: RowLayout, frames: bool, pool_size: int):
        self.env = env
        self.device = env.device
        self.layout = layout
        self.frames = frames
        self.env_ids = list(env_ids)
        self.ids = torch.as_tensor(env_ids, dtype=torch.long, device=self.device)
        contiguous = self.env_ids == list(range(self.env_ids[0], self.env_ids[0] + len(self.env_ids)))
        self._rows = slice(self.env_ids[0], self.env_ids[-1] + 1) if contiguous else None
        self._cached: list = [None] * len(layout.fields)  # (source tensor, its rows as uint8) per field
        self._pool: queue.Queue | None = None
        self._pool_size = pool_size
        self._on_cpu = self.device.type == "cpu"
        self._terminal_renderer = None  # K envs' worth: the env's own renderer may hold camera observations
        self.writer_alive = lambda: True  # the recorder points this at its writer thread

    def _byte_rows(self, t: torch.Tensor, dtype: torch.dtype, name: str) -> torch.Tensor:
        """The logged envs' rows of ``t`` as a (K, bytes) uint8 tensor: a view when env_ids are contiguous."""
        if not isinstance(t, torch.Tensor) or t.dtype != dtype or t.device != self.device:
            got = f"{t.dtype} on {t.device}" if isinstance(t, torch.Tensor) else type(t).__name__
            raise EpisodeLogError(f"record_step() expects {name} as a {dtype} tensor on {self.device}; got {got}")
        t = t.detach()
        t = t[self._rows] if self._rows is not None else t.index_select(0, self.ids)
        rows = t.reshape(len(self.env_ids), -1).contiguous().view(torch.uint8)
        return rows.numpy() if self._on_cpu else rows  # NumPy concatenates small CPU arrays ~10x faster

    def _views(self, sources) -> list[torch.Tensor]:
        parts = []
        for i, (t, (name, _, dtype, _)) in enumerate(zip(sources, self.layout.fields)):
            cached = self._cached[i]
            if cached is None or cached[0] is not t:
                cached = (t, self._byte_rows(t, dtype, name))
                if self._rows is not None and t.is_contiguous():  # a view of the buffer: valid next step too
                    self._cached[i] = cached
            parts.append(cached[1])
        return parts

    # ---- per step -------------------------------------------------------------------------------
    def gather(self, actions, reward, terminated, truncated, info):
        """The (K, row_bytes) uint8 rows of this step in new memory: a device tensor (a NumPy array on the CPU)."""
        parts = self._views(self.layout.sources(actions, reward, terminated, truncated, info, self.env.state))
        if self.frames:
            images = self.env.render_camera(self.env_ids).reshape(len(self.env_ids), -1).to(torch.uint8)
            terminal = self._render_terminal(terminated, truncated, info).reshape(len(self.env_ids), -1)
            parts += [images.numpy(), terminal.numpy()] if self._on_cpu else [images, terminal]
        rows = np.concatenate(parts, axis=1) if self._on_cpu else torch.cat(parts, dim=1)
        if rows.shape[1] != self.layout.row_bytes:
            raise EpisodeLogError(f"record_step() got tensors of unexpected shapes ({rows.shape[1]} bytes per env, "
                                  f"expected {self.layout.row_bytes}): pass exactly what env.step() took and returned")
        return rows

    def _render_terminal(self, terminated, truncated, info) -> torch.Tensor:
        """(K, H, W, 3) frames of info["final_state"] for the logged envs whose episode ended at this step.

        render_camera() shows the state after auto-reset, so the terminal state is rendered here, into a
        renderer of its own, masked on the device by the done flags (no host sync in the step).
        """
        if self._terminal_renderer is None:
            from gj_warp.camera import CameraConfig, CameraRenderer

            c = CameraConfig.from_env_config(self.env.config)
            self._terminal_renderer = CameraRenderer(
                len(self.env_ids), self.env.num_humans, width=c.width, height=c.height, fov_deg=c.fov_deg,
                traversal=c.traversal, room_half_size=c.room_half_size, device=self.device,
                layout=getattr(self.env.config, "camera_layout", "auto"))  # the env's frames, byte for byte
        final = info["final_state"]
        # Rows of contiguous env_ids are contiguous views (no copy); others are gathered.
        take = ((lambda t: t.detach()[self._rows]) if self._rows is not None
                else (lambda t: t.detach().index_select(0, self.ids)))
        robot_pos = take(final["robot_pos"])
        # The forward vector is C − robot: the view kernel normalizes it, as update_derived does (and takes
        # (1, 0) where the robot sits on C), so this is f = unit(C − robot) without more kernels here.
        to_center = take(final["center"]) - robot_pos
        done = (take(terminated) | take(truncated)).to(torch.uint8)
        return self._terminal_renderer.render(robot_pos, to_center, take(final["human_pos"]),
                                              take(final["human_heading"]), mask=done)

    def to_host(self, rows: torch.Tensor, block: bool):
        """Start the one device→host copy; returns a HostRows, or None when no buffer is free and not block."""
        if self.device.type != "cuda":
            return HostRows(rows, None, None)
        if self._pool is None:
            self._pool = queue.Queue()
            for _ in range(self._pool_size):
                self._pool.put(torch.empty(rows.shape, dtype=torch.uint8, pin_memory=True))
        host = None
        while host is None:
            try:
                host = self._pool.get(timeout=POOL_POLL_S) if block else self._pool.get_nowait()
            except queue.Empty:
                if not block:
                    return None
                if not self.writer_alive():
                    raise EpisodeLogError("the episode writer thread has stopped; no host buffer will come free")
        host.copy_(rows, non_blocking=True)
        event = torch.cuda.Event()
        event.record(torch.cuda.current_stream(self.device))
        return HostRows(host, event, self._pool)

    # ---- at start() -----------------------------------------------------------------------------
    def snapshot(self) -> dict:
        """The logged envs' current state and counters on the host (a synchronous copy: start() is rare)."""
        state = self.env.state
        ids = self.ids
        take = lambda name: state[name].detach().index_select(0, ids).cpu().numpy().copy()
        snap = {
            "states": [{name: take(name)[j].reshape(self.layout.shapes[name]) for name in STATE_FIELDS}
                       for j in range(len(self.env_ids))],
            "episode_return": take("episode_return"),
            "episode": take("episode"),
            "step": take("step"),
            "seed": take("seed"),
            "frames": None,
        }
        if self.frames:
            snap["frames"] = self.env.render_camera(self.env_ids).cpu().numpy().copy()
        return snap


class HostRows:
    """A step's rows on the way to the host: wait() returns them as numpy, release() recycles the buffer."""

    def __init__(self, tensor: torch.Tensor, event, pool):
        self.tensor, self.event, self.pool = tensor, event, pool

    def wait(self) -> np.ndarray:
        if self.event is not None:
            self.event.synchronize()
        return self.tensor if isinstance(self.tensor, np.ndarray) else self.tensor.numpy()

    def release(self) -> None:
        if self.pool is not None:
            self.pool.put(self.tensor)
            self.pool = None
