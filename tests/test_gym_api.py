"""The gymnasium faces: make() gives a checked single env, make_vec() the native batched one."""

import gymnasium as gym
import numpy as np
import torch
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

import gj_warp  # noqa: F401  (registers the env id)
from gj_warp.gym_api import GroupJoinVectorEnv


def test_single_env_passes_check_env():
    """gymnasium.make gives a numpy env that passes gymnasium's env checker."""
    env = gym.make("gj_warp/GroupJoin-v0")
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (16,) and obs.dtype == np.float32
    obs, reward, terminated, truncated, info = env.step(np.zeros(2, np.float32))
    assert isinstance(reward, float) and set(info) >= {"step_cost", "success"}


def test_single_env_ends_with_the_last_observation():
    """At the end of an episode the single env returns that episode's last observation, not the next one's."""
    env = gym.make("gj_warp/GroupJoin-v0", episode_steps=3)
    env.reset(seed=1)
    for _ in range(3):
        obs, _, terminated, truncated, _ = env.step(np.zeros(2, np.float32))
    assert truncated and not terminated
    np.testing.assert_allclose(obs, env.unwrapped.env._final_obs[0].numpy())


def test_make_vec_returns_the_native_batched_env():
    """gymnasium.make_vec returns GroupJoinVectorEnv speaking torch, auto-resetting in the same step."""
    venv = gym.make_vec("gj_warp/GroupJoin-v0", num_envs=5)
    assert isinstance(venv, GroupJoinVectorEnv) and venv.num_envs == 5
    assert venv.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    obs, info = venv.reset(seed=0)
    assert isinstance(obs, torch.Tensor) and obs.shape == (5, 16)
    obs, reward, terminated, truncated, info = venv.step(torch.zeros(5, 2))
    assert reward.shape == (5,) and terminated.dtype == torch.bool and "final_obs" in info
    assert venv.observation_space.shape == (5, 16) and venv.action_space.shape == (5, 2)
