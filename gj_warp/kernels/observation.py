"""Vector observation (SPEC §6), divided by 10, 8 + 4K floats: C − robot and the wall offsets in the world frame,
then the robot's velocity and each human's offset and velocity in the world frame (the thesis') or in the
robot's frame (forward f, right s: the axes its action thrusts along; p.obs_robot_frame)."""

import warp as wp

from gj_warp.kernels.params import SimParams
from gj_warp.kernels.state import SimState


@wp.func
def to_frame(u: wp.vec2, forward: wp.vec2, robot_frame: int) -> wp.vec2:
    """u in the world frame, or as (u·f, u·s) with s = (f_y, −f_x) when robot_frame != 0."""
    if robot_frame == 0:
        return u
    return wp.vec2(wp.dot(u, forward), u[0] * forward[1] - u[1] * forward[0])


@wp.func
def write_vector_obs(s: SimState, obs: wp.array2d(dtype=wp.float32), env: int, p: SimParams):
    x = s.robot_pos[env]
    c = s.center[env] - x
    v = to_frame(s.robot_vel[env], s.robot_forward[env], p.obs_robot_frame)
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
        rel = to_frame(s.human_pos[env, k] - x, s.robot_forward[env], p.obs_robot_frame)
        hv = to_frame(s.human_vel[env, k], s.robot_forward[env], p.obs_robot_frame)
        obs[env, 8 + 4 * k] = rel[0] * k_scale
        obs[env, 9 + 4 * k] = rel[1] * k_scale
        obs[env, 10 + 4 * k] = hv[0] * k_scale
        obs[env, 11 + 4 * k] = hv[1] * k_scale
