"""Environment configuration: one frozen dataclass, validated on construction (SPEC §1-6)."""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import math
from dataclasses import dataclass
from typing import Literal, get_args

from gj_warp.errors import ConfigError


# A command-line parser (tyro) builds nested configs field by field and turns a ValueError raised while building
# one into an error box naming its internal wrapper ("__tyro-dummy-inner__.env"); the scripts therefore build
# them with the checks held back and run them once on the finished config, so a bad value gets our one-line
# ConfigError, which names the field.
_CHECKS_DEFERRED = contextvars.ContextVar("gj_warp_config_checks_deferred", default=False)


@contextlib.contextmanager
def checks_deferred():
    """Inside, config dataclasses skip their __post_init__ checks; run_checks() runs them afterwards."""
    token = _CHECKS_DEFERRED.set(True)
    try:
        yield
    finally:
        _CHECKS_DEFERRED.reset(token)


def checks_are_deferred() -> bool:
    """True inside checks_deferred(): a config's __post_init__ returns at once."""
    return _CHECKS_DEFERRED.get()


def parse_checked(parse, *args, **kwargs):
    """``parse(*args, **kwargs)`` (tyro.cli, tyro.extras.overridable_config_cli) with the checks held back, then
    run on the parsed config: a bad value ends as the field's one-line ConfigError."""
    with checks_deferred():
        config = parse(*args, **kwargs)
    return run_checks(config)


def run_checks(config):
    """Run the __post_init__ checks of ``config`` and of every config dataclass inside it (innermost first)."""
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            run_checks(value)
    if hasattr(config, "__post_init__"):
        config.__post_init__()
    return config

ObsMode = Literal["vector", "camera", "camera_speed"]
RewardPreset = Literal["polite", "v0.2a", "v0.1a", "v0.2b"]
Spawn = Literal["random", "demo"]
Traversal = Literal["analytic", "sphere"]
CameraLayout = Literal["auto", "pixel", "quad", "column", "strip", "row"]
ObsFrame = Literal["world", "robot"]


@dataclass(frozen=True)
class RewardWeights:
    """Weights of SPEC §5: r = w_e·E + (1 − w_e)·A + progress − intrusion steps (+1 on success),
    E = k_p·p + bonus − k_v·|v|² − c. The last two terms are ours (the ``polite`` preset); 0 in the thesis'."""

    egoism_weight: float
    potential_gain: float
    bonus: float
    """Constant bonus when p > 0 (v0.2a, v0.1a)."""
    bonus_per_potential: float
    """Bonus proportional to p when p > 0 (v0.2b: −0.75·p)."""
    speed_cost: float
    step_cost: float
    progress_gain: float = 0.0
    """Potential-based shaping (Ng, Harada & Russell 1999) with Φ = −progress_gain·|robot − C|: each step pays
    progress_gain × (metres the robot got closer to C). It telescopes, so no loop or lingering earns it."""
    intrusion_step_cost: float = 0.0
    """Paid on every step that ends with the robot within δ_p = 1.2 m of any human (SPEC §9's intrusion steps)."""


REWARD_PRESETS: dict[str, RewardWeights] = {
    # Ours, the default task's (EnvConfig's docstring): v0.2a without its ego bonus, which paid more per step
    # than the step cost and so paid lingering. Every step now costs at least w_e·c = 0.008, so only joining
    # stops the bill; the progress potential (0.5 per metre) points the way and cannot be farmed; a step in
    # a personal space costs 0.1 more (12 steps' worth), so rounding a human beats pushing through.
    # The measurements behind each number: RESULTS.md reward-polite and learning-ablation.
    "polite": RewardWeights(0.004, 0.012, 0.0, 0.0, 0.16, 2.0, progress_gain=0.5, intrusion_step_cost=0.1),
    "v0.2a": RewardWeights(0.004, 0.012, 2.4, 0.0, 0.16, 2.0),
    "v0.1a": RewardWeights(0.0035, 0.012, 3.6, 0.0, 0.16, 2.0),
    "v0.2b": RewardWeights(0.09, 1.0, 0.0, -0.75, 0.16, 0.01),
}

# Demo starts of the original (SPEC §1): C = (0, 0), humans at (±1, 0).
DEMO_STARTS: tuple[tuple[float, float], ...] = (
    (-5.4, -5.4), (0.0, -5.4), (5.4, -5.4), (-5.4, -0.9),
    (5.4, 0.9), (-5.4, 5.4), (0.0, 5.4), (5.4, 5.4),
)

REWARD_TERMS: tuple[str, ...] = (
    "ego_potential", "ego_bonus", "speed_cost", "step_cost",
    "human_displacement", "personal_space_intrusion", "success",
    "progress", "intrusion_step",
)


def _check_range(name: str, value, low=None, high=None, low_open=False, integer=False) -> None:
    if integer and (isinstance(value, bool) or not isinstance(value, int)):
        raise ConfigError(f"EnvConfig.{name} must be an integer, got {value!r}")
    if not integer and (isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value)):
        raise ConfigError(f"EnvConfig.{name} must be a finite number, got {value!r}")
    lo_ok = low is None or (value > low if low_open else value >= low)
    hi_ok = high is None or value <= high
    if not (lo_ok and hi_ok):
        lo = "-inf" if low is None else (str(low) if integer else f"{low:g}")
        hi = "inf" if high is None else (str(high) if integer else f"{high:g}")
        bracket = "(" if low_open else "["
        raise ConfigError(f"EnvConfig.{name} = {value!r} is out of range; allowed: {bracket}{lo}, {hi}]")


def _check_choice(name: str, value, choices) -> None:
    if value not in choices:
        raise ConfigError(f"EnvConfig.{name} = {value!r} is not allowed; choose one of {', '.join(map(repr, choices))}")


THESIS_TASK: dict = {"reward_preset": "v0.2a", "obs_frame": "world", "episode_steps": 300}
"""The thesis' task (SPEC §1, §5, §6): v0.2a reward, world-frame vector observations, 5 s episodes."""


@dataclass(frozen=True)
class EnvConfig:
    """Everything that defines a batch of group-joining environments.

    The defaults are the *default task*, our extension of the thesis' (SPEC §5's decision of 2026-12-16):
    the 'polite' reward, vector observations in the robot's frame and 20 s episodes. Under it a prompt
    polite join earns the highest return and PPO learns one on every seed measured; under the thesis'
    task (``EnvConfig.thesis()``, THESIS_TASK) a slow approach that does not join pays best. The evidence:
    RESULTS.md reward-polite, learning-ablation and the seed tables.
    """

    num_envs: int = 64
    """Number of environments stepped together (the batch size N)."""
    num_humans: int = 2
    """Humans per group, K (SPEC §1: 2 by default, 2..8)."""
    obs_mode: ObsMode = "vector"
    """Observation mode of SPEC §6."""
    reward_preset: RewardPreset = "polite"
    """Reward weights: 'polite' (ours, the default task) or SPEC §5's thesis presets 'v0.2a', 'v0.1a', 'v0.2b'."""
    obs_frame: ObsFrame = "robot"
    """Vector mode: the frame of the robot's velocity and the humans' offsets and velocities, 'robot' (forward,
    right: the axes the action thrusts along; ours, the default task) or 'world' (SPEC §6, the thesis')."""
    episode_steps: int = 1200
    """Steps before an episode is truncated (1200 = 20 s at 60 Hz, the default task; SPEC §1's thesis: 300)."""
    dt: float = 1.0 / 60.0
    """Simulation time step in seconds; one action per step."""
    room_half_size: float = 24.5
    """Half the side of the square room, L (walls at |x|, |y| = L)."""
    center_range: float = 6.0
    """Group centre spawns uniformly in [−center_range, center_range]²."""
    robot_range: float = 9.0
    """Robot spawns uniformly in [−robot_range, robot_range]²."""
    min_start_distance: float = 2.5
    """The robot is resampled until it starts at least this far from the group centre."""
    ospace_radius: float = 1.0
    """Radius r_o of the o-space ring the humans stand on; success when the robot gets closer than this."""
    spawn: Spawn = "random"
    """'random' (SPEC §1) or 'demo': every reset places env i at demo start i % 8, C = (0, 0)."""
    camera_width: int = 96
    """First-person image width in pixels (camera modes and render_camera)."""
    camera_height: int = 96
    """First-person image height in pixels."""
    camera_fov_deg: float = 26.5
    """Vertical field of view of the first-person camera, degrees (square pixels)."""
    camera_traversal: Traversal = "analytic"
    """'analytic' ray-primitive intersection or 'sphere' tracing of the scene's distance field."""
    camera_layout: CameraLayout = "auto"
    """How the renderer lays its threads over the frames (gj_warp.camera.CameraRenderer): 'auto' is a thread per
    pixel on CUDA, whose bytes the recorded GPU camera runs were trained on, and the fastest on the CPU, where every
    layout renders the same bytes. On CUDA 'column' (analytic only) renders 1.5x (64²) to 1.65x (96²) as fast on an
    H100 and changes a few pixels in 100,000 (BENCHMARKS.md camera-cuda)."""
    use_cuda_graph: bool = True
    """On CUDA, capture step() as a CUDA graph (ignored on the CPU)."""

    def __post_init__(self) -> None:
        if checks_are_deferred():
            return
        _check_range("num_envs", self.num_envs, 1, 1 << 24, integer=True)
        _check_range("num_humans", self.num_humans, 2, 8, integer=True)
        _check_choice("obs_mode", self.obs_mode, ("vector", "camera", "camera_speed"))
        _check_choice("reward_preset", self.reward_preset, tuple(REWARD_PRESETS))
        _check_choice("spawn", self.spawn, ("random", "demo"))
        _check_choice("obs_frame", self.obs_frame, ("world", "robot"))
        _check_choice("camera_traversal", self.camera_traversal, ("analytic", "sphere"))
        _check_choice("camera_layout", self.camera_layout, get_args(CameraLayout))
        _check_range("episode_steps", self.episode_steps, 1, 1 << 30, integer=True)
        _check_range("dt", self.dt, 0.0, 0.1, low_open=True)
        _check_range("room_half_size", self.room_half_size, 5.0, 1000.0)
        _check_range("ospace_radius", self.ospace_radius, 0.5, 5.0)
        limit = self.room_half_size - self.ospace_radius - 1.0
        _check_range("center_range", self.center_range, 0.0, limit)
        _check_range("robot_range", self.robot_range, 0.0, self.room_half_size - 1.0)
        # The start annulus must leave room: the robot box has to reach min_start_distance from any centre.
        reach = self.robot_range + self.center_range
        _check_range("min_start_distance", self.min_start_distance, 0.0, max(0.0, min(reach, 2.0 * self.robot_range) * 0.9))
        _check_range("camera_width", self.camera_width, 8, 1024, integer=True)
        _check_range("camera_height", self.camera_height, 8, 1024, integer=True)
        _check_range("camera_fov_deg", self.camera_fov_deg, 1.0, 170.0)
        if not isinstance(self.use_cuda_graph, bool):
            raise ConfigError(f"EnvConfig.use_cuda_graph must be a bool, got {self.use_cuda_graph!r}")

    @property
    def reward(self) -> RewardWeights:
        """The weights of the chosen reward preset."""
        return REWARD_PRESETS[self.reward_preset]

    @property
    def obs_dim(self) -> int:
        """Length of the vector observation: 8 + 4K."""
        return 8 + 4 * self.num_humans

    def replace(self, **changes) -> "EnvConfig":
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    @classmethod
    def thesis(cls, **changes) -> "EnvConfig":
        """The thesis' task (THESIS_TASK), with any other fields set by ``changes``."""
        return cls(**{**THESIS_TASK, **changes})
