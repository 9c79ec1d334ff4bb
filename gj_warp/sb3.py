"""Stable-Baselines3's ``VecEnv`` over the batched env: ``PPO("MlpPolicy", GroupJoinSB3VecEnv(num_envs=256))``.

SB3 takes a gymnasium env only as single envs stepped one by one in a DummyVecEnv or SubprocVecEnv; this
class hands it the whole batch in one step instead, with SB3's contract:

- numpy in and out: ``step(actions)`` -> ``(obs, rewards, dones, infos)``, rewards float32 and dones bool of
  shape (N,), ``infos`` a list of N dicts;
- SB3's auto-reset: the observation of an env that ended is the first of its next episode; the true last one
  is in its info's ``terminal_observation``, beside ``is_success`` (read by SB3's success rate) and, on every
  step, ``TimeLimit.truncated`` (the episode hit its limit without joining: PPO bootstraps from it);
- ``seed(s)`` gives env i the seed s + i at the next ``reset()``, as DummyVecEnv does; env i's episodes stay
  a function of (seed, i, episode index);
- the N envs are one batched object, so ``get_attr`` reads that object's attribute (one value per env asked),
  and ``set_attr`` / ``env_method`` act on it once and take every env or none (``indices`` None or all N).

The batch runs through gymnasium's face of the env (gj_warp/gym_vector.py, SAME_STEP auto-reset, numpy
copies); every keyword of ``gymnasium.make_vec("gj_warp/GroupJoin-v0", ...)`` but ``autoreset_mode``,
``array``, ``copy`` and ``episode_statistics`` works here. Wrap it in SB3's ``VecMonitor`` for episode returns
in SB3's logs and ``evaluate_policy``. stable-baselines3 is optional (``pip install stable-baselines3``):
importing this module without it is an ImportError that says so.
"""

from __future__ import annotations

from typing import Any

import numpy as np

try:
    from stable_baselines3.common.vec_env import VecEnv
except ImportError as exc:  # SB3 is in the test extra, not a dependency of gj_warp
    raise ImportError("gj_warp.sb3 needs stable-baselines3 (pip install stable-baselines3, or gj_warp[test])") from exc

from gj_warp.config import EnvConfig
from gj_warp.errors import ConfigError
from gj_warp.gym_vector import GroupJoinVectorEnv

_FIXED = ("autoreset_mode", "array", "copy", "episode_statistics")


def _index(obs, i: int):
    """Env i's entry of a batched observation (an array, or a dict of arrays in the camera modes)."""
    if isinstance(obs, dict):
        return {k: v[i].copy() for k, v in obs.items()}
    return obs[i].copy()


class GroupJoinSB3VecEnv(VecEnv):
    """N envs of gj_warp stepped as one batch behind SB3's VecEnv interface (see the module docstring)."""

    def __init__(self, num_envs: int = 64, device: str = "cpu", config: EnvConfig | None = None,
                 render_mode: str | None = None, **overrides):
        fixed = sorted(set(overrides) & set(_FIXED))
        if fixed:
            raise ConfigError(f"GroupJoinSB3VecEnv: {', '.join(fixed)} cannot be chosen: SB3's VecEnv contract fixes "
                              "autoreset_mode=SAME_STEP, array='numpy', copy=True, episode_statistics=False "
                              "(wrap it in VecMonitor for episode statistics)")
        self.venv = GroupJoinVectorEnv(num_envs, device, config, autoreset_mode="SAME_STEP", render_mode=render_mode,
                                       **overrides)
        self._actions: np.ndarray | None = None
        super().__init__(self.venv.num_envs, self.venv.single_observation_space, self.venv.single_action_space)

    # ---- reset and step ----------------------------------------------------------------------------
    def reset(self):
        """Start an episode in every env (an env still at step 0 keeps its episode); the seeds of ``seed()``
        are used once, as in DummyVecEnv. The options of ``set_options`` are dropped: the env takes none."""
        seeds = self._seeds if any(s is not None for s in self._seeds) else None
        obs, _ = self.venv.reset(seed=seeds)
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        if self._actions is None:
            raise ConfigError("GroupJoinSB3VecEnv.step_wait: call step_async(actions) first")
        actions, self._actions = self._actions, None
        obs, reward, terminated, truncated, info = self.venv.step(actions)
        dones = terminated | truncated
        # SB3's meaning of TimeLimit.truncated: the limit ended an episode that did not terminate.
        # is_success on every step, as the single env's info carries it (False until an episode joins)
        infos = [{"TimeLimit.truncated": t, "is_success": False} for t in (truncated & ~terminated).tolist()]
        ended = np.flatnonzero(dones)
        if ended.size:
            success = info["episode_success"]
            for i in ended.tolist():
                infos[i]["terminal_observation"] = _index(info["final_obs"], i)
                infos[i]["is_success"] = bool(success[i])
        return obs, reward.astype(np.float32, copy=False), dones, infos

    def close(self) -> None:
        self.venv.close()

    # ---- the batch as N envs -----------------------------------------------------------------------
    def _indices(self, indices) -> list[int]:
        chosen = list(self._get_indices(indices))
        bad = [i for i in chosen if isinstance(i, bool) or not isinstance(i, (int, np.integer))
               or not 0 <= i < self.num_envs]
        if bad:
            raise ConfigError(f"indices must be ints in [0, {self.num_envs}); got {bad!r}")
        return chosen

    def _all_indices(self, indices, what: str) -> list[int]:
        chosen = self._indices(indices)
        if sorted(chosen) != list(range(self.num_envs)):
            raise ConfigError(f"{what}: the {self.num_envs} envs of GroupJoinSB3VecEnv are one batched env, so it acts "
                              f"on all of them at once; indices must be None or every index; got {chosen!r}")
        return chosen

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        """The batched env's attribute ``attr_name``, once per env asked (an AttributeError if it has none)."""
        chosen = self._indices(indices)
        value = getattr(self.venv, attr_name)
        return [value for _ in chosen]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        """Set ``attr_name`` on the batched env (every env: ``indices`` None or all N)."""
        self._all_indices(indices, "set_attr")
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        """Call the batched env's ``method_name`` once (``indices`` None or all N); its result once per env."""
        chosen = self._all_indices(indices, "env_method")
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result for _ in chosen]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        """No env of the batch sits in a gymnasium wrapper (SB3's VecMonitor wraps the VecEnv instead)."""
        return [False for _ in self._indices(indices)]

    def get_images(self):
        """The N RGB frames of ``render_mode`` ("rgb_array": first-person, "rgb_array_topdown": from above)."""
        frames = self.venv.render()
        return [None] * self.num_envs if frames is None else list(frames)
