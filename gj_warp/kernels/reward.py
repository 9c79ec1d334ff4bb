"""Reward (SPEC §5) from the state after the step, term by term."""

import warp as wp

from gj_warp.kernels.params import SimParams
from gj_warp.kernels.state import SimState, StepOutputs

# Row of each term in StepOutputs.terms; the order of gj_warp.config.REWARD_TERMS.
EGO_POTENTIAL = wp.constant(0)
EGO_BONUS = wp.constant(1)
SPEED_COST = wp.constant(2)
STEP_COST = wp.constant(3)
HUMAN_DISPLACEMENT = wp.constant(4)
PERSONAL_SPACE_INTRUSION = wp.constant(5)
SUCCESS = wp.constant(6)
PROGRESS = wp.constant(7)
INTRUSION_STEP = wp.constant(8)


@wp.func
def write_reward(s: SimState, out: StepOutputs, env: int, success: bool, prev_distance: float, p: SimParams) -> float:
    """r = w_e·E + (1 − w_e)·A + progress − intrusion step (+1 on success); each weighted term goes to
    out.terms, their sum is returned. prev_distance is |robot − C| before the step (for the progress potential)."""
    v = s.robot_vel[env]
    robot = s.robot_pos[env]
    potential = wp.dot(v, s.robot_force[env])
    w_e = p.egoism_weight
    bonus = float(0.0)
    if potential > 0.0:
        bonus = p.bonus + p.bonus_per_potential * potential
    displacement = float(0.0)
    intrusion = float(0.0)
    inside = float(0.0)
    for k in range(p.num_humans):
        displacement -= p.potential_gain * wp.dot(s.human_force[env, k], s.human_vel[env, k])
        intrusion -= s.human_repulsion[env, k] / p.intrusion_scale
        if wp.length(s.human_pos[env, k] - robot) < p.personal_radius:
            inside = 1.0
    succ = float(0.0)
    if success:
        succ = p.success_reward
    t0 = w_e * p.potential_gain * potential
    t1 = w_e * bonus
    t2 = -w_e * p.speed_cost * wp.dot(v, v)
    t3 = -w_e * p.step_cost
    t4 = (1.0 - w_e) * displacement
    t5 = (1.0 - w_e) * intrusion
    t7 = p.progress_gain * (prev_distance - wp.length(robot - s.center[env]))
    t8 = -p.intrusion_step_cost * inside
    out.terms[EGO_POTENTIAL, env] = t0
    out.terms[EGO_BONUS, env] = t1
    out.terms[SPEED_COST, env] = t2
    out.terms[STEP_COST, env] = t3
    out.terms[HUMAN_DISPLACEMENT, env] = t4
    out.terms[PERSONAL_SPACE_INTRUSION, env] = t5
    out.terms[SUCCESS, env] = succ
    out.terms[PROGRESS, env] = t7
    out.terms[INTRUSION_STEP, env] = t8
    return t0 + t1 + t2 + t3 + t4 + t5 + succ + t7 + t8
