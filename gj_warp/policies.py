"""Baseline policies of SPEC §9, batched on the env's device: random, sfm (ideal group member), straight,
and ours, straight@V (V m/s straight at C: the reward's pace/success trade-off, one speed at a time).

Each is a callable ``policy(obs) -> actions`` of shape (N, 2); the scripted ones read ``env.state`` (the
robot's velocity, forward vector and F_robot) rather than the observation, as the original's baseline did.
"""

from __future__ import annotations

import torch

from gj_warp.errors import ConfigError
from gj_warp.seeding import check_seed, fold_seed

ACCEL_PER_STEP = 0.05  # velocity change per step at |a| = 1 (SPEC §2)


def robot_frame(env):
    """The robot's forward and right unit vectors, (N, 2) each."""
    f = env.state.robot_forward
    right = torch.stack([f[:, 1], -f[:, 0]], dim=1)
    return f, right


def track_velocity(env, desired: torch.Tensor, gain: float) -> torch.Tensor:
    """Proportional control of the velocity error, expressed as an action in the robot frame."""
    f, right = robot_frame(env)
    error = (desired - env.state.robot_vel) * (gain / (1.0 / ACCEL_PER_STEP))
    return torch.stack([(error * f).sum(1), (error * right).sum(1)], dim=1).clamp_(-1.0, 1.0)


def check_speed(owner: str, speed: float) -> None:
    """A baseline's tracked speed must be in (0, 5] m/s."""
    if not 0.0 < speed <= 5.0:
        raise ConfigError(f"{owner} speed = {speed!r} is out of range; allowed: (0, 5] m/s")


def check_distance(owner: str, distance: float) -> None:
    """A lingering baseline's hold distance must be in (1, 20] m: outside the ring, so it never joins."""
    if not 1.0 < distance <= 20.0:
        raise ConfigError(f"{owner} distance = {distance!r} is out of range; allowed: (1, 20] m")


class RandomPolicy:
    """a ~ U[−1, 1]², from a generator of its own on the env's device."""

    def __init__(self, env, seed: int = 0):
        self.env = env
        self.generator = torch.Generator(device=env.device).manual_seed(fold_seed(check_seed(seed), 64))
        self.actions = torch.empty(env.num_envs, 2, device=env.device)

    def __call__(self, obs=None) -> torch.Tensor:
        return self.actions.uniform_(-1.0, 1.0, generator=self.generator)


class SocialForcePolicy:
    """The robot as an ideal group member: track speed · unit(F_robot), or straight at C where F_robot = 0."""

    def __init__(self, env, speed: float = 1.5, gain: float = 10.0):
        check_speed("sfm", speed)
        if not 0.0 < gain <= 20.0:
            raise ConfigError(f"sfm gain = {gain!r} is out of range; allowed: (0, 20]")
        self.env, self.speed, self.gain = env, speed, gain

    def __call__(self, obs=None) -> torch.Tensor:
        force = self.env.state.robot_force
        norm = force.norm(dim=1, keepdim=True)
        direction = torch.where(norm > 1e-6, force / norm.clamp_min(1e-6), self.env.state.robot_forward)
        return track_velocity(self.env, self.speed * direction, self.gain)


class StraightPolicy:
    """Full speed straight at C: full forward thrust, sideways thrust cancelling any drift."""

    def __init__(self, env):
        self.env = env

    def __call__(self, obs=None) -> torch.Tensor:
        f, right = robot_frame(self.env)
        side = -(self.env.state.robot_vel * right).sum(1) / ACCEL_PER_STEP
        return torch.stack([torch.ones_like(side), side.clamp(-1.0, 1.0)], dim=1)


class StraightAtSpeed:
    """'straight@V': track V m/s straight at C (the sfm's proportional controller)."""

    def __init__(self, env, speed: float, gain: float = 10.0):
        check_speed("straight@", speed)
        self.env, self.speed, self.gain, self.name = env, speed, gain, f"straight@{speed:g}"

    def __call__(self, obs=None) -> torch.Tensor:
        return track_velocity(self.env, self.speed * self.env.state.robot_forward, self.gain)


class Linger:
    """'linger@D': approach at up to 2 m/s and hold D m from C, never joining (the return of staying away)."""

    def __init__(self, env, distance: float, speed: float = 2.0, gain: float = 10.0):
        check_distance("linger@", distance)
        self.env, self.distance, self.speed, self.gain, self.name = env, distance, speed, gain, f"linger@{distance:g}"

    def __call__(self, obs=None) -> torch.Tensor:
        state = self.env.state
        away = state.robot_pos - state.center
        target = state.center + away / away.norm(dim=1, keepdim=True).clamp_min(1e-6) * self.distance
        desired = 2.0 * (target - state.robot_pos)  # arrive without overshooting: slow down within 1 m
        norm = desired.norm(dim=1, keepdim=True)
        desired = torch.where(norm > self.speed, desired / norm.clamp_min(1e-6) * self.speed, desired)
        return track_velocity(self.env, desired, self.gain)


BASELINES = {"random": RandomPolicy, "sfm": SocialForcePolicy, "straight": StraightPolicy}
PARAMETRIC = {"straight": (StraightAtSpeed, "speed in m/s", "straight@2"), "linger": (Linger, "distance in m", "linger@2.5")}
BASELINE_NAMES = (*BASELINES, "straight@V", "linger@D")  # as error messages list them


def is_baseline(name: str) -> bool:
    """Whether ``name`` names a baseline (a well-formed one or not) rather than, say, a checkpoint's path."""
    return name in BASELINES or name.split("@", 1)[0] in PARAMETRIC and "@" in name


def parameter(name: str) -> float:
    """The number of 'straight@V' or 'linger@D'."""
    kind = name.split("@", 1)[0]
    _, what, example = PARAMETRIC[kind]
    try:
        return float(name.split("@", 1)[1])
    except ValueError:
        raise ConfigError(f"policy {name!r}: expected '{kind}@<{what}>', e.g. '{example}'") from None


def straight_speed(name: str) -> float:
    """V of 'straight@V', checked: a number in (0, 5] m/s."""
    speed = parameter(name)
    check_speed("straight@", speed)
    return speed


def check_baseline(name: str) -> None:
    """Refuse a name that is no baseline, or a malformed 'straight@V' / 'linger@D', before any env is built."""
    if name.startswith("straight@"):
        straight_speed(name)
    elif name.startswith("linger@"):
        check_distance("linger@", parameter(name))
    elif name not in BASELINES:
        raise ConfigError(f"policy {name!r} is not a baseline; choose one of {', '.join(map(repr, BASELINE_NAMES))}")


def make_policy(name: str, env, **kwargs):
    """A baseline policy by name: 'random', 'sfm', 'straight', 'straight@V' (V m/s straight at C) or 'linger@D'
    (hold D m from C)."""
    check_baseline(name)
    if name.startswith("straight@"):
        return StraightAtSpeed(env, straight_speed(name), **kwargs)
    if name.startswith("linger@"):
        return Linger(env, parameter(name), **kwargs)
    return BASELINES[name](env, **kwargs)
