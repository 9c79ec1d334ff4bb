"""How smooth and how informative a frozen encoder's features are on the frames a policy will see.

A policy learns from the features of consecutive frames, standardised by the observation normaliser. Two
numbers say how good they are for it, before any training:

- the jump ratio, the mean over features of E[(z_{t+1} − z_t)²] / 2 for consecutive steps of one episode, z
  standardised over all frames: 0 for a feature that does not change between steps, 1 for one that is drawn
  afresh each step (a soft-argmax point jumping between pixels is nearer 1);
- probe R², what a small MLP fitted on the features of some envs explains, on the other envs, of three facts of
  the scene in the robot's frame: how far ahead the group centre is, and how far ahead and aside the nearest
  human is (the robot always faces the centre, so the centre is never aside).

Frames come from a camera env driven half by the sfm baseline (joining), half by uniform random actions.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from gj_warp.errors import ConfigError

TARGETS = ("centre ahead", "nearest ahead", "nearest aside")
"""The probed facts, robot frame, metres / 5."""


@dataclass
class ProbeFrames:
    """Frames of T steps of N envs, what is true of each, and which steps ended an episode."""

    images: torch.Tensor  # (T, N, H, W, 3) uint8
    targets: torch.Tensor  # (T, N, 3) float32
    done: torch.Tensor  # (T, N) bool: the step after t begins a new episode


MAX_PROBE_FRAME_BYTES = 4 * 2**30
"""The rendered frames (uint8 RGB, num_envs x steps of them) are held at once: 4 GiB at most."""


def check_probe_flags(num_envs, steps, image_size, threads, temperature_scales, record: str = "") -> None:
    """ConfigError for scripts/probe_encoder.py's flags out of range, before any frame is rendered: integers within
    bounds, the frames within MAX_PROBE_FRAME_BYTES, finite positive temperature scales, a valid RESULTS.md section."""
    import math
    import re

    # 17 pixels: the least a soft-argmax encoder takes (gj_warp.sae.models.MIN_KEYPOINT_IMAGE_SIZE)
    for flag, value, low, high in (("--num-envs", num_envs, 4, 65536), ("--steps", steps, 2, 1_000_000),
                                   ("--image-size", image_size, 17, 1024), ("--threads", threads, 1, 1024)):
        if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
            raise ConfigError(f"{flag} = {value!r} is out of range; allowed: integers in [{low}, {high:,}]")
    frame_bytes = num_envs * steps * image_size * image_size * 3
    if frame_bytes > MAX_PROBE_FRAME_BYTES:
        raise ConfigError(f"--num-envs {num_envs} x --steps {steps} frames of {image_size}x{image_size} need "
                          f"{frame_bytes / 2**30:.1f} GiB at once; allowed: {MAX_PROBE_FRAME_BYTES / 2**30:g} GiB "
                          "(fewer envs or steps)")
    bad = [v for v in temperature_scales if not isinstance(v, (int, float)) or not math.isfinite(v) or not 0 < v <= 1e4]
    if bad or not temperature_scales:
        raise ConfigError(f"--temperature-scales {list(temperature_scales)!r}: each must be a finite number in "
                          "(0, 10000]")
    if record and not re.fullmatch(r"[A-Za-z0-9_.-]+", record):
        raise ConfigError(f"--record {record!r}: a RESULTS.md section name is letters, digits, '_', '.', '-'")


def render_probe_frames(num_envs: int = 64, steps: int = 400, image_size: int = 24, seed: int = 7,
                        fov_deg: float | None = None) -> ProbeFrames:
    """Render ``steps`` frames of ``num_envs`` camera_speed envs on the CPU, with the robot-frame facts of each, through
    a camera of ``fov_deg`` degrees (EnvConfig.camera_fov_deg; None: its default, SPEC §6's)."""
    # imported here, as in gj_warp.sae.transform, so that the SAE modules import without Warp
    from gj_warp.config import EnvConfig
    from gj_warp.env import GroupJoinEnv
    from gj_warp.policies import RandomPolicy, SocialForcePolicy

    if num_envs < 4 or steps < 2:
        raise ConfigError(f"the probe needs at least 4 envs (some to fit, some to test) and 2 steps; got {num_envs} and {steps}")
    view = {} if fov_deg is None else {"camera_fov_deg": fov_deg}
    env = GroupJoinEnv(EnvConfig(num_envs=num_envs, obs_mode="camera_speed", camera_width=image_size,
                                 camera_height=image_size, **view), device="cpu")
    obs, _ = env.reset(seed=seed)
    sfm, noise = SocialForcePolicy(env), RandomPolicy(env, seed=seed)
    joins = (torch.arange(num_envs) % 2 == 0)[:, None]
    images, targets, done = [], [], []
    for _ in range(steps):
        images.append(obs["image"].clone())
        targets.append(scene_facts(env))
        obs, _, terminated, truncated, _ = env.step(torch.where(joins, sfm(), noise()))
        done.append(terminated | truncated)
    return ProbeFrames(torch.stack(images), torch.stack(targets), torch.stack(done))


def scene_facts(env) -> torch.Tensor:
    """(N, 3): the centre's distance ahead, the nearest human's offsets ahead and aside, in metres / 5."""
    from gj_warp.policies import robot_frame

    s = env.state
    forward, right = robot_frame(env)
    offsets = s.human_pos - s.robot_pos[:, None]
    nearest = offsets[torch.arange(offsets.shape[0]), offsets.norm(dim=2).argmin(dim=1)]
    centre = s.center - s.robot_pos
    return torch.stack([(centre * forward).sum(1), (nearest * forward).sum(1), (nearest * right).sum(1)], 1) / 5.0


def standardise(features: torch.Tensor) -> torch.Tensor:
    """(T, N, F) features, each standardised over all T·N frames (as the observation normaliser would)."""
    flat = features.reshape(-1, features.shape[-1])
    return (features - flat.mean(0)) / (flat.std(0) + 1e-6)


def jump_ratio(features: torch.Tensor, done: torch.Tensor) -> float:
    """Mean over features of E[(z_{t+1} − z_t)²] / 2 over the consecutive steps of one episode (module docstring)."""
    z = standardise(features.float())
    same_episode = ~done[:-1]
    steps = (z[1:] - z[:-1])[same_episode]
    return float((steps.pow(2).mean(0) / 2).mean())


def probe_r2(features: torch.Tensor, targets: torch.Tensor, fit_envs: int, seed: int = 0,
             iterations: int = 1500) -> torch.Tensor:
    """R² per target on envs fit_envs.. of a 2×128 tanh MLP fitted (Adam) on the standardised features of envs ..fit_envs."""
    z = standardise(features.float())
    x, y = z[:, :fit_envs].reshape(-1, z.shape[-1]), targets[:, :fit_envs].reshape(-1, targets.shape[-1])
    x_test, y_test = z[:, fit_envs:].reshape(-1, z.shape[-1]), targets[:, fit_envs:].reshape(-1, targets.shape[-1])
    generator = torch.Generator().manual_seed(seed)
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        net = torch.nn.Sequential(torch.nn.Linear(x.shape[1], 128), torch.nn.Tanh(), torch.nn.Linear(128, 128),
                                  torch.nn.Tanh(), torch.nn.Linear(128, y.shape[1]))
    optimiser = torch.optim.Adam(net.parameters(), lr=3e-3)
    for _ in range(iterations):
        batch = torch.randint(0, x.shape[0], (512,), generator=generator)
        loss = (net(x[batch]) - y[batch]).pow(2).mean()
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    with torch.no_grad():
        return 1.0 - (net(x_test) - y_test).pow(2).mean(0) / y_test.var(0)


def encode_frames(encoder, frames: ProbeFrames, batch: int = 1024) -> torch.Tensor:
    """(T, N, F) features of every frame through ``encoder`` (a FrozenEncoder of obs_mode 'camera')."""
    flat = frames.images.reshape(-1, *frames.images.shape[2:])
    out = torch.cat([encoder({"image": flat[i:i + batch]}) for i in range(0, flat.shape[0], batch)])
    return out.reshape(*frames.images.shape[:2], -1)


def probe_encoder(encoder, frames: ProbeFrames, fit_fraction: float = 0.75) -> dict:
    """One row: the jump ratio, the mean presence ρ (SAEV and Finn) and the probe R² of each target."""
    features = encode_frames(encoder, frames)
    fit_envs = max(1, min(frames.images.shape[1] - 1, int(frames.images.shape[1] * fit_fraction)))
    r2 = probe_r2(features, frames.targets, fit_envs)
    row = {"jump ratio": round(jump_ratio(features, frames.done), 4)}
    if encoder.encoder.spatial:
        row["mean presence"] = round(float(features[..., 2::3].mean()), 3)
    row.update({f"R² {name}": round(float(value), 3) for name, value in zip(TARGETS, r2)})
    return row
