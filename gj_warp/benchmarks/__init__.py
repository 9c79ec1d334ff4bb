"""Benchmarks, one module per area, each with a ``Config`` dataclass and ``run(cfg) -> list[dict]``.

``scripts/bench.py AREA`` runs one and prints (or, with ``--record``, records) its table.
"""

import time

import torch


def synchronize(device) -> None:
    """Wait for the device, so a clock read after it measures finished work."""
    dev = torch.device(device)
    if dev.type == "cuda":
        torch.cuda.synchronize(dev)


def timed(fn, device, min_seconds: float = 1.0, warmup: int = 3, min_reps: int = 5) -> tuple[float, int]:
    """(seconds per call, calls timed) of ``fn()``, after warm-up, repeating until ``min_seconds`` pass."""
    for _ in range(warmup):
        fn()
    synchronize(device)
    reps, start = 0, time.perf_counter()
    while True:
        fn()
        reps += 1
        if reps >= min_reps and reps & (reps - 1) == 0:  # check the clock at powers of two only
            synchronize(device)
            elapsed = time.perf_counter() - start
            if elapsed >= min_seconds:
                return elapsed / reps, reps
