"""GroupJoinEnv: N group-joining environments stepped together by Warp kernels, torch tensors in and out.

Every buffer is allocated once in __init__ as a torch tensor on the env's device; the kernels see them
through zero-copy Warp views, so step() only launches kernels (on CUDA, one captured graph). The tensors
returned by reset() and step() are these buffers: the next step overwrites them, so clone what you keep.
"""

from __future__ import annotations

import contextlib
import os
from types import SimpleNamespace

import gj_warp.warp_runtime  # noqa: F401  (first: it quiets Warp before the kernels import it)
import gymnasium as gym
import numpy as np
import torch
import warp as wp
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from gj_warp.config import DEMO_STARTS, REWARD_TERMS, EnvConfig
from gj_warp.env_checks import DeferredActionErrors, check_actions, check_memory, to_env_ids, to_mask, to_state_values
from gj_warp.env_params import HUMAN_RADIUS, ROBOT_RADIUS, make_params
from gj_warp.errors import ActionError, ConfigError
from gj_warp.kernels.state import SimState, StepOutputs
from gj_warp.kernels.step import autoreset_kernel, check_actions_kernel, derive_kernel, reset_kernel, step_kernel
from gj_warp.seeding import check_seed, kernel_seed
from gj_warp.warp_runtime import resolve_device, view

VEC2_FIELDS = frozenset(
    ("robot_pos", "robot_vel", "robot_forward", "robot_force", "human_pos", "human_vel", "human_force", "center")
)


class TensorViews(dict):
    """A dict of torch views that also reads as attributes (env.state.robot_pos == env.state['robot_pos'])."""

    def __getattr__(self, name):
        try:
            return self[name]
        except KeyError:
            raise AttributeError(name) from None


class GroupJoinEnv:
    """Batched group joining (SPEC §1-6). See the module docstring for the buffer contract."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": ["rgb_array"]}

    def __init__(self, config: EnvConfig | None = None, device: str | torch.device = "cpu", autoreset: bool = True):
        """``autoreset=False`` leaves an ended env at its terminal state until reset() (the gymnasium adapters'
        NEXT_STEP, DISABLED and single-env modes build on it); info's final_* buffers are then not written."""
        config = EnvConfig() if config is None else config
        if not isinstance(config, EnvConfig):
            raise ConfigError(f"config must be an EnvConfig; got {type(config).__name__}")
        if not isinstance(autoreset, bool):
            raise ConfigError(f"autoreset must be a bool; got {autoreset!r}")
        self.config = config
        self.autoreset = autoreset
        self.metadata = {**self.metadata, "autoreset_mode": AutoresetMode.SAME_STEP if autoreset else AutoresetMode.DISABLED}
        self.device = resolve_device(device)
        check_memory(config, self.device)  # a config too large for the device: one ConfigError, nothing allocated
        self.num_envs = n = config.num_envs
        self.num_humans = k = config.num_humans
        self.obs_dim = config.obs_dim
        self.seed: int | None = None
        self._wp_device = wp.device_from_torch(self.device)
        # Launch on torch's current stream, so kernels and torch ops on the env's tensors stay ordered.
        self._stream = wp.stream_from_torch(torch.cuda.current_stream(self.device)) if self.device.type == "cuda" else None
        self._launch_stream = self._stream

        def zeros(*shape, dtype=torch.float32):
            return torch.zeros(shape, dtype=dtype, device=self.device)

        self.state = TensorViews(
            robot_pos=zeros(n, 2), robot_vel=zeros(n, 2), robot_forward=zeros(n, 2), robot_force=zeros(n, 2),
            human_pos=zeros(n, k, 2), human_vel=zeros(n, k, 2), human_heading=zeros(n, k),
            human_force=zeros(n, k, 2), human_repulsion=zeros(n, k), center=zeros(n, 2),
            step=zeros(n, dtype=torch.int32), episode=zeros(n, dtype=torch.int32),
            episode_return=zeros(n), seed=zeros(n, dtype=torch.int32),
        )
        self._obs = zeros(n, self.obs_dim)
        self._reward = zeros(n)
        self._terms = zeros(len(REWARD_TERMS), n)
        self._terminated = zeros(n, dtype=torch.bool)
        self._truncated = zeros(n, dtype=torch.bool)
        self._done = zeros(n, dtype=torch.bool)
        self._final_obs = zeros(n, self.obs_dim)
        self.final_state = TensorViews(
            robot_pos=zeros(n, 2), robot_vel=zeros(n, 2), human_pos=zeros(n, k, 2), human_vel=zeros(n, k, 2),
            human_heading=zeros(n, k), center=zeros(n, 2),
        )
        self._final_return = zeros(n)
        self._final_length = zeros(n, dtype=torch.int32)
        self._final_success = zeros(n, dtype=torch.bool)
        self._action_error = zeros(1, dtype=torch.int32)
        self._actions = zeros(n, 2)
        self._mask = zeros(n, dtype=torch.bool)

        self._sim = self._make_sim_struct()
        self._out = self._make_outputs_struct()
        self._wp = SimpleNamespace(**{name: getattr(self._sim, name) for name in self.state})
        self._params = make_params(config)
        self._demo_starts = wp.array(np.asarray(DEMO_STARTS, dtype=np.float32), dtype=wp.vec2, device=self._wp_device)
        self._actions_wp = view(self._actions, wp.vec2)
        self._mask_wp = view(self._mask)

        self._camera = None
        self._renderer = None
        if config.obs_mode != "vector":
            from gj_warp.camera_obs import CameraObservation

            self._camera = CameraObservation(self)
        self._setup_spaces()

        self._info = {
            "final_obs": self._final_obs if self._camera is None else self._camera.final_obs(),
            "reward_terms": {name: self._terms[i] for i, name in enumerate(REWARD_TERMS)},
            "episode_return": self._final_return,
            "episode_length": self._final_length,
            "episode_success": self._final_success,
            "final_state": self.final_state,
        }
        self._graph = None
        self._use_graph = self.device.type == "cuda" and config.use_cuda_graph and self._camera is None
        self._action_errors = DeferredActionErrors(self._action_error, n)
        self.reset(seed=None)

    # ---- construction helpers -------------------------------------------------------------------
    def _make_sim_struct(self) -> SimState:
        sim = SimState()
        for name, tensor in self.state.items():
            setattr(sim, name, view(tensor, wp.vec2 if name in VEC2_FIELDS else None))
        return sim

    def _make_outputs_struct(self) -> StepOutputs:
        out = StepOutputs()
        out.obs, out.reward, out.terms = view(self._obs), view(self._reward), view(self._terms)
        out.terminated, out.truncated = view(self._terminated), view(self._truncated)
        out.final_obs, out.final_return = view(self._final_obs), view(self._final_return)
        out.final_length, out.final_success = view(self._final_length), view(self._final_success)
        fs = self.final_state
        out.final_robot_pos, out.final_robot_vel = view(fs.robot_pos, wp.vec2), view(fs.robot_vel, wp.vec2)
        out.final_human_pos, out.final_human_vel = view(fs.human_pos, wp.vec2), view(fs.human_vel, wp.vec2)
        out.final_human_heading, out.final_center = view(fs.human_heading), view(fs.center, wp.vec2)
        out.action_error = view(self._action_error)
        return out

    def _setup_spaces(self) -> None:
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        if self._camera is None:
            # Every entry is an offset inside the room or a speed of a few m/s, divided by 10.
            bound = 2.0 * self.config.room_half_size * 0.1 + 1.0
            self.single_observation_space = gym.spaces.Box(-bound, bound, (self.obs_dim,), np.float32)
        else:
            self.single_observation_space = self._camera.single_observation_space
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)

    def _launch(self, kernel, inputs) -> None:
        wp.launch(kernel, dim=self.num_envs, inputs=inputs, device=self._wp_device, stream=self._launch_stream)

    # ---- the API --------------------------------------------------------------------------------
    def _observation(self):
        return self._obs if self._camera is None else self._camera.obs()

    def reset(self, seed: int | None = None, mask=None, options: dict | None = None):
        """Start new episodes in the envs of ``mask`` (all by default) and return ``(obs, info)``.

        With an int ``seed`` (any non-negative int; above 2**31 folded into the kernels' 31 bits by a hash,
        gj_warp/seeding.py) those envs restart their episode counters under that seed, so env i's
        episodes are a function of (seed, i, episode index) alone. Without one they continue their stream
        (the first reset without a seed draws one from the OS).
        """
        env_mask = to_mask(mask, self.num_envs, self.device)
        if seed is not None:
            seed = check_seed(seed)
            if bool(env_mask.any()):  # a reset of no env leaves the env's seed as it was
                self.seed = seed
            self.state.seed[env_mask] = kernel_seed(seed)  # seed itself below 2**31 (gj_warp/seeding.py)
            self.state.episode[env_mask] = 0
        elif self.seed is None:
            self.seed = int.from_bytes(os.urandom(4), "little") & 0x7FFFFFFF
            self.state.seed[:] = self.seed
        else:
            self.state.episode += env_mask.to(torch.int32)  # arithmetic, not a masked index: no host sync on CUDA
        self._action_error.zero_()
        self._action_errors.forget()
        self._start_episodes(env_mask)
        return self._observation(), self._info

    def start_next_episodes(self, mask) -> None:
        """Start the next episode (same seed, episode index + 1) in the envs of ``mask``, as auto-reset does.

        Unlike reset() it leaves a pending action error to be reported (the gymnasium adapter's NEXT_STEP
        mode calls it after every step) and returns nothing.
        """
        env_mask = to_mask(mask, self.num_envs, self.device)
        self.state.episode += env_mask.to(torch.int32)
        self._start_episodes(env_mask)

    def _start_episodes(self, env_mask: torch.Tensor) -> None:
        self._mask.copy_(env_mask)
        self._launch(reset_kernel, [self._sim, self._out, self._mask_wp, self._demo_starts, self._params])
        if self._camera is not None:
            self._camera.refresh(env_mask)

    def step(self, actions: torch.Tensor):
        """Advance every env by one step of SPEC §5 and return ``(obs, reward, terminated, truncated, info)``."""
        self._action_errors.raise_reported()
        check_actions(actions, self.num_envs, self.device)
        self._actions.copy_(actions)
        if self._use_graph:
            self._launch_graph()
        else:
            self._launch_device_step()
        if self.device.type == "cuda":
            self._action_errors.watch()
        return self._observation(), self._reward, self._terminated, self._truncated, self._info

    def step_on_device(self, actions: torch.Tensor):
        """step() as device work alone, for a caller that captures it into a CUDA graph of its own (the trainer's
        rollout step, TrainConfig.rollout_graph): the same kernels into the same buffers, on the stream of
        launching_on(), with no host read and no event. Actions are checked for shape, dtype and device on the host;
        a non-finite one refuses the step on the device as in step(), but nothing reports it, so the caller must pass
        finite actions (the trainer's are nan_to_num'd and clipped)."""
        check_actions(actions, self.num_envs, self.device)
        self._actions.copy_(actions)
        self._launch_device_step()
        return self._observation(), self._reward, self._terminated, self._truncated, self._info

    @contextlib.contextmanager
    def launching_on(self, stream: torch.cuda.Stream | None):
        """Inside the block every kernel of this env, its physics and its camera, launches on the torch CUDA
        ``stream`` (e.g. the one a CUDA graph captures from) instead of the stream current at construction; None, or
        an env on the CPU, changes nothing."""
        if stream is None or self.device.type != "cuda":
            yield
            return
        launch, saved = wp.stream_from_torch(stream), self._launch_stream
        cameras = [] if self._camera is None else [self._camera, self._camera.renderer]
        saved_cameras = [camera.stream for camera in cameras]
        self._launch_stream = launch
        for camera in cameras:
            camera.stream = launch
        try:
            yield
        finally:
            self._launch_stream = saved
            for camera, value in zip(cameras, saved_cameras):
                camera.stream = value

    def _launch_device_step(self) -> None:
        """The kernels of one step (no graph): physics, and in the camera modes the frames around auto-reset."""
        if self._camera is None:
            self._launch_step(autoreset=int(self.autoreset))
        elif not self.autoreset:
            self._launch_step(autoreset=0)
            self._camera.refresh(None)
        else:
            self._launch_step(autoreset=0)
            torch.logical_or(self._terminated, self._truncated, out=self._done)
            self._camera.capture_final(self._done)
            self._launch(autoreset_kernel, [self._sim, self._out, self._demo_starts, self._params])
            self._camera.refresh(self._done)

    def _launch_step(self, autoreset: int) -> None:
        self._launch(check_actions_kernel, [self._actions_wp, self._out])
        if self.device.type == "cpu":
            self._raise_if_actions_not_finite()
        self._launch(step_kernel, [self._sim, self._out, self._actions_wp, self._demo_starts, self._params, autoreset])

    def _raise_if_actions_not_finite(self) -> None:
        bad = int(self._action_error[0])  # on the CPU reading the count costs nothing
        if bad:
            self._action_error.zero_()
            raise ActionError(f"actions must be finite; {bad} of {self.num_envs} envs got NaN or inf (nothing was stepped)")

    def _launch_graph(self) -> None:
        if self._graph is None:
            self._launch_step(autoreset=int(self.autoreset))  # the first step also loads the module, which a capture must not do
            # torch's default stream cannot be captured: capture on a side stream, replay on the current one.
            side = torch.cuda.Stream(self.device)
            side.wait_stream(torch.cuda.current_stream(self.device))
            self._launch_stream = wp.stream_from_torch(side)
            try:
                with wp.ScopedCapture(device=self._wp_device, stream=self._launch_stream) as capture:
                    self._launch_step(autoreset=int(self.autoreset))
            finally:
                self._launch_stream = self._stream
            torch.cuda.current_stream(self.device).wait_stream(side)
            self._graph = capture.graph
            return
        wp.capture_launch(self._graph, stream=self._stream)

    def check_errors(self) -> None:
        """Wait for the device and raise the ActionError of any non-finite action not yet reported."""
        self._action_errors.raise_reported(wait=True)

    # ---- placing agents -------------------------------------------------------------------------
    def set_state(self, robot_pos=None, robot_vel=None, human_pos=None, human_vel=None, center=None,
                  human_heading=None, env_ids=None, reset_episode: bool = True):
        """Place agents exactly in the envs ``env_ids`` (all by default) and recompute every derived quantity.

        Values are arrays of shape (M, 2) (robot_pos, robot_vel, center), (M, K, 2) (human_pos, human_vel)
        or (M, K) (human_heading, a starting value kept only where the forces give no direction), M =
        len(env_ids). With ``reset_episode`` the envs start a fresh episode (step 0, return 0) from there.
        Returns the observation.
        """
        ids = to_env_ids(env_ids, self.num_envs, self.device)
        m, k = ids.numel(), self.num_humans
        shapes = {"robot_pos": (m, 2), "robot_vel": (m, 2), "center": (m, 2), "human_pos": (m, k, 2),
                  "human_vel": (m, k, 2), "human_heading": (m, k)}
        given = {"robot_pos": robot_pos, "robot_vel": robot_vel, "human_pos": human_pos, "human_vel": human_vel,
                 "center": center, "human_heading": human_heading}
        half = self.config.room_half_size
        limits = {"robot_pos": half - ROBOT_RADIUS, "human_pos": half - HUMAN_RADIUS, "center": half}
        values = to_state_values(given, shapes, self.device, position_limits=limits)
        for name, value in values.items():
            self.state[name][ids] = value
        if reset_episode:
            self.state.step[ids] = 0
            self.state.episode_return[ids] = 0.0
        self._mask.zero_()
        self._mask[ids] = True
        self._launch(derive_kernel, [self._sim, self._out, self._mask_wp, self._params])
        if self._camera is not None:
            self._camera.refresh(self._mask)  # refresh copies the mask into its own buffer
        return self._observation()

    # ---- pictures -------------------------------------------------------------------------------
    def steps_to_truncation(self) -> torch.Tensor:
        """(N,) int32 on the device: steps until each env's episode reaches episode_steps unless it joins first."""
        return self.config.episode_steps - self.state.step

    def render_camera(self, env_ids=None) -> torch.Tensor:
        """The current first-person frames, uint8 (M, H, W, 3), in any observation mode.

        With ``env_ids`` only those envs are rendered; they are checked like set_state's (distinct ints in
        [0, N)), a tensor on the device too: rendering is not in the step, so the host sync is affordable.
        """
        if self._renderer is None:
            if self._camera is not None and getattr(self._camera, "renderer", None) is not None:
                self._renderer = self._camera.renderer
            else:
                from gj_warp.camera import CameraRenderer

                self._renderer = CameraRenderer.for_env(self)
        w = self._wp
        if env_ids is None:
            self._renderer.render(w.robot_pos, w.robot_forward, w.human_pos, w.human_heading)
            return self._renderer.frames.clone()
        ids = to_env_ids(env_ids, self.num_envs, self.device)
        self._mask.zero_()
        self._mask[ids] = True
        self._renderer.render(w.robot_pos, w.robot_forward, w.human_pos, w.human_heading, mask=self._mask)
        return self._renderer.frames[ids]

    def close(self) -> None:
        self._graph = None

    # ---- copies and pickles: rebuilt from the config, then the state copied in ----------------------
    def __getstate__(self) -> dict:
        """The config, device, seed and every state and observation tensor (on the CPU): enough to rebuild."""
        self._action_errors.raise_reported(wait=self.device.type == "cuda")
        return {"config": self.config, "device": str(self.device), "autoreset": self.autoreset, "seed": self.seed,
                "state": {name: t.detach().cpu().clone() for name, t in self.state.items()},
                "obs": self._obs.detach().cpu().clone()}

    def __setstate__(self, saved: dict) -> None:
        self.__init__(saved["config"], device=saved["device"], autoreset=saved["autoreset"])
        for name, tensor in saved["state"].items():
            self.state[name].copy_(tensor)
        self._obs.copy_(saved["obs"])
        self.seed = saved["seed"]
        if self._camera is not None:
            self._camera.refresh(None)
