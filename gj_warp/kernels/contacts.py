"""Contacts and walls (SPEC §4): one pass over the pairs in a fixed order, then the walls."""

import warp as wp

from gj_warp.kernels.geometry import EPS, agent_pos, agent_vel, set_agent_pos, set_agent_vel
from gj_warp.kernels.params import SimParams
from gj_warp.kernels.state import SimState


@wp.func
def agent_radius(a: int, p: SimParams) -> float:
    if a == 0:
        return p.robot_radius
    return p.human_radius


@wp.func
def resolve_pair(s: SimState, env: int, a: int, b: int, p: SimParams):
    """Push an overlapping pair apart equally; if closing, both take the mean normal velocity (equal masses)."""
    pa = agent_pos(s.robot_pos, s.human_pos, env, a)
    pb = agent_pos(s.robot_pos, s.human_pos, env, b)
    delta = pb - pa
    d = wp.length(delta)
    overlap = agent_radius(a, p) + agent_radius(b, p) - d
    if overlap > 0.0:
        n = wp.vec2(1.0, 0.0)
        if d > EPS:
            n = delta / d
        set_agent_pos(s.robot_pos, s.human_pos, env, a, pa - 0.5 * overlap * n)
        set_agent_pos(s.robot_pos, s.human_pos, env, b, pb + 0.5 * overlap * n)
        va = agent_vel(s.robot_vel, s.human_vel, env, a)
        vb = agent_vel(s.robot_vel, s.human_vel, env, b)
        van = wp.dot(va, n)
        vbn = wp.dot(vb, n)
        if van - vbn > 0.0:
            mean = 0.5 * (van + vbn)
            set_agent_vel(s.robot_vel, s.human_vel, env, a, va + (mean - van) * n)
            set_agent_vel(s.robot_vel, s.human_vel, env, b, vb + (mean - vbn) * n)


@wp.func
def clamp_to_walls(s: SimState, env: int, a: int, p: SimParams):
    """Keep the agent inside |x|, |y| ≤ L − radius, zeroing the velocity component into the wall."""
    limit = p.room_half_size - agent_radius(a, p)
    x = agent_pos(s.robot_pos, s.human_pos, env, a)
    v = agent_vel(s.robot_vel, s.human_vel, env, a)
    for axis in range(2):
        if x[axis] > limit:
            x[axis] = limit
            if v[axis] > 0.0:
                v[axis] = 0.0
        if x[axis] < -limit:
            x[axis] = -limit
            if v[axis] < 0.0:
                v[axis] = 0.0
    set_agent_pos(s.robot_pos, s.human_pos, env, a, x)
    set_agent_vel(s.robot_vel, s.human_vel, env, a, v)


@wp.func
def resolve_contacts(s: SimState, env: int, p: SimParams):
    n_agents = p.num_humans + 1
    for a in range(n_agents):
        for b in range(a + 1, n_agents):
            resolve_pair(s, env, a, b, p)
    for a in range(n_agents):
        clamp_to_walls(s, env, a, p)
