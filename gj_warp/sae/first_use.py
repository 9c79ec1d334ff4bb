"""Encoders that are not shipped but trained once on first use and kept in the user's cache.

The thesis' ConvAE at 96×96 holds about 131M weights (0.5 GB; gj_warp/sae/models.py), too large to ship in the
package, so ``load_pretrained("convae-small")`` trains it the first time it is asked for (a progress bar, about
two minutes on one GPU, the study's recipe) and keeps it in the cache (``cache_dir()``); later runs load it from
there. A file lock makes concurrent first uses train it once.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import sys
from pathlib import Path

FIRST_USE = {
    "convae-small": dict(model="convae", image_size=96, steps=4000, batch_size=64, num_envs=64, heldout_triplets=256,
                         eval_every=100, patience=8, episode_steps=1200),
}
"""Name → SAETrainConfig fields of each encoder trained on first use (the full study's ConvAE recipe)."""

MAX_MINUTES = {"cuda": 2.0, "cpu": 20.0}
"""Wall-clock cap of a first-use training per device type (held-out patience may stop it earlier)."""


def cache_dir() -> Path:
    """$GJ_WARP_CACHE, else $XDG_CACHE_HOME/gj_warp, else ~/.cache/gj_warp."""
    if os.environ.get("GJ_WARP_CACHE"):
        return Path(os.environ["GJ_WARP_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "gj_warp"


def cached_path(name: str) -> Path:
    return cache_dir() / "checkpoints" / f"{name}.pt"


@contextlib.contextmanager
def _training_lock(path: Path):
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path.with_name(path.name + ".lock"), "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes, also when the process dies
        yield


def train_on_first_use(name: str, device) -> Path:
    """The cached checkpoint of ``name``, trained now if absent; KeyError when ``name`` is not trainable here."""
    recipe = FIRST_USE[name]
    path = cached_path(name)
    if path.is_file():
        return path
    with _training_lock(path):
        if path.is_file():  # another process trained it while this one waited
            return path
        import torch

        from gj_warp.sae.run import run_training
        from gj_warp.sae.train import SAETrainConfig

        device = torch.device(device)
        minutes = MAX_MINUTES["cuda" if device.type == "cuda" else "cpu"]
        print(f"[gj_warp] encoder {name!r} is not shipped (the thesis' ConvAE is 0.5 GB): training it once, at most "
              f"{minutes:g} minutes on {device}; it is kept in {path}", file=sys.stderr, flush=True)
        cfg = SAETrainConfig(**recipe, device=str(device), max_minutes=minutes, output_dir=str(path.parent / name),
                             checkpoint_path=str(path), warmup_steps=min(100, max(1, recipe["steps"] // 5)))
        run_training(cfg, command=f"gj_warp.sae.first_use {name}", results_path=None, progress=True)
    return path
