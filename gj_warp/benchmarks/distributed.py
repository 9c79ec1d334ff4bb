"""Data-parallel training env-steps/s and scaling efficiency over 1, 2, 4, 8 processes (issue 8).

Each (preset, processes) cell is one torchrun job on this host, ``gj-warp train PRESET --distributed``
with ``num_envs`` envs per process (weak scaling: every process keeps the work of one), run for ``warmup``
+ ``iterations`` iterations. The rate is the global env steps of the timed iterations over their wall time
on rank 0 (every iteration ends in collectives, so no rank runs ahead); the efficiency is that rate over
``processes`` times the rate of the 1-process job. On CUDA process r drives cuda:r, so a host of G GPUs
measures up to G processes; on a CPU the processes share the cores. The jobs run ``python -m gj_warp.cli train``
with this package first on their path, so they train with the gj_warp that launched them, installed or a checkout.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from gj_warp.benchmarks.train import check_counts, fitting_minibatches
from gj_warp.ppo.presets import preset
from gj_warp.ppo.run_log import read_metrics

SECTION = "distributed"
TITLE = "Data-parallel PPO (torchrun): env-steps/s and scaling efficiency"
# The folder holding this gj_warp package: the jobs import the same one, wherever the caller stands.
PACKAGE_PARENT = Path(__file__).resolve().parents[2]


@dataclass(frozen=True)
class Config:
    device: str = "cpu"
    """'cpu' (gloo) or 'cuda' (NCCL, process r on cuda:r)."""
    presets: list[str] = field(default_factory=lambda: ["quick"])
    """Training presets to measure (e.g. vector-ff camera_speed-saev-ff on GPUs)."""
    processes: list[int] = field(default_factory=lambda: [1, 2])
    """Process counts to measure (1 is always measured first: the reference of the efficiency)."""
    num_envs: int = 0
    """Envs per process for vector presets (0: the preset's own)."""
    camera_num_envs: int = 0
    """Envs per process for camera presets (0: the preset's own)."""
    iterations: int = 5
    """Timed iterations per job."""
    warmup: int = 2
    """Iterations run before timing (kernel loading, communicator set-up)."""
    encoder: str = ""
    """Camera presets: a frozen-encoder name or checkpoint path instead of the preset's."""
    timeout_s: int = 1800
    """Wall-clock limit of one torchrun job."""

    def __post_init__(self) -> None:
        check_counts(self)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _train_args(cfg: Config, name: str, processes: int, out: str) -> tuple[list[str], int, int]:
    """``gj-warp train`` arguments of one job, its envs per process and its global samples per iteration."""
    run = preset(name)
    num_envs = (cfg.num_envs if run.env.obs_mode == "vector" else cfg.camera_num_envs) or run.env.num_envs
    batch = num_envs * run.ppo.num_steps * processes
    args = [name, "--distributed", "--device", cfg.device, "--num-envs", str(num_envs),
            "--ppo.num-minibatches", str(fitting_minibatches(run, num_envs)), "--total-steps", str(batch * (cfg.warmup + cfg.iterations)),
            "--out", out, "--no-progress", "--checkpoint-every", str(10**6)]
    if cfg.encoder:
        args += ["--net.encoder", cfg.encoder]
    return args, num_envs, batch


def _job(cfg: Config, name: str, processes: int) -> dict:
    with tempfile.TemporaryDirectory() as out:
        args, num_envs, batch = _train_args(cfg, name, processes, out)
        command = [sys.executable, "-m", "torch.distributed.run", f"--nproc-per-node={processes}",
                   "--master-addr=127.0.0.1", f"--master-port={_free_port()}", "-m", "gj_warp.cli", "train", *args]
        path = os.environ.get("PYTHONPATH")
        env = {**os.environ, "OMP_NUM_THREADS": "1",
               "PYTHONPATH": str(PACKAGE_PARENT) + (os.pathsep + path if path else "")}
        if cfg.device == "cpu":
            env.setdefault("GLOO_SOCKET_IFNAME", "lo")
        job = subprocess.run(command, capture_output=True, text=True, timeout=cfg.timeout_s, env=env)
        row = {"preset": name, "device": cfg.device, "processes": processes, "N per process": num_envs}
        if job.returncode != 0:
            tail = (job.stderr or job.stdout).strip().splitlines()[-1:] or ["no output"]
            return {**row, "env-steps/s": f"not run: exit {job.returncode}: {tail[0]}"[:160]}
        timed = read_metrics(out)[cfg.warmup:]
    wall = sum(batch / r["sps"] for r in timed)
    rate = batch * len(timed) / wall
    return {**row, "env-steps/s": rate, "per process": rate / processes, "iterations timed": len(timed)}


def run(cfg: Config) -> list[dict]:
    rows = []
    for name in cfg.presets:
        reference = None
        for processes in sorted(set(cfg.processes) | {1}):
            row = _job(cfg, name, processes)
            rate = row["env-steps/s"]
            if processes == 1 and isinstance(rate, float):
                reference = rate
            ok = isinstance(rate, float) and reference
            row["scaling efficiency"] = rate / (processes * reference) if ok else float("nan")
            rows.append(row)
    return rows
