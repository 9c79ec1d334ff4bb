"""Training data for the autoencoders, made on the fly: triplets of consecutive first-person frames.

A source yields ``TripletBatch``es: frames (t−1, t, t+1) as the camera gives them (uint8, NHWC) and,
for the tracking measurement, where each human's torso appears in frame t. Two sources share the
interface:

- ``SimulatorTriplets``: the batched env in ``obs_mode="camera"`` driven by uniformly random actions
  (the original trained on frames of the untrained policy). Every env keeps its last three frames;
  a triplet is taken from an env only once it has three frames of the same episode (auto-reset
  starts a new run of frames). No dataset touches the disk.
- ``SyntheticBlobs``: coloured discs moving at constant velocity on a two-tone background; a
  stand-in with exact ground truth, for tests.

``collect_frames`` draws a fixed set (the held-out set that decides early stopping, from its own
seed), and ``save_frames``/``load_frames`` write and read such a set as an .npz for reproducibility.
"""

from __future__ import annotations

import math
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from gj_warp.atomic import atomic_path
from gj_warp.errors import ConfigError
from gj_warp.sae.tracking import project_torsos
from gj_warp.sae.transform import images_to_network


@dataclass
class TripletBatch:
    """A batch of frame triplets and the ground truth the tracking measurement needs."""

    images: torch.Tensor
    """uint8 [3, B, H, W, 3]: frames t−1, t, t+1."""
    torso_pixels: torch.Tensor
    """float32 [B, K, 2]: (column, row) of human k's torso in frame t, continuous pixel coordinates
    (pixel (i, j) covers [j, j+1) × [i, i+1)); NaN where it is behind the camera or outside the image."""

    @property
    def batch_size(self) -> int:
        return self.images.shape[1]

    def network_images(self) -> torch.Tensor:
        """float [3, B, 3, H, W] in [0, 1], channels-last in memory."""
        three, batch, height, width, _ = self.images.shape
        return images_to_network(self.images.reshape(three * batch, height, width, 3)).view(three, batch, 3, height, width)

    def to(self, device) -> "TripletBatch":
        return TripletBatch(self.images.to(device), self.torso_pixels.to(device))

    def __getitem__(self, index) -> "TripletBatch":
        return TripletBatch(self.images[:, index], self.torso_pixels[index])


def concat_batches(batches: list[TripletBatch]) -> TripletBatch:
    return TripletBatch(torch.cat([b.images for b in batches], 1), torch.cat([b.torso_pixels for b in batches], 0))


def _check_positive(owner: str, name: str, value: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ConfigError(f"{owner}.{name} = {value!r} is out of range; allowed: integers >= 1")


class SyntheticBlobs:
    """Triplets of K coloured discs (blue, green, ...) moving at constant velocity over a sky/floor image."""

    COLOURS = ((40, 70, 210), (40, 170, 70), (210, 60, 50), (200, 160, 30), (150, 60, 190), (40, 170, 190))

    def __init__(self, batch_size: int, image_size: int = 96, num_blobs: int = 2, seed: int = 0, device="cpu"):
        _check_positive("SyntheticBlobs", "batch_size", batch_size)
        _check_positive("SyntheticBlobs", "image_size", image_size)
        if not 1 <= num_blobs <= len(self.COLOURS):
            raise ConfigError(f"SyntheticBlobs.num_blobs = {num_blobs!r} is out of range; allowed: [1, {len(self.COLOURS)}]")
        self.batch_size, self.image_size, self.num_humans = batch_size, image_size, num_blobs
        self.device = torch.device(device)
        self.generator = torch.Generator(device="cpu").manual_seed(seed)

    def sample(self) -> TripletBatch:
        b, k, size = self.batch_size, self.num_humans, self.image_size
        g = self.generator
        centre = torch.rand(b, k, 2, generator=g) * (0.8 * size) + 0.1 * size
        velocity = (torch.rand(b, k, 2, generator=g) - 0.5) * (0.06 * size)
        radius = torch.rand(b, k, generator=g) * (0.06 * size) + 0.05 * size
        coords = torch.arange(size, dtype=torch.float32) + 0.5
        rows, cols = coords.view(size, 1), coords.view(1, size)
        background = torch.where(rows < size / 2, torch.tensor([200.0, 215.0, 235.0]).view(3, 1, 1),
                                 torch.tensor([225.0, 215.0, 195.0]).view(3, 1, 1)).expand(3, size, size)
        colours = torch.tensor(self.COLOURS[:k], dtype=torch.float32)  # [K, 3]
        frames = []
        for offset in (-1.0, 0.0, 1.0):
            position = centre + offset * velocity
            image = background.expand(b, 3, size, size).clone()
            for blob in range(k):  # later blobs are drawn over earlier ones
                d2 = (rows - position[:, blob, 0, None, None]) ** 2 + (cols - position[:, blob, 1, None, None]) ** 2
                r = radius[:, blob, None, None]
                cover = torch.clamp(r - d2.sqrt() + 0.5, 0.0, 1.0)  # one-pixel antialiased edge
                shade = 1.0 - 0.35 * d2 / (r * r)  # Lambert-like darkening towards the rim
                disc = colours[blob].view(1, 3, 1, 1) * shade.clamp(0.5, 1.0).unsqueeze(1)
                image = image + cover.unsqueeze(1) * (disc - image)
            frames.append(image.round().clamp(0, 255).to(torch.uint8).permute(0, 2, 3, 1))
        inside = ((centre >= 0) & (centre < size)).all(-1, keepdim=True)
        torso = torch.where(inside, centre.flip(-1), torch.full_like(centre, math.nan))  # (row, col) -> (col, row)
        return TripletBatch(torch.stack(frames).to(self.device), torso.to(self.device))


class SimulatorTriplets:
    """Triplets rendered by a GroupJoinEnv in camera mode under uniformly random actions.

    ``stride`` env steps pass between two harvests, so successive triplets of one env are not
    near-duplicates (the scene barely changes in 1/60 s); each harvest takes one triplet from every
    env that has three frames of its current episode.
    """

    def __init__(self, batch_size: int, num_envs: int = 64, seed: int = 0, device="cpu", stride: int = 8,
                 episode_steps: int = 300, num_humans: int = 2, image_size: int = 96, fov_deg: float = 26.5):
        from gj_warp import EnvConfig, GroupJoinEnv
        from gj_warp.policies import RandomPolicy

        _check_positive("SimulatorTriplets", "batch_size", batch_size)
        _check_positive("SimulatorTriplets", "stride", stride)
        config = EnvConfig(num_envs=num_envs, num_humans=num_humans, obs_mode="camera", episode_steps=episode_steps,
                           camera_width=image_size, camera_height=image_size, camera_fov_deg=fov_deg)
        self.env = GroupJoinEnv(config, device=device)
        self.policy = RandomPolicy(self.env, seed=seed)
        self.batch_size, self.stride = batch_size, stride
        self.image_size, self.num_humans = config.camera_height, num_humans
        self.device = self.env.device
        n, size = num_envs, config.camera_height
        obs, _ = self.env.reset(seed=seed)
        self._frames = torch.zeros(3, n, size, size, 3, dtype=torch.uint8, device=self.device)
        self._torso = torch.zeros(3, n, num_humans, 2, device=self.device)
        self._age = torch.zeros(n, dtype=torch.int64, device=self.device)  # frames of the current episode held
        self._slot = 0
        self._store(obs["image"])
        self._pool: list[TripletBatch] = []
        self._pooled = 0

    def _store(self, images: torch.Tensor) -> None:
        """Put the env's current frames and torso pixels in the ring's next slot."""
        self._slot = (self._slot + 1) % 3
        self._frames[self._slot].copy_(images)
        s = self.env.state
        self._torso[self._slot] = project_torsos(s.robot_pos, s.robot_forward, s.human_pos, self.env.config)
        self._age += 1

    def _step(self) -> None:
        obs, _, terminated, truncated, _ = self.env.step(self.policy())
        done = terminated | truncated
        self._store(obs["image"])
        self._age = torch.where(done, torch.ones_like(self._age), self._age)  # a reset frame starts a new run

    def _harvest(self) -> None:
        for _ in range(self.stride):
            self._step()
        ready = (self._age >= 3).nonzero().squeeze(1)
        if ready.numel() == 0:
            return
        order = [(self._slot + 1) % 3, (self._slot + 2) % 3, self._slot]  # oldest first: t−1, t, t+1
        images = self._frames[order][:, ready]
        torso = self._torso[order[1]][ready]
        self._pool.append(TripletBatch(images, torso))
        self._pooled += ready.numel()

    def sample(self) -> TripletBatch:
        while self._pooled < self.batch_size:
            self._harvest()
        batch = concat_batches(self._pool)
        rest = batch[self.batch_size:]
        self._pool, self._pooled = ([rest], rest.batch_size) if rest.batch_size else ([], 0)
        return batch[: self.batch_size]


def collect_frames(source, count: int) -> TripletBatch:
    """The first ``count`` triplets a source yields, as one batch (e.g. the fixed held-out set)."""
    _check_positive("collect_frames", "count", count)
    batches, total = [], 0
    while total < count:
        batch = source.sample()
        batches.append(batch)
        total += batch.batch_size
    return concat_batches(batches)[:count]


def save_frames(path: str | os.PathLike, frames: TripletBatch) -> Path:
    """Write a triplet set to an .npz (compressed) through a temporary file and a rename."""
    path = Path(path)
    with atomic_path(path, suffix=".tmp.npz") as tmp:
        np.savez_compressed(tmp, images=frames.images.cpu().numpy(), torso_pixels=frames.torso_pixels.cpu().numpy())
    return path


def load_frames(path: str | os.PathLike, device="cpu") -> TripletBatch:
    """Read a triplet set written by save_frames."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"frames file not found: {path}")
    try:
        with np.load(path) as data:
            images, torso = data["images"], data["torso_pixels"]
    except (OSError, ValueError, KeyError, zipfile.BadZipFile) as exc:
        raise ConfigError(f"frames file {path} is corrupt or not a gj_warp frame set: {exc}") from exc
    if images.dtype != np.uint8 or images.ndim != 5 or images.shape[0] != 3 or images.shape[-1] != 3:
        raise ConfigError(f"frames file {path}: images must be uint8 (3, M, H, W, 3); got {images.dtype} {images.shape}")
    if torso.ndim != 3 or torso.shape[0] != images.shape[1] or torso.shape[2] != 2:
        raise ConfigError(f"frames file {path}: torso_pixels must be (M, K, 2) with M = {images.shape[1]}; got {torso.shape}")
    return TripletBatch(torch.from_numpy(images).to(device), torch.from_numpy(torso).float().to(device))
