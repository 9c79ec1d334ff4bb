"""The top-down view: where things are drawn, what colour, and the snapshot composition."""

import math

import cv2
import numpy as np
import torch

from gj_warp.camera import HUMAN_COLOURS
from gj_warp.topdown import BACKGROUND, SnapshotConfig, draw_topdown, take_snapshot, topdown_views, write_png

SIZE, HALF = 200, 5.0  # 20 px per metre, view centred on the origin


def pixel(img, x, y):
    """The image pixel at world (x, y) for a view of half-extent HALF centred on (0, 0)."""
    col = int((x + HALF) * SIZE / (2 * HALF))
    row = int((HALF - y) * SIZE / (2 * HALF))
    return img[row, col].astype(int)


def scene():
    return dict(robot_pos=np.array([0.0, -3.0]), robot_forward=np.array([0.0, 1.0]),
                human_pos=np.array([[-1.0, 0.0], [1.0, 0.0]]), human_heading=np.array([0.0, math.pi / 2]),
                center=np.array([0.0, 0.0]))


def draw(**kw):
    s = scene()
    return draw_topdown(s["robot_pos"], s["robot_forward"], s["human_pos"], s["human_heading"], s["center"],
                        size=SIZE, view_center=(0.0, 0.0), half_extent=HALF, **kw)


def test_agents_drawn_in_place_in_their_colours():
    """Humans are discs of their colour at their position (x right, y up); the robot is a dark disc."""
    img = draw()
    assert img.shape == (SIZE, SIZE, 3) and img.dtype == np.uint8
    np.testing.assert_allclose(pixel(img, -1.12, -0.08), HUMAN_COLOURS[0], atol=6)  # blue at (-1, 0), left
    np.testing.assert_allclose(pixel(img, 0.9, -0.1), HUMAN_COLOURS[1], atol=6)  # green at (+1, 0), right
    assert pixel(img, 0.1, -3.1).max() < 90  # the robot at (0, -3)


def test_heading_and_personal_space():
    """A dark tick points along each heading; personal spaces (1.2 m) are tinted, outside them is background."""
    img = draw()
    # Human 0 faces +x: its tick covers (-1 + 0.45, 0), not (-1 - 0.45, 0); human 1 faces +y.
    assert pixel(img, -0.55, 0.0).max() < 80 and pixel(img, -1.45, 0.0).max() > 150
    assert pixel(img, 1.0, 0.45).max() < 80 and pixel(img, 1.0, -0.45).max() > 150
    tinted, outside = pixel(img, -1.0, 0.9), pixel(img, -1.0, 1.45)
    assert tinted[2] > tinted[0] + 10  # blue tint inside human 0's personal space
    assert abs(outside - np.array(BACKGROUND)).max() <= 25  # background (or a faint grid line)


def test_trails_numpy_and_torch_inputs_agree():
    """Trails are drawn; topdown_views gives the same image from torch tensors and from numpy (logged) data."""
    trail = np.stack([np.linspace(3.0, 3.0, 20), np.linspace(-4.0, 4.0, 20)], -1)
    plain, with_trail = draw(), draw(robot_trail=trail)
    assert (plain != with_trail).any(-1)[:, 150:170].sum() > 100  # the column band around x = 3 m
    s = {k: v[None] for k, v in scene().items()}
    kw = dict(size=64, view_center=(0.0, 0.0), half_extent=HALF)
    from_numpy = topdown_views(s, [0], **kw)[0]
    from_torch = topdown_views({k: torch.tensor(v, dtype=torch.float32) for k, v in s.items()}, [0], **kw)[0]
    assert np.abs(from_numpy.astype(int) - from_torch.astype(int)).max() <= 1


def test_demo_snapshot_layout_and_png_round_trip(tmp_path):
    """The demo snapshot holds 8 (first-person | top-down) pairs; write_png writes a readable PNG."""
    img = take_snapshot(SnapshotConfig(demo=True, size=48, columns=4))
    assert img.shape == (2 * (48 + 6), 4 * (2 * 48 + 4 + 6), 3)
    path = tmp_path / "snap.png"
    write_png(path, img)
    np.testing.assert_array_equal(cv2.imread(str(path))[..., ::-1], img)
