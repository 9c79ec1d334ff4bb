"""The camera benchmark at a tiny size: a row per traversal, size and batch, the step row, and the culled counts."""

import numpy as np
import pytest

from reference import CAMERA_AHEAD, HUMAN_RADIUS

from gj_warp.benchmarks.camera import Config, reset_like_scenes, run
from gj_warp.camera import CameraRenderer


def listed_humans(robot, forward, humans, tan_half_width):
    """NumPy reference of view_setup_kernel's culling: humans whose bounding circle meets the horizontal view."""
    counts = []
    for r, f, hs in zip(robot, forward, humans):
        f = f / np.linalg.norm(f)
        eye = r + CAMERA_AHEAD * f
        count = 0
        for h in hs:
            rel = h - eye
            depth, side, dist = rel @ f, rel[0] * f[1] - rel[1] * f[0], np.linalg.norm(rel)
            low, high = -np.inf, np.inf
            if dist > HUMAN_RADIUS + 1e-4:
                centre, half = np.arctan2(side, depth), np.arcsin(HUMAN_RADIUS / dist)
                low = -np.inf if centre - half <= -np.pi / 2 + 1e-4 else np.tan(centre - half)
                high = np.inf if centre + half >= np.pi / 2 - 1e-4 else np.tan(centre + half)
            count += depth > -HUMAN_RADIUS and high >= -tan_half_width and low <= tan_half_width
        counts.append(count)
    return np.array(counts)


def test_rows_per_traversal_and_size_and_the_step_row():
    """Both traversals at two sizes give timed rows whose visible-humans column is the NumPy culling reference's mean."""
    rows = run(Config(num_envs=[6], sizes=(16, 24), step_num_envs=[4], min_seconds=0.0, num_humans=3, seed=2))
    assert [(r["what"], r["size"]) for r in rows] == [
        ("render analytic", "16x16"), ("render analytic", "24x24"), ("render sphere", "16x16"),
        ("render sphere", "24x24"), ("step, obs_mode=camera", "96x96")]
    assert all(r["N"] == 6 and r["frames/s"] > 0 for r in rows[:4])
    assert [r["layout"] for r in rows[:4]] == ["strip", "strip", "row", "row"]  # 'auto' on the CPU
    assert rows[4]["N"] == 4 and rows[4]["env-steps/s"] > 0 and rows[4]["frames/s"] == ""
    robot, forward, humans, _ = (t.numpy().astype(np.float64) for t in reset_like_scenes(6, 3, 2, "cpu"))
    tan_half_width = CameraRenderer(1, 3, width=16, height=16)._params.tan_half_width
    expected = listed_humans(robot, forward, humans, tan_half_width).mean()
    assert 0 < expected < 3  # the seed's scenes cull some humans, so a count of all or none would fail
    assert all(r["visible humans/env"] == pytest.approx(expected, abs=1e-6) for r in rows[:4])


def test_column_and_strip_layout_rows_are_analytic_only():
    """Asked for the pixel, column and strip layouts, the benchmark renders all three for the analytic traversal and
    only the pixel one for sphere tracing, which the column and strip layouts do not render."""
    rows = run(Config(num_envs=[4], sizes=(16,), layouts=("pixel", "column", "strip"), step_num_envs=[],
                      min_seconds=0.0))
    assert [(r["what"], r["layout"]) for r in rows] == [
        ("render analytic", "pixel"), ("render analytic", "column"), ("render analytic", "strip"),
        ("render sphere", "pixel")]


def test_fast_math_rows_say_so_and_the_next_run_is_back_to_default():
    """--fast-math names itself in every row's 'what' and a plain run afterwards compiles without it again."""
    import warp as wp

    from gj_warp.kernels import camera as camera_kernels

    rows = run(Config(num_envs=[2], sizes=(8,), traversals=("analytic",), step_num_envs=[], min_seconds=0.0,
                      fast_math=True))
    assert [r["what"] for r in rows] == ["render analytic, fast math"]
    assert wp.get_module_options(camera_kernels)["fast_math"]
    rows = run(Config(num_envs=[2], sizes=(8,), traversals=("analytic",), step_num_envs=[], min_seconds=0.0))
    assert [r["what"] for r in rows] == ["render analytic"] and not wp.get_module_options(camera_kernels)["fast_math"]


def test_auto_and_the_layout_it_picks_give_one_row():
    """Asked for 'auto' and 'row', sphere tracing (whose CPU 'auto' is 'row') is timed once per size and batch, the
    analytic traversal ('auto' is 'strip' there) twice."""
    rows = run(Config(num_envs=[4], sizes=(16,), layouts=("auto", "row"), step_num_envs=[], min_seconds=0.0))
    assert [(r["what"], r["layout"]) for r in rows] == [
        ("render analytic", "strip"), ("render analytic", "row"), ("render sphere", "row")]
