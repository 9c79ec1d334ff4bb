"""Device code of the camera observation modes (gj_warp/camera_obs.py): robot speeds and final-frame copies."""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.kernel
def robot_speed_kernel(
    robot_vel: wp.array(dtype=wp.vec2),
    robot_forward: wp.array(dtype=wp.vec2),
    speed: wp.array(dtype=wp.vec2),
):
    """(v . f, v . s) with s = (f_y, -f_x): forward and sideways speed in m/s."""
    n = wp.tid()
    v = robot_vel[n]
    f = robot_forward[n]
    speed[n] = wp.vec2(v[0] * f[0] + v[1] * f[1], v[0] * f[1] - v[1] * f[0])


@wp.kernel
def keep_final_words_kernel(
    done: wp.array(dtype=wp.uint8),
    frame_words: wp.array2d(dtype=wp.int32),
    final_words: wp.array2d(dtype=wp.int32),
):
    """Copy the frames of finished envs, 4 bytes per thread, into the final-observation frames."""
    n, w = wp.tid()
    if done[n] != wp.uint8(0):
        final_words[n, w] = frame_words[n, w]


@wp.kernel
def keep_final_bytes_kernel(
    done: wp.array(dtype=wp.uint8),
    frame_bytes: wp.array2d(dtype=wp.uint8),
    final_bytes: wp.array2d(dtype=wp.uint8),
):
    """The same copy one byte per thread, for frames whose size is not a multiple of 4 bytes."""
    n, w = wp.tid()
    if done[n] != wp.uint8(0):
        final_bytes[n, w] = frame_bytes[n, w]
