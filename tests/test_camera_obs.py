"""The camera observation modes inside GroupJoinEnv: spaces, contents, final observations, and no rendering
in the vector mode."""

import re

import numpy as np
import pytest
import torch
import warp as wp

from gj_warp import EnvConfig, GroupJoinEnv
from gj_warp.camera import CameraRenderer
from gj_warp.errors import ConfigError
from gj_warp.kernels import camera as camera_kernels
from gj_warp.kernels import camera_obs as camera_obs_kernels
from gj_warp.kernels import camera_analytic, camera_sdf
from test_camera import labels

SMALL = dict(camera_width=24, camera_height=16)


def make_env(obs_mode, num_envs=6, **kw):
    return GroupJoinEnv(EnvConfig(num_envs=num_envs, obs_mode=obs_mode, **{**SMALL, **kw}), device="cpu")


def render_state(robot_pos, robot_forward, human_pos, human_heading, width=24, height=16):
    n, k = human_pos.shape[:2]
    r = CameraRenderer(n, k, width=width, height=height)
    return r.render(*(torch.as_tensor(x, dtype=torch.float32).contiguous()
                      for x in (robot_pos, robot_forward, human_pos, human_heading))).clone()


def speeds(vel, forward):
    vel, forward = np.asarray(vel, np.float64), np.asarray(forward, np.float64)
    return np.stack([(vel * forward).sum(-1), vel[:, 0] * forward[:, 1] - vel[:, 1] * forward[:, 0]], -1)


@pytest.mark.parametrize("mode", ["camera", "camera_speed"])
def test_spaces_and_observation_contents(mode):
    """The camera modes declare Dict spaces, and obs match them and a direct render of env.state."""
    env = make_env(mode)
    image = env.single_observation_space["image"]
    assert image.shape == (16, 24, 3) and image.dtype == np.uint8 and image.low.min() == 0 and image.high.max() == 255
    assert env.observation_space["image"].shape == (6, 16, 24, 3)
    assert ("speed" in env.single_observation_space.spaces) == (mode == "camera_speed")
    obs, _ = env.reset(seed=3)
    buffer = obs["image"]
    for _ in range(3):
        obs, *_ = env.step(torch.rand(6, 2) * 2 - 1)
    assert obs["image"] is buffer and set(obs) == set(env.single_observation_space.spaces)
    assert env.single_observation_space["image"].contains(obs["image"][0].numpy())
    s = env.state
    assert torch.equal(obs["image"], render_state(s.robot_pos, s.robot_forward, s.human_pos, s.human_heading))
    if mode == "camera_speed":
        assert obs["speed"].shape == (6, 2) and obs["speed"].dtype == torch.float32
        np.testing.assert_allclose(obs["speed"].numpy(), speeds(s.robot_vel, s.robot_forward), atol=1e-6)
        assert np.abs(obs["speed"].numpy()).max() > 1e-3  # the robots really move


def test_final_obs_is_the_terminal_frame_and_obs_the_reset_one():
    """At truncation, final_obs holds the render of the terminal state; obs shows the fresh episode."""
    env = make_env("camera_speed", num_envs=4, episode_steps=3)
    env.reset(seed=5)
    actions = torch.tensor([[1.0, 0.5]]).repeat(4, 1)
    for _ in range(2):
        obs, _, _, truncated, info = env.step(actions)
        assert not truncated.any()
    obs, _, terminated, truncated, info = env.step(actions)
    assert truncated.all() and not terminated.any()
    fs, s = env.final_state, env.state
    forward = fs.center - fs.robot_pos
    forward = forward / forward.norm(dim=-1, keepdim=True)
    final_frames = render_state(fs.robot_pos, forward, fs.human_pos, fs.human_heading)
    assert torch.equal(info["final_obs"]["image"], final_frames)
    np.testing.assert_allclose(info["final_obs"]["speed"].numpy(), speeds(fs.robot_vel, forward), atol=1e-5)
    assert torch.equal(obs["image"], render_state(s.robot_pos, s.robot_forward, s.human_pos, s.human_heading))
    assert not torch.equal(obs["image"], final_frames)
    assert (obs["speed"] == 0).all()  # a fresh episode starts at rest


def test_set_state_rerenders_the_group_seen_from_the_south():
    """After set_state, humans at (-1, 0) and (+1, 0) seen from (0, -5) show blue left and green right."""
    env = make_env("camera", num_envs=2, camera_width=96, camera_height=96)
    env.reset(seed=0)
    obs = env.set_state(robot_pos=[[0.0, -5.0]], robot_vel=[[0.0, 0.0]], center=[[0.0, 0.0]],
                        human_pos=[[[-1.0, 0.0], [1.0, 0.0]]], human_vel=np.zeros((1, 2, 2)), env_ids=[1])
    lab = labels(obs["image"][1].numpy(), 2)
    cols = np.arange(96)[None].repeat(96, 0)
    assert (lab == 0).sum() > 50 and (lab == 1).sum() > 50
    assert cols[lab == 0].max() < 48 and cols[lab == 1].min() >= 48


def count_camera_launches(monkeypatch):
    launched = []
    real_launch = wp.launch
    camera_modules = {m.__name__ for m in (camera_kernels, camera_analytic, camera_sdf, camera_obs_kernels)}

    def spy(kernel, *args, **kwargs):
        if kernel.module.name in camera_modules:
            launched.append(kernel.key)
        return real_launch(kernel, *args, **kwargs)

    monkeypatch.setattr(wp, "launch", spy)
    return launched


def test_vector_mode_never_launches_the_camera_kernels(monkeypatch):
    """Stepping and resetting in vector mode launches no camera kernel; the camera mode does (control)."""
    launched = count_camera_launches(monkeypatch)
    env = make_env("vector", episode_steps=2)
    env.reset(seed=1)
    for _ in range(4):
        env.step(torch.zeros(6, 2))
    assert launched == [] and env._camera is None
    camera_env = make_env("camera", episode_steps=2)
    camera_env.reset(seed=1)
    camera_env.step(torch.zeros(6, 2))
    assert {"view_setup_kernel", "render_analytic_strips_kernel"} <= set(launched)


def test_render_camera_in_vector_mode():
    """render_camera() renders the current state in any mode; env_ids picks envs."""
    env = make_env("vector", num_envs=3)
    env.reset(seed=2)
    env.step(torch.ones(3, 2))
    s = env.state
    want = render_state(s.robot_pos, s.robot_forward, s.human_pos, s.human_heading)
    assert torch.equal(env.render_camera(), want)
    assert torch.equal(env.render_camera(env_ids=[2, 0]), want[[2, 0]])


def test_the_env_renders_in_the_layout_its_config_names():
    """EnvConfig.camera_layout reaches the env's renderer: 'column' on this CPU gives the default layout's bytes
    (every CPU layout does) through resets and steps, and a layout the frames cannot take is refused when the env is
    built, with the renderer's message."""
    envs = [make_env("camera_speed", num_envs=4, episode_steps=5, **layout) for layout in ({}, {"camera_layout": "column"})]
    assert envs[1]._camera.renderer.layout == "column" and envs[0]._camera.renderer.layout != "column"
    torch.manual_seed(0)
    actions = torch.rand(8, 4, 2) * 2 - 1
    for env in envs:
        env.reset(seed=3)
    for a in actions:
        frames = [env.step(a)[0]["image"].clone() for env in envs]
        assert torch.equal(frames[0], frames[1])
    with pytest.raises(ConfigError) as err:
        make_env("camera", num_envs=2, camera_width=30, camera_layout="quad")
    assert str(err.value) == "CameraRenderer layout 'quad' needs a width that is a multiple of 4; got 30 (use layout 'pixel')"


def test_the_camera_launches_on_a_stream_it_checks():
    """The renderer's and the observation's launch stream is public, None on the CPU, and a wrong one is refused."""
    env = make_env("camera_speed", num_envs=2)
    camera = env._camera
    assert camera.stream is None and camera.renderer.stream is None
    with env.launching_on(None):
        assert camera.stream is None and camera.renderer.stream is None
    camera.renderer.stream = None
    with pytest.raises(ConfigError, match=re.escape("CameraRenderer.stream must be None on the CPU; got str")):
        camera.renderer.stream = "cuda:0"
    with pytest.raises(ConfigError, match=re.escape("CameraObservation.stream must be None on the CPU; got int")):
        camera.stream = 0


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_launching_on_moves_the_cameras_kernels_to_the_stream_and_back():
    """Inside env.launching_on(stream) the observation's and the renderer's kernels launch on that stream; after it,
    on the stream of construction again."""
    env = GroupJoinEnv(EnvConfig(num_envs=2, obs_mode="camera_speed", **SMALL), device="cuda")
    camera, side = env._camera, torch.cuda.Stream()
    before = (camera.stream, camera.renderer.stream)
    with env.launching_on(side):
        assert camera.stream.cuda_stream == camera.renderer.stream.cuda_stream == side.cuda_stream
    assert (camera.stream, camera.renderer.stream) == before
