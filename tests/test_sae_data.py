"""Triplet sources (synthetic blobs, the simulator), frame-set files, torso projection and tracking errors."""

import math
import re

import numpy as np
import pytest
import torch

from gj_warp import EnvConfig, GroupJoinEnv
from gj_warp.errors import ConfigError
from gj_warp.policies import RandomPolicy
from gj_warp.sae.data import SimulatorTriplets, SyntheticBlobs, collect_frames, load_frames, save_frames
from gj_warp.sae.run import make_sources
from gj_warp.sae.train import SAETrainConfig
from gj_warp.sae.tracking import BODY_TOP, TORSO_HEIGHT, project_torsos, tracking_errors


def test_synthetic_blobs_shapes_and_ground_truth():
    """Blob triplets are uint8 (3, B, H, W, 3); each torso pixel shows its blob's colour in frame t."""
    batch = SyntheticBlobs(5, image_size=40, seed=2).sample()
    assert batch.images.shape == (3, 5, 40, 40, 3) and batch.images.dtype == torch.uint8
    assert batch.torso_pixels.shape == (5, 2, 2)
    colours = torch.tensor(SyntheticBlobs.COLOURS[:2], dtype=torch.float32)
    checked = 0
    for b in range(5):
        for k in range(2):
            col, row = batch.torso_pixels[b, k]
            if math.isnan(col):
                continue
            pixel = batch.images[1, b, int(row), int(col)].float()
            nearest = (colours - pixel).norm(dim=1).argmin()
            checked += int(nearest == k)
    assert checked >= 7  # a few centres may be covered by the other blob
    torch.testing.assert_close(SyntheticBlobs(5, image_size=40, seed=2).sample().images, batch.images)


def test_synthetic_blobs_move_between_frames():
    """The three frames of a triplet differ (the blobs move) and the network form is (3, B, 3, H, W) in [0, 1]."""
    batch = SyntheticBlobs(4, image_size=32, seed=0).sample()
    assert not torch.equal(batch.images[0], batch.images[2])
    x = batch.network_images()
    assert x.shape == (3, 4, 3, 32, 32) and 0.0 <= x.min() and x.max() <= 1.0


def test_torso_projection_by_hand_and_on_the_rendered_frame():
    """A human 5 m ahead: torso at column 48, row 48·(1 + 0.535/4.9/tan 13.25°) ≈ 70.26, and the pixel is blue."""
    assert TORSO_HEIGHT == pytest.approx(0.465)
    from gj_warp.kernels.camera import BODY_TOP as KERNEL_BODY_TOP

    assert BODY_TOP == pytest.approx(float(KERNEL_BODY_TOP))
    config = EnvConfig(num_envs=1, obs_mode="camera")
    env = GroupJoinEnv(config, device="cpu")
    env.reset(seed=0)
    obs = env.set_state(robot_pos=[[0.0, 0.0]], center=[[6.0, 0.0]], human_pos=[[[5.0, 0.0], [7.0, 3.0]]])
    s = env.state
    pixels = project_torsos(s.robot_pos, s.robot_forward, s.human_pos, config)
    expected_row = 48.0 * (1.0 + (1.0 - TORSO_HEIGHT) / 4.9 / math.tan(math.radians(13.25)))
    np.testing.assert_allclose(pixels[0, 0].numpy(), [48.0, expected_row], rtol=1e-5)
    assert torch.isnan(pixels[0, 1]).all()  # 3 m to the side at 7 m depth: outside a 26.5° view
    r, g, b = obs["image"][0, int(expected_row), 48].tolist()
    assert b > r + 60 and b > g + 60  # human 0 is blue


def replay_frames(num_envs, seed, steps, episode_steps):
    """Frames, episode numbers and torso pixels of every env at every step of the same seeded run."""
    config = EnvConfig(num_envs=num_envs, obs_mode="camera", episode_steps=episode_steps)
    env = GroupJoinEnv(config, device="cpu")
    policy = RandomPolicy(env, seed=seed)
    obs, _ = env.reset(seed=seed)
    frames, episodes = [obs["image"].clone()], [env.state.episode.clone()]
    torsos = [project_torsos(env.state.robot_pos, env.state.robot_forward, env.state.human_pos, config)]
    for _ in range(steps):
        obs, *_ = env.step(policy())
        frames.append(obs["image"].clone())
        episodes.append(env.state.episode.clone())
        torsos.append(project_torsos(env.state.robot_pos, env.state.robot_forward, env.state.human_pos, config))
    return torch.stack(frames), torch.stack(episodes), torch.stack(torsos)


def test_simulator_triplets_are_three_consecutive_frames_of_one_episode():
    """Every triplet equals frames (s−1, s, s+1) of one env in one episode of an identical replay."""
    stream = SimulatorTriplets(batch_size=7, num_envs=3, seed=4, stride=2, episode_steps=4)
    batches = [stream.sample() for _ in range(3)]
    frames, episodes, torsos = replay_frames(3, 4, steps=3 * 7 * 2, episode_steps=4)
    matched = distinct = 0
    for batch in batches:
        assert batch.images.shape == (3, 7, 96, 96, 3)
        for i in range(batch.batch_size):
            hits = [
                (s, e) for s in range(1, frames.shape[0] - 1) for e in range(3)
                if torch.equal(frames[s, e], batch.images[1, i])
            ]
            # consecutive frames can be identical (a robot at rest), so any matching step will do
            consistent = [
                (s, e) for s, e in hits
                if torch.equal(frames[s - 1, e], batch.images[0, i]) and torch.equal(frames[s + 1, e], batch.images[2, i])
                and episodes[s - 1, e] == episodes[s, e] == episodes[s + 1, e]
                and torch.allclose(batch.torso_pixels[i], torsos[s, e], equal_nan=True)
            ]
            assert consistent, f"triplet {i} is not three consecutive frames of one episode"
            matched += 1
            distinct += int(not torch.equal(batch.images[0, i], batch.images[2, i]))
    assert matched == 21 and distinct >= 10  # most triplets show motion, so their order is checked
    assert int(episodes[-1].min()) >= 3  # the run crossed several auto-resets


def test_simulator_triplets_and_the_sae_sources_render_through_the_view_they_are_given():
    """fov_deg reaches the data envs (SimulatorTriplets, SAETrainConfig via make_sources): the same episodes give other
    frames, and each torso's offset from the image centre (12, 12) shrinks by tan(13.25°) / tan(26.5°) = 0.4723."""
    narrow = SimulatorTriplets(batch_size=16, num_envs=8, seed=4, stride=2, image_size=24)
    wide = SimulatorTriplets(batch_size=16, num_envs=8, seed=4, stride=2, image_size=24, fov_deg=53.0)
    assert (narrow.env.config.camera_fov_deg, wide.env.config.camera_fov_deg) == (26.5, 53.0)
    a, b = narrow.sample(), wide.sample()
    assert not torch.equal(a.images, b.images)
    seen = ~a.torso_pixels.isnan().any(-1)
    assert int(seen.sum()) >= 16  # the robots start facing the group, so most torsos are in both views
    ratio = math.tan(math.radians(13.25)) / math.tan(math.radians(26.5))
    torch.testing.assert_close(b.torso_pixels[seen] - 12.0, ratio * (a.torso_pixels[seen] - 12.0), atol=1e-4, rtol=0)
    cfg = SAETrainConfig(image_size=24, fov_deg=53.0, num_envs=4, batch_size=4, heldout_triplets=8, device="cpu")
    train_source, heldout = make_sources(cfg)
    assert train_source.env.config.camera_fov_deg == 53.0 and heldout.images.shape[1:] == (8, 24, 24, 3)


def test_collect_save_and_load_a_frame_set(tmp_path):
    """A held-out set survives the .npz round trip bit for bit; bad files are clear errors."""
    frames = collect_frames(SyntheticBlobs(4, image_size=24, seed=1), 10)
    assert frames.batch_size == 10
    path = save_frames(tmp_path / "heldout.npz", frames)
    loaded = load_frames(path)
    assert torch.equal(loaded.images, frames.images)
    torch.testing.assert_close(loaded.torso_pixels, frames.torso_pixels, equal_nan=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["heldout.npz"]
    with pytest.raises(ConfigError, match=re.escape(f"frames file not found: {tmp_path / 'x.npz'}")):
        load_frames(tmp_path / "x.npz")
    (tmp_path / "bad.npz").write_bytes(b"junk")
    with pytest.raises(ConfigError, match=re.escape(f"frames file {tmp_path / 'bad.npz'} is corrupt or not a gj_warp frame set")):
        load_frames(tmp_path / "bad.npz")


def test_tracking_errors_by_hand():
    """Point 1 follows human 0 at 3-4-5 distance (error 5); point 0 sits on human 1; NaN frames are skipped."""
    torso = torch.tensor([[[10.0, 10.0], [50.0, 50.0]],
                          [[20.0, 10.0], [math.nan, math.nan]],
                          [[30.0, 10.0], [60.0, 50.0]]])
    points = torch.stack([torso[:, 1].nan_to_num(0.0), torso[:, 0] + torch.tensor([3.0, 4.0])], dim=1)
    rows = tracking_errors(points, torso)
    assert rows[0]["best_point"] == 1 and rows[0]["mean_error_px"] == pytest.approx(5.0) and rows[0]["frames"] == 3
    assert rows[0]["constant_guess_error_px"] == pytest.approx(20.0 / 3.0)  # |−10|, 0, |10| around the mean row 20
    assert rows[1]["best_point"] == 0 and rows[1]["mean_error_px"] == pytest.approx(0.0) and rows[1]["frames"] == 2


def test_bad_stream_settings():
    """Sizes below 1 are rejected with the allowed range."""
    with pytest.raises(ConfigError, match=re.escape("SyntheticBlobs.batch_size = 0 is out of range; allowed: integers >= 1")):
        SyntheticBlobs(0)
    with pytest.raises(ConfigError, match=re.escape("SimulatorTriplets.stride = 0 is out of range; allowed: integers >= 1")):
        SimulatorTriplets(4, num_envs=2, stride=0)
