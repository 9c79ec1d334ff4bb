"""Robot dynamics (SPEC §2): the action accelerates the robot in its own frame; it never steers its heading."""

import warp as wp

from gj_warp.kernels.params import SimParams
from gj_warp.kernels.state import SimState


@wp.func
def move_robot(s: SimState, env: int, action: wp.vec2, p: SimParams):
    a_fwd = wp.clamp(action[0], -1.0, 1.0)
    a_side = wp.clamp(action[1], -1.0, 1.0)
    f = s.robot_forward[env]
    right = wp.vec2(f[1], -f[0])
    v = s.robot_vel[env] + p.accel_per_step * (a_fwd * f + a_side * right)
    if wp.dot(v, v) > p.soft_speed_sq:
        v = v * p.soft_speed_decay
    s.robot_vel[env] = v
    s.robot_pos[env] = s.robot_pos[env] + v * p.dt
