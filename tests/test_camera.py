"""The analytic renderer on constructed scenes with known answers and against a NumPy ray caster."""

import math
import re

import numpy as np
import pytest
import torch
import warp as wp

from reference import CAMERA_AHEAD

from gj_warp import camera as cam
from gj_warp.camera import CameraConfig, CameraRenderer, project_points, to_network
from gj_warp.errors import ConfigError, StateError
from gj_warp.kernels import camera as kc

BACKGROUND_RGB = [cam.SKY_RGB, cam.FLOOR_RGB, cam.WALL_RGB]


def tensors(robot_pos, robot_forward, human_pos, human_heading, device="cpu"):
    def t(x):
        return torch.tensor(np.asarray(x), dtype=torch.float32, device=device).contiguous()

    return t(robot_pos), t(robot_forward), t(human_pos), t(human_heading)


def looking_at(robot_pos, target):
    robot_pos, target = np.asarray(robot_pos, float), np.asarray(target, float)
    f = target - robot_pos
    return f / np.linalg.norm(f, axis=-1, keepdims=True)


def labels(frames: np.ndarray, num_humans: int) -> np.ndarray:
    """Per pixel: the human k whose colour it has (shading keeps the chromaticity), or -1 for background."""
    rgb = frames.astype(np.float64) + 1.0
    chroma = rgb / rgb.sum(-1, keepdims=True)
    refs = np.asarray(list(cam.HUMAN_COLOURS[:num_humans]) + BACKGROUND_RGB, dtype=np.float64) + 1.0
    refs = refs / refs.sum(-1, keepdims=True)
    nearest = np.argmin(((chroma[..., None, :] - refs) ** 2).sum(-1), axis=-1)
    return np.where(nearest < num_humans, nearest, -1)


def reference_render(robot_pos, robot_forward, human_pos, human_heading, width, height, fov_deg, half=24.5):
    """A float64 NumPy ray caster of the same scene and look (SPEC §6), one env at a time."""
    tv = math.tan(math.radians(fov_deg) / 2)
    tu = tv * width / height
    u = (2 * (np.arange(width) + 0.5) / width - 1) * tu
    v = (1 - 2 * (np.arange(height) + 0.5) / height) * tv
    uu, vv = np.meshgrid(u, v)
    light = np.asarray(cam.LIGHT_DIRECTION, float) / np.linalg.norm(cam.LIGHT_DIRECTION)
    amb, dif, dark = float(kc.AMBIENT), float(kc.DIFFUSE), float(kc.PATCH_DARKNESS)

    def lambert(base, normal):
        return np.asarray(base, float) * (amb + dif * np.maximum(normal @ light, 0.0))[..., None]

    out = []
    for n in range(len(robot_pos)):
        f = robot_forward[n] / np.linalg.norm(robot_forward[n])
        s = np.array([f[1], -f[0]])
        eye = np.array([*(robot_pos[n] + CAMERA_AHEAD * f), 1.0])
        d = np.stack([f[0] + uu * s[0], f[1] + uu * s[1], vv], -1)  # (H, W, 3)
        cands = []  # (t, colour) per primitive, t = inf where missed
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(d[..., 2] < 0, -1.0 / d[..., 2], np.inf)
            cands.append((t, np.broadcast_to(lambert(cam.FLOOR_RGB, np.array([0, 0, 1.0])), d.shape)))
            for axis in (0, 1):
                for sign in (1.0, -1.0):
                    t = (sign * half - eye[axis]) / d[..., axis]
                    p = eye + t[..., None] * d
                    ok = (t > 0) & (p[..., 2] >= 0) & (p[..., 2] <= 2.0) & (np.abs(p[..., 1 - axis]) <= half)
                    normal = np.zeros(3)
                    normal[axis] = -sign
                    cands.append((np.where(ok, t, np.inf), np.broadcast_to(lambert(cam.WALL_RGB, normal), d.shape)))
            for k in range(human_pos.shape[1]):
                base = cam.HUMAN_COLOURS[k]
                heading = np.array([math.cos(human_heading[n, k]), math.sin(human_heading[n, k]), 0.0])
                o = eye - np.array([*human_pos[n, k], 0.0])
                # head sphere
                oc = o - np.array([0, 0, 1.10])
                a, b, c = (d * d).sum(-1), (d @ oc), oc @ oc - 0.17**2
                t = (-b - np.sqrt(b * b - a * c)) / a
                t = np.where(np.isfinite(t) & (t > 0), t, np.inf)
                normal = (o + t[..., None] * d - np.array([0, 0, 1.10])) / 0.17
                col = lambert(base, normal)
                col = np.where((normal @ heading > float(kc.FACE_COS))[..., None], col * dark, col)
                cands.append((t, col))
                # body: radius(z) = 0.28 + slope z for 0 <= z <= 0.93
                slope = (0.15 - 0.28) / 0.93
                ra, rb = 0.28 + slope * o[2], slope * d[..., 2]
                a = d[..., 0] ** 2 + d[..., 1] ** 2 - rb**2
                b = o[0] * d[..., 0] + o[1] * d[..., 1] - ra * rb
                c = o[0] ** 2 + o[1] ** 2 - ra**2
                t = (-b - np.sqrt(b * b - a * c)) / a
                p = o + t[..., None] * d
                t = np.where(np.isfinite(t) & (t > 0) & (p[..., 2] >= 0) & (p[..., 2] <= 0.93), t, np.inf)
                p = o + np.where(np.isfinite(t), t, 0)[..., None] * d
                radial = p[..., :2] / np.linalg.norm(p[..., :2], axis=-1, keepdims=True)
                normal = np.concatenate([radial, np.full(t.shape + (1,), -slope)], -1)
                col = lambert(base, normal / np.linalg.norm(normal, axis=-1, keepdims=True))
                tablet = (p[..., 2] > 0.45) & (p[..., 2] < 0.72) & (radial @ heading[:2] > 0.8)
                cands.append((t, np.where(tablet[..., None], col * dark, col)))
                # body top disc
                t = (0.93 - o[2]) / d[..., 2]
                p = o + t[..., None] * d
                t = np.where((t > 0) & (p[..., 0] ** 2 + p[..., 1] ** 2 <= 0.15**2), t, np.inf)
                cands.append((t, np.broadcast_to(lambert(base, np.array([0, 0, 1.0])), d.shape)))
        ts = np.stack([c[0] for c in cands])
        cols = np.stack([c[1] for c in cands])
        best = np.argmin(ts, axis=0)
        img = np.take_along_axis(cols, best[None, ..., None], axis=0)[0]
        img = np.where(np.isinf(ts.min(0))[..., None], np.asarray(cam.SKY_RGB, float), img)
        out.append(np.clip(np.floor(img + 0.5), 0, 255).astype(np.uint8))
    return np.stack(out)


def demo_like_scenes(n, k, seed):
    """Groups on the SPEC §1 ring, robots around them looking at the centre, plus some random headings."""
    rng = np.random.default_rng(seed)
    center = rng.uniform(-6, 6, (n, 2))
    ang = rng.uniform(0, 2 * np.pi, n)[:, None] + 2 * np.pi * np.arange(k) / k
    human = center[:, None] + np.stack([np.cos(ang), np.sin(ang)], -1)
    robot = center + rng.uniform(-9, 9, (n, 2))
    robot[: n // 2] = center[: n // 2] + rng.uniform(1.5, 4, (n // 2, 1)) * looking_at(0, rng.normal(size=(n // 2, 2)))
    heading = rng.uniform(-np.pi, np.pi, (n, k))
    forward = looking_at(robot, center)
    forward[::3] = looking_at(0, rng.normal(size=(len(forward[::3]), 2)))  # some cameras look elsewhere
    return robot, forward, human, heading


def crowded_scenes(n, k, seed):
    """Demo-like scenes plus close-ups, humans overlapping in view, and cameras near walls and corners."""
    rng = np.random.default_rng(seed)
    robot, forward, human, heading = demo_like_scenes(n, k, seed)
    close = slice(0, n // 4)  # a human 0.6-1.5 m ahead, filling much of the frame
    dist = rng.uniform(0.6, 1.5, (n // 4, 1))
    human[close, 0] = robot[close] + (CAMERA_AHEAD + dist) * forward[close]
    corner = slice(n // 4, n // 2)  # near a corner of the room, looking at walls
    robot[corner] = np.array([22.0, -22.0]) + rng.uniform(-2, 2, (n // 4, 2))
    forward[corner] = np.stack([np.cos(a := rng.uniform(-np.pi, np.pi, n // 4)), np.sin(a)], -1)
    human[corner] = robot[corner, None] + 3.0 * forward[corner, None] + rng.uniform(-1.2, 1.2, (n // 4, k, 2))
    return robot, forward, human, heading


def test_human_straight_ahead_lands_in_middle_columns_and_one_behind_is_absent():
    """A blue human 5 m ahead fills the middle columns in blue; a green one behind the camera is not drawn."""
    r = CameraRenderer(1, 2, width=48, height=48)
    frames = r.render(*tensors([[0, -5]], [[0, 1]], [[[0, 0], [0, -7]]], [[-np.pi / 2, 0]])).numpy()
    lab = labels(frames[0], 2)
    # Body at depth 4.9 m spans 0.5 m / 4.9 m / tan(13.25 deg) * 24 = ~10 columns around the centre 24.
    assert (lab[30, 20:28] == 0).all() and (lab[30, :14] == -1).all() and (lab[30, 34:] == -1).all()
    assert (lab == 1).sum() == 0
    assert (lab == 0).sum() > 100


def test_frustum_culling_keeps_exactly_the_humans_in_view():
    """Humans behind or beside the camera are culled per env; one poking in at the left edge is kept and drawn."""
    # Eye (0, -4.9) facing +y, half-width slope tan(13.25 deg) = 0.2355. At depth 4 m a centre at x = -1.142 is
    # outside the view (slope -0.286) but its 0.28 m radius reaches slope about -0.21, inside it.
    humans = [[0.0, 0.0], [0.0, -7.0], [-4.0, -4.9], [-1.142, -0.9]]
    r = CameraRenderer(1, 4, width=48, height=48)
    frames = r.render(*tensors([[0, -5]], [[0, 1]], [humans], [[0.0] * 4])).numpy()
    count, index = r.visible_humans()
    assert count.tolist() == [2] and sorted(index[0, :2].tolist()) == [0, 3]
    lab = labels(frames[0], 4)
    cols = np.arange(48)[None].repeat(48, 0)
    assert (lab == 3).sum() > 10 and cols[lab == 3].max() < 6 and not np.isin(lab, [1, 2]).any()


def test_floor_below_horizon_sky_or_wall_above():
    """With no human in view, rows below the horizon are floor or wall, rows above sky or wall."""
    r = CameraRenderer(2, 2, width=32, height=32)
    frames = r.render(*tensors([[0, -5], [10, 10]], [[0, 1], [0.6, 0.8]], [[[0, -9], [1, -9]]] * 2,
                               [[0, 0]] * 2)).numpy()
    light = np.asarray(cam.LIGHT_DIRECTION) / np.linalg.norm(cam.LIGHT_DIRECTION)
    floor = np.floor(np.asarray(cam.FLOOR_RGB) * (0.5 + 0.5 * light[2]) + 0.5)
    sky = np.asarray(cam.SKY_RGB)
    for img in frames:
        is_floor = (img == floor).all(-1)
        is_sky = (img == sky).all(-1)
        is_wall = (img[..., 0] == img[..., 1]) & (img[..., 1] == img[..., 2])  # the walls are the only grey
        assert (is_floor | is_sky | is_wall).all()
        assert not is_floor[:16].any() and not is_sky[16:].any()
        assert is_sky[0].all() and is_floor[-1].all() and is_wall[15:17].all()


def test_group_seen_from_the_south_has_plus_x_on_the_right():
    """Humans at (-1, 0) blue and (+1, 0) green seen from (0, -5) looking at (0, 0): green right, blue left."""
    r = CameraRenderer(1, 2)
    frames = r.render(*tensors([[0, -5]], [[0, 1]], [[[-1, 0], [1, 0]]], [[0, np.pi]])).numpy()
    lab = labels(frames[0], 2)
    cols = np.arange(96)[None].repeat(96, 0)
    assert (lab == 0).sum() > 50 and (lab == 1).sum() > 50
    assert cols[lab == 0].max() < 48 and cols[lab == 1].min() >= 48


def test_face_patch_shows_heading():
    """The head centre is dark when the human faces the camera and lit when it faces away."""
    r = CameraRenderer(2, 1, width=64, height=64)
    frames = r.render(*tensors([[0, -4]] * 2, [[0, 1]] * 2, [[[0, 0]]] * 2, [[-np.pi / 2], [np.pi / 2]])).numpy()
    px = project_points(np.array([[[0, 0, cam.HEAD_HEIGHT]]] * 2), np.array([[0, -4]] * 2), np.array([[0, 1]] * 2),
                        64, 64).pixels
    col, row = px[0, 0].astype(int)
    facing, away = frames[0, row, col].astype(int), frames[1, row, col].astype(int)
    assert facing[2] < 0.4 * away[2] and labels(frames[:, row:row + 1, col:col + 1], 1).ravel().tolist() == [0, 0]


@pytest.mark.parametrize("width,height,fov,scenes",
                         [(48, 32, 26.5, demo_like_scenes), (40, 40, 60.0, crowded_scenes)])
def test_matches_numpy_ray_caster(width, height, fov, scenes):
    """The analytic kernel renders the same bytes as a float64 NumPy ray caster (up to edge pixels)."""
    scene = scenes(12, 3, seed=1)
    r = CameraRenderer(12, 3, width=width, height=height, fov_deg=fov)
    got = r.render(*tensors(*scene)).numpy().astype(int)
    want = reference_render(*scene, width, height, fov).astype(int)
    diff = np.abs(got - want).max(-1)
    assert (diff <= 1).mean() > 0.999
    lab = labels(want, 3)
    assert all((lab == k).sum() > 20 for k in range(3))  # every human is really in some view


def test_same_state_same_bytes_same_buffer_zero_copy():
    """Rendering twice gives identical bytes in the same tensor, which Warp writes without a copy."""
    scene = tensors(*demo_like_scenes(4, 2, seed=2))
    r = CameraRenderer(4, 2, width=32, height=32)
    first = r.render(*scene)
    kept, ptr = first.clone(), first.data_ptr()
    second = r.render(*scene)
    assert second is r.frames and second.data_ptr() == ptr and torch.equal(second, kept)
    assert wp.from_torch(r.frames).ptr == r.frames.data_ptr() == r.frames_wp.ptr
    assert r.frames.dtype == torch.uint8 and tuple(r.frames.shape) == (4, 32, 32, 3)


def test_warp_array_inputs_and_mask():
    """Warp arrays work as inputs; with a mask only the masked envs' frames are rewritten."""
    rp, f, hp, hh = tensors(*demo_like_scenes(3, 2, seed=3))
    r = CameraRenderer(3, 2, width=16, height=16)
    full = r.render(wp.from_torch(rp, dtype=wp.vec2), wp.from_torch(f, dtype=wp.vec2),
                    wp.from_torch(hp, dtype=wp.vec2), wp.from_torch(hh)).clone()
    r.frames.fill_(7)
    r.render(rp, f, hp, hh, mask=torch.tensor([False, True, False]))
    assert torch.equal(r.frames[1], full[1])
    assert (r.frames[0] == 7).all() and (r.frames[2] == 7).all()


def test_bad_inputs_raise_clear_errors():
    """Wrong shapes, dtypes and configs name what was expected."""
    r = CameraRenderer(2, 2, width=8, height=8)
    rp, f, hp, hh = tensors(*demo_like_scenes(2, 2, seed=4))
    with pytest.raises(StateError, match=re.escape(
            "human_pos must be a contiguous float32 tensor of shape (2, 2, 2) on cpu; "
            "got torch.float32 tensor of shape (2, 3, 2) on cpu")):
        r.render(rp, f, torch.zeros(2, 3, 2), hh)
    with pytest.raises(StateError, match=re.escape("robot_pos must be a contiguous float32 tensor of shape (2, 2)")):
        r.render(rp.double(), f, hp, hh)
    with pytest.raises(StateError, match=re.escape("robot_forward must be a wp.array of vec2f with shape (2,)")):
        r.render(rp, wp.zeros(3, dtype=wp.vec2), hp, hh)
    with pytest.raises(StateError, match=re.escape("mask must be a torch tensor of shape (2,) on cpu; got")):
        r.render(rp, f, hp, hh, mask=torch.ones(3, dtype=torch.bool))
    with pytest.raises(ConfigError, match=re.escape("CameraConfig.fov_deg must be a number in [1.0, 170.0]; got 0.5")):
        CameraRenderer(2, 2, fov_deg=0.5)
    with pytest.raises(ConfigError, match=re.escape(
            "CameraConfig.traversal must be 'analytic' or 'sphere'; got 'raster'")):
        CameraConfig(traversal="raster")
    with pytest.raises(ConfigError, match=re.escape("CameraRenderer num_humans must be an integer in [1, 8]; got 9")):
        CameraRenderer(2, 9)


def test_project_points_hand_worked_and_on_rendered_heads():
    """project_points gives the hand-worked pixel, and a projected head centre lands on that human's colour."""
    # Robot (0, -5) facing +y: eye (0, -4.9, 1). Point (0.5, 0, 1.5): depth 4.9, right 0.5, up 0.5.
    # tan(13.25 deg) = 0.235483; col = (0.5/4.9/0.235483 + 1) * 48 = 68.80, row = (1 - 0.5/4.9/0.235483) * 48.
    p = project_points(np.array([[[0.5, 0.0, 1.5], [0, -6, 1]]]), np.array([[0.0, -5]]), np.array([[0.0, 1]]))
    t = 0.5 / 4.9 / math.tan(math.radians(13.25))
    np.testing.assert_allclose(p.pixels[0, 0], [(t + 1) * 48, (1 - t) * 48], rtol=1e-5)
    assert p.depth[0, 0] == pytest.approx(4.9) and p.in_view.tolist() == [[True, False]]

    robot, forward, human, heading = demo_like_scenes(24, 1, seed=5)
    frames = CameraRenderer(24, 1, width=64, height=48).render(*tensors(robot, forward, human, heading)).numpy()
    proj = project_points(torch.tensor(cam.head_centres(human)), torch.tensor(robot), torch.tensor(forward), 64, 48)
    seen = proj.in_view[:, 0].numpy()
    assert seen.sum() >= 8 and (~seen).sum() >= 2
    for n in np.flatnonzero(seen):
        col, row = proj.pixels[n, 0].numpy().astype(int)
        assert labels(frames[n, row, col][None, None], 1)[0, 0] == 0


def test_to_network_is_a_scaled_channels_last_permute():
    """to_network gives float (N, 3, H, W) = frames / 255, channels-last in memory; bad input is refused."""
    frames = torch.randint(0, 256, (2, 5, 7, 3), dtype=torch.uint8)
    x = to_network(frames)
    assert x.shape == (2, 3, 5, 7) and x.dtype == torch.float32
    assert x.is_contiguous(memory_format=torch.channels_last)
    assert torch.equal(x[1, 2, 4, 6], frames[1, 4, 6, 2].float() / 255) and float(x.max()) <= 1.0
    with pytest.raises(StateError, match=re.escape("images must be a uint8 tensor of shape (N, H, W, 3); got")):
        to_network(frames.float())
