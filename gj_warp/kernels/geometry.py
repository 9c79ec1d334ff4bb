"""Small vector helpers shared by the kernels, and agent access by index (0 = robot, 1..K = humans)."""

import warp as wp

EPS = wp.constant(1.0e-6)


@wp.func
def unit(v: wp.vec2) -> wp.vec2:
    """v / |v|, and 0 for a (near) zero vector: SPEC §3 defines unit(0) = 0."""
    n = wp.length(v)
    if n < EPS:
        return wp.vec2(0.0, 0.0)
    return v / n


@wp.func
def agent_pos(robot_pos: wp.array(dtype=wp.vec2), human_pos: wp.array2d(dtype=wp.vec2), env: int, a: int) -> wp.vec2:
    if a == 0:
        return robot_pos[env]
    return human_pos[env, a - 1]


@wp.func
def agent_vel(robot_vel: wp.array(dtype=wp.vec2), human_vel: wp.array2d(dtype=wp.vec2), env: int, a: int) -> wp.vec2:
    if a == 0:
        return robot_vel[env]
    return human_vel[env, a - 1]


@wp.func
def set_agent_pos(robot_pos: wp.array(dtype=wp.vec2), human_pos: wp.array2d(dtype=wp.vec2), env: int, a: int, value: wp.vec2):
    if a == 0:
        robot_pos[env] = value
    else:
        human_pos[env, a - 1] = value


@wp.func
def set_agent_vel(robot_vel: wp.array(dtype=wp.vec2), human_vel: wp.array2d(dtype=wp.vec2), env: int, a: int, value: wp.vec2):
    if a == 0:
        robot_vel[env] = value
    else:
        human_vel[env, a - 1] = value
