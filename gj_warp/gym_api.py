"""Gymnasium faces of the simulator, registered as ``gj_warp/GroupJoin-v0``.

- ``gymnasium.make("gj_warp/GroupJoin-v0")``: one env on the CPU that speaks **numpy**
  (it passes ``gymnasium.utils.env_checker.check_env``).
- ``gymnasium.make_vec("gj_warp/GroupJoin-v0", num_envs=N, device="cuda")``: the native batched env as a
  ``gymnasium.vector.VectorEnv`` that speaks **torch** on its device, zero copy, auto-resetting in the
  same step (``metadata["autoreset_mode"]``); ``info["final_obs"]`` holds the ended episodes' last observation.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode, VectorEnv

from gj_warp.config import EnvConfig
from gj_warp.env import GroupJoinEnv
from gj_warp.errors import ActionError



def _config(num_envs: int, config: EnvConfig | None, overrides: dict) -> EnvConfig:
    base = config if config is not None else EnvConfig()
    return base.replace(num_envs=num_envs, **overrides)


def _to_numpy(x):
    if isinstance(x, dict):
        return {k: _to_numpy(v) for k, v in x.items()}
    return x.detach().cpu().numpy().copy()


class GroupJoinVectorEnv(VectorEnv):
    """The batched env behind the VectorEnv interface; observations, rewards and flags are torch tensors."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": ["rgb_array"]}

    def __init__(self, num_envs: int = 64, device: str = "cpu", config: EnvConfig | None = None, **overrides):
        self.env = GroupJoinEnv(_config(num_envs, config, overrides), device=device)
        self.num_envs = self.env.num_envs
        self.single_observation_space = self.env.single_observation_space
        self.single_action_space = self.env.single_action_space
        self.observation_space = self.env.observation_space
        self.action_space = self.env.action_space
        self.device = self.env.device

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        mask = (options or {}).get("reset_mask")
        return self.env.reset(seed=seed, mask=mask)

    def step(self, actions):
        return self.env.step(actions)

    def render(self):
        return self.env.render_camera()

    def close_extras(self, **kwargs):
        self.env.close()


class GroupJoinSingleEnv(gym.Env):
    """One env (N = 1) on the CPU with numpy observations and actions, for tools that expect ``gym.Env``."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 60}

    def __init__(self, render_mode: str | None = None, config: EnvConfig | None = None, **overrides):
        self.env = GroupJoinEnv(_config(1, config, overrides), device="cpu")
        self.observation_space = self.env.single_observation_space
        self.action_space = self.env.single_action_space
        self.render_mode = render_mode
        self._actions = torch.zeros(1, 2)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obs, _ = self.env.reset(seed=seed)
        return self._single(obs), {}

    def step(self, action):
        a = self._action_array(action)
        self._actions[0] = torch.from_numpy(a)
        obs, reward, terminated, truncated, info = self.env.step(self._actions)
        done = bool(terminated[0]) or bool(truncated[0])
        last = info["final_obs"] if done else obs  # the core env has already started the next episode
        step_info = {name: float(v[0]) for name, v in info["reward_terms"].items()}
        return self._single(last), float(reward[0]), bool(terminated[0]), bool(truncated[0]), step_info

    @staticmethod
    def _action_array(action) -> np.ndarray:
        """``action`` as a float32 (2,) array, or an ActionError naming what the action space expects."""
        expected = "an array of shape (2,) of real numbers (the action space's shape)"
        try:
            arr = np.asarray(action)
        except (TypeError, ValueError) as exc:
            raise ActionError(f"action must be {expected}; got {type(action).__name__}") from exc
        if arr.dtype.kind not in "iuf":
            raise ActionError(f"action must be {expected}; got dtype {arr.dtype}")
        if arr.shape != (2,):
            raise ActionError(f"action must be {expected}; got shape {arr.shape}")
        return arr.astype(np.float32)

    def _single(self, obs):
        arr = _to_numpy(obs)
        return {k: v[0] for k, v in arr.items()} if isinstance(arr, dict) else arr[0]

    def render(self):
        if self.render_mode == "rgb_array":
            return self.env.render_camera()[0].numpy()
        return None
