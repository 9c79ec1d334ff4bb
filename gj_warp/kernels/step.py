"""The kernels the environment launches: step, auto-reset, reset by mask, re-derive after set_state.

One thread per environment: with K ≤ 8 agents the whole step of SPEC §5 stays in one thread's registers
and L1, so a step is a single launch (two in camera modes, where frames are rendered between physics and
auto-reset).
"""

import warp as wp

from gj_warp.kernels.contacts import resolve_contacts
from gj_warp.kernels.observation import write_vector_obs
from gj_warp.kernels.params import SimParams
from gj_warp.kernels.reset import spawn
from gj_warp.kernels.reward import write_reward
from gj_warp.kernels.robot import move_robot
from gj_warp.kernels.social_force import move_humans, update_derived
from gj_warp.kernels.state import SimState, StepOutputs

wp.set_module_options({"enable_backward": False})


@wp.func
def finish_episode(s: SimState, out: StepOutputs, env: int, p: SimParams):
    """Keep the ended episode's last observation and state in the final_* buffers."""
    for j in range(8 + 4 * p.num_humans):
        out.final_obs[env, j] = out.obs[env, j]
    out.final_robot_pos[env] = s.robot_pos[env]
    out.final_robot_vel[env] = s.robot_vel[env]
    out.final_center[env] = s.center[env]
    for k in range(p.num_humans):
        out.final_human_pos[env, k] = s.human_pos[env, k]
        out.final_human_vel[env, k] = s.human_vel[env, k]
        out.final_human_heading[env, k] = s.human_heading[env, k]


@wp.func
def start_episode(s: SimState, out: StepOutputs, env: int, demo_starts: wp.array(dtype=wp.vec2), p: SimParams):
    spawn(s, env, demo_starts, p)
    update_derived(s, env, p)
    write_vector_obs(s, out.obs, env, p)


@wp.kernel
def check_actions_kernel(actions: wp.array(dtype=wp.vec2), out: StepOutputs):
    """Count envs with non-finite actions; the step kernel steps nothing while the count is not 0."""
    env = wp.tid()
    a = actions[env]
    if not (wp.isfinite(a[0]) and wp.isfinite(a[1])):
        wp.atomic_add(out.action_error, 0, 1)


@wp.kernel
def step_kernel(
    s: SimState,
    out: StepOutputs,
    actions: wp.array(dtype=wp.vec2),
    demo_starts: wp.array(dtype=wp.vec2),
    p: SimParams,
    autoreset: int,
):
    env = wp.tid()
    if out.action_error[0] != 0:
        return
    prev_distance = wp.length(s.robot_pos[env] - s.center[env])
    move_robot(s, env, actions[env], p)
    move_humans(s, env, p)
    resolve_contacts(s, env, p)
    s.step[env] = s.step[env] + 1
    update_derived(s, env, p)

    success = wp.length(s.robot_pos[env] - s.center[env]) < p.ospace_radius
    r = write_reward(s, out, env, success, prev_distance, p)
    out.reward[env] = r
    s.episode_return[env] = s.episode_return[env] + r
    truncated = (s.step[env] >= p.episode_steps) and (not success)
    out.terminated[env] = success
    out.truncated[env] = truncated
    write_vector_obs(s, out.obs, env, p)
    if success or truncated:
        out.final_return[env] = s.episode_return[env]
        out.final_length[env] = s.step[env]
        out.final_success[env] = success
        if autoreset != 0:
            finish_episode(s, out, env, p)
            s.episode[env] = s.episode[env] + 1
            start_episode(s, out, env, demo_starts, p)


@wp.kernel
def autoreset_kernel(s: SimState, out: StepOutputs, demo_starts: wp.array(dtype=wp.vec2), p: SimParams):
    """Auto-reset for modes that render between physics and reset (the step ran with autoreset = 0)."""
    env = wp.tid()
    if out.action_error[0] != 0:
        return
    if out.terminated[env] or out.truncated[env]:
        finish_episode(s, out, env, p)
        s.episode[env] = s.episode[env] + 1
        start_episode(s, out, env, demo_starts, p)


@wp.kernel
def reset_kernel(s: SimState, out: StepOutputs, mask: wp.array(dtype=wp.bool), demo_starts: wp.array(dtype=wp.vec2), p: SimParams):
    env = wp.tid()
    if mask[env]:
        start_episode(s, out, env, demo_starts, p)
        out.terminated[env] = False
        out.truncated[env] = False


@wp.kernel
def derive_kernel(s: SimState, out: StepOutputs, mask: wp.array(dtype=wp.bool), p: SimParams):
    """After set_state: recompute forces, headings, forward vector and observation of the masked envs."""
    env = wp.tid()
    if mask[env]:
        update_derived(s, env, p)
        write_vector_obs(s, out.obs, env, p)
