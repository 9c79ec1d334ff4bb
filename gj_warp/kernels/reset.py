"""Spawning episodes (SPEC §1) with counter-based randomness: env i's episode e depends only on (seed, i, e)."""

import warp as wp

from gj_warp.kernels.params import SimParams
from gj_warp.kernels.state import SimState

MAX_ROBOT_TRIES = wp.constant(64)


@wp.func
def episode_rng(seed: int, env: int, episode: int) -> wp.uint32:
    return wp.rand_init(wp.int32(wp.rand_init(seed, env)), episode)


@wp.func
def spawn(s: SimState, env: int, demo_starts: wp.array(dtype=wp.vec2), p: SimParams):
    """Place the group and the robot for episode s.episode[env]; all velocities 0, step 0."""
    center = wp.vec2(0.0, 0.0)
    theta = float(0.0)
    robot = demo_starts[env % demo_starts.shape[0]]
    if p.spawn_demo == 0:
        rng = episode_rng(s.seed[env], env, s.episode[env])
        center = wp.vec2(wp.randf(rng, -p.center_range, p.center_range), wp.randf(rng, -p.center_range, p.center_range))
        theta = wp.randf(rng, 0.0, 2.0 * wp.pi)
        robot = wp.vec2(wp.randf(rng, -p.robot_range, p.robot_range), wp.randf(rng, -p.robot_range, p.robot_range))
        for _try in range(MAX_ROBOT_TRIES):
            if wp.length(robot - center) < p.min_start_distance:
                robot = wp.vec2(wp.randf(rng, -p.robot_range, p.robot_range), wp.randf(rng, -p.robot_range, p.robot_range))
        # Practically unreachable (each try fails with probability < 0.1): push the last sample out radially.
        offset = robot - center
        if wp.length(offset) < p.min_start_distance:
            direction = wp.vec2(1.0, 0.0)
            if wp.length(offset) > 1.0e-6:
                direction = wp.normalize(offset)
            robot = center + p.min_start_distance * direction
    s.center[env] = center
    for k in range(p.num_humans):
        angle = theta + 2.0 * wp.pi * float(k) / float(p.num_humans)
        s.human_pos[env, k] = center + p.ospace_radius * wp.vec2(wp.cos(angle), wp.sin(angle))
        s.human_vel[env, k] = wp.vec2(0.0, 0.0)
        s.human_heading[env, k] = angle + wp.pi  # facing the centre until the forces say otherwise
    s.robot_pos[env] = robot
    s.robot_vel[env] = wp.vec2(0.0, 0.0)
    s.robot_forward[env] = wp.vec2(1.0, 0.0)  # replaced by unit(C − robot) in update_derived
    s.step[env] = 0
    s.episode_return[env] = 0.0
