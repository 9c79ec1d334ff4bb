"""Bad input to the env's host API (set_state, reset, render_camera), the gymnasium single env and the recorder."""

import io
import re

import numpy as np
import pytest
import torch

from gj_warp import ActionError, ConfigError, EnvConfig, GroupJoinEnv, StateError
from gj_warp.episodes.recorder import EpisodeRecorder
from gj_warp.errors import EpisodeLogError
from gj_warp.gym_api import GroupJoinSingleEnv


@pytest.fixture
def env():
    e = GroupJoinEnv(EnvConfig(num_envs=3), device="cpu")
    e.reset(seed=5)
    return e


def snapshot(env):
    return {name: env.state[name].clone() for name in ("robot_pos", "robot_vel", "human_pos", "human_vel", "center", "step")}


def assert_unchanged(env, before):
    for name, value in before.items():
        assert torch.equal(env.state[name], value), name


@pytest.mark.parametrize("name, value, message", [
    ("robot_pos", [[30.0, 0.0]], "robot_pos must lie inside the walls, |x|, |y| <= 24.25 m; got a coordinate of 30"),
    ("robot_pos", [[0.0, -24.3]], "robot_pos must lie inside the walls, |x|, |y| <= 24.25 m; got a coordinate of 24.3"),
    ("human_pos", [[[0.0, 25.0], [1.0, 0.0]]], "human_pos must lie inside the walls, |x|, |y| <= 24.22 m; got a coordinate of 25"),
    ("center", [[-40.0, 0.0]], "center must lie inside the walls, |x|, |y| <= 24.5 m; got a coordinate of 40"),
    ("robot_vel", [[1e20, 0.0]], "robot_vel must be a speed of at most 100 m/s; got 1e+20 m/s"),
    ("human_vel", [[[0.0, 0.0], [80.0, 80.0]]], "human_vel must be a speed of at most 100 m/s; got 113.137 m/s"),
    ("robot_pos", np.array([[1 + 2j, 0.0]]), "robot_pos must be a real float array of shape (1, 2); got dtype complex128"),
    ("robot_pos", torch.zeros(1, 2, dtype=torch.complex64), "robot_pos must be a real float array of shape (1, 2); got dtype complex64"),
    ("robot_pos", np.array([[True, False]]), "robot_pos must be a real float array of shape (1, 2); got dtype bool"),
    ("robot_pos", torch.zeros(1, 2, device="meta"), "robot_pos must be a real float array of shape (1, 2); got a meta-device tensor"),
    ("robot_pos", "0, 0", "robot_pos must be a real float array of shape (1, 2); got str '0, 0'"),
])
def test_set_state_refuses_unphysical_values(env, name, value, message):
    """Positions outside the walls, huge speeds, complex/bool/meta/str values raise StateError; state is unchanged."""
    before = snapshot(env)
    with pytest.raises(StateError, match=re.escape(message)):
        env.set_state(**{name: value}, env_ids=[1])
    assert_unchanged(env, before)


def test_set_state_accepts_the_walls_themselves(env):
    """A robot touching a wall and a speed of exactly 100 m/s are accepted."""
    env.set_state(robot_pos=[[24.25, -24.25]], robot_vel=[[100.0, 0.0]], env_ids=[0])
    assert env.state.robot_pos[0].tolist() == [24.25, -24.25]


@pytest.mark.parametrize("env_ids, message", [
    ("0", "env_ids must be a 1-D sequence of ints in [0, 3); got str '0'"),
    ("01", "env_ids must be a 1-D sequence of ints in [0, 3); got str '01'"),
    (torch.zeros(1, dtype=torch.long, device="meta"), "env_ids must be a 1-D sequence of ints in [0, 3); got a meta-device tensor"),
])
def test_set_state_refuses_string_and_meta_env_ids(env, env_ids, message):
    """env_ids given as a string or a meta tensor raise StateError, not TypeError/NotImplementedError."""
    before = snapshot(env)
    with pytest.raises(StateError, match=re.escape(message)):
        env.set_state(robot_pos=[[1.0, 1.0]], env_ids=env_ids)
    assert_unchanged(env, before)


@pytest.mark.parametrize("mask, message", [
    ("all", "mask must be a bool array of shape (3,); got str 'all'"),
    (torch.ones(3, dtype=torch.bool, device="meta"), "mask must be a bool array of shape (3,); got a meta-device tensor"),
])
def test_reset_refuses_string_and_meta_masks(env, mask, message):
    """reset(mask="all") and a meta-device mask raise StateError and reset nothing."""
    before = snapshot(env)
    with pytest.raises(StateError, match=re.escape(message)):
        env.reset(mask=mask)
    assert_unchanged(env, before)


def test_reset_of_no_env_keeps_the_seed(env):
    """reset(seed=777) with an all-False mask leaves env.seed and every env's state as they were."""
    before = snapshot(env)
    env.reset(seed=777, mask=torch.zeros(3, dtype=torch.bool))
    assert env.seed == 5
    assert_unchanged(env, before)


@pytest.mark.parametrize("env_ids, message", [
    (torch.tensor([-1]), "env_ids must lie in [0, 3); got values from -1 to -1"),
    (torch.tensor([3]), "env_ids must lie in [0, 3); got values from 3 to 3"),
    (torch.tensor([1, 1]), "env_ids must be distinct; got repeated indices"),
])
def test_render_camera_checks_device_tensor_ids(env, env_ids, message):
    """A tensor of ids on the env's device is checked too: -1 does not render env N-1, N is no IndexError."""
    with pytest.raises(StateError, match=re.escape(message)):
        env.render_camera(env_ids)


@pytest.mark.parametrize("action, message", [
    (np.zeros(3, np.float32), "got shape (3,)"),
    (np.zeros((1, 2), np.float32), "got shape (1, 2)"),
    (np.float32(0.0), "got shape ()"),
    (np.array(["a", "b"]), "got dtype <U1"),
    (np.array([1j, 0]), "got dtype complex128"),
])
def test_gym_single_env_refuses_bad_action_shapes(action, message):
    """The gymnasium single env raises ActionError naming the (2,) shape, and steps nothing."""
    env = GroupJoinSingleEnv()
    env.reset(seed=0)
    step = env.env.state.step.clone()
    expected = "action must be an array of shape (2,) of real numbers (the action space's shape); " + message
    with pytest.raises(ActionError, match=re.escape(expected)):
        env.step(action)
    assert torch.equal(env.env.state.step, step)


def test_recorder_refuses_a_directory_at_once(env, tmp_path):
    """EpisodeRecorder on a directory raises EpisodeLogError in the constructor and leaves no .partial file."""
    with pytest.raises(EpisodeLogError, match=re.escape(f"EpisodeRecorder output must be a file path; {tmp_path} is a directory")):
        EpisodeRecorder(tmp_path, env)
    assert not tmp_path.with_name(tmp_path.name + ".partial").exists()


def test_recorder_refuses_string_env_ids(env):
    """env_ids="01" is refused, not read as [0, 1]."""
    with pytest.raises(ConfigError, match=re.escape("EpisodeRecorder env_ids must be a sequence of ints in [0, 3); got '01'")):
        EpisodeRecorder(io.BytesIO(), env, env_ids="01")


def test_a_config_too_large_for_the_device_is_refused_before_allocating():
    """A camera config of 2^20 envs at 1024x1024 (about 6 TiB of frames) is one ConfigError naming the size and the
    device's memory, not the allocator's traceback; buffer_bytes counts the two frame buffers by hand."""
    from gj_warp.env_checks import buffer_bytes

    config = EnvConfig(num_envs=2**20, obs_mode="camera", camera_width=1024, camera_height=1024)
    assert buffer_bytes(config) == 2**20 * (4 * (64 + 16 * 2 + 2 * config.obs_dim) + 2 * 1024 * 1024 * 3)
    with pytest.raises(ConfigError, match=re.escape(
            f"EnvConfig(num_envs=1048576, camera 1024x1024) needs about {buffer_bytes(config) / 2**30:.1f} GiB for its "
            "buffers; cpu has ")) as err:
        GroupJoinEnv(config, device="cpu")
    assert str(err.value).endswith(" GiB: fewer envs or a smaller camera")
