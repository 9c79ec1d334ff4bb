"""The study's figures: learning curves over seeds, the thesis' trajectory comparison, the side-by-side video.

Everything is drawn from files the steps left behind (metrics.jsonl of the training runs, the MCAP logs
of the evaluations), so ``--report-only`` redraws it without running anything.
- Learning curves: per configuration, the mean over seeds (line) ± the sample std (band) of the training
  episodes' return and success rate at each iteration, against env steps.
- Trajectories: for each of the 8 demo starts, the robot's path under the best learned policy, sfm and
  straight, overlaid, with each run's human trails (the humans move differently under each policy).
- Video: the best learned policy (left) and sfm (right) from each demo start in turn, one shared top-down
  frame per start (gj_warp.episodes.replay's view), real time at 60/video_every frames per second.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: the study runs on machines without a display
import cv2  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from gj_warp.atomic import save_figure  # noqa: E402
from gj_warp.camera_geometry import HUMAN_COLOURS  # noqa: E402
from gj_warp.errors import EpisodeLogError  # noqa: E402

POLICY_COLOURS = {"learned": "#d62728", "sfm": "#9467bd", "straight": "#7f7f7f"}
"""Policy colours of the trajectory figure, apart from the humans' own (blue, green for K = 2)."""


def _save(fig, path: Path) -> Path:
    return save_figure(fig, path, dpi=90)


def seed_curves(metric_rows: list[list[dict]], bins: int = 40) -> dict[str, np.ndarray]:
    """Training curves of several seeds on one grid: ``bins`` equal spans of env steps (the x value is each
    span's end); per seed and span, the return and success rate of the training episodes that ended in it
    (the iterations' means weighted by their episode counts: a short rollout ends few episodes, so single
    iterations are noisy). NaN where a seed ended no episode in a span or did not get that far.
    Returns steps (B,), return_mean and success_rate (S, B)."""
    last = max((row["global_step"] for rows in metric_rows for row in rows), default=0)
    edges = np.linspace(0.0, float(last), bins + 1)
    sums = np.zeros((3, len(metric_rows), bins))  # episodes, return × episodes, success × episodes
    for s, rows in enumerate(metric_rows):
        for row in rows:
            episodes = row.get("episodes") or 0
            if not episodes or row.get("return_mean") is None:
                continue
            b = min(int(np.searchsorted(edges, row["global_step"], side="left")) - 1, bins - 1)
            b = max(b, 0)
            sums[:, s, b] += (episodes, episodes * row["return_mean"], episodes * (row.get("success_rate") or 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        return {"steps": edges[1:], "return_mean": sums[1] / np.where(sums[0] > 0, sums[0], np.nan),
                "success_rate": sums[2] / np.where(sums[0] > 0, sums[0], np.nan)}


def _band(ax, steps: np.ndarray, matrix: np.ndarray, colour, label: str, scale: float = 1.0) -> None:
    with np.errstate(invalid="ignore"), _quiet():
        count = np.sum(np.isfinite(matrix), axis=0)
        mean = np.nanmean(matrix, axis=0) * scale
        std = np.where(count > 1, np.nanstd(matrix, axis=0, ddof=1), 0.0) * scale
    ok = np.isfinite(mean) & np.isfinite(steps)
    if not ok.any():
        label += " (no training episode ended)"
    ax.plot(steps[ok], mean[ok], ".-", color=colour, label=label, markersize=3)
    ax.fill_between(steps[ok], (mean - std)[ok], (mean + std)[ok], color=colour, alpha=0.2, linewidth=0)


class _quiet:
    """Silence NumPy's 'mean of empty slice' warnings for iterations no seed reached."""

    def __enter__(self):
        import warnings

        self._catch = warnings.catch_warnings()
        self._catch.__enter__()
        warnings.simplefilter("ignore", RuntimeWarning)

    def __exit__(self, *exc):
        self._catch.__exit__(*exc)


def plot_config_curves(metric_rows: list[list[dict]], path: Path, title: str) -> Path:
    """Return and success rate (mean ± std over seeds) of one configuration."""
    curves = seed_curves(metric_rows)
    fig, (ax_return, ax_success) = plt.subplots(1, 2, figsize=(9, 3.2))
    label = f"mean ± std over {len(metric_rows)} seeds"
    _band(ax_return, curves["steps"], curves["return_mean"], "C0", label)
    _band(ax_success, curves["steps"], curves["success_rate"], "C0", label, scale=100.0)
    ax_return.set(xlabel="env steps", ylabel="training episode return")
    ax_success.set(xlabel="env steps", ylabel="training success rate (%)", ylim=(-2, 102))
    for ax in (ax_return, ax_success):
        ax.grid(alpha=0.3)
    ax_return.legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def plot_group_curves(curves_by_config: dict[str, list[list[dict]]], path: Path, title: str) -> Path:
    """Every configuration's mean return ± std over seeds in one panel (x: fraction of each run's budget,
    since the configurations train for different numbers of steps)."""
    fig, ax = plt.subplots(figsize=(7, 3.8))
    for i, (name, rows) in enumerate(curves_by_config.items()):
        curves = seed_curves(rows)
        steps = curves["steps"]
        if not len(steps) or steps[-1] <= 0:
            continue
        _band(ax, steps / steps[-1], curves["return_mean"], f"C{i % 10}", name)
    ax.set(xlabel="fraction of the run's env steps", ylabel="training episode return")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def first_episodes(episodes: list, count: int = 8) -> list:
    """The first logged episode of each env 0..count−1 (a demo log has one start per env)."""
    by_env: dict[int, object] = {}
    for episode in sorted(episodes, key=lambda e: (e.env_id, e.episode, e.start_time_ns)):
        by_env.setdefault(episode.env_id, episode)
    missing = [i for i in range(count) if i not in by_env]
    if missing:
        raise EpisodeLogError(f"the demo log has no episode of env(s) {missing}")
    return [by_env[i] for i in range(count)]


def plot_trajectories(runs: dict[str, list], path: Path, labels: dict[str, str], ospace_radius: float = 1.0,
                      personal_space: float = 1.2, half_extent: float = 6.5) -> Path:
    """The 8 demo starts: each policy's robot path (solid) and the humans' trails under it (dotted), overlaid.

    runs: policy name ('learned', 'sfm', 'straight') → 8 Episodes (demo start i = element i)."""
    fig, axes = plt.subplots(2, 4, figsize=(13, 6.6))
    for start, ax in enumerate(axes.flat):
        first = next(iter(runs.values()))[start].trajectory
        for k, human in enumerate(first["human_pos"][0]):
            ax.add_patch(plt.Circle(human, personal_space, fill=False, ls="--", lw=0.6, color="0.6"))
            colour = np.asarray(HUMAN_COLOURS[k % len(HUMAN_COLOURS)]) / 255.0
            ax.add_patch(plt.Circle(human, 0.28, color=colour, alpha=0.6))
        ax.add_patch(plt.Circle(first["center"][0], ospace_radius, fill=False, lw=0.8, color="0.3"))
        for name, episodes in runs.items():
            traj = episodes[start].trajectory
            colour = POLICY_COLOURS.get(name, "k")
            robot = traj["robot_pos"]
            ax.plot(robot[:, 0], robot[:, 1], color=colour, lw=1.6, label=labels.get(name, name))
            ax.plot(robot[-1, 0], robot[-1, 1], "o", color=colour, ms=4)
            for k in range(traj["human_pos"].shape[1]):
                trail = traj["human_pos"][:, k]
                ax.plot(trail[:, 0], trail[:, 1], ":", color=colour, lw=1.2)
                ax.plot(trail[-1, 0], trail[-1, 1], "s", color=colour, ms=3)
        ax.plot(*first["robot_pos"][0], "k^", ms=6)
        ax.set_aspect("equal")
        ax.set(xlim=(-half_extent, half_extent), ylim=(-half_extent, half_extent))  # the same scale in every panel
        x, y = first["robot_pos"][0]
        ax.set_title(f"demo start {start} ({x:.1f}, {y:.1f})", fontsize=8)
        ax.grid(alpha=0.2)
        ax.tick_params(labelsize=6)
    axes.flat[0].legend(fontsize=6, loc="best")
    fig.suptitle("Robot paths (solid; ▲ start, ● end) and the humans' trails under each policy (dotted; ■ end) "
                 "from the demo starts; discs: humans at the start, dashed: their personal space (1.2 m)", fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


def write_side_by_side(left: list, right: list, path: Path, labels: tuple[str, str], dt: float, every: int = 2,
                       size: int = 256) -> Path:
    """MP4 of two policies from the same demo starts: left and right panels, one start after another."""
    return write_panels([left, right], path, list(labels), dt, every, size, columns=2)


def write_panels(runs: list[list], path: Path, labels: list[str], dt: float, every: int = 2, size: int = 256,
                 columns: int = 2) -> Path:
    """MP4 of several policies from the same demo starts, a panel each in rows of ``columns``, one start after
    another, every panel of a start in the same frame of the world so that the paths compare at a glance."""
    from gj_warp.episodes.replay import TopDownView
    from gj_warp.topdown import auto_frame

    rows = -(-len(runs) // columns)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.mp4")
    video = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), max(1.0, 1.0 / (dt * every)),
                            (columns * size, rows * size))
    if not video.isOpened():
        raise EpisodeLogError(f"OpenCV cannot write an MP4 (mp4v) to {tmp}")
    blank = np.zeros((size, size, 3), dtype=np.uint8)
    try:
        for start, episodes in enumerate(zip(*runs)):
            views = [TopDownView(ep, size=size) for ep in episodes]
            centre, half = auto_frame(*[ep.trajectory[k] for ep in episodes for k in ("robot_pos", "human_pos")])
            for view in views:
                view.view_center, view.half_extent = centre, half
            last = max(ep.length for ep in episodes)
            for t in list(range(0, last + 1, every)) + ([last] if last % every else []):
                panels = [view.draw(min(t, ep.length), f"start {start} {label} t={min(t, ep.length) * dt:.2f}s")
                          for view, ep, label in zip(views, episodes, labels)]
                panels += [blank] * (rows * columns - len(panels))
                grid = np.concatenate([np.concatenate(panels[r * columns:(r + 1) * columns], axis=1)
                                       for r in range(rows)], axis=0)
                video.write(np.ascontiguousarray(grid[..., ::-1]))
    finally:
        video.release()
    os.replace(tmp, path)
    return path


def copy_figure(source: str | Path, path: Path) -> Path | None:
    """Copy a figure another part made (the SAE run's) beside the study's; None if it does not exist."""
    source = Path(source)
    if not source.is_file():
        return None
    path.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(source, path)
    return path

