"""Env-steps/s of SB3 on the env (issue 57): GroupJoinSB3VecEnv (the batch in one step) beside a DummyVecEnv of
``gym.make`` envs (SB3's way to take a gymnasium env), under random actions and under ``PPO.learn``.

The PPO rate is the env steps of ``iterations`` rollouts over the wall time of ``learn``, updates included,
after one rollout and update of warm-up. Each iteration collects ``rollout_samples`` samples whatever N
(``n_steps = rollout_samples // N``), so the update costs the same at every N and what changes is the stepping;
the rest of PPO is SB3's defaults, its networks on the CPU. stable-baselines3 is imported only when this runs.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import torch

from gj_warp.benchmarks import timed
from gj_warp.config import checks_are_deferred
from gj_warp.errors import ConfigError
from gj_warp.gym_api import ENV_ID

SECTION = "sb3"
TITLE = "SB3: env-steps/s of GroupJoinSB3VecEnv and of a DummyVecEnv of gym.make, random actions and PPO.learn"


@dataclass(frozen=True)
class Config:
    device: str = "cpu"
    """Device of GroupJoinSB3VecEnv's envs ('cpu' or 'cuda[:N]'; the DummyVecEnv and SB3's networks are on the CPU)."""
    num_envs: list[int] = field(default_factory=lambda: [1, 16, 64, 256])
    """Batch sizes to measure."""
    dummy_max_envs: int = 64
    """DummyVecEnv only up to this N (it steps N Python envs one by one)."""
    steps_per_call: int = 10
    """Random-action steps per timed call."""
    min_seconds: float = 1.0
    """Time each random-action path for at least this long."""
    rollout_samples: int = 2048
    """Samples per PPO iteration (n_steps = rollout_samples // N; SB3's default n_steps of one env)."""
    iterations: int = 2
    """Timed PPO iterations (rollout and update) per path."""
    learn: bool = True
    """Also measure PPO.learn (off: random actions only)."""
    torch_threads: int = 1
    """torch's intra-op threads while measuring. 1: on a shared 2-core CPU (load ~10) SB3's update with torch's
    default 2 threads ran ~30x slower than with 1 (a 64-env learn of 2,048 steps: 78 s against 4.0 s, 2026-12-25)."""

    def __post_init__(self) -> None:
        if checks_are_deferred():
            return
        for name in ("steps_per_call", "rollout_samples", "iterations", "torch_threads"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"Config.{name} = {value!r} is out of range; allowed: an int >= 1")
        bad = [n for n in self.num_envs if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= self.rollout_samples]
        if not self.num_envs or bad:
            raise ConfigError(f"Config.num_envs = {list(self.num_envs)!r} is out of range; allowed: one or more ints in "
                              f"[1, rollout_samples = {self.rollout_samples}]")


def _paths(n: int, cfg: Config) -> dict:
    """name -> a function building a fresh VecEnv of n envs, for every path measured at n."""
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv

    from gj_warp.sb3 import GroupJoinSB3VecEnv

    paths = {"GroupJoinSB3VecEnv": lambda: GroupJoinSB3VecEnv(num_envs=n, device=cfg.device)}
    if n <= cfg.dummy_max_envs:
        paths["DummyVecEnv of gym.make"] = lambda: DummyVecEnv([lambda: gym.make(ENV_ID) for _ in range(n)])
    return paths


def _random_rate(make, n: int, cfg: Config) -> float:
    vec = make()
    vec.seed(0)
    vec.reset()
    actions = np.random.default_rng(0).uniform(-1, 1, (n, 2)).astype(np.float32)

    def steps():
        for _ in range(cfg.steps_per_call):
            vec.step(actions)

    seconds, _ = timed(steps, "cpu", cfg.min_seconds)  # numpy out: every step has synchronised already
    vec.close()
    return n * cfg.steps_per_call / seconds


def _learn_rate(make, n: int, cfg: Config) -> float:
    from stable_baselines3 import PPO

    vec = make()
    n_steps = cfg.rollout_samples // n
    model = PPO("MlpPolicy", vec, n_steps=n_steps, batch_size=min(64, n_steps * n), seed=0, device="cpu")
    model.learn(n_steps * n)  # warm-up: one rollout and update (kernel loading, first allocations)
    start = time.perf_counter()
    model.learn(cfg.iterations * n_steps * n, reset_num_timesteps=False)
    wall = time.perf_counter() - start
    vec.close()
    return cfg.iterations * n_steps * n / wall


def run(cfg: Config) -> list[dict]:
    rows = []
    threads = torch.get_num_threads()
    torch.set_num_threads(cfg.torch_threads)
    try:
        for n in cfg.num_envs:
            for name, make in _paths(n, cfg).items():
                device = cfg.device if name == "GroupJoinSB3VecEnv" else "cpu"
                row = {"path": name, "env device": device, "N": n, "torch threads": cfg.torch_threads,
                       "random actions env-steps/s": _random_rate(make, n, cfg)}
                if cfg.learn:
                    row["PPO.learn env-steps/s"] = _learn_rate(make, n, cfg)
                    row["n_steps"] = cfg.rollout_samples // n
                rows.append(row)
    finally:
        torch.set_num_threads(threads)
    return rows
