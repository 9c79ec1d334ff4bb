"""The study's trajectory section: the best learned policy against sfm and straight from the demo starts (figure and
MP4), and every configuration side by side, drawn from the evaluations' MCAP logs."""

from __future__ import annotations

import math
import os
from pathlib import Path

from gj_warp.results import markdown_table, section_path
from gj_warp.study import figures
from gj_warp.study.aggregate import group_tables, study_groups
from gj_warp.study.config import StudyConfig
from gj_warp.study.markers import read_marker
from gj_warp.study.plan import baseline_key, eval_key


def _link(cfg: StudyConfig, path: Path | None) -> str:
    """A markdown path of ``path`` relative to the file the sections land in ('(missing)' when there is none)."""
    if path is None:
        return "(missing)"
    results_file = section_path(cfg.results_path, f"study-{cfg.size}-overview")  # a front page's topic file
    return Path(os.path.relpath(Path(path).resolve(), results_file.resolve().parent)).as_posix()


def figures_dir(cfg: StudyConfig) -> Path:
    """Where the study's figures go."""
    return Path(cfg.figures_dir) if cfg.figures_dir else Path(cfg.out) / "figures"


def best_learned(cfg: StudyConfig) -> tuple[str, int] | None:
    """(configuration, seed) of the main study whose policy the trajectory figure and the MP4 show: the
    configuration that joined most often on random episodes (mean over seeds; ties: higher mean return),
    then its seed by the same order. Success comes first because the figure shows how a policy joins: at
    small budgets the highest return can belong to a policy that stays where it starts."""
    tables = group_tables(cfg, study_groups(cfg)["main"], "random")
    trained = [s for s in tables["configs"] if s.seeds]
    if not trained:
        return None

    def order(success: float, ret: float) -> tuple[float, float]:
        return tuple(v if math.isfinite(v) else -math.inf for v in (success, ret))

    best = max(trained, key=lambda s: order(s.metrics["success_rate"].mean, s.metrics["mean_return"].mean))
    rows = {s: read_marker(cfg.out, eval_key("main", best.name, s)) for s in range(cfg.seeds)}
    rows = {s: m["result"]["random"] for s, m in rows.items() if m is not None}
    seed = max(rows, key=lambda s: order(rows[s]["success_rate"], rows[s]["mean_return"]))
    return best.name, seed


def trajectories_markdown(cfg: StudyConfig) -> str:
    from gj_warp.episodes import read_episodes
    from gj_warp.study.evaluation import DEMO_LOG

    best = best_learned(cfg)
    logs = {"sfm": Path(cfg.out) / baseline_key(2, "sfm") / DEMO_LOG,
            "straight": Path(cfg.out) / baseline_key(2, "straight") / DEMO_LOG}
    if best is not None:
        logs = {"learned": Path(cfg.out) / eval_key("main", *best) / DEMO_LOG, **logs}
    if best is None or not all(p.is_file() for p in logs.values()):
        return ("### Trajectory comparison\n\nNot yet: it needs an evaluated learned policy and the sfm and straight "
                "demo logs.")
    runs = {name: figures.first_episodes(read_episodes(path)) for name, path in logs.items()}
    label = f"learned: {best[0]} seed {best[1]}"
    picture = figures.plot_trajectories(runs, figures_dir(cfg) / "trajectories.png",
                                        {"learned": label, "sfm": "sfm", "straight": "straight"})
    video = figures.write_side_by_side(runs["learned"], runs["sfm"], figures_dir(cfg) / "learned_vs_sfm.mp4",
                                       (label, "sfm"), dt=1.0 / 60.0, every=cfg.video_every)
    every_config = all_configurations_video(cfg)
    rows = []
    for start in range(8):
        row = {"demo start": start}
        for name, episodes in runs.items():
            episode = episodes[start]
            row[f"{name}: joined"] = "yes" if episode.summary.success else "no"
            row[f"{name}: steps"] = episode.length
        rows.append(row)
    return "\n".join([
        "### Trajectory comparison (the thesis' demo starts)",
        "",
        "Best learned policy of the main study (highest success rate on random episodes, then mean return): "
        f"**{best[0]}, seed {best[1]}**, against sfm and straight from the same 8 starts; drawn from the "
        "evaluation's MCAP logs.",
        "",
        f"![trajectories]({_link(cfg, picture)})",
        "",
        "Side by side, the learned policy (left) and sfm (right) from each start in turn: "
        f"[{video.name}]({_link(cfg, video)})",
        "",
        every_config,
        "",
        markdown_table(rows),
    ])


def all_configurations_video(cfg: StudyConfig) -> str:
    """Every configuration of the main study (its seed that joined most often, then the higher return) beside sfm
    and straight from the 8 demo starts, one MP4; a line naming what is missing while some are not evaluated."""
    from gj_warp.episodes import read_episodes
    from gj_warp.study.evaluation import DEMO_LOG

    runs, labels, missing = [], [], []
    for config in cfg.configs:
        rows = {s: read_marker(cfg.out, eval_key("main", config, s)) for s in range(cfg.seeds)}
        rows = {s: m["result"]["random"] for s, m in rows.items() if m is not None}
        logs = {s: Path(cfg.out) / eval_key("main", config, s) / DEMO_LOG for s in rows}
        rows = {s: r for s, r in rows.items() if logs[s].is_file()}
        if not rows:
            missing.append(config)
            continue
        seed = max(rows, key=lambda s: (rows[s]["success_rate"], rows[s]["mean_return"]))
        runs.append(figures.first_episodes(read_episodes(logs[seed])))
        labels.append(f"{config} s{seed}")
    for policy in ("sfm", "straight"):
        log = Path(cfg.out) / baseline_key(2, policy) / DEMO_LOG
        if log.is_file():
            runs.append(figures.first_episodes(read_episodes(log)))
            labels.append(policy)
    if len(runs) < 2:
        return "All configurations side by side: not yet (fewer than two evaluated policies)."
    # small panels at half the frame rate: ten policies in one MP4 of a few MB
    video = figures.write_panels(runs, figures_dir(cfg) / "all_configurations.mp4", labels, dt=1.0 / 60.0,
                                 every=2 * cfg.video_every, size=128, columns=5)
    note = f" (not yet evaluated: {', '.join(missing)})" if missing else ""
    return (f"All configurations side by side from the same 8 starts, each its best seed on random episodes, with sfm "
            f"and straight{note}: [{video.name}]({_link(cfg, video)})")
