"""The study's targets and the thesis' table beside ours, from the steps actually done.

Every target line says **met**, **missed** or **not yet measured**, and a verdict drawn from part of the study
says which part: "met" is only written for what was measured and met.
"""

from __future__ import annotations

import math

from gj_warp.study.aggregate import ORIGINAL_EARLY, ConfigSummary, group_tables, study_groups
from gj_warp.study.config import StudyConfig
from gj_warp.study.markers import read_marker
from gj_warp.study.plan import plan

LEARNED_SUCCESS = 0.95
"""Issue 56's bar for a configuration that learns: ≥ 95 % success on each seed (with fewer intrusion steps than
straight and a return above sfm's)."""

GPU_MINUTES = 60.0
"""Issue 56's budget for the whole study: at most 60 minutes of one H100."""


def _worst(rows: list[dict], key: str, low_is_bad: bool) -> float:
    values = [r[key] for r in rows if r.get(key) is not None and math.isfinite(r[key])]
    if not values:
        return math.nan
    return min(values) if low_is_bad else max(values)


def learning_verdict(summary: ConfigSummary, straight: ConfigSummary | None, sfm: ConfigSummary | None) -> str:
    """Issue 56's learning target for one configuration: every seed ≥ 95 % success, fewer intrusion steps than
    straight and a return above sfm's; 'not yet measured' until a seed is evaluated (and while a baseline is not)."""
    if not summary.rows or straight is None or not straight.rows or sfm is None or not sfm.rows:
        return "**not yet measured**"
    limit_intrusion = straight.rows[0]["intrusion_steps"]
    limit_return = sfm.rows[0]["mean_return"]
    failed = []
    for seed, row in enumerate(summary.rows):
        misses = []
        if not row["success_rate"] >= LEARNED_SUCCESS:
            misses.append(f"success {100 * row['success_rate']:.1f} %")
        if not row["intrusion_steps"] < limit_intrusion:
            misses.append(f"{row['intrusion_steps']:.3g} intrusion steps")
        if not row["mean_return"] > limit_return:
            misses.append(f"return {row['mean_return']:.3g}")
        if misses:
            failed.append(f"{', '.join(misses)}")
    if failed:
        return f"**missed** on {len(failed)} of {len(summary.rows)} evaluated seeds ({'; '.join(failed)})"
    if len(summary.rows) < summary.planned:
        return (f"met on the {len(summary.rows)} of {summary.planned} seeds evaluated so far, **not yet measured** on "
                "the rest")
    return "**met**"


def learning_targets_markdown(cfg: StudyConfig, group_name: str = "main") -> list[str]:
    """One line per configuration of a group: issue 56's learning target on random episodes."""
    groups = study_groups(cfg)
    if group_name not in groups:
        return []
    tables = group_tables(cfg, groups[group_name], "random")
    baselines = {s.name: s for s in tables["baselines"]}
    straight, sfm = baselines.get("straight"), baselines.get("sfm")
    bar = (f"≥ {100 * LEARNED_SUCCESS:g} % success on each seed, fewer intrusion steps than straight"
           + (f" ({straight.rows[0]['intrusion_steps']:.3g})" if straight and straight.rows else "")
           + " and a return above sfm's" + (f" ({sfm.rows[0]['mean_return']:.3g})" if sfm and sfm.rows else ""))
    return [f"- {group_name}, {s.name} learns ({bar}): {learning_verdict(s, straight, sfm)}." for s in tables["configs"]]


def _step_seconds(cfg: StudyConfig) -> tuple[list[tuple[object, float]], list[object]]:
    """(step, seconds) of the done steps and the steps left, in plan order."""
    done, left = [], []
    for step in plan(cfg):
        marker = read_marker(cfg.out, step.key)
        if marker is None:
            left.append(step)
        else:
            seconds = marker["result"].get("train_wall_s", marker["wall_s"]) if step.kind == "train" else marker["wall_s"]
            done.append((step, float(seconds)))
    return done, left


def projected_seconds(cfg: StudyConfig) -> tuple[float, float, int]:
    """(seconds of the done steps, projected seconds of the steps left, how many left had no measured likeness):
    a step left is projected at the mean of the done steps of its kind and configuration, else of its kind."""
    done, left = _step_seconds(cfg)
    by_config: dict[tuple, list[float]] = {}
    by_kind: dict[str, list[float]] = {}
    for step, seconds in done:
        by_config.setdefault((step.kind, step.config, step.task), []).append(seconds)
        by_kind.setdefault(step.kind, []).append(seconds)
    projected, unknown = 0.0, 0
    for step in left:
        like = by_config.get((step.kind, step.config, step.task)) or by_kind.get(step.kind)
        if like:
            projected += sum(like) / len(like)
        else:
            unknown += 1
    return sum(s for _, s in done), projected, unknown


def time_target_markdown(cfg: StudyConfig, held_s: float) -> str:
    """Issue 56's budget: the whole study in ≤ 60 minutes of one GPU; met or missed only once it is complete (or
    already over), with the projection of what is left otherwise."""
    spent_s, projected_s, unknown = projected_seconds(cfg)
    _, left = _step_seconds(cfg)
    head = f"- the full study needs ≤ {GPU_MINUTES:g} minutes of one GPU: "
    if not left:
        verdict = "**met**" if held_s <= 60 * GPU_MINUTES else "**missed**"
        return head + f"{verdict} ({held_s / 60:.1f} min of GPU time held by the invocations)."
    projection = (f"; the {len(left)} steps left project to {projected_s / 60:.0f} min more at the measured rates"
                  + (f", {unknown} of them with no measured likeness yet" if unknown else ""))
    if held_s > 60 * GPU_MINUTES:
        return head + f"**missed** ({held_s / 60:.1f} min held so far, with steps left{projection})."
    return head + (f"**not yet measured** ({held_s / 60:.1f} min held so far; the done steps' own times add up to "
                   f"{spent_s / 60:.1f} min{projection}).")


def _cell(summary: ConfigSummary, key: str, low_is_bad: bool, scale: float = 1.0, digits: int = 3) -> str:
    value = summary.metrics[key]
    if value.n == 0:
        return "n/a"
    text = f"{scale * value.mean:.{digits}g}" + (f" ± {scale * value.std:.{digits}g}" if value.n > 1 else "")
    if not summary.baseline and value.n > 1:
        text += f" (worst {scale * _worst(summary.rows, key, low_is_bad):.{digits}g})"
    return text


THESIS_LABELS = {"random": "random (lower baseline)", "vector-lstm": "Vector+LSTM (upper baseline)",
                 "camera-saev-lstm": "CameraOnly+SAEV+LSTM", "camera-convae-lstm": "CameraOnly+ConvAE+LSTM"}


def thesis_table_markdown(cfg: StudyConfig, group_name: str = "main") -> list[str]:
    """The thesis' relative performance (SPEC §9: the early numbers, all that was recovered) beside ours."""
    from gj_warp.results import markdown_table

    groups = study_groups(cfg)
    tables = group_tables(cfg, groups[group_name], "random")
    rows = []
    for summary in tables["configs"] + tables["baselines"]:
        thesis = ORIGINAL_EARLY.get(summary.name)
        seeds = "baseline" if summary.baseline else f"{summary.seeds}/{summary.planned}"
        rows.append({"configuration": summary.name, "thesis rel. perf. (%)": "not recovered" if thesis is None
                     else f"{thesis:g}", "ours rel. perf. (%)": _cell(summary, "relative_performance", True),
                     "success (%)": _cell(summary, "success_rate", True, scale=100.0),
                     "intrusion steps": _cell(summary, "intrusion_steps", False),
                     "human displacement (m)": _cell(summary, "human_displacement_m", False), "seeds": seeds})
    caveat = tables["reference_caveat"]
    return [f"Ours: {cfg.eval_episodes} random episodes per policy, final checkpoints, mean ± sample std over seeds "
            "and the worst seed; relative performance against random and the mean return of "
            f"`{tables['reference'] or 'none'}`." + (f" **Relative performance means nothing here:** {caveat}."
                                                     if caveat else ""), "", markdown_table(rows), ""]


DIFFERENCES = """Where ours differs from the thesis, and why. The thesis' numbers are its early ones (SPEC §9, probably
under its v0.1a reward; the final table was not recovered), so only their order compares, not their values. Ours
train on the default task: the polite reward (v0.2a paid a slow approach that never joins best), robot-frame
vectors (in the world frame PPO learnt to cut through personal spaces) and 20 s episodes (from the far starts a join
takes longer than 5 s); the thesis-task group trains the same configurations on the thesis' own task. Budgets are
ours: vector 6M steps at 256 envs, camera 30M at 4,096 envs (at the thesis' 3M how politely a camera policy joins
is a draw), learning rates 3e-4 / 1e-4 instead of 1e-4 / 1e-7 (the ablation runs 1e-7). Camera-only feed-forward
policies see the features of 3 frames 4 steps apart, as ML-Agents could stack observations: one frame cannot show
the robot its own speed. docs/presets.md gives the measurement behind each choice."""
