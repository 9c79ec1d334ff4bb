"""The first-person camera's batched Warp renderer on the host.

``CameraRenderer`` owns one uint8 (N, H, W, 3) torch tensor, ``frames``, and every other buffer it needs;
``render()`` only launches two kernels (per-env view setup with frustum culling, then the pixels' colours)
that write straight into that tensor through a zero-copy Warp view. Its configuration, colours and pinhole
geometry (``to_network``, ``project_points``) live in gj_warp.camera_geometry, which needs no Warp, and are
re-exported here.
"""

from __future__ import annotations

from typing import get_args

import numpy as np
import torch
import warp as wp

from gj_warp.camera_geometry import (  # noqa: F401  (re-exported: the camera's public names stay importable here)
    CAMERA_AHEAD,
    BODY_TOP,
    CAMERA_HEIGHT,
    FLOOR_RGB,
    HEAD_HEIGHT,
    HUMAN_COLOURS,
    LIGHT_DIRECTION,
    SKY_RGB,
    WALL_RGB,
    CameraConfig,
    ProjectedPoints,
    describe,
    head_centres,
    project_points,
    to_network,
)
from gj_warp.config import CameraLayout, Traversal
from gj_warp.errors import ConfigError, StateError
from gj_warp.kernels import camera as kernels
from gj_warp.kernels import camera_analytic, camera_sdf
from gj_warp.warp_runtime import init_warp, resolve_device

Layout = CameraLayout
LAYOUTS: tuple[str, ...] = get_args(Layout)

_PIXEL_KERNELS = {
    ("analytic", "pixel"): camera_analytic.render_analytic_kernel,
    ("analytic", "quad"): camera_analytic.render_analytic_quad_kernel,
    ("analytic", "column"): camera_analytic.render_analytic_columns_kernel,
    ("analytic", "strip"): camera_analytic.render_analytic_strips_kernel,
    ("analytic", "row"): camera_analytic.render_analytic_rows_kernel,
    ("sphere", "pixel"): camera_sdf.render_sphere_kernel,
    ("sphere", "quad"): camera_sdf.render_sphere_quad_kernel,
    ("sphere", "row"): camera_sdf.render_sphere_rows_kernel,
}


def renders(traversal: str, layout: str) -> bool:
    """Whether CameraRenderer draws ``traversal`` in thread layout ``layout`` ('auto' picks one that does): the
    column and strip layouts are for the analytic traversal only."""
    return layout == "auto" or (traversal, layout) in _PIXEL_KERNELS


def auto_layout(traversal: str, device_type: str, n: int, h: int, w: int) -> str:
    """The thread layout 'auto' renders for (n, h, w) frames on a 'cuda' or 'cpu' device, the first of these that can:
    on CUDA a thread per pixel, whose GPU bytes the recorded camera runs were trained on (the other layouts change a
    few pixels in 100,000 there); on the CPU, where every layout gives the same bytes, the fastest this 2-core host
    measured (bench.py camera: for the analytic traversal 'strip' 2.0x to 2.2x 'row' at 64² and 96², BENCHMARKS.md
    camera-cpu at 8289ac7; 'column' 1.3x 'row' on 2026-12-22 before its kernel's changes of that day); 'row' always
    can."""
    order = ("pixel", "row") if device_type == "cuda" else ("strip", "column", "row")
    return next(layout for layout in order if _layout_refusal(layout, traversal, n, h, w) is None)


def _layout_refusal(layout: str, traversal: str, n: int, h: int, w: int) -> str | None:
    """Why CameraRenderer cannot draw ``traversal`` into (n, h, w) frames in thread layout ``layout`` (not 'auto'),
    naming the way out; None when it can. The explicit choice is refused with it, and 'auto' passes over it."""
    # The pixel, quad, strip and column layouts number pixels with 32-bit ints; beyond that, rows are the fallback.
    if layout in ("pixel", "quad", "strip", "column") and n * h * w >= 2**31:
        return (f"CameraRenderer layout {layout!r} needs num_envs * height * width < 2**31; got {n} * {h} * {w} "
                f"(use layout 'row' or fewer envs)")
    if layout in ("quad", "strip") and w % 4:
        way_out = "pixel" if layout == "quad" else "column"
        return (f"CameraRenderer layout {layout!r} needs a width that is a multiple of 4; got {w} (use layout "
                f"{way_out!r})")
    if not renders(traversal, layout):  # the traversal itself was checked by CameraConfig
        # a sphere-traced column, its cylinder crossings kept per column, ran at under half the 'pixel' rate on an
        # H200 (205 registers a thread): the march, not the set-up, is a traced pixel's cost
        return (f"CameraRenderer layout {layout!r} renders the analytic traversal only; got traversal {traversal!r} "
                f"(use layout 'pixel' or 'row')")
    return None


# The kernels hold their own copies of these (wp.constant): the host's must match.
for _name, _host, _device in (("CAMERA_HEIGHT", CAMERA_HEIGHT, kernels.CAMERA_HEIGHT),
                              ("CAMERA_AHEAD", CAMERA_AHEAD, kernels.CAMERA_AHEAD),
                              ("HEAD_HEIGHT", HEAD_HEIGHT, kernels.HEAD_Z), ("BODY_TOP", BODY_TOP, kernels.BODY_TOP)):
    assert abs(_host - float(_device)) < 1e-9, f"{_name} differs between host and kernels"


def _shaded(rgb, normal, light) -> wp.vec3:
    lit = kernels.AMBIENT + kernels.DIFFUSE * max(float(np.dot(normal, light)), 0.0)
    return wp.vec3(*(c * lit for c in rgb))


def make_params(config: CameraConfig) -> kernels.CameraParams:
    """The kernels' parameter struct for one camera configuration."""
    p = kernels.CameraParams()
    w, h = config.width, config.height
    tw, th = config.tan_half_width, config.tan_half_height
    p.width, p.height, p.pixels_per_env = w, h, w * h
    p.u_scale, p.u_first = 2.0 * tw / w, -tw + tw / w
    p.v_scale, p.v_first = -2.0 * th / h, th - th / h
    p.tan_half_width, p.tan_half_height = tw, th
    p.pixel_margin = 2.0 * max(tw / w, th / h)
    p.room_half_size = config.room_half_size
    light = np.asarray(LIGHT_DIRECTION, dtype=np.float64)
    light /= np.linalg.norm(light)
    p.light = wp.vec3(*light)
    p.sky_rgb = wp.vec3(*SKY_RGB)
    p.floor_rgb = _shaded(FLOOR_RGB, (0, 0, 1), light)
    p.wall_xpos_rgb = _shaded(WALL_RGB, (-1, 0, 0), light)  # inward normals
    p.wall_xneg_rgb = _shaded(WALL_RGB, (1, 0, 0), light)
    p.wall_ypos_rgb = _shaded(WALL_RGB, (0, -1, 0), light)
    p.wall_yneg_rgb = _shaded(WALL_RGB, (0, 1, 0), light)
    p.hit_cone = config.hit_fraction * 2.0 * th / h
    p.max_steps = config.max_steps
    p.relaxation = config.relaxation
    return p


class CameraRenderer:
    """Batched first-person renderer writing uint8 (N, H, W, 3) frames into one preallocated tensor."""

    def __init__(self, num_envs: int, num_humans: int, width: int = 96, height: int = 96, fov_deg: float = 26.5,
                 traversal: Traversal = "analytic", room_half_size: float = 24.5, device: str | torch.device = "cpu",
                 max_steps: int = 256, hit_fraction: float = 0.05, relaxation: float = 1.6,
                 layout: Layout = "auto"):
        for name, value, high in (("num_envs", num_envs, 1 << 24), ("num_humans", num_humans, len(HUMAN_COLOURS))):
            if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= high:
                raise ConfigError(f"CameraRenderer {name} must be an integer in [1, {high}]; got {value!r}")
        self.config = CameraConfig(width=width, height=height, fov_deg=fov_deg, traversal=traversal,
                                   room_half_size=room_half_size, max_steps=max_steps, hit_fraction=hit_fraction,
                                   relaxation=relaxation)
        if layout not in LAYOUTS:
            names = ", ".join(repr(name) for name in LAYOUTS[:-1])
            raise ConfigError(f"CameraRenderer layout must be {names} or {LAYOUTS[-1]!r}; got {layout!r}")
        n, k, h, w = num_envs, num_humans, height, width
        if layout != "auto" and (why := _layout_refusal(layout, traversal, n, h, w)):
            raise ConfigError(why)
        init_warp()
        self.device = resolve_device(device)
        self.num_envs, self.num_humans = num_envs, num_humans
        self._wp_device = wp.device_from_torch(self.device)
        self._stream = (wp.stream_from_torch(torch.cuda.current_stream(self.device))
                        if self.device.type == "cuda" else None)

        self.frames = torch.zeros((n, h, w, 3), dtype=torch.uint8, device=self.device)
        """The rendered frames, uint8 (N, H, W, 3): the same tensor after every render()."""
        self.frames_wp = wp.from_torch(self.frames)
        self._mask = torch.zeros(n, dtype=torch.uint8, device=self.device)
        self._mask_wp = wp.from_torch(self._mask)
        self._views = kernels.ViewLists()
        self._views.camera = wp.zeros(n, dtype=wp.vec4, device=self._wp_device)
        self._views.count = wp.zeros(n, dtype=wp.int32, device=self._wp_device)
        self._views.box = wp.zeros((n, k), dtype=wp.vec4, device=self._wp_device)
        self._views.human = wp.zeros((n, k), dtype=wp.vec4, device=self._wp_device)
        self._views.index = wp.zeros((n, k), dtype=wp.int32, device=self._wp_device)
        self._palette = wp.array(np.asarray(HUMAN_COLOURS, dtype=np.float32), dtype=wp.vec3, device=self._wp_device)
        self._params = make_params(self.config)
        self.layout = auto_layout(traversal, self.device.type, n, h, w) if layout == "auto" else layout
        self._pixel_kernel = _PIXEL_KERNELS[(traversal, self.layout)]
        self._pixel_dim = {"pixel": n * h * w, "quad": n * h * w // 4, "column": n * w, "strip": n * w // 4,
                           "row": (n, h)}[self.layout]
        # The same memory three ways: the quad and strip layouts write 32-bit words, the pixel and column layouts 3-byte
        # pixels, each pixel's bytes at one address (its 4-D index costs the pixel kernel three 64-bit multiplies), and
        # the row layout indexes the 4-D frames, which a thread walking along a row steps through as fast (this CPU).
        if self.layout in ("quad", "strip"):
            self._pixel_out = wp.from_torch(self.frames.view(-1).view(torch.int32), dtype=wp.uint32)
        elif self.layout == "row":
            self._pixel_out = self.frames_wp
        else:
            self._pixel_out = wp.from_torch(self.frames.view(-1, 3), dtype=wp.vec3ub)

    @classmethod
    def for_env(cls, env, traversal: Traversal | None = None) -> CameraRenderer:
        """A renderer sized and configured for a GroupJoinEnv (its camera_* config fields, camera_layout included)."""
        c = CameraConfig.from_env_config(env.config)
        return cls(env.num_envs, env.num_humans, width=c.width, height=c.height, fov_deg=c.fov_deg,
                   traversal=traversal or c.traversal, room_half_size=c.room_half_size, device=env.device,
                   layout=getattr(env.config, "camera_layout", "auto"))

    @property
    def width(self) -> int:
        return self.config.width

    @property
    def height(self) -> int:
        return self.config.height

    @property
    def stream(self) -> wp.Stream | None:
        """The Warp stream render() launches on: torch's current CUDA stream at construction, None on the CPU. Set it
        to launch elsewhere, e.g. on the stream a CUDA graph captures from (GroupJoinEnv.launching_on does)."""
        return self._stream

    @stream.setter
    def stream(self, stream: wp.Stream | None) -> None:
        self._stream = checked_stream("CameraRenderer", stream, self._wp_device)

    def render(self, robot_pos, robot_forward, human_pos, human_heading, mask: torch.Tensor | None = None):
        """Render every env (or those whose ``mask`` entry is nonzero) into ``frames`` and return it.

        robot_pos, robot_forward: (N,) wp.vec2 arrays or (N, 2) float32 tensors; human_pos: (N, K) wp.vec2
        or (N, K, 2); human_heading: (N, K) float32 radians, the face pointing along (cos h, sin h).
        Frames of envs left out by the mask keep their previous content.
        """
        n, k = self.num_envs, self.num_humans
        inputs = (
            self._warp_input(robot_pos, "robot_pos", wp.vec2, (n,)),
            self._warp_input(robot_forward, "robot_forward", wp.vec2, (n,)),
            self._warp_input(human_pos, "human_pos", wp.vec2, (n, k)),
            self._warp_input(human_heading, "human_heading", wp.float32, (n, k)),
        )
        use_mask = 0
        if mask is not None:
            if not isinstance(mask, torch.Tensor) or tuple(mask.shape) != (n,) or mask.device != self.device:
                raise StateError(f"mask must be a torch tensor of shape ({n},) on {self.device}; got "
                                 f"{describe(mask)}")
            self._mask.copy_(mask)
            use_mask = 1
        wp.launch(kernels.view_setup_kernel, dim=n,
                  inputs=[self._params, *inputs, self._mask_wp, use_mask, self._views],
                  device=self._wp_device, stream=self._stream)
        wp.launch(self._pixel_kernel, dim=self._pixel_dim,
                  inputs=[self._params, self._palette, self._views, self._pixel_out],
                  device=self._wp_device, stream=self._stream)
        return self.frames

    def visible_humans(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The last render's culled lists, zero copy: (N,) int32 counts of the humans each env's view kept, and
        (N, K) int32 indices whose first count entries name them (the rest are stale)."""
        return wp.to_torch(self._views.count), wp.to_torch(self._views.index)

    def env_mask(self, env_ids) -> torch.Tensor:
        """A (N,) bool mask of the envs in ``env_ids`` (ints, a list or a tensor), checked against N."""
        ids = torch.as_tensor(env_ids, dtype=torch.long).reshape(-1)
        if ids.numel() and (int(ids.min()) < 0 or int(ids.max()) >= self.num_envs):
            raise StateError(f"env_ids must lie in [0, {self.num_envs}); got {ids.tolist()}")
        mask = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
        mask[ids.to(self.device)] = True
        return mask

    def _warp_input(self, x, name: str, dtype, shape: tuple[int, ...]):
        if isinstance(x, wp.array):
            if x.dtype != dtype or tuple(x.shape) != shape or x.device != self._wp_device:
                raise StateError(f"{name} must be a wp.array of {dtype.__name__} with shape {shape} on "
                                 f"{self._wp_device}; got {x.dtype.__name__} {tuple(x.shape)} on {x.device}")
            return x
        tensor_shape = shape + ((2,) if dtype is wp.vec2 else ())
        if (not isinstance(x, torch.Tensor) or x.dtype != torch.float32 or tuple(x.shape) != tensor_shape
                or x.device != self.device or not x.is_contiguous()):
            raise StateError(f"{name} must be a contiguous float32 tensor of shape {tensor_shape} on {self.device}; "
                             f"got {describe(x)}")
        return wp.from_torch(x, dtype=dtype)


def checked_stream(owner: str, stream, device: wp.Device) -> wp.Stream | None:
    """``stream`` if ``owner`` on Warp device ``device`` can launch on it (a wp.Stream of that CUDA device, or None for
    the device's current Warp stream; None on the CPU), else a ConfigError."""
    if stream is None or (isinstance(stream, wp.Stream) and device.is_cuda and stream.device == device):
        return stream
    allowed = f"a wp.Stream of {device} or None" if device.is_cuda else "None on the CPU"
    got = f"a wp.Stream of {stream.device}" if isinstance(stream, wp.Stream) else type(stream).__name__
    raise ConfigError(f"{owner}.stream must be {allowed}; got {got}")


def set_cuda_fast_math(enabled: bool) -> None:
    """Compile the camera kernels for CUDA with fast math (approximate division, square root and transcendentals,
    denormals flushed to zero) or, the default, without.

    Process-wide, like TF32 for the trainer: Warp rebuilds the three camera modules at their next launch. The CPU
    build ignores it, so CPU frames are the same bytes either way. On an H200 (2026-12-21) it rendered the
    analytic column layout 1.21x and sphere tracing 1.45x as fast, and changed 2 to 3 pixels in 100,000 (analytic)
    and 3 in 1,000,000 (sphere) of 16,384 frames, which is why it is not the default: the GPU camera runs of
    RESULTS.md were trained on the default bytes.
    """
    if not isinstance(enabled, bool):
        raise ConfigError(f"set_cuda_fast_math takes True or False; got {enabled!r}")
    for module in (kernels, camera_analytic, camera_sdf):
        wp.set_module_options({"fast_math": enabled}, module=module)


