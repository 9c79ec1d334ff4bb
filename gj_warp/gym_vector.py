"""``gymnasium.make_vec("gj_warp/GroupJoin-v0", num_envs=N, device=...)``: the batched env as a VectorEnv.

By default it behaves like gymnasium's ``SyncVectorEnv``, so gymnasium's vector wrappers and CleanRL-style
loops run on it unchanged: numpy arrays that are the caller's to keep (``copy=True``), NEXT_STEP auto-reset,
info in gymnasium's layout. Keyword arguments chosen at make time:

- ``array="torch"``: torch tensors on the env's device instead of numpy; with ``copy=False`` they are the
  core env's own buffers (zero copy; the next step overwrites them). ``copy=False`` with numpy on the CPU
  gives views of those buffers.
- ``autoreset_mode``: ``NEXT_STEP`` (default: the step after an env ends resets it, returning the first
  observation with reward 0; its action is ignored), ``SAME_STEP`` (the core env's own mode: the ending
  step returns the next episode's first observation, the ended one's in ``info["final_obs"]``) or
  ``DISABLED`` (an ended env stays at its terminal state until ``reset(options={"reset_mask": ...})``).
- ``episode_statistics=True``: the env writes ``info["episode"]`` = {r, l, t} and ``info["_episode"]`` itself,
  as gymnasium's RecordEpisodeStatistics would (which refuses an env that already writes them, so it is off
  by default).
- ``render_mode``: ``"rgb_array"`` (first-person frames) or ``"rgb_array_topdown"``; render() gives a tuple
  of per-env RGB uint8 numpy frames, as vector RecordVideo expects.

Every mode keeps env i's episodes a function of (seed, i, episode index): a reset never skips an index.
"""

from __future__ import annotations

import time

import numpy as np
import torch
from gymnasium.vector import AutoresetMode, VectorEnv

from gj_warp.config import EnvConfig
from gj_warp.env import GroupJoinEnv
from gj_warp.env_checks import to_mask
from gj_warp.errors import ActionError, ConfigError
from gj_warp.gym_common import (
    RENDER_MODES, check_render_mode, env_config, episode_steps_from, real_array, render_fps, topdown_frame)
from gj_warp.seeding import check_seed

ARRAYS = ("numpy", "torch")


def _autoreset_mode(value) -> AutoresetMode:
    if isinstance(value, AutoresetMode):
        return value
    names = {mode.name: mode for mode in AutoresetMode} | {mode.value: mode for mode in AutoresetMode}
    if isinstance(value, str) and value in names:
        return names[value]
    raise ConfigError(f"make_vec: autoreset_mode={value!r} is not allowed; choose one of "
                      f"{', '.join('AutoresetMode.' + m.name for m in AutoresetMode)} (or their names as strings)")


def to_action_tensor(actions, num_envs: int, device: torch.device) -> torch.Tensor:
    """``actions`` (a torch tensor of any real dtype and device, a numpy array, a nested list) as float32 on
    ``device``; an ActionError naming the expected shape for anything else (nothing is stepped)."""
    expected = f"an array of shape ({num_envs}, 2) of real numbers (numpy or torch)"
    if not isinstance(actions, torch.Tensor):
        actions = torch.from_numpy(real_array(actions, "actions", expected))
    elif actions.dtype == torch.bool or actions.is_complex() or actions.device.type == "meta":
        raise ActionError(f"actions must be {expected}; got dtype {actions.dtype} on {actions.device}")
    if tuple(actions.shape) != (num_envs, 2):
        raise ActionError(f"actions must have shape ({num_envs}, 2); got {tuple(actions.shape)}")
    return actions.to(device=device, dtype=torch.float32)


class GroupJoinVectorEnv(VectorEnv):
    """The batched env behind the VectorEnv interface (see the module docstring for the options)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": RENDER_MODES, "render_fps": 60}

    def __init__(self, num_envs: int = 64, device: str = "cpu", config: EnvConfig | None = None, *,
                 autoreset_mode=AutoresetMode.NEXT_STEP, copy: bool = True, array: str = "numpy",
                 episode_statistics: bool = False, render_mode: str | None = None,
                 max_episode_steps: int | None = None, **overrides):
        where = "make_vec"
        self.autoreset_mode = _autoreset_mode(autoreset_mode)
        for name, value in (("copy", copy), ("episode_statistics", episode_statistics)):
            if not isinstance(value, bool):
                raise ConfigError(f"{where}: {name} must be a bool; got {value!r}")
        if array not in ARRAYS:
            raise ConfigError(f"{where}: array={array!r} is not allowed; choose one of {', '.join(map(repr, ARRAYS))}")
        check_render_mode(render_mode, where)
        overrides = episode_steps_from(max_episode_steps, overrides, where)
        config = env_config(num_envs, config, overrides, where)
        self.env = GroupJoinEnv(config, device=device, autoreset=self.autoreset_mode == AutoresetMode.SAME_STEP)
        self.num_envs = self.env.num_envs
        self.device = self.env.device
        self.copy, self.array, self.episode_statistics, self.render_mode = copy, array, episode_statistics, render_mode
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode, "render_fps": render_fps(config)}
        self.single_observation_space = self.env.single_observation_space
        self.single_action_space = self.env.single_action_space
        self.observation_space = self.env.observation_space
        self.action_space = self.env.action_space
        # NEXT_STEP: envs that ended on the last step, reset by this one (a device mask: no host sync).
        self._pending = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
        self._every_env = torch.ones(self.num_envs, dtype=torch.bool, device=self.device)
        self._episode_start = np.full(self.num_envs, time.perf_counter())

    # ---- conversion to what the caller gets ----------------------------------------------------------
    def _out(self, x):
        if isinstance(x, dict):
            return {k: self._out(v) for k, v in x.items()}
        if self.array == "torch":
            return x.clone() if self.copy else x
        arr = x.detach().cpu().numpy()
        # On the CPU .numpy() shares the env's buffer; on a GPU .cpu() has copied already.
        return arr.copy() if self.copy and self.device.type == "cpu" else arr

    def _mask_out(self, mask: torch.Tensor):
        return mask.clone() if self.array == "torch" else mask.detach().cpu().numpy().copy()

    # ---- the VectorEnv API -------------------------------------------------------------------------
    def reset(self, *, seed=None, options: dict | None = None):
        """Reset the envs of ``options["reset_mask"]`` (all by default); ``seed`` is None, a non-negative int
        (every env restarts that seed's episode stream) or a list of N such ints or Nones (one per env).
        Everything is checked before any env is reset: a refused call changes nothing."""
        mask = self._reset_mask(options)
        seeds = self._checked_seeds(seed)
        if isinstance(seeds, list):
            self._reset_each(seeds, mask)
        else:
            self._reset_some(seeds, mask)
            if seeds is not None:
                super().reset(seed=seeds)  # seeds self.np_random, as gymnasium's vector envs do
        self._pending &= ~mask
        self._episode_start[mask.cpu().numpy()] = time.perf_counter()
        return self._out(self.env._observation()), {}

    def _reset_mask(self, options: dict | None) -> torch.Tensor:
        return to_mask((options or {}).get("reset_mask"), self.num_envs, self.device)

    def _checked_seeds(self, seed):
        """``seed`` as None, a Python int or a list of N Python ints / Nones; a ConfigError for anything else."""
        if not isinstance(seed, (list, tuple)):
            return None if seed is None else check_seed(seed, "reset: seed")
        if len(seed) != self.num_envs:
            raise ConfigError(f"reset: a list of seeds must have one entry per env ({self.num_envs}); got {len(seed)}")
        try:
            return [None if s is None else check_seed(s) for s in seed]
        except ConfigError:
            raise ConfigError(f"reset: a list of seeds must hold non-negative ints or None; got {list(seed)!r}") from None

    def _reset_some(self, seed, mask: torch.Tensor) -> None:
        if seed is not None:
            self.env.reset(seed=seed, mask=mask)
            return
        # An env still at step 0 (auto-reset by SAME_STEP, or just reset) keeps that episode, so a reset()
        # after auto-resets starts no episode that nobody played: env i's episode e stays (seed, i, e).
        self.env.reset(mask=mask & (self.env.state.step != 0))

    def _reset_each(self, seeds: list, mask: torch.Tensor) -> None:
        host_mask = mask.cpu().numpy()
        given = {s for s, m in zip(seeds, host_mask) if m}
        # The unseeded envs first: the env's first unseeded reset draws one seed for every env, which the seeded
        # groups then overwrite; the seeded groups in ascending order, so env.seed ends as the largest.
        for value in sorted(given, key=lambda s: -1 if s is None else s):
            group = torch.as_tensor(host_mask & np.array([s == value for s in seeds]), device=self.device)
            self._reset_some(value, group)

    def step(self, actions):
        actions = to_action_tensor(actions, self.num_envs, self.device)
        obs, reward, terminated, truncated, info = self.env.step(actions)
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            # The envs that ended last step were stepped from their terminal state above; starting their
            # next episode now overwrites that, and reset's kernel clears their flags.
            pending = self._pending
            if self.device.type != "cpu" or bool(pending.any()):  # on the CPU a look is cheaper than a launch
                self.env.start_next_episodes(pending)
                reward.masked_fill_(pending, 0.0)
            torch.logical_or(terminated, truncated, out=self._pending)
        done = terminated | truncated
        out = self._info(info, done)
        obs = self.env._observation()
        return self._out(obs), self._out(reward), self._out(terminated), self._out(truncated), out

    def _info(self, info: dict, done: torch.Tensor) -> dict:
        """The step's info in gymnasium's layout: every key of an ended episode paired with its ``_key`` mask."""
        mask = self._mask_out(done)
        ended = {"episode_return": self._out(info["episode_return"]), "_episode_return": mask,
                 "episode_length": self._out(info["episode_length"]), "_episode_length": mask,
                 "episode_success": self._out(info["episode_success"]), "_episode_success": mask}
        # The reward terms are written for every env on every step, so their masks are all True; nested as
        # SyncVectorEnv nests a dict (a mask beside the dict and beside each entry), which gymnasium's
        # DictInfoToList before 1.4 requires.
        terms = self._out(info["reward_terms"])
        every = self._mask_out(self._every_env)
        out = {"reward_terms": {**terms, **{f"_{name}": every for name in terms}}, "_reward_terms": every, **ended}
        if self.autoreset_mode == AutoresetMode.SAME_STEP:
            out["final_obs"], out["_final_obs"] = self._out(info["final_obs"]), mask
            state = self._out(info["final_state"])
            out["final_state"], out["_final_state"] = {**state, **{f"_{name}": mask for name in state}}, mask
            final_info = {"reward_terms": {**terms, **{f"_{name}": mask for name in terms}}, "_reward_terms": mask,
                          **ended, "is_success": ended["episode_success"], "_is_success": mask}
            out["final_info"], out["_final_info"] = final_info, mask
        if self.episode_statistics:  # reads the done mask on the host: a sync on a GPU, so only when asked
            host_done = done.cpu().numpy()
            if host_done.any():
                out["episode"], out["_episode"] = self._episode_stats(info, host_done), mask
        return out

    def _episode_stats(self, info: dict, host_done: np.ndarray) -> dict:
        """{r, l, t} of the episodes that ended this step (0 elsewhere), as RecordEpisodeStatistics writes them."""
        now = time.perf_counter()
        seconds = np.round(now - self._episode_start, 6)
        self._episode_start[host_done] = now
        returns = info["episode_return"].detach().cpu().numpy().astype(np.float64)
        lengths = info["episode_length"].detach().cpu().numpy().astype(np.int64)
        stats = {"r": np.where(host_done, returns, 0.0), "l": np.where(host_done, lengths, 0),
                 "t": np.where(host_done, seconds, 0.0)}
        if self.array == "torch":
            stats = {k: torch.as_tensor(v, device=self.device) for k, v in stats.items()}
        return stats

    def render(self):
        """A tuple of N RGB uint8 numpy frames (render_mode "rgb_array" or "rgb_array_topdown"), else None."""
        if self.render_mode == "rgb_array":
            return tuple(self.env.render_camera().cpu().numpy())
        if self.render_mode == "rgb_array_topdown":
            return tuple(topdown_frame(self.env, i) for i in range(self.num_envs))
        return None

    def close_extras(self, **kwargs):
        if hasattr(self, "env"):  # gymnasium's __del__ closes an env whose __init__ refused its arguments too
            self.env.close()

