"""``gymnasium.make("gj_warp/GroupJoin-v0")``: one env (N = 1) on the CPU with numpy in and out.

The core env runs without auto-reset here, so after the last step the env stands at its terminal state
(render() shows it, as a video's last frame should) and reset() starts exactly the next episode of the
(seed, i, e) stream.

The episode limit: the env truncates at its own ``episode_steps`` (default 1200), and the unwrapped env's
``spec.max_episode_steps`` reports it, so ``gym.make(env.spec)`` and ``EnvSpec.from_json(spec.to_json())``
rebuild the same env (the registration has no limit of its own: gymnasium wraps a TimeLimit only when asked).
``gym.make(ID, max_episode_steps=K)`` is gymnasium's own TimeLimit(K) over that env, recorded in the outer
spec, so the same round trips keep it too: episodes end at min(K, episode_steps); ``episode_steps=K`` sets
the env's own limit (give it for episodes longer than 1200 steps). gymnasium never passes K to the env, which
therefore cannot know it: every step's info says whether the episode succeeded (``is_success``, which SB3's
success rate reads on the last step, whichever limit ended it).
"""

from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import torch

from gj_warp.config import EnvConfig
from gj_warp.env import GroupJoinEnv
from gj_warp.errors import ActionError, ConfigError
from gj_warp.gym_common import (
    ENV_ID, RENDER_MODES, check_render_mode, env_config, episode_steps_from, real_array, render_fps, topdown_frame)
from gj_warp.seeding import check_seed


def _numpy(x):
    if isinstance(x, dict):
        return {k: _numpy(v) for k, v in x.items()}
    return x.detach().cpu().numpy().copy()


def refuse_batch_arguments(num_envs, device, where: str) -> None:
    """The single env is one env on the CPU: a batch or a device belongs to make_vec."""
    if num_envs is not None and num_envs != 1:
        raise ConfigError(f"{where} gives one env; got num_envs={num_envs!r}. For a batch use "
                          f"gymnasium.make_vec({ENV_ID!r}, num_envs={num_envs!r}, device=...)")
    if device is not None and str(device) != "cpu":
        raise ConfigError(f"{where} gives one env on the CPU; got device={device!r}. For envs on {device!r} use "
                          f"gymnasium.make_vec({ENV_ID!r}, num_envs=N, device={device!r})")


def make_single_env(**kwargs) -> "GroupJoinSingleEnv":
    """The registered entry point of ``gymnasium.make``: GroupJoinSingleEnv(**kwargs).

    A function rather than the class, so gymnasium sees no render_modes of its own to wrap ``render_mode="human"``
    in HumanRendering (pygame, not a dependency): the env refuses it by name instead.
    """
    return GroupJoinSingleEnv(**kwargs)


class GroupJoinSingleEnv(gym.Env):
    """One env on the CPU with numpy observations and actions, for tools that expect ``gym.Env``."""

    metadata = {"render_modes": RENDER_MODES, "render_fps": 60}

    def __init__(self, render_mode: str | None = None, config: EnvConfig | None = None, *, num_envs=None,
                 device=None, max_episode_steps: int | None = None, **overrides):
        where = "gymnasium.make"
        refuse_batch_arguments(num_envs, device, where)
        check_render_mode(render_mode, where)
        overrides = episode_steps_from(max_episode_steps, overrides, where)
        self.env = GroupJoinEnv(env_config(1, config, overrides, where), device="cpu", autoreset=False)
        self.observation_space = self.env.single_observation_space
        self.action_space = self.env.single_action_space
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": render_fps(self.env.config)}
        self._actions = torch.zeros(1, 2)
        self._spec = None

    @property
    def spec(self):
        """gymnasium's EnvSpec with ``max_episode_steps`` = the env's own episode_steps (TimeAwareObservation
        and anyone else reading the limit see the one the env truncates at)."""
        if self._spec is None:
            return None
        spec = copy.copy(self._spec)
        spec.max_episode_steps = self.env.config.episode_steps
        return spec

    @spec.setter
    def spec(self, value) -> None:
        self._spec = value

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            seed = check_seed(seed, "reset: seed")  # a NumPy int too (gymnasium takes only Python ints)
        super().reset(seed=seed)
        if seed is not None:
            obs, _ = self.env.reset(seed=seed)
        elif int(self.env.state.step[0]) != 0:  # an env still at step 0 keeps that episode: no index is skipped
            obs, _ = self.env.reset()
        else:
            obs = self.env._observation()
        return self._single(obs), {}

    def step(self, action):
        self._actions[0] = torch.from_numpy(self._action_array(action))
        obs, reward, terminated, truncated, info = self.env.step(self._actions)
        terminated, truncated = bool(terminated[0]), bool(truncated[0])
        step_info = {name: float(v[0]) for name, v in info["reward_terms"].items()}
        # On every step, not only at the env's own ends: a TimeLimit above may end the episode here. A join ends
        # the episode (terminated), so an episode that is still running has not succeeded.
        step_info["is_success"] = terminated
        return self._single(obs), float(reward[0]), terminated, truncated, step_info

    @staticmethod
    def _action_array(action) -> np.ndarray:
        """``action`` as a float32 (2,) array, or an ActionError naming what the action space expects."""
        expected = "an array of shape (2,) of real numbers (the action space's shape)"
        arr = real_array(action, "action", expected)
        if arr.shape != (2,):
            raise ActionError(f"action must be {expected}; got shape {arr.shape}")
        return arr.astype(np.float32)

    def _single(self, obs):
        arr = _numpy(obs)
        return {k: v[0] for k, v in arr.items()} if isinstance(arr, dict) else arr[0]

    def render(self):
        if self.render_mode == "rgb_array":
            return self.env.render_camera()[0].numpy()
        if self.render_mode == "rgb_array_topdown":
            return topdown_frame(self.env, 0)
        return None

    def close(self):
        self.env.close()
