"""Shared fixtures: the devices to test on (CPU always, CUDA when present) and random scenes."""

import importlib
import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import gj_warp.warp_runtime  # noqa: F401  (quiets Warp before anything imports it)

DEVICES = ["cpu"] + (["cuda:0"] if torch.cuda.is_available() else [])


def _warp_cpu_available() -> bool:
    import warp as wp

    return wp.is_cpu_available()


def _cuda_triton_available() -> bool:
    from gj_warp.sae.epilogue import has_triton

    return torch.cuda.is_available() and has_triton()


# A CUDA test that also runs Warp's kernels on the CPU, or compiles for CUDA, skips with the reason where a GPU host
# lacks Warp's CPU compiler or Triton, instead of failing deep in a compiler.
needs_warp_cpu = pytest.mark.skipif(not _warp_cpu_available(), reason="needs Warp's CPU compiler (none in this Warp)")
needs_cuda_triton = pytest.mark.skipif(not _cuda_triton_available(),
                                       reason="needs CUDA and Triton (torch.compile's CUDA backend)")


@pytest.fixture(params=DEVICES)
def device(request):
    return request.param


def random_scenes(n: int, k: int, seed: int = 0, room: float = 24.5) -> dict:
    """Scenes that reach every branch: intrusions, overlaps, walls, settled humans, fast robots."""
    rng = np.random.default_rng(seed)
    center = rng.uniform(-6, 6, (n, 2))
    kind = np.arange(n) % 5
    center[kind == 4] = np.array([room - 0.6, -room + 0.7]) + rng.uniform(-0.3, 0.3, (int((kind == 4).sum()), 2))
    theta = rng.uniform(0, 2 * np.pi, n)
    ang = theta[:, None] + 2 * np.pi * np.arange(k)[None] / k
    ring = np.stack([np.cos(ang), np.sin(ang)], -1)
    human = center[:, None] + ring * 1.0
    perturb = rng.normal(0, 0.4, (n, k, 2))
    human[kind == 1] += perturb[kind == 1]  # off the ring
    human[kind == 2] = center[kind == 2, None] + rng.uniform(-1.5, 1.5, (int((kind == 2).sum()), k, 2))  # crowded
    human[kind == 0] += rng.uniform(-0.05, 0.05, (int((kind == 0).sum()), k, 2))  # inside the settled band
    robot = center + rng.uniform(-9, 9, (n, 2))
    near = (kind == 2) | (kind == 3) | (kind == 4)
    robot[near] = human[near, 0] + rng.uniform(-0.6, 0.6, (int(near.sum()), 2))  # in a personal space, overlapping
    robot_vel = rng.uniform(-3, 3, (n, 2))
    robot_vel[kind == 3] *= 2.5  # above the soft speed cap
    human_vel = rng.uniform(-1, 1, (n, k, 2))
    # set_state refuses agents beyond the walls: those past one stand on it (|x|, |y| = L - radius) instead.
    robot = np.clip(robot, -(room - 0.25), room - 0.25)
    human = np.clip(human, -(room - 0.28), room - 0.28)
    return dict(robot_pos=robot, robot_vel=robot_vel, human_pos=human, human_vel=human_vel, center=center)


def load_script(name):
    """A user's command as its module gj_warp.cli.<name> (scripts/<name>.py is a shim over it), or a research tool
    of tools/research/ as a module (under a name no installed package has)."""
    if importlib.util.find_spec(f"gj_warp.cli.{name}") is not None:
        return importlib.import_module(f"gj_warp.cli.{name}")
    path = Path(__file__).resolve().parent.parent / "tools" / "research" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"gj_warp_script_{name}", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module
