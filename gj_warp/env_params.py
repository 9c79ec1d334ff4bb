"""The physics kernels' parameter struct, built once from an EnvConfig; the constants are SPEC §1-6."""

from __future__ import annotations

from gj_warp.config import EnvConfig
from gj_warp.kernels.params import SimParams

ROBOT_RADIUS = 0.25
HUMAN_RADIUS = 0.28


def make_params(config: EnvConfig) -> SimParams:
    """The kernels' parameter struct; the constants are SPEC §1-6."""
    w = config.reward
    p = SimParams()
    p.num_humans = config.num_humans
    p.episode_steps = config.episode_steps
    p.dt = config.dt
    p.room_half_size = config.room_half_size
    p.robot_radius = ROBOT_RADIUS
    p.human_radius = HUMAN_RADIUS
    p.ospace_radius = config.ospace_radius
    p.spawn_demo = int(config.spawn == "demo")
    p.center_range = config.center_range
    p.robot_range = config.robot_range
    p.min_start_distance = config.min_start_distance
    p.public_radius, p.social_radius, p.personal_radius = 8.0, 5.0, 1.2
    p.settled_band = 0.1
    p.force_scale, p.drag = 30.0, 10.0
    p.accel_per_step, p.soft_speed_sq, p.soft_speed_decay = 0.05, 25.0, 0.95
    p.egoism_weight = w.egoism_weight
    p.potential_gain = w.potential_gain
    p.bonus = w.bonus
    p.bonus_per_potential = w.bonus_per_potential
    p.speed_cost = w.speed_cost
    p.step_cost = w.step_cost
    p.progress_gain = w.progress_gain
    p.intrusion_step_cost = w.intrusion_step_cost
    p.intrusion_scale = 3.8
    p.success_reward = 1.0
    p.obs_scale = 0.1
    p.obs_robot_frame = int(config.obs_frame == "robot")
    return p
