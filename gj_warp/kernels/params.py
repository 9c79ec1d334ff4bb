"""Parameters of the simulation, one struct built once from the config and passed to every kernel."""

import warp as wp


@wp.struct
class SimParams:
    num_humans: wp.int32
    episode_steps: wp.int32
    dt: wp.float32
    room_half_size: wp.float32
    robot_radius: wp.float32
    human_radius: wp.float32
    ospace_radius: wp.float32
    # spawn (SPEC §1)
    spawn_demo: wp.int32
    center_range: wp.float32
    robot_range: wp.float32
    min_start_distance: wp.float32
    # social force model (SPEC §3)
    public_radius: wp.float32
    social_radius: wp.float32
    personal_radius: wp.float32
    settled_band: wp.float32
    force_scale: wp.float32
    drag: wp.float32
    # robot (SPEC §2)
    accel_per_step: wp.float32
    soft_speed_sq: wp.float32
    soft_speed_decay: wp.float32
    # reward (SPEC §5)
    egoism_weight: wp.float32
    potential_gain: wp.float32
    bonus: wp.float32
    bonus_per_potential: wp.float32
    speed_cost: wp.float32
    step_cost: wp.float32
    progress_gain: wp.float32
    intrusion_step_cost: wp.float32
    intrusion_scale: wp.float32
    success_reward: wp.float32
    obs_scale: wp.float32
    obs_robot_frame: wp.int32
