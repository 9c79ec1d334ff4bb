"""Gymnasium faces of the simulator, registered as ``gj_warp/GroupJoin-v0``.

- ``gymnasium.make("gj_warp/GroupJoin-v0")``: one env on the CPU that speaks **numpy**
  (gj_warp/gym_single.py; it passes gymnasium's and SB3's ``check_env``).
- ``gymnasium.make_vec("gj_warp/GroupJoin-v0", num_envs=N, device=...)``: the native batched env as a
  ``gymnasium.vector.VectorEnv`` (gj_warp/gym_vector.py): numpy copies and NEXT_STEP auto-reset by default,
  like ``SyncVectorEnv``, so gymnasium's vector wrappers and CleanRL-style loops run on it unchanged;
  ``array="torch", copy=False`` keeps the batch on its device, zero copy.

This module holds what both share: building the EnvConfig from make()'s keyword arguments, with a
ConfigError naming what was expected where gymnasium would otherwise pass a TypeError through.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from gj_warp.config import EnvConfig
from gj_warp.errors import ActionError, ConfigError

ENV_ID = "gj_warp/GroupJoin-v0"
RENDER_MODES = ["rgb_array", "rgb_array_topdown"]
"""``rgb_array``: the robot's first-person camera frame; ``rgb_array_topdown``: the scene from above (gj_warp/topdown.py)."""

_FIELDS = tuple(f.name for f in dataclasses.fields(EnvConfig))


def env_config(num_envs: int, config: EnvConfig | None, overrides: dict, where: str) -> EnvConfig:
    """``config`` (default EnvConfig()) with ``num_envs`` and the EnvConfig fields in ``overrides``."""
    if config is not None and not isinstance(config, EnvConfig):
        raise ConfigError(f"{where}: config must be an EnvConfig; got {type(config).__name__}")
    unknown = sorted(set(overrides) - set(_FIELDS))
    if unknown:
        raise ConfigError(f"{where}: unknown keyword argument(s) {', '.join(map(repr, unknown))}; "
                          f"allowed: the EnvConfig fields {', '.join(f for f in _FIELDS if f != 'num_envs')}")
    base = config if config is not None else EnvConfig()
    return base.replace(num_envs=num_envs, **overrides)


def episode_steps_from(max_episode_steps, overrides: dict, where: str) -> dict:
    """``overrides`` with gymnasium's ``max_episode_steps`` turned into the env's own ``episode_steps``.

    The env truncates its episodes itself (and says whether it succeeded on that step), so the two names
    must be one number: both given and different is a ConfigError rather than two silent limits.
    """
    if max_episode_steps is None:
        return overrides
    given = overrides.get("episode_steps")
    if given is not None and given != max_episode_steps:
        raise ConfigError(f"{where}: max_episode_steps={max_episode_steps!r} and episode_steps={given!r} disagree; "
                          "give one (they are the same limit: the env truncates its episodes itself)")
    return {**overrides, "episode_steps": max_episode_steps}


def real_array(value, noun: str, expected: str) -> np.ndarray:
    """``value`` as a numpy array of real numbers, or an ActionError '<noun> must be <expected>; got ...'."""
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError) as exc:
        raise ActionError(f"{noun} must be {expected}; got {type(value).__name__}") from exc
    if arr.dtype.kind not in "iuf":
        raise ActionError(f"{noun} must be {expected}; got dtype {arr.dtype}")
    return arr


def render_fps(config: EnvConfig) -> int:
    """Frames per second of a video with one frame per step: 1 / dt, rounded."""
    return max(1, round(1.0 / config.dt))


def __getattr__(name):
    # The env classes import Warp; keep ``import gj_warp.gym_api`` light, as the registration is.
    if name == "GroupJoinVectorEnv":
        from gj_warp.gym_vector import GroupJoinVectorEnv

        return GroupJoinVectorEnv
    if name == "GroupJoinSingleEnv":
        from gj_warp.gym_single import GroupJoinSingleEnv

        return GroupJoinSingleEnv
    raise AttributeError(f"module 'gj_warp.gym_api' has no attribute {name!r}")
