"""What the gymnasium faces (gj_warp/gym_single.py, gj_warp/gym_vector.py) share: the env id and render modes,
building the EnvConfig from make()'s keyword arguments, the episode limit's two names, and the checks whose
ConfigError names what was expected where gymnasium would otherwise pass a TypeError through.

Imports go one way: gym_api -> gym_single / gym_vector -> gym_common (as gymnasium/vector's envs import
gymnasium.vector.utils, never the package that exports them).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from gj_warp.config import EnvConfig
from gj_warp.errors import ActionError, ConfigError, UnknownKeywordError

ENV_ID = "gj_warp/GroupJoin-v0"
RENDER_MODES = ["rgb_array", "rgb_array_topdown"]
"""``rgb_array``: the robot's first-person camera frame; ``rgb_array_topdown``: the scene from above (gj_warp/topdown.py)."""

_FIELDS = tuple(f.name for f in dataclasses.fields(EnvConfig))


def env_config(num_envs: int, config: EnvConfig | None, overrides: dict, where: str) -> EnvConfig:
    """``config`` (default EnvConfig()) with ``num_envs`` and the EnvConfig fields in ``overrides``."""
    if config is not None and not isinstance(config, EnvConfig):
        raise ConfigError(f"{where}: config must be an EnvConfig; got {type(config).__name__}")
    unknown = [name for name in overrides if name not in _FIELDS]
    if unknown:  # Python's own wording names the first one
        raise UnknownKeywordError(f"{where}() got an unexpected keyword argument {unknown[0]!r}; allowed: the EnvConfig "
                                  f"fields {', '.join(f for f in _FIELDS if f != 'num_envs')}")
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


def check_render_mode(render_mode, where: str) -> None:
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise ConfigError(f"{where}: render_mode={render_mode!r} is not allowed; choose None or one of "
                          f"{', '.join(map(repr, RENDER_MODES))}")


def topdown_frame(env, index: int, size: int = 256) -> np.ndarray:
    """Env ``index`` seen from above, RGB uint8 (size, size, 3), on a fixed view of the spawn area (a video
    whose frame followed the agents would hide their motion)."""
    from gj_warp.topdown import draw_topdown  # OpenCV and the renderer's colours: only when a frame is drawn

    c, s = env.config, env.state
    half = min(max(c.robot_range, c.center_range + c.ospace_radius) + 2.0, c.room_half_size + 0.5)
    return draw_topdown(s.robot_pos[index], s.robot_forward[index], s.human_pos[index], s.human_heading[index],
                        s.center[index], size=size, view_center=(0.0, 0.0), half_extent=half,
                        ospace_radius=c.ospace_radius, fov_deg=c.camera_fov_deg, room_half_size=c.room_half_size)
