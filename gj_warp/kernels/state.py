"""The batched simulation state and per-step outputs, as structs of arrays (zero-copy views of torch tensors)."""

import warp as wp


@wp.struct
class SimState:
    robot_pos: wp.array(dtype=wp.vec2)
    robot_vel: wp.array(dtype=wp.vec2)
    robot_forward: wp.array(dtype=wp.vec2)
    robot_force: wp.array(dtype=wp.vec2)  # F_robot, the ideal-member force at the robot (SPEC §3)
    human_pos: wp.array2d(dtype=wp.vec2)
    human_vel: wp.array2d(dtype=wp.vec2)
    human_heading: wp.array2d(dtype=wp.float32)
    human_force: wp.array2d(dtype=wp.vec2)  # F_i, cached: it drives the humans in the next step
    human_repulsion: wp.array2d(dtype=wp.float32)  # |F_rep,i|
    center: wp.array(dtype=wp.vec2)
    step: wp.array(dtype=wp.int32)
    episode: wp.array(dtype=wp.int32)  # per-env episode counter: with the seed, it picks the spawn
    episode_return: wp.array(dtype=wp.float32)
    seed: wp.array(dtype=wp.int32)  # per-env base seed of the last reset(seed=...)


@wp.struct
class StepOutputs:
    obs: wp.array2d(dtype=wp.float32)
    reward: wp.array(dtype=wp.float32)
    terms: wp.array2d(dtype=wp.float32)  # (num terms, N), order of gj_warp.config.REWARD_TERMS
    terminated: wp.array(dtype=wp.bool)
    truncated: wp.array(dtype=wp.bool)
    final_obs: wp.array2d(dtype=wp.float32)
    final_return: wp.array(dtype=wp.float32)
    final_length: wp.array(dtype=wp.int32)
    final_success: wp.array(dtype=wp.bool)
    final_robot_pos: wp.array(dtype=wp.vec2)
    final_robot_vel: wp.array(dtype=wp.vec2)
    final_human_pos: wp.array2d(dtype=wp.vec2)
    final_human_vel: wp.array2d(dtype=wp.vec2)
    final_human_heading: wp.array2d(dtype=wp.float32)
    final_center: wp.array(dtype=wp.vec2)
    action_error: wp.array(dtype=wp.int32)  # [0]: envs whose action was not finite; != 0 steps nothing
