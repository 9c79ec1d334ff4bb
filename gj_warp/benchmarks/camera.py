"""First-person camera: frames/s of both traversals over image sizes and batch sizes, and env-steps/s of the
camera observation mode (issue 3).

Scenes follow the SPEC §1 reset distribution (group on the ring, robot 2.5-9 m away, looking at the group),
so most frames show both humans. ``--processes 2`` on the CPU splits the envs over two processes that render
at the same time (Warp runs a CPU kernel on one thread) and reports their summed rate. On the CPU, "per
CPU-second" divides by the process's CPU time instead of the wall clock: the rate of one uncontended core.
"""

from __future__ import annotations

import itertools
import multiprocessing as mp
import time
from dataclasses import dataclass
from typing import Optional

import numpy as np
import torch

from gj_warp.benchmarks import synchronize, timed

SECTION = "camera"
WARMUP = 3
TITLE = "First-person camera: frames/s and camera-mode env-steps/s"


@dataclass(frozen=True)
class Config:
    device: str = "cpu"
    """'cpu' or 'cuda[:N]'."""
    num_envs: Optional[list[int]] = None
    """Batch sizes to render (default: 64 1024 4096 16384 on CUDA, 64 256 1024 on the CPU)."""
    sizes: tuple[int, ...] = (64, 96)
    """Square image sizes in pixels."""
    traversals: tuple[str, ...] = ("analytic", "sphere")
    """Traversals to measure."""
    layouts: tuple[str, ...] = ("auto",)
    """Thread layouts to measure ('auto': the renderer's choice; 'pixel', 'quad', 'column', 'strip' or 'row'; 'column'
    and 'strip' render the analytic traversal only and are left out of the sphere rows)."""
    num_humans: int = 2
    """Humans per group."""
    fast_math: bool = False
    """Compile the camera kernels for CUDA with fast math (gj_warp.camera.set_cuda_fast_math; the CPU ignores it)."""
    step_num_envs: Optional[list[int]] = None
    """Batch sizes for env-steps/s in camera mode at 96x96 (default: 16384 on CUDA, 64 256 on the CPU; [] skips)."""
    min_seconds: float = 1.0
    """Time each row for at least this long."""
    processes: int = 1
    """CPU only: split the envs over this many processes rendering at once and report the summed frames/s."""
    seed: int = 0
    """Seed of the benchmark scenes."""


def reset_like_scenes(n: int, k: int, seed: int, device) -> tuple[torch.Tensor, ...]:
    """robot_pos, robot_forward, human_pos, human_heading tensors drawn like SPEC §1 resets."""
    rng = np.random.default_rng(seed)
    center = rng.uniform(-6, 6, (n, 2))
    ang = rng.uniform(0, 2 * np.pi, n)[:, None] + 2 * np.pi * np.arange(k) / k
    human = center[:, None] + np.stack([np.cos(ang), np.sin(ang)], -1)
    robot = center + rng.uniform(-9, 9, (n, 2))
    near = np.linalg.norm(robot - center, axis=1) < 2.5
    while near.any():
        robot[near] = center[near] + rng.uniform(-9, 9, (int(near.sum()), 2))
        near = np.linalg.norm(robot - center, axis=1) < 2.5
    forward = (center - robot) / np.linalg.norm(center - robot, axis=1, keepdims=True)
    heading = ang + np.pi  # facing the group centre

    def t(x):
        return torch.tensor(x, dtype=torch.float32, device=device).contiguous()

    return t(robot), t(forward), t(human), t(heading)


def _defaults(cfg: Config, device: torch.device) -> tuple[list[int], list[int]]:
    cuda = device.type == "cuda"
    num_envs = cfg.num_envs if cfg.num_envs is not None else ([64, 1024, 4096, 16384] if cuda else [64, 256, 1024])
    step_envs = cfg.step_num_envs if cfg.step_num_envs is not None else ([16384] if cuda else [64, 256])
    return num_envs, step_envs


def _render_rate(traversal: str, size: int, n: int, k: int, seed: int, device: str, min_seconds: float,
                 barrier=None, layout: str = "auto") -> tuple[float, float, float, float, str]:
    """(frames/s, seconds per render, visible humans per env, frames per second of this process's CPU time,
    the layout rendered)."""
    from gj_warp.camera import CameraRenderer

    renderer = CameraRenderer(n, k, width=size, height=size, traversal=traversal, device=device, layout=layout)
    scene = reset_like_scenes(n, k, seed, renderer.device)
    renderer.render(*scene)
    visible = float(renderer.visible_humans()[0].float().mean())
    if barrier is not None:
        barrier.wait()
    cpu_start = time.process_time()
    seconds, reps = timed(lambda: renderer.render(*scene), renderer.device, min_seconds, warmup=WARMUP)
    cpu_seconds = (time.process_time() - cpu_start) / (reps + WARMUP)
    return n / seconds, seconds, visible, n / cpu_seconds, renderer.layout


_BARRIER = None  # set in each worker process: the renders start together


def _init_worker(barrier) -> None:
    global _BARRIER
    _BARRIER = barrier


def _worker(job):
    traversal, size, n, k, seed, min_seconds, layout = job
    return _render_rate(traversal, size, n, k, seed, "cpu", min_seconds, _BARRIER, layout)


def _render_rate_split(cfg: Config, traversal: str, size: int, n: int,
                       layout: str) -> tuple[float, float, float, float, str]:
    """Summed frames/s of cfg.processes CPU processes, each rendering its share of the n envs at once."""
    ctx = mp.get_context("spawn")
    barrier = ctx.Barrier(cfg.processes)
    share = n // cfg.processes
    jobs = [(traversal, size, share, cfg.num_humans, cfg.seed + p, cfg.min_seconds, layout)
            for p in range(cfg.processes)]
    with ctx.Pool(cfg.processes, initializer=_init_worker, initargs=(barrier,)) as pool:
        results = pool.map(_worker, jobs)
    rate = sum(r[0] for r in results)
    return rate, n / rate, float(np.mean([r[2] for r in results])), sum(r[3] for r in results), results[0][4]


def _step_rate(cfg: Config, n: int) -> tuple[float, float, float]:
    from gj_warp import EnvConfig, GroupJoinEnv
    from gj_warp.policies import make_policy

    env = GroupJoinEnv(EnvConfig(num_envs=n, num_humans=cfg.num_humans, obs_mode="camera"), device=cfg.device)
    obs, _ = env.reset(seed=cfg.seed)
    policy = make_policy("random", env, seed=cfg.seed)
    cpu_start = time.process_time()
    seconds, reps = timed(lambda: env.step(policy(obs)), env.device, cfg.min_seconds, warmup=WARMUP)
    return n / seconds, seconds, n * (reps + WARMUP) / (time.process_time() - cpu_start)


def run(cfg: Config) -> list[dict]:
    from gj_warp.camera import auto_layout, renders, set_cuda_fast_math
    from gj_warp.warp_runtime import resolve_device

    device = resolve_device(cfg.device)
    num_envs, step_envs = _defaults(cfg, device)
    set_cuda_fast_math(cfg.fast_math)
    math = ", fast math" if cfg.fast_math else ""
    split = cfg.processes > 1 and device.type == "cpu"
    rows, measured = [], set()
    for traversal, layout in itertools.product(cfg.traversals, cfg.layouts):
        if not renders(traversal, layout):
            continue  # CameraRenderer refuses it (the column and strip layouts render the analytic traversal only)
        for size in cfg.sizes:
            for n in num_envs:
                concrete = auto_layout(traversal, device.type, n, size, size) if layout == "auto" else layout
                if (traversal, concrete, size, n) in measured:
                    continue  # 'auto' and the layout it picks: one row
                measured.add((traversal, concrete, size, n))
                if split:
                    rate, seconds, visible, cpu_rate, used = _render_rate_split(cfg, traversal, size, n, layout)
                else:
                    rate, seconds, visible, cpu_rate, used = _render_rate(traversal, size, n, cfg.num_humans, cfg.seed,
                                                                          str(device), cfg.min_seconds, layout=layout)
                rows.append({"device": str(device), "what": f"render {traversal}{math}", "layout": used,
                             "size": f"{size}x{size}", "N": n,
                             "processes": cfg.processes if split else 1, "frames/s": rate, "env-steps/s": "",
                             "ms/call": 1e3 * seconds, "per CPU-second": cpu_rate if device.type == "cpu" else "",
                             "visible humans/env": visible})
    for n in step_envs:
        rate, seconds, cpu_rate = _step_rate(cfg, n)
        synchronize(device)
        rows.append({"device": str(device), "what": f"step, obs_mode=camera{math}", "layout": "auto",
                     "size": "96x96", "N": n, "processes": 1,
                     "frames/s": "", "env-steps/s": rate, "ms/call": 1e3 * seconds,
                     "per CPU-second": cpu_rate if device.type == "cpu" else "", "visible humans/env": ""})
    return rows


if __name__ == "__main__":  # a quick look without scripts/bench.py
    start = time.perf_counter()
    for row in run(Config(num_envs=[64], step_num_envs=[64], min_seconds=0.2)):
        print(row)
    print(f"{time.perf_counter() - start:.1f} s")
