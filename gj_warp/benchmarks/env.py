"""Env-steps/s of the vector env under the random policy, over batch sizes (issue: core simulator)."""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from gj_warp import EnvConfig, GroupJoinEnv
from gj_warp.benchmarks import timed
from gj_warp.policies import make_policy

SECTION = "env"
TITLE = "Vector env: env-steps/s, random policy"


@dataclass(frozen=True)
class Config:
    device: str = "cpu"
    """'cpu' or 'cuda[:N]'."""
    num_envs: list[int] = field(default_factory=lambda: [1, 64, 1024, 16384])
    """Batch sizes to measure (on CUDA, e.g. up to 1048576)."""
    num_humans: int = 2
    """Humans per group."""
    steps_per_call: int = 10
    """Steps per timed call."""
    min_seconds: float = 1.0
    """Time each batch size for at least this long."""
    cuda_graph: bool = True
    """Capture step() as a CUDA graph (CUDA only)."""


def run(cfg: Config) -> list[dict]:
    rows = []
    for n in cfg.num_envs:
        env = GroupJoinEnv(EnvConfig(num_envs=n, num_humans=cfg.num_humans, use_cuda_graph=cfg.cuda_graph), device=cfg.device)
        env.reset(seed=0)
        policy = make_policy("random", env, seed=0)

        def steps():
            for _ in range(cfg.steps_per_call):
                env.step(policy())

        seconds, reps = timed(steps, env.device, cfg.min_seconds)
        rate = n * cfg.steps_per_call / seconds
        rows.append({"device": str(env.device), "N": n, "K": cfg.num_humans, "env-steps/s": rate,
                     "us/step": 1e6 * seconds / cfg.steps_per_call, "graph": cfg.cuda_graph and env.device.type == "cuda"})
        del env
        if torch.cuda.is_available():
            torch.cuda.empty_cache()
    return rows
