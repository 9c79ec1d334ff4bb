"""Env-steps/s with and without episode logging (K logged envs, with and without frames), issue 6.

Each row steps N envs under the random policy; the logged rows also call EpisodeRecorder.record_step after
every step (lossless, to a real file in a temporary directory), so the rate includes the gather, the one
device→host copy, the writer thread's share of the cores and any back-pressure from its bounded queue.
With frames, the rate also includes rendering the first-person frames (a vector env renders nothing).
"CPU us/step" is the process CPU time (all threads) per batched step, steadier than wall time on a shared
machine; "CPU us/logged env-step" is the logging's share of it per logged env.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import torch

from gj_warp import EnvConfig, GroupJoinEnv
from gj_warp.benchmarks import synchronize, timed
from gj_warp.episodes import EpisodeRecorder
from gj_warp.policies import make_policy

SECTION = "logging"
TITLE = "Episode logging: env-steps/s with and without an EpisodeRecorder"


@dataclass(frozen=True)
class Config:
    device: str = "cpu"
    """'cpu' or 'cuda[:N]'."""
    num_envs: Optional[int] = None
    """Envs stepped together (N); default 64 on the CPU, 4096 on CUDA."""
    logged_envs: list[int] = field(default_factory=lambda: [1, 16])
    """Numbers of logged envs (K) to measure."""
    frames: list[bool] = field(default_factory=lambda: [False, True])
    """Measure without and with first-person frames."""
    steps_per_call: int = 50
    """Env steps per timed call."""
    min_seconds: float = 2.0
    """Time each row for at least this long."""
    queue_size: int = 64
    """Recorder queue size (steps)."""


WARMUP = 2


def _rate(env, policy, cfg: Config, recorder=None) -> tuple[float, float]:
    """(env-steps/s of wall time, process CPU µs per batched step: all threads, steadier under contention)."""
    def steps():
        for _ in range(cfg.steps_per_call):
            actions = policy()
            result = env.step(actions)
            if recorder is not None:
                recorder.record_step(actions, *result[1:])

    cpu_start = time.process_time()
    seconds, reps = timed(steps, env.device, cfg.min_seconds, warmup=WARMUP)
    cpu = time.process_time() - cpu_start
    return env.num_envs * cfg.steps_per_call / seconds, 1e6 * cpu / ((reps + WARMUP) * cfg.steps_per_call)


def run(cfg: Config) -> list[dict]:
    num_envs = cfg.num_envs or (4096 if torch.device(cfg.device).type == "cuda" else 64)
    env = GroupJoinEnv(EnvConfig(num_envs=num_envs), device=cfg.device)
    policy = make_policy("random", env, seed=0)
    env.reset(seed=0)
    base, base_cpu = _rate(env, policy, cfg)
    rows = [{"device": str(env.device), "N": num_envs, "K logged": 0, "frames": False, "env-steps/s": base,
             "vs. no logging": 1.0, "CPU us/step": base_cpu, "CPU us/logged env-step": 0.0, "dropped": 0,
             "bytes/logged step": 0.0}]
    for frames in cfg.frames:
        for k in cfg.logged_envs:
            with tempfile.TemporaryDirectory() as tmp:
                path = Path(tmp) / "episodes.mcap"
                with EpisodeRecorder(path, env, env_ids=list(range(k)), frames=frames,
                                     queue_size=cfg.queue_size) as rec:
                    env.reset(seed=0)
                    rec.start()
                    rate, cpu = _rate(env, policy, cfg, rec)
                    synchronize(env.device)
                counts = rec.counts
                size = path.stat().st_size
            rows.append({"device": str(env.device), "N": num_envs, "K logged": k, "frames": frames,
                         "env-steps/s": rate, "vs. no logging": rate / base, "CPU us/step": cpu,
                         "CPU us/logged env-step": (cpu - base_cpu) / k, "dropped": counts["dropped"],
                         "bytes/logged step": size / max(counts["written"], 1)})
    env.close()
    if torch.cuda.is_available():
        torch.cuda.empty_cache()
    return rows
