"""Vector observation (SPEC §6): world frame, divided by 10, 8 + 4K floats."""

import warp as wp

from gj_warp.kernels.params import SimParams
from gj_warp.kernels.state import SimState


@wp.func
def write_vector_obs(s: SimState, obs: wp.array2d(dtype=wp.float32), env: int, p: SimParams):
    x = s.robot_pos[env]
    c = s.center[env] - x
    v = s.robot_vel[env]
    L = p.room_half_size
    k_scale = p.obs_scale
    obs[env, 0] = c[0] * k_scale
    obs[env, 1] = c[1] * k_scale
    obs[env, 2] = (x[0] + L) * k_scale
    obs[env, 3] = (x[0] - L) * k_scale
    obs[env, 4] = (x[1] + L) * k_scale
    obs[env, 5] = (x[1] - L) * k_scale
    obs[env, 6] = v[0] * k_scale
    obs[env, 7] = v[1] * k_scale
    for k in range(p.num_humans):
        rel = s.human_pos[env, k] - x
        hv = s.human_vel[env, k]
        obs[env, 8 + 4 * k] = rel[0] * k_scale
        obs[env, 9 + 4 * k] = rel[1] * k_scale
        obs[env, 10 + 4 * k] = hv[0] * k_scale
        obs[env, 11 + 4 * k] = hv[1] * k_scale
