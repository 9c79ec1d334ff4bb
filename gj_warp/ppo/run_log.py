"""A run's metrics: one JSON line per iteration (cut back to the checkpoint on resume), optional TensorBoard
scalars, the learning-curve PNG drawn from the JSONL, the one host read per iteration, and the MCAP
recorder of training episodes."""

from __future__ import annotations

import json
import math
import os
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path

import torch

from gj_warp.atomic import save_figure, storing
from gj_warp.errors import CheckpointError, ConfigError
from gj_warp.ppo.config import config_to_dict
from gj_warp.ppo.loss import LOSS_METRICS
from gj_warp.results import atomic_write_text

METRICS_NAME = "metrics.jsonl"
CURVE_NAME = "learning_curve.png"
CURVE_EVERY_S = 30.0
"""Wall time between two redraws of the learning curve while a run goes on (the last checkpoint always redraws)."""


TIMING_METRICS = ("wall_s", "sps", "rollout_s", "update_s", "cpu_s")
"""The metrics that time an iteration rather than describe its training: two runs that train the same differ in
these only."""


def without_timing(rows: list[dict]) -> list[dict]:
    """Metrics rows less their TIMING_METRICS: what two runs that train the same have in common."""
    return [{k: v for k, v in row.items() if k not in TIMING_METRICS} for row in rows]


def first_difference(a: list[dict], b: list[dict]) -> tuple[int, dict[str, tuple]] | None:
    """The first row where two runs' metrics differ, timing aside, as (its index, {metric: (a's value, b's)}); None
    where they agree on every row both have. Values compare exactly: JSON keeps a float's every bit."""
    for index, (row_a, row_b) in enumerate(zip(without_timing(a), without_timing(b))):
        differing = {k: (row_a.get(k), row_b.get(k)) for k in dict.fromkeys([*row_a, *row_b])
                     if row_a.get(k) != row_b.get(k)}
        if differing:
            return index, differing
    return None


def read_metrics(path: str | os.PathLike) -> list[dict]:
    """Every row of a metrics.jsonl (a file or a run directory) up to the first that is not a JSON object: a torn
    last line is skipped, and a file that is no metrics at all (a checkpoint.pt, say) has no rows."""
    path = Path(path)
    path = path / METRICS_NAME if path.is_dir() else path
    rows = []
    if path.exists():
        try:
            text = path.read_text(errors="replace")  # binary bytes become a line that is not JSON
        except OSError as err:
            raise ConfigError(f"cannot read metrics {str(path)!r}: {err.strerror or err}") from None
        for line in text.splitlines():
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                break
            if not isinstance(row, dict):
                break
            rows.append(row)
    return rows


def check_rows_reach(rows: list[dict], iteration: int, path: Path) -> None:
    """CheckpointError unless ``rows`` are iterations 1..``iteration``, one each: a resume onto a metrics.jsonl that
    was cut short or deleted is refused, not continued with a silent gap (the lost rows cannot be rebuilt: their
    episodes and losses are in no checkpoint), and the file is left as it is."""
    have = [r.get("iteration") for r in rows]
    if have == list(range(1, iteration + 1)):
        return
    missing = sorted(set(range(1, iteration + 1)) - set(have))
    if not path.exists():
        state = "is missing"
    elif missing:
        state = f"holds {len(have)} of its {iteration} rows (missing: iterations {missing[0]}-{missing[-1]})"
    else:
        state = "holds its rows out of order"
    raise CheckpointError(f"the checkpoint continues from iteration {iteration} but {path} {state}; resuming would "
                          "leave a gap in the run's metrics: put the file back, or start the run over with --overwrite")


class MetricsLog:
    """Appends iteration rows to <run_dir>/metrics.jsonl (and TensorBoard when asked)."""

    def __init__(self, run_dir: str | os.PathLike, keep_until_iteration: int, tensorboard: bool = False):
        self.run_dir = Path(run_dir)
        self.path = self.run_dir / METRICS_NAME
        # A resumed run continues from its checkpoint: rows written after it (before a crash) are redone.
        kept = [r for r in read_metrics(self.path) if r["iteration"] <= keep_until_iteration]
        check_rows_reach(kept, keep_until_iteration, self.path)
        atomic_write_text(self.path, "".join(json.dumps(r) + "\n" for r in kept))
        self.rows = kept
        # unbuffered: a row that a full disk refused is not flushed again (and refused again) at close()
        with storing(self.path):
            self._file = open(self.path, "ab", buffering=0)
        self._writer = None
        if tensorboard:
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError as err:
                raise ConfigError(f"TrainConfig.tensorboard = True needs the tensorboard package: {err}") from err
            self._writer = SummaryWriter(str(self.run_dir / "tensorboard"))

    def append(self, row: dict) -> None:
        """Write one iteration's row (NaN becomes null)."""
        clean = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in row.items()}
        line = memoryview((json.dumps(clean) + "\n").encode())
        with storing(self.path):  # a torn last line is what read_metrics skips; resume cuts back to the checkpoint
            while line:
                line = line[self._file.write(line):]
        self.rows.append(clean)
        if self._writer is not None:
            for key, value in clean.items():
                if isinstance(value, (int, float)) and key not in ("iteration", "global_step"):
                    self._writer.add_scalar(key, value, row["global_step"])

    def close(self) -> None:
        self._file.close()
        if self._writer is not None:
            self._writer.close()


def plot_learning_curve(rows: list[dict], path: str | os.PathLike, title: str = "") -> None:
    """Success rate and mean episode return against env steps (iterations without finished episodes skipped),
    with the deterministic evaluations that choose best.pt as points."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    done = [r for r in rows if r.get("episodes")]
    steps = [r["global_step"] for r in done]
    fig, (ax_success, ax_return) = plt.subplots(1, 2, figsize=(9, 3.2))
    ax_success.plot(steps, [100.0 * r["success_rate"] for r in done])
    ax_success.set(xlabel="env steps", ylabel="success rate (%)", ylim=(-2, 102))
    ax_return.plot(steps, [r["return_mean"] for r in done])
    greedy = [r for r in rows if r.get("greedy_success_rate") is not None]
    if greedy:
        label = "deterministic policy (best.pt evaluations)"
        ax_success.plot([r["global_step"] for r in greedy], [100.0 * r["greedy_success_rate"] for r in greedy], "o",
                        ms=3, label=label)
        ax_return.plot([r["global_step"] for r in greedy], [r["greedy_return_mean"] for r in greedy], "o", ms=3)
        ax_success.legend(fontsize=7, loc="lower right")
    ax_return.set(xlabel="env steps", ylabel="mean episode return")
    for ax in (ax_success, ax_return):
        ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path, dpi=90)


class CurveWriter:
    """Redraws a run's learning curve at checkpoints, at most once every ``every_s`` seconds, and always at the last.

    One redraw costs ~0.3 s of matplotlib on a 2-core CPU; at every checkpoint of `quick` (146 of them) that was
    ~46 s, 14 % of the README's main job. Every 30 s still keeps the figure current for anyone watching a run.
    """

    def __init__(self, path: str | os.PathLike, title: str = "", every_s: float = CURVE_EVERY_S,
                 clock: Callable[[], float] = time.monotonic):
        self.path, self.title, self.every_s, self._clock = Path(path), title, every_s, clock
        self._last: float | None = None

    def update(self, rows: list[dict], final: bool) -> bool:
        """Redraw from ``rows`` if this is the run's last checkpoint, the first, or ``every_s`` has passed."""
        now = self._clock()
        if not final and self._last is not None and now - self._last < self.every_s:
            return False
        plot_learning_curve(rows, self.path, title=self.title)
        self._last = now
        return True


def read_host(parts: dict[str, torch.Tensor]) -> dict[str, list[float]]:
    """Copy several device tensors to the host in one transfer (one sync), split back by name."""
    flat = [t.reshape(-1).float() for t in parts.values()]
    values = torch.cat(flat).tolist()
    out, start = {}, 0
    for name, t in zip(parts, flat):
        out[name] = values[start:start + t.numel()]
        start += t.numel()
    return out


def iteration_row(host: dict, term_names: tuple[str, ...], *, iteration: int,
                  global_step: int, wall_s: float, batch_size: int, elapsed_s: float, rollout_s: float, cpu_s: float,
                  learning_rate: float, clip_coef: float, ent_coef: float) -> dict:
    """One metrics.jsonl row from an iteration's host read (read_host's "episodes", "losses", "explained_variance",
    "log_std_mean") and its timing and schedule; per-episode means are NaN when no episode ended."""
    episodes, return_sum, success_sum, length_sum, *term_sums = host["episodes"]
    per_episode = (lambda total: total / episodes) if episodes else (lambda total: float("nan"))
    return {"iteration": iteration, "global_step": global_step, "wall_s": round(wall_s, 3),
            "sps": round(batch_size / elapsed_s, 1), "rollout_s": round(rollout_s, 4),
            "update_s": round(elapsed_s - rollout_s, 4), "cpu_s": round(cpu_s, 4),
            "episodes": int(episodes), "success_rate": per_episode(success_sum),
            "return_mean": per_episode(return_sum), "length_mean": per_episode(length_sum),
            **{f"term/{name}": per_episode(v) for name, v in zip(term_names, term_sums)},
            **dict(zip(LOSS_METRICS, host["losses"])), "explained_variance": host["explained_variance"][0],
            "log_std_mean": host["log_std_mean"][0],
            "learning_rate": learning_rate, "clip_coef": clip_coef, "ent_coef": ent_coef}


def progress_bar(title: str, total: int, initial: int):
    """The tqdm bar of a training run, counted in env steps."""
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="step", unit_scale=True, dynamic_ncols=True, desc=title)


def open_episode_recorder(cfg, env, run_dir: Path, start_iteration: int):
    """An MCAP recorder of envs 0..log_episodes−1 (a resumed run starts a new file beside the first one)."""
    from gj_warp.episodes import EpisodeRecorder

    name = "episodes.mcap" if start_iteration == 0 else f"episodes-from-iteration-{start_iteration}.mcap"
    metadata = {"preset": cfg.preset, "seed": cfg.seed, "log_every": cfg.log_every, "source": "scripts/train.py",
                "train_config": config_to_dict(cfg)}
    return EpisodeRecorder(run_dir / name, env, env_ids=list(range(cfg.log_episodes)), metadata=metadata)


def window_summary(window: deque) -> dict:
    """Success rate and mean return over the episodes finished in the last few iterations."""
    episodes = sum(w[0] for w in window)
    if not episodes:
        return {"episodes": 0, "success_rate": math.nan, "return_mean": math.nan}
    return {"episodes": int(episodes), "success_rate": sum(w[1] for w in window) / episodes,
            "return_mean": sum(w[2] for w in window) / episodes}
