"""Slow, obviously-correct NumPy references of SPEC §2-6, one env at a time, in float64."""

from __future__ import annotations

import numpy as np

ROBOT_RADIUS, HUMAN_RADIUS = 0.25, 0.28
PUBLIC, SOCIAL, PERSONAL = 8.0, 5.0, 1.2
SETTLED_BAND, FORCE_SCALE, DRAG = 0.1, 30.0, 10.0
EPS = 1e-6
CAMERA_AHEAD = 0.1  # the eye sits 0.1 m ahead of the robot centre (SPEC §6)


def unit(v):
    n = np.linalg.norm(v)
    return np.zeros(2) if n < EPS else v / n


def agents(robot_pos, human_pos):
    """Agent positions, robot first, as a (K+1, 2) array."""
    return np.vstack([robot_pos[None], human_pos])


def ospace_count(pos, center, r_o):
    radii = np.array([ROBOT_RADIUS] + [HUMAN_RADIUS] * (len(pos) - 1))
    return int(np.sum(np.linalg.norm(pos - center, axis=1) < r_o + radii))


def territorial_force(pos, a, center, r_o):
    """(F, |F_rep|, heading direction) on agent a from all other agents (SPEC §3)."""
    r = pos[a]
    others = [pos[b] for b in range(len(pos)) if b != a]
    d = [np.linalg.norm(o - r) for o in others]
    pub = [o for o, di in zip(others, d) if di < PUBLIC]
    soc = [o for o, di in zip(others, d) if di < SOCIAL]
    pers = [(o, di) for o, di in zip(others, d) if di < PERSONAL]
    f_rep = np.zeros(2)
    if pers:
        d_min = min(di for _, di in pers)
        f_rep = -(PERSONAL - d_min) ** 2 * unit(sum(o - r for o, _ in pers))
    f_eq = np.zeros(2)
    if soc:
        c = (r + sum(soc)) / (len(soc) + 1)
        m = np.mean([np.linalg.norm(o - c) for o in soc])
        if np.linalg.norm(c - r) > EPS:
            f_eq = (1 - m / np.linalg.norm(c - r)) * (c - r)
    alpha = len(pub) / (ospace_count(pos, center, r_o) + 1)
    f_coh = np.zeros(2)
    dc = np.linalg.norm(center - r)
    if dc > EPS:
        f_coh = alpha * (1 - r_o / dc) * (center - r)
    settled = abs(dc - r_o) < SETTLED_BAND
    force = unit(f_rep) + (0 if settled else 2 * unit(f_coh) + unit(f_eq))
    heading = sum((o - r for o in soc), np.zeros(2)) + sum((o - r for o in pub), np.zeros(2))
    return force, np.linalg.norm(f_rep), heading


def derived(st, r_o):
    """Recompute robot forward, F_robot, F_i, |F_rep,i| and headings in place (SPEC §2-3)."""
    pos = agents(st["robot_pos"], st["human_pos"])
    to_c = st["center"] - st["robot_pos"]
    if np.linalg.norm(to_c) > EPS:
        st["robot_forward"] = to_c / np.linalg.norm(to_c)
    st["robot_force"] = territorial_force(pos, 0, st["center"], r_o)[0]
    k = len(st["human_pos"])
    st["human_force"] = np.zeros((k, 2))
    st["human_repulsion"] = np.zeros(k)
    for i in range(k):
        f, rep, hd = territorial_force(pos, i + 1, st["center"], r_o)
        st["human_force"][i], st["human_repulsion"][i] = f, rep
        if np.linalg.norm(hd) > EPS:
            st["human_heading"][i] = np.arctan2(hd[1], hd[0])
    return st


def contacts(pos, vel, L):
    """One pass over the pairs (robot, h0), (robot, h1), ..., (h0, h1), ..., then the walls (SPEC §4)."""
    radii = [ROBOT_RADIUS] + [HUMAN_RADIUS] * (len(pos) - 1)
    for a in range(len(pos)):
        for b in range(a + 1, len(pos)):
            delta = pos[b] - pos[a]
            d = np.linalg.norm(delta)
            overlap = radii[a] + radii[b] - d
            if overlap > 0:
                n = delta / d if d > EPS else np.array([1.0, 0.0])
                pos[a] = pos[a] - 0.5 * overlap * n
                pos[b] = pos[b] + 0.5 * overlap * n
                van, vbn = vel[a] @ n, vel[b] @ n
                if van - vbn > 0:
                    mean = 0.5 * (van + vbn)
                    vel[a] = vel[a] + (mean - van) * n
                    vel[b] = vel[b] + (mean - vbn) * n
    for a in range(len(pos)):
        lim = L - radii[a]
        for ax in range(2):
            if pos[a, ax] > lim:
                pos[a, ax] = lim
                vel[a, ax] = min(vel[a, ax], 0.0)
            if pos[a, ax] < -lim:
                pos[a, ax] = -lim
                vel[a, ax] = max(vel[a, ax], 0.0)
    return pos, vel


def reward(st, success, w, prev_distance):
    """The weighted terms of SPEC §5 (and the polite preset's two) at the state after the step."""
    v = st["robot_vel"]
    p = v @ st["robot_force"]
    w_e = w.egoism_weight
    bonus = (w.bonus + w.bonus_per_potential * p) if p > 0 else 0.0
    disp = -w.potential_gain * sum(st["human_force"][i] @ st["human_vel"][i] for i in range(len(st["human_vel"])))
    intr = -sum(st["human_repulsion"]) / 3.8
    return {
        "ego_potential": w_e * w.potential_gain * p,
        "ego_bonus": w_e * bonus,
        "speed_cost": -w_e * w.speed_cost * (v @ v),
        "step_cost": -w_e * w.step_cost,
        "human_displacement": (1 - w_e) * disp,
        "personal_space_intrusion": (1 - w_e) * intr,
        "success": 1.0 if success else 0.0,
        "progress": w.progress_gain * (prev_distance - np.linalg.norm(st["robot_pos"] - st["center"])),
        "intrusion_step": -w.intrusion_step_cost * float(
            any(np.linalg.norm(h - st["robot_pos"]) < 1.2 for h in st["human_pos"])),
    }


def vector_obs(st, L, frame="world"):
    """SPEC §6's vector observation; with frame 'robot' the velocities and human offsets as (u·f, u·s)."""
    f = st["robot_forward"]
    rotate = (lambda u: np.array([u @ f, u[0] * f[1] - u[1] * f[0]])) if frame == "robot" else (lambda u: u)
    x, v = st["robot_pos"], rotate(st["robot_vel"])
    parts = [st["center"] - x, [x[0] + L, x[0] - L, x[1] + L, x[1] - L], v]
    for i in range(len(st["human_pos"])):
        parts += [rotate(st["human_pos"][i] - x), rotate(st["human_vel"][i])]
    return np.concatenate([np.asarray(p, dtype=np.float64) for p in parts]) / 10.0


def step(st, action, cfg):
    """One step of SPEC §5 for one env; returns (new state, reward terms, terminated, truncated, obs)."""
    st = {k: np.array(v, dtype=np.float64) for k, v in st.items()}
    prev_distance = np.linalg.norm(st["robot_pos"] - st["center"])
    a = np.clip(action, -1, 1)
    f = st["robot_forward"]
    s = np.array([f[1], -f[0]])
    v = st["robot_vel"] + 0.05 * (a[0] * f + a[1] * s)
    if v @ v > 25:
        v = v * 0.95
    st["robot_vel"] = v
    st["robot_pos"] = st["robot_pos"] + v * cfg.dt
    for i in range(len(st["human_pos"])):
        hv = (st["human_vel"][i] + FORCE_SCALE * unit(st["human_force"][i]) * cfg.dt) / (1 + DRAG * cfg.dt)
        st["human_vel"][i] = hv
        st["human_pos"][i] = st["human_pos"][i] + hv * cfg.dt
    pos, vel = contacts(agents(st["robot_pos"], st["human_pos"]), agents(st["robot_vel"], st["human_vel"]), cfg.room_half_size)
    st["robot_pos"], st["human_pos"] = pos[0], pos[1:]
    st["robot_vel"], st["human_vel"] = vel[0], vel[1:]
    st["step"] = st["step"] + 1
    derived(st, cfg.ospace_radius)
    success = np.linalg.norm(st["robot_pos"] - st["center"]) < cfg.ospace_radius
    terms = reward(st, success, cfg.reward, prev_distance)
    truncated = (st["step"] >= cfg.episode_steps) and not success
    return st, terms, bool(success), bool(truncated), vector_obs(st, cfg.room_half_size, cfg.obs_frame)
