"""Env-steps/s through each gymnasium face (issue 18): the native env, make_vec's options, SyncVectorEnv."""

from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np
import torch

from gj_warp import EnvConfig, GroupJoinEnv
from gj_warp.benchmarks import timed
from gj_warp.gym_api import ENV_ID

SECTION = "gym"
TITLE = "Gymnasium faces: env-steps/s, fixed random actions"


@dataclass(frozen=True)
class Config:
    device: str = "cpu"
    """'cpu' or 'cuda[:N]' (native env and make_vec; SyncVectorEnv always runs single CPU envs)."""
    num_envs: list[int] = field(default_factory=lambda: [1, 64, 1024])
    """Batch sizes to measure."""
    sync_max_envs: int = 64
    """SyncVectorEnv only up to this N (it steps N Python envs one by one)."""
    steps_per_call: int = 10
    """Steps per timed call."""
    min_seconds: float = 1.0
    """Time each path for at least this long."""


def _paths(n: int, cfg: Config) -> dict:
    """name -> (env, actions) for every path measured at batch size n."""
    ID = ENV_ID
    paths = {"native GroupJoinEnv (torch, zero copy, SAME_STEP)": GroupJoinEnv(EnvConfig(num_envs=n), device=cfg.device)}
    for label, kwargs in (("numpy, copy (default)", {}), ("numpy, copy=False", {"copy": False}),
                          ("torch, copy", {"array": "torch"}), ("torch, copy=False", {"array": "torch", "copy": False}),
                          ("numpy, copy, SAME_STEP", {"autoreset_mode": "SAME_STEP"})):
        paths[f"make_vec {label}"] = gym.make_vec(ID, num_envs=n, device=cfg.device, **kwargs)
    if n <= cfg.sync_max_envs:
        paths["SyncVectorEnv of gym.make"] = gym.make_vec(ID, num_envs=n, vectorization_mode="sync")
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
    out = {}
    for name, env in paths.items():
        torch_actions = name.startswith("native") or "torch" in name
        out[name] = (env, torch.from_numpy(actions).to(cfg.device) if torch_actions else actions)
    return out


def run(cfg: Config) -> list[dict]:
    rows = []
    for n in cfg.num_envs:
        for name, (env, actions) in _paths(n, cfg).items():
            env.reset(seed=0)

            def steps():
                for _ in range(cfg.steps_per_call):
                    env.step(actions)

            seconds, _ = timed(steps, cfg.device, cfg.min_seconds)
            rows.append({"path": name, "device": cfg.device, "N": n, "env-steps/s": n * cfg.steps_per_call / seconds,
                         "us/step": 1e6 * seconds / cfg.steps_per_call})
            env.close()
    return rows
