"""Benchmarks, one module per area, each with a ``Config`` dataclass and ``run(cfg) -> list[dict]``.

``scripts/bench.py AREA`` runs one and prints (or, with ``--record``, records) its table.
"""

import dataclasses
import math
import time

import torch

from gj_warp.errors import ConfigError

MAX_COUNT = 2**24
"""The upper bound of every count a benchmark takes (envs, steps, iterations...): EnvConfig.num_envs' own."""
MAX_SECONDS = 3600.0
"""The upper bound of a benchmark's time per measurement (--min-seconds): an hour, not a hang."""


def check_numbers(cfg, prog: str) -> None:
    """ConfigError naming the flag for a number out of range in a benchmark Config: counts are integers in
    [0, MAX_COUNT] (seeds any int >= 0), times finite in (0, MAX_SECONDS]. Before, ``bench.py env --min-seconds nan``
    timed forever (no elapsed time is >= NaN)."""
    for field in dataclasses.fields(cfg):
        value = getattr(cfg, field.name)
        flag = f"{prog} --{field.name.replace('_', '-')}"
        for item in value if isinstance(value, (list, tuple)) else [value]:
            if isinstance(item, bool) or not isinstance(item, (int, float)):
                continue
            if isinstance(item, float) or field.name.endswith(("seconds", "_s")):
                if not math.isfinite(item) or not 0 < item <= MAX_SECONDS:
                    raise ConfigError(f"{flag} = {item!r} is out of range; allowed: (0, {MAX_SECONDS:g}] seconds")
            elif item < 0 or (item > MAX_COUNT and "seed" not in field.name):
                high = "" if "seed" in field.name else f", {MAX_COUNT:,}"
                raise ConfigError(f"{flag} = {item!r} is out of range; allowed: integers in [0{high}]")


def synchronize(device) -> None:
    """Wait for the device, so a clock read after it measures finished work."""
    dev = torch.device(device)
    if dev.type == "cuda":
        torch.cuda.synchronize(dev)


def timed(fn, device, min_seconds: float = 1.0, warmup: int = 3, min_reps: int = 5) -> tuple[float, int]:
    """(seconds per call, calls timed) of ``fn()``, after warm-up, repeating until ``min_seconds`` pass."""
    if not (isinstance(min_seconds, (int, float)) and math.isfinite(min_seconds) and min_seconds <= MAX_SECONDS):
        raise ConfigError(f"min_seconds = {min_seconds!r} is out of range; allowed: finite, at most {MAX_SECONDS:g}")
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
