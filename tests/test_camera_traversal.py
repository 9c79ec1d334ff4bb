"""Sphere tracing of the scene's SDF against the analytic traversal of the same scene."""

import re

import numpy as np
import pytest
import torch

from gj_warp.camera import CameraRenderer
from gj_warp.errors import ConfigError
from conftest import needs_warp_cpu
from test_camera import crowded_scenes, labels, tensors


def test_traversals_agree_on_99_percent_of_pixels():
    """Over random scenes, sphere tracing and the analytic traversal give the same colour (within 8/255)."""
    scene = tensors(*crowded_scenes(32, 4, seed=11))
    analytic = CameraRenderer(32, 4, width=64, height=64).render(*scene).numpy().astype(int)
    sphere = CameraRenderer(32, 4, width=64, height=64, traversal="sphere").render(*scene).numpy().astype(int)
    agree = np.abs(analytic - sphere).max(-1) <= 8
    assert agree.mean() >= 0.99
    # The scenes really reach the hard cases: lots of human pixels, close-ups, several humans per view.
    lab = labels(analytic, 4)
    assert (lab >= 0).mean() > 0.1
    assert max((lab[n] >= 0).mean() for n in range(8)) > 0.4
    assert sum(len(set(lab[n].ravel()) - {-1}) >= 2 for n in range(32)) >= 8


def test_sphere_traversal_is_deterministic_and_masked():
    """Sphere tracing repeats its bytes exactly and, with a mask, rewrites only the masked envs."""
    scene = tensors(*crowded_scenes(4, 2, seed=12))
    r = CameraRenderer(4, 2, width=24, height=24, traversal="sphere")
    first = r.render(*scene).clone()
    assert torch.equal(r.render(*scene), first)
    r.frames.zero_()
    r.render(*scene, mask=torch.tensor([True, False, False, True]))
    assert torch.equal(r.frames[[0, 3]], first[[0, 3]]) and (r.frames[[1, 2]] == 0).all()


def test_pixel_quad_column_strip_and_row_layouts_render_the_same_bytes():
    """The per-pixel, per-4-pixel, (analytic) per-column and per-4-column and per-row thread layouts give identical CPU
    frames, masked too."""
    scene = tensors(*crowded_scenes(8, 3, seed=13))
    mask = torch.tensor([True, False] * 4)
    for traversal in ("analytic", "sphere"):
        rows = CameraRenderer(8, 3, width=40, height=24, traversal=traversal, layout="row").render(*scene)
        assert (rows != rows[0, 0, 0]).any()
        for layout in ("pixel", "quad", "column", "strip") if traversal == "analytic" else ("pixel", "quad"):
            other = CameraRenderer(8, 3, width=40, height=24, traversal=traversal, layout=layout)
            assert torch.equal(other.render(*scene), rows), layout
            other.frames.zero_()
            other.render(*scene, mask=mask)
            assert torch.equal(other.frames[mask], rows[mask]) and (other.frames[~mask] == 0).all(), layout


def test_column_and_strip_layouts_find_each_columns_sky_wall_and_floor_rows_exactly():
    """With no human in view the column layouts' per-column search for where the wall and the floor begin gives the
    per-pixel kernel's bytes, for cameras far from and close to walls and corners (the rows it lands on vary)."""
    rng = np.random.default_rng(15)
    n = 48
    robot = np.concatenate([rng.uniform(-24.0, 24.0, (n // 2, 2)),  # anywhere, some close to a wall
                            np.array([24.0, -24.0]) * rng.choice([-1.0, 1.0], (n // 2, 2)) * rng.uniform(0.6, 0.99, (n // 2, 1))])
    angle = rng.uniform(-np.pi, np.pi, n)
    forward = np.stack([np.cos(angle), np.sin(angle)], -1)
    human = robot[:, None] - 3.0 * forward[:, None]  # behind the camera: culled, so every pixel is background
    scene = tensors(robot, forward, human, np.zeros((n, 1)))
    for height in (37, 64):
        pixel = CameraRenderer(n, 1, width=24, height=height, layout="pixel").render(*scene).numpy()
        changes = np.nonzero((pixel[:, 1:] != pixel[:, :-1]).any(-1))[1] + 1  # rows where a column's background changes
        assert len(set(changes.tolist())) >= height // 3, height
        for layout in ("column", "strip"):
            other = CameraRenderer(n, 1, width=24, height=height, layout=layout).render(*scene).numpy()
            assert np.array_equal(other, pixel), (layout, height)


def test_auto_layout_on_the_cpu_is_the_fastest_that_renders_the_frames():
    """On the CPU 'auto' is a thread per 4 columns for the analytic traversal at widths in fours, a thread per column
    at other widths and a thread per row for sphere tracing, which the column layouts do not render."""
    assert CameraRenderer(2, 2, width=24, height=16).layout == "strip"
    assert CameraRenderer(2, 2, width=30, height=16).layout == "column"
    assert CameraRenderer(2, 2, width=24, height=16, traversal="sphere").layout == "row"


def test_quad_and_strip_layouts_need_a_width_in_fours():
    """The quad and strip layouts refuse a width that is not a multiple of 4, naming the width and the way out."""
    with pytest.raises(ConfigError, match=re.escape("CameraRenderer layout 'quad' needs a width that is a multiple "
                                                    "of 4; got 30 (use layout 'pixel')")):
        CameraRenderer(2, 2, width=30, height=24, layout="quad")
    with pytest.raises(ConfigError, match=re.escape("CameraRenderer layout 'strip' needs a width that is a multiple "
                                                    "of 4; got 30 (use layout 'column')")):
        CameraRenderer(2, 2, width=30, height=24, layout="strip")


def test_layouts_refuse_what_they_cannot_render():
    """A layout refuses frames beyond its 32-bit numbering, an unknown name and (column, strip) sphere tracing, naming
    the way out."""
    with pytest.raises(ConfigError, match=re.escape("CameraRenderer layout 'column' needs num_envs * height * width < "
                                                    "2**31; got 300000 * 96 * 96 (use layout 'row' or fewer envs)")):
        CameraRenderer(300000, 2, width=96, height=96, layout="column")
    with pytest.raises(ConfigError, match=re.escape("CameraRenderer layout 'strip' needs num_envs * height * width < "
                                                    "2**31; got 300000 * 96 * 96 (use layout 'row' or fewer envs)")):
        CameraRenderer(300000, 2, width=96, height=96, layout="strip")
    with pytest.raises(ConfigError, match=re.escape("CameraRenderer layout must be 'auto', 'pixel', 'quad', 'column', "
                                                    "'strip' or 'row'; got 'tile'")):
        CameraRenderer(2, 2, layout="tile")
    with pytest.raises(ConfigError, match=re.escape("CameraRenderer layout 'column' renders the analytic traversal "
                                                    "only; got traversal 'sphere' (use layout 'pixel' or 'row')")):
        CameraRenderer(2, 2, traversal="sphere", layout="column")
    with pytest.raises(ConfigError, match=re.escape("CameraRenderer layout 'strip' renders the analytic traversal "
                                                    "only; got traversal 'sphere' (use layout 'pixel' or 'row')")):
        CameraRenderer(2, 2, traversal="sphere", layout="strip")


def test_sphere_traversal_takes_the_closed_form_background_outside_the_humans():
    """Rays that meet no human's bounding cylinder get the analytic background's exact bytes (no march)."""
    scene = tensors(*crowded_scenes(16, 3, seed=14))
    analytic = CameraRenderer(16, 3, width=48, height=32).render(*scene)
    sphere = CameraRenderer(16, 3, width=48, height=32, traversal="sphere").render(*scene)
    background = torch.from_numpy(labels(analytic.numpy(), 3) < 0)
    # Shrink the human silhouettes' complement by a pixel each way: edges may differ by a fraction of a pixel.
    far = background.clone()
    for axis in (1, 2):
        for shift in (1, -1):
            far &= torch.roll(background, shift, dims=axis)
    assert far.float().mean() > 0.5
    assert torch.equal(sphere[far], analytic[far])


@needs_warp_cpu  # selected by "-k cuda", yet it renders on the CPU
def test_cuda_fast_math_is_a_switch_the_cpu_build_ignores():
    """set_cuda_fast_math sets the three camera modules' option and back; CPU frames are the same bytes with it on."""
    import warp as wp

    from gj_warp.camera import set_cuda_fast_math
    from gj_warp.kernels import camera as camera_kernels
    from gj_warp.kernels import camera_analytic, camera_sdf

    scene = tensors(*crowded_scenes(4, 2, seed=21))
    renderer = CameraRenderer(4, 2, width=20, height=16, traversal="sphere")
    plain = renderer.render(*scene).clone()
    try:
        set_cuda_fast_math(True)
        assert all(wp.get_module_options(m)["fast_math"] for m in (camera_kernels, camera_analytic, camera_sdf))
        assert torch.equal(renderer.render(*scene), plain)
    finally:
        set_cuda_fast_math(False)
    assert not any(wp.get_module_options(m)["fast_math"] for m in (camera_kernels, camera_analytic, camera_sdf))
    with pytest.raises(ConfigError, match=re.escape("set_cuda_fast_math takes True or False; got 'yes'")):
        set_cuda_fast_math("yes")


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_layouts_and_fast_math_agree_with_the_pixel_kernel():
    """On CUDA the column, strip and quad layouts, and fast math, change at most 1 pixel in 1,000 of the pixel kernel's
    frames (they differ only where the compiler rounds differently: 2-6 in 100,000 on an H200)."""
    from gj_warp.camera import set_cuda_fast_math

    scene = tensors(*crowded_scenes(64, 3, seed=22))
    scene = [x.cuda() for x in scene]

    def frames(layout: str, traversal: str = "analytic") -> torch.Tensor:
        return CameraRenderer(64, 3, width=64, height=64, traversal=traversal, device="cuda",
                              layout=layout).render(*scene).clone()

    def changed(a: torch.Tensor, b: torch.Tensor) -> float:
        return float((a != b).any(-1).float().mean())

    plain = {t: frames("pixel", t) for t in ("analytic", "sphere")}
    assert changed(frames("column"), plain["analytic"]) <= 1e-3
    assert changed(frames("strip"), plain["analytic"]) <= 1e-3
    assert changed(frames("quad", "sphere"), plain["sphere"]) <= 1e-3
    try:
        set_cuda_fast_math(True)
        assert changed(frames("column"), plain["analytic"]) <= 1e-3
        assert changed(frames("strip"), plain["analytic"]) <= 1e-3
        assert changed(frames("pixel", "sphere"), plain["sphere"]) <= 1e-3
    finally:
        set_cuda_fast_math(False)


def test_cuda_kernels_keep_their_register_caps():
    """The pixel, column and sphere kernels keep the CUDA register caps their GPU rates rest on (BENCHMARKS.md)."""
    from gj_warp.kernels import camera_analytic, camera_sdf

    # uncapped, ptxas gave them 56, 91 and 79 registers; CPU CI cannot time the GPU, so the caps are pinned here
    assert camera_analytic.render_analytic_kernel.options.get("cuda_max_registers") == 48
    assert camera_analytic.render_analytic_columns_kernel.options.get("cuda_max_registers") == 64
    assert camera_sdf.render_sphere_kernel.options.get("cuda_max_registers") == 48
