"""The env's camera observation modes (SPEC §6): ``camera`` (an RGB frame) and ``camera_speed`` (plus speeds).

GroupJoinEnv builds one ``CameraObservation`` when its obs_mode is not "vector" and calls it at fixed
points of step() and reset(); the vector mode never builds one, so it never renders. Per step:

1. ``capture_final(done)`` after the physics step, before auto-reset: renders every env at its new state
   (the next observation of the envs that go on, the terminal one of those that ended) and keeps the frames
   and speeds of the finished envs in the final-observation buffers;
2. ``refresh(done)`` after auto-reset: re-renders only the envs that were reset.

So a step renders N + (number of finished envs) frames. Every buffer is allocated here once; ``obs()`` and
``final_obs()`` return the same dicts of the same tensors every time (clone to keep them).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch
import warp as wp
from gymnasium.vector.utils import batch_space

from gj_warp.camera import CameraRenderer, checked_stream
from gj_warp.camera_geometry import CameraConfig, describe
from gj_warp.env_checks import MAX_SPEED
from gj_warp.errors import ConfigError, StateError
from gj_warp.kernels import camera_obs as kernels

CAMERA_MODES = ("camera", "camera_speed")


class CameraObservation:
    """Frames (and speeds) of every env, rendered into preallocated buffers at the env's hook points."""

    def __init__(self, env):
        config = env.config
        if config.obs_mode not in CAMERA_MODES:
            raise ConfigError(f"CameraObservation needs obs_mode in {CAMERA_MODES}; got {config.obs_mode!r}")
        self.mode = config.obs_mode
        self.with_speed = self.mode == "camera_speed"
        self.num_envs = n = env.num_envs
        self.device = env.device
        self._wp = env._wp
        self._wp_device = wp.device_from_torch(self.device)
        self._stream = (wp.stream_from_torch(torch.cuda.current_stream(self.device))
                        if self.device.type == "cuda" else None)
        self.renderer = CameraRenderer.for_env(env)
        """The renderer of the observations; env.render_camera() may share it."""
        c = CameraConfig.from_env_config(config)
        h, w = c.height, c.width

        self.frames = self.renderer.frames
        self.final_frames = torch.zeros_like(self.frames)
        self.speed = torch.zeros((n, 2), dtype=torch.float32, device=self.device)
        self.final_speed = torch.zeros_like(self.speed)
        self._done = torch.zeros(n, dtype=torch.uint8, device=self.device)
        self._done_wp = wp.from_torch(self._done)
        self._speed_wp = wp.from_torch(self.speed, dtype=wp.vec2)
        # Finished envs' frames are copied 4 bytes per thread where the frame size allows it.
        if (h * w * 3) % 4 == 0:
            self._copy_kernel = kernels.keep_final_words_kernel
            self._copy_views = (wp.from_torch(self.frames.view(n, -1).view(torch.int32)),
                                wp.from_torch(self.final_frames.view(n, -1).view(torch.int32)))
        else:
            self._copy_kernel = kernels.keep_final_bytes_kernel
            self._copy_views = (wp.from_torch(self.frames.view(n, -1)), wp.from_torch(self.final_frames.view(n, -1)))

        spaces = {"image": gym.spaces.Box(0, 255, (h, w, 3), np.uint8)}
        if self.with_speed:
            # set_state refuses faster agents, so MAX_SPEED bounds every speed the env can report.
            spaces["speed"] = gym.spaces.Box(-MAX_SPEED, MAX_SPEED, (2,), np.float32)
        self.single_observation_space = gym.spaces.Dict(spaces)
        self.observation_space = batch_space(self.single_observation_space, n)
        self._obs = {"image": self.frames}
        self._final_obs = {"image": self.final_frames}
        if self.with_speed:
            self._obs["speed"] = self.speed
            self._final_obs["speed"] = self.final_speed

    @property
    def stream(self) -> wp.Stream | None:
        """The Warp stream its own kernels (speeds, final-frame copies) launch on, as CameraRenderer.stream is its
        renderer's: torch's current CUDA stream at construction, None on the CPU."""
        return self._stream

    @stream.setter
    def stream(self, stream: wp.Stream | None) -> None:
        self._stream = checked_stream("CameraObservation", stream, self._wp_device)

    def capture_final(self, done: torch.Tensor) -> None:
        """Render the state after the physics step and keep finished envs' frames and speeds as final obs."""
        self._check_mask(done, "done")
        self._render(None)
        self._done.copy_(done)
        words = self._copy_views[0].shape[1]
        wp.launch(self._copy_kernel, dim=(self.num_envs, words), inputs=[self._done_wp, *self._copy_views],
                  device=self._wp_device, stream=self._stream)
        if self.with_speed:
            torch.where(done[:, None], self.speed, self.final_speed, out=self.final_speed)

    def refresh(self, mask: torch.Tensor | None) -> None:
        """Re-render the envs in ``mask`` (None = all), e.g. after a reset or set_state."""
        if mask is not None:
            self._check_mask(mask, "mask")
        self._render(mask)

    def obs(self) -> dict:
        """{"image": uint8 (N, H, W, 3)} (+ "speed": float32 (N, 2) = (v . f, v . s) m/s for camera_speed)."""
        return self._obs

    def final_obs(self) -> dict:
        """The same keys for the last observation of the episodes that ended this step (valid where done)."""
        return self._final_obs

    def _render(self, mask: torch.Tensor | None) -> None:
        w = self._wp
        self.renderer.render(w.robot_pos, w.robot_forward, w.human_pos, w.human_heading, mask=mask)
        if self.with_speed:
            wp.launch(kernels.robot_speed_kernel, dim=self.num_envs,
                      inputs=[w.robot_vel, w.robot_forward, self._speed_wp], device=self._wp_device,
                      stream=self._stream)

    def _check_mask(self, mask, name: str) -> None:
        if (not isinstance(mask, torch.Tensor) or mask.dtype != torch.bool or tuple(mask.shape) != (self.num_envs,)
                or mask.device != self.device):
            raise StateError(f"{name} must be a bool tensor of shape ({self.num_envs},) on {self.device}; got "
                             f"{describe(mask)}")
