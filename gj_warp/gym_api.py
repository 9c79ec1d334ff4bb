"""Gymnasium faces of the simulator, registered as ``gj_warp/GroupJoin-v0``.

- ``gymnasium.make("gj_warp/GroupJoin-v0")``: one env on the CPU that speaks **numpy**
  (gj_warp/gym_single.py; it passes gymnasium's and SB3's ``check_env``).
- ``gymnasium.make_vec("gj_warp/GroupJoin-v0", num_envs=N, device=...)``: the native batched env as a
  ``gymnasium.vector.VectorEnv`` (gj_warp/gym_vector.py): numpy copies and NEXT_STEP auto-reset by default,
  like ``SyncVectorEnv``, so gymnasium's vector wrappers and CleanRL-style loops run on it unchanged;
  ``array="torch", copy=False`` keeps the batch on its device, zero copy.

This module is the public face: the env classes (imported lazily) and the shared names of gj_warp/gym_common.py.
Imports go one way, gym_api -> gym_single / gym_vector -> gym_common: neither env module imports this one.
"""

from __future__ import annotations

from gj_warp.gym_common import ENV_ID, RENDER_MODES, env_config, episode_steps_from, real_array, render_fps  # noqa: F401


def __getattr__(name):
    # The env classes import Warp; keep ``import gj_warp.gym_api`` light, as the registration is.
    if name == "GroupJoinVectorEnv":
        from gj_warp.gym_vector import GroupJoinVectorEnv

        return GroupJoinVectorEnv
    if name == "GroupJoinSingleEnv":
        from gj_warp.gym_single import GroupJoinSingleEnv

        return GroupJoinSingleEnv
    raise AttributeError(f"module 'gj_warp.gym_api' has no attribute {name!r}")
