"""Territorial social force model (SPEC §3), for humans and for the robot's ideal-member force."""

import warp as wp

from gj_warp.kernels.geometry import EPS, agent_pos, unit
from gj_warp.kernels.params import SimParams
from gj_warp.kernels.state import SimState


@wp.func
def ospace_overlap_count(s: SimState, env: int, p: SimParams) -> int:
    """n_o: agents (robot and humans) whose disc overlaps the o-space disc around C."""
    c = s.center[env]
    n = int(0)
    if wp.length(s.robot_pos[env] - c) < p.ospace_radius + p.robot_radius:
        n += 1
    for k in range(p.num_humans):
        if wp.length(s.human_pos[env, k] - c) < p.ospace_radius + p.human_radius:
            n += 1
    return n


@wp.func
def equality_force(s: SimState, env: int, a: int, r: wp.vec2, sum_soc: wp.vec2, n_soc: int, p: SimParams) -> wp.vec2:
    """F_eq = (1 − m/|c − r|)(c − r) on agent a at r, from the sum of its social neighbours' offsets r_j − r.

    Computed from offsets to r, never from absolute positions: near a wall (|x| ≈ 24 m) float32 rounds an
    absolute centroid by up to ~1e-6 m (half an ulp), as much as EPS, which turned the exact zero of a lone
    neighbour (c the midpoint, m = |c − r|) into a unit vector of arbitrary sign. From offsets, c − r = δ/2
    and m = |δ − δ/2| are the same float, so F_eq is exactly 0 as SPEC §3 has it.
    """
    to_c = sum_soc / float(n_soc + 1)
    dist_c = wp.length(to_c)
    if dist_c <= EPS:
        return wp.vec2(0.0, 0.0)  # SPEC §3: 0 when |c − r| ~ 0
    spread = float(0.0)
    for b in range(p.num_humans + 1):
        if b != a:
            delta = agent_pos(s.robot_pos, s.human_pos, env, b) - r
            if wp.length(delta) < p.social_radius:
                spread += wp.length(delta - to_c)
    spread = spread / float(n_soc)
    return (1.0 - spread / dist_c) * to_c


@wp.func
def territorial_force(s: SimState, env: int, a: int, n_overlap: int, p: SimParams):
    """Force on agent a (0 = robot, k + 1 = human k) from every other agent.

    Returns (F, |F_rep|, heading direction). F = 2·unit(F_coh) + unit(F_eq) + unit(F_rep), without the
    cohesion and equality terms while the agent is settled on the ring.
    """
    r = agent_pos(s.robot_pos, s.human_pos, env, a)
    center = s.center[env]
    n_pub = int(0)
    n_soc = int(0)
    n_pers = int(0)
    sum_pub = wp.vec2(0.0, 0.0)
    sum_soc = wp.vec2(0.0, 0.0)
    sum_pers = wp.vec2(0.0, 0.0)
    d_min = float(1.0e30)
    for b in range(p.num_humans + 1):
        if b != a:
            delta = agent_pos(s.robot_pos, s.human_pos, env, b) - r
            d = wp.length(delta)
            if d < p.public_radius:
                n_pub += 1
                sum_pub += delta
            if d < p.social_radius:
                n_soc += 1
                sum_soc += delta
            if d < p.personal_radius:
                n_pers += 1
                sum_pers += delta
                d_min = wp.min(d_min, d)

    f_rep = wp.vec2(0.0, 0.0)
    if n_pers > 0:
        gap = p.personal_radius - d_min
        f_rep = -(gap * gap) * unit(sum_pers)
    force = unit(f_rep)

    to_center = center - r
    dist_center = wp.length(to_center)
    settled = wp.abs(dist_center - p.ospace_radius) < p.settled_band
    if not settled:
        if n_soc > 0:
            force += unit(equality_force(s, env, a, r, sum_soc, n_soc, p))
        alpha = float(n_pub) / float(n_overlap + 1)
        if dist_center > EPS:
            force += 2.0 * unit(alpha * (1.0 - p.ospace_radius / dist_center) * to_center)
    return force, wp.length(f_rep), sum_soc + sum_pub


@wp.func
def update_derived(s: SimState, env: int, p: SimParams):
    """Recompute what follows from positions: robot forward, F_robot, every F_i and |F_rep,i|, headings."""
    to_center = s.center[env] - s.robot_pos[env]
    dist = wp.length(to_center)
    if dist > EPS:
        s.robot_forward[env] = to_center / dist
    n_overlap = ospace_overlap_count(s, env, p)
    f_robot, rep_robot, dir_robot = territorial_force(s, env, 0, n_overlap, p)
    s.robot_force[env] = f_robot
    for k in range(p.num_humans):
        f, rep, heading_dir = territorial_force(s, env, k + 1, n_overlap, p)
        s.human_force[env, k] = f
        s.human_repulsion[env, k] = rep
        if wp.length(heading_dir) > EPS:
            s.human_heading[env, k] = wp.atan2(heading_dir[1], heading_dir[0])


@wp.func
def move_humans(s: SimState, env: int, p: SimParams):
    """Mass-1 humans driven by their cached force: v = (v + scale·unit(F)·dt) / (1 + drag·dt); r += v·dt."""
    for k in range(p.num_humans):
        v = (s.human_vel[env, k] + p.force_scale * unit(s.human_force[env, k]) * p.dt) / (1.0 + p.drag * p.dt)
        s.human_vel[env, k] = v
        s.human_pos[env, k] = s.human_pos[env, k] + v * p.dt
