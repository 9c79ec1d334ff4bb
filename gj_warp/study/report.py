"""The study's RESULTS.md sections, generated from the done markers and logs in ``out`` (nothing typed by hand).

Sections (``<size>`` is full, quick or tiny, so each size keeps its own): study-<size>-overview (what ran,
on what, for how long, the issue's targets), -main (the thesis' configurations), -humans (K = 3, 4),
-ablation (the original's camera learning rate and batch), -trajectories (figure and video), -sae (the
autoencoders, the SAEV feature points and their tracking error).
"""

from __future__ import annotations

import datetime
import math
from collections.abc import Callable
from pathlib import Path

from gj_warp.results import git_commit, markdown_table, update_section
from gj_warp.study import figures
from gj_warp.study.aggregate import METRICS, ORIGINAL_EARLY, ConfigSummary, group_tables, study_groups
from gj_warp.study.config import StudyConfig
from gj_warp.study.plan import Group, plan, run_key, sae_key
from gj_warp.study.markers import read_invocations, read_marker
from gj_warp.study.trajectories import _link, figures_dir, trajectories_markdown
from gj_warp.study.targets import DIFFERENCES, learning_targets_markdown, thesis_table_markdown, time_target_markdown

SIZE_LABELS = {
    "full": "full size, one GPU",
    "quick": "CPU quick size (2 shared cores): small networks, 32×32 images, step budgets of thousands to tens of "
             "thousands. It checks that every part of the study runs and reports; it does not measure what the "
             "configurations can learn",
    "tiny": "tiny test size: a handful of PPO iterations, numbers without meaning",
}


def summary_table(summaries: list[ConfigSummary], original: bool = False) -> str:
    """One row per configuration (mean ± std over seeds) and per baseline (one evaluation)."""
    rows = []
    for summary in summaries:
        seeds = "baseline" if summary.baseline else f"{summary.seeds}/{summary.planned}"
        row = {"policy": summary.name, "seeds": seeds}
        for key, title in METRICS:
            value = summary.metrics[key]
            text = value.format()
            if not summary.baseline and 0 < value.n < summary.seeds:
                text += f" ({value.n} seed{'s' if value.n != 1 else ''})"
            row[title] = text
        if original:
            early = ORIGINAL_EARLY.get(summary.name)
            row["original early rel. perf. (%)"] = "" if early is None else f"{early:g}"
        rows.append(row)
    return markdown_table(rows)


def _episode_note(cfg: StudyConfig, episode_set: str) -> str:
    if episode_set == "random":
        return f"{cfg.eval_episodes} random episodes per policy (seed {cfg.eval_seed})"
    return "the 8 demo starts of SPEC §1 (one episode each)"


def _caveat_markdown(tables: dict) -> str:
    """The warning after a table's heading when its relative performance means nothing ('' otherwise)."""
    caveat = tables["reference_caveat"]
    return f" **Relative performance means nothing here:** {caveat}." if caveat else ""


def group_markdown(cfg: StudyConfig, group: Group, reference_group: Group | None = None,
                   original: bool = False) -> list[str]:
    parts = []
    for episode_set in ("random", "demo"):
        tables = group_tables(cfg, group, episode_set, reference_group)
        reference = tables["reference"] or "none (no vector configuration)"
        caveat = _caveat_markdown(tables)
        parts += [f"**{group.name}, K = {group.num_humans}: {_episode_note(cfg, episode_set)}.** Mean ± sample std "
                  f"over training seeds; relative performance against random and the mean return of `{reference}` "
                  f"({tables['reference_group']}) on the same episodes.{caveat}", "",
                  summary_table(tables["configs"] + tables["baselines"], original=original), ""]
    return parts


def _curves(cfg: StudyConfig, group: Group) -> tuple[list[str], dict[str, list[list[dict]]]]:
    from gj_warp.ppo.run_log import read_metrics

    links, by_config = [], {}
    for config in group.configs:
        rows = [read_metrics(Path(cfg.out) / run_key(group.name, config, s)) for s in range(cfg.seeds)]
        rows = [r for r in rows if r]
        if not rows:
            continue
        by_config[config] = rows
        path = figures.plot_config_curves(rows, figures_dir(cfg) / "curves" / f"{group.name}-{config}.png",
                                          f"{config} ({group.name}, K = {group.num_humans}): training curves")
        links.append(f"[{config}]({_link(cfg, path)})")
    return links, by_config


def curves_markdown(cfg: StudyConfig, group: Group) -> list[str]:
    links, by_config = _curves(cfg, group)
    if not by_config:
        return ["Learning curves: no training run has metrics yet."]
    overview = figures.plot_group_curves(by_config, figures_dir(cfg) / f"curves-{group.name}.png",
                                         f"{group.name}: training return, mean ± std over seeds")
    return [f"Learning curves (training episodes, mean ± std over seeds): ![curves]({_link(cfg, overview)})  ",
            "per configuration: " + ", ".join(links)]


def _time_spent(cfg: StudyConfig) -> tuple[dict[str, float], int, int]:
    """Seconds per step kind (training: the trainer's own wall time over all invocations), done and planned."""
    spent: dict[str, float] = {}
    steps = plan(cfg)
    done = 0
    for step in steps:
        marker = read_marker(cfg.out, step.key)
        if marker is None:
            continue
        done += 1
        seconds = marker["result"].get("train_wall_s", marker["wall_s"]) if step.kind == "train" else marker["wall_s"]
        spent[step.kind] = spent.get(step.kind, 0.0) + float(seconds)
    return spent, done, len(steps)


def targets_markdown(cfg: StudyConfig, spent_s: float, wall_s: float = 0.0) -> list[str]:
    """The issue's targets, checked against what the main study measured on random episodes."""
    groups = study_groups(cfg)
    tables = group_tables(cfg, groups["main"], "random")
    by_name = {s.name: s for s in tables["configs"] + tables["baselines"]}
    lines = []
    speed = [by_name[c] for c in ("camera_speed-saev-ff", "camera_speed-saev-lstm")
             if c in by_name and by_name[c].seeds]
    if speed:
        best = max(speed, key=lambda s: s.metrics["relative_performance"].mean
                   if math.isfinite(s.metrics["relative_performance"].mean) else -math.inf)
        value = best.metrics["relative_performance"].mean
        verdict = "**met**" if math.isfinite(value) and value >= 90.0 else "**missed**"
        if tables["reference_caveat"]:
            verdict = f"**not measurable**, {tables['reference_caveat']}"
        lines.append(f"- camera_speed+SAEV reaches ≥ 90 % relative performance: {verdict} (best: {best.name}, "
                     f"{best.metrics['relative_performance'].format()} %).")
    straight = by_name.get("straight")
    learned = [s for s in tables["configs"] if s.seeds]
    if straight is not None and straight.rows and learned:
        for key, label in (("intrusion_steps", "personal-space intrusion steps"),
                           ("human_displacement_m", "human displacement")):
            limit = straight.metrics[key].mean
            worse = [s.name for s in learned if not s.metrics[key].mean < limit]
            verdict = "met" if not worse else "missed by " + ", ".join(worse)
            # a policy that stays away from the group intrudes on nobody: say where "fewer" says little
            never = [s.name for s in learned if s.metrics["success_rate"].mean == 0 and s.name not in worse]
            note = f" ({', '.join(never)} never joined, so fewer says little there)" if never else ""
            lines.append(f"- every learned configuration has fewer {label} than straight ({limit:.3g}): "
                         f"**{verdict}**{note}.")
    complete = all(s.seeds == s.planned for s in learned) and len(learned) == len(tables["configs"])
    if lines and not complete:
        measured = sum(s.seeds for s in learned)
        planned = sum(s.planned for s in tables["configs"])
        lines = [line.replace(":", f" (so far: {measured} of {planned} runs evaluated):", 1) if "fewer" in line else line
                 for line in lines]
    lines += learning_targets_markdown(cfg)
    if cfg.size == "full":
        # with several workers the steps overlap, so the GPU was held for the invocations' wall time
        lines.append(time_target_markdown(cfg, wall_s or spent_s))
    return lines or ["- (no evaluated configuration yet)"]


def overview_markdown(cfg: StudyConfig) -> str:
    spent, done, planned = _time_spent(cfg)
    total = sum(spent.values())
    invocations = read_invocations(cfg.out)
    invocation_rows = [{"finished": i["finished"], "device": i.get("device", "?"), "commit": i.get("commit", "?"),
                        "workers": i.get("workers", 1), "minutes": round(i["seconds"] / 60.0, 2),
                        "steps run": i["ran"], "command": f"`{i.get('command', '(not recorded)')}`"}
                       for i in invocations]
    budget_rows = [
        {"budget": "seeds per configuration", "value": cfg.seeds},
        {"budget": "env steps: vector-ff / vector-lstm / camera ff / camera lstm",
         "value": " / ".join(f"{cfg.steps_of(c):,}" for c in ("vector-ff", "vector-lstm", "camera-saev-ff",
                                                                 "camera-saev-lstm"))},
        {"budget": "minibatches per epoch: feed-forward / LSTM (0 = preset)",
         "value": f"{cfg.num_minibatches} / {cfg.lstm_num_minibatches or cfg.num_minibatches}"},
        {"budget": "steps run at once (worker processes)", "value": cfg.workers},
        {"budget": "training envs × rollout steps (0 = preset)", "value": f"{cfg.num_envs} × {cfg.num_steps}"},
        {"budget": "networks (vector / camera / speeds / LSTM; () = preset)",
         "value": f"{cfg.vector_hidden} / {cfg.camera_hidden} / {cfg.speed_hidden} / {cfg.lstm_size}"},
        {"budget": "camera image", "value": f"{cfg.image_size}×{cfg.image_size}"},
        {"budget": "episode limit", "value": f"{cfg.episode_steps} steps ({cfg.episode_steps / 60:g} s)"},
        {"budget": "discount γ (0 = the presets' 0.99)", "value": cfg.gamma},
        {"budget": "autoencoder steps × batch (max minutes)",
         "value": f"{cfg.sae_steps} × {cfg.sae_batch_size} ({cfg.sae_max_minutes:g})"},
        {"budget": "evaluation episodes per policy (+ 8 demo starts)", "value": cfg.eval_episodes},
        {"budget": "checkpoint evaluated (best: best.pt when kept, gj_warp/ppo/best.py; every N iterations, "
                   "0 = preset)", "value": cfg.evaluate_checkpoint
         + (f" (every {cfg.best_every})" if cfg.evaluate_checkpoint == "best" else "")},
        {"budget": "extra group sizes K; their configurations", "value": f"{cfg.humans}; {cfg.humans_configs}"},
        {"budget": "ablation", "value": f"{cfg.ablation_config or 'none'}: lr {cfg.ablation_learning_rate:g}, "
                                        f"minibatch {cfg.ablation_minibatch_size}"},
    ]
    time_rows = [{"steps": kind, "seconds": round(seconds, 1)} for kind, seconds in sorted(spent.items())]
    time_rows.append({"steps": "all", "seconds": round(total, 1)})
    status = "complete" if done == planned else f"in progress, {done} of {planned} steps done"
    lines = [
        f"## Study, {SIZE_LABELS[cfg.size]}: {status}",
        "",
        "### The thesis' table beside ours (main study, K = 2)",
        "",
        *thesis_table_markdown(cfg),
        DIFFERENCES,
        "",
        "### How the study ran",
        "",
        f"Steps done: {done} of {planned}" + ("" if done == planned else " (the study is incomplete: rerun the "
                                              "command to resume)") + f"; {len(invocations)} invocation(s), "
        f"{sum(i['seconds'] for i in invocations) / 60:.1f} min of wall time in all (report generated "
        f"{datetime.date.today().isoformat()} at commit {git_commit()}).",
        "",
        markdown_table(invocation_rows) if invocation_rows else "(no invocation recorded)",
        "",
        markdown_table(budget_rows),
        "",
        "Measured time of the finished steps (training: the trainer's own wall time; start-up and report excluded):",
        "",
        markdown_table(time_rows),
        "",
        "Targets (main study, random episodes; issue 56):",
        "",
        *targets_markdown(cfg, total, sum(i["seconds"] for i in invocations)),
    ]
    return "\n".join(lines)


def sae_markdown(cfg: StudyConfig) -> str:
    lines = ["### Autoencoders pretrained for the study (SPEC §7)", ""]
    rows, tracking = [], []
    for model, label in (("saev", "SAEV"), ("convae", "ConvAE")):
        marker = read_marker(cfg.out, sae_key(model))
        if marker is None:
            continue
        result = marker["result"]
        heldout = result.get("heldout", {})
        rows.append({"model": label, "steps": result["steps_done"], "stopped by": result["stop_reason"],
                     "minutes": round(result["train_minutes"], 2), "held-out MSE": heldout.get("mse", math.nan),
                     "mean-frame MSE": result["heldout_mean_frame_mse"],
                     "held-out presence ρ": heldout.get("presence_mean", "")})
        name = "saev_feature_points.png" if model == "saev" else f"{model}_reconstructions.png"
        source = Path(result["figures"]["reconstructions"])
        if not source.is_file():  # recorded where the study ran (another machine's live copy): it is in its folder
            source = Path(cfg.out) / sae_key(model) / source.name
        figure = figures.copy_figure(source, figures_dir(cfg) / name)
        lines_fig = f"{label} inputs and reconstructions" + (" with the 16 feature points" if model == "saev" else "")
        tracking += [f"{lines_fig}: ![{model}]({_link(cfg, figure)})", ""]
        if model == "saev":
            track_rows = [{"human": r["human"], "frames in view": r["frames"], "nearest point": r["best_point"],
                           "mean error px": r["mean_error_px"], "median error px": r["median_error_px"],
                           "constant guess px": r["constant_guess_error_px"]} for r in result.get("tracking", [])]
            if track_rows:
                tracking += [f"SAEV tracking error on held-out frames ({cfg.image_size}×{cfg.image_size} pixels; the "
                             "feature point nearest each human's projected torso, against always guessing the torso's "
                             "mean position; gj_warp.sae.tracking):", "", markdown_table(track_rows), ""]
    if not rows:
        return "\n".join(lines + ["No autoencoder pretrained yet."])
    return "\n".join(lines + [markdown_table(rows), "", *tracking])


def ablation_markdown(cfg: StudyConfig) -> str:
    groups = study_groups(cfg)
    if "ablation" not in groups:
        return "### Ablation\n\nNo ablation in this study."
    ablation, main = groups["ablation"], groups["main"]
    config = cfg.ablation_config
    lines = [f"### Ablation: the original's camera learning rate and batch on {config}", "",
             f"The same configuration trained with lr {cfg.ablation_learning_rate:g} and minibatches of "
             f"{cfg.ablation_minibatch_size} samples (the original's camera settings, SPEC §8) against the main "
             "study's run of it (our defaults); both evaluated on the same episodes, relative performance against the "
             "main study's references.", ""]
    for episode_set in ("random", "demo"):
        main_tables = group_tables(cfg, main, episode_set)
        ours = [s for s in main_tables["configs"] if s.name == config]
        theirs = group_tables(cfg, ablation, episode_set, reference_group=main)["configs"]
        for summary, label in ((ours, "ours"), (theirs, "original lr/batch")):
            for s in summary:
                s.name = f"{config} ({label})"
        lines += [f"**{_episode_note(cfg, episode_set)}:**{_caveat_markdown(main_tables)}", "",
                  summary_table(ours + theirs), ""]
    return "\n".join(lines + curves_markdown(cfg, ablation))


def write_report(cfg: StudyConfig, log: Callable[[str], None] = print) -> None:
    """Draw the figures and rewrite the study-<size>-* sections of cfg.results_path."""
    groups = study_groups(cfg)
    prefix = f"study-{cfg.size}"
    path = cfg.results_path
    title = "Results" if Path(path).name == "RESULTS.md" else "The thesis' study on one GPU (generated by scripts/study.py)"
    update_section(path, f"{prefix}-overview", overview_markdown(cfg), title=title)
    main = groups["main"]
    original_note = ("The original's early numbers (SPEC §9, probably with the v0.1a reward): random −1.18 (0 %), "
                     "Vector+LSTM 0.88 (100 %), CameraOnly+SAEV+LSTM −0.014 (56.5 %), CameraOnly+ConvAE+LSTM 0.133 "
                     "(63.7 %).")
    update_section(path, f"{prefix}-main", "\n".join(
        ["### Main study: the thesis' configurations (K = 2)", "", *group_markdown(cfg, main, original=True),
         original_note, "", *curves_markdown(cfg, main)]))
    if "thesis-task" in groups:
        task = groups["thesis-task"]
        update_section(path, f"{prefix}-thesis-task", "\n".join(
            ["### The thesis' own task: v0.2a reward, world-frame vectors, 5 s episodes (K = 2)", "",
             *learning_targets_markdown(cfg, "thesis-task"), "", *group_markdown(cfg, task, original=True),
             *curves_markdown(cfg, task)]))
    humans = [g for g in groups.values() if g.name.startswith("humans")]
    humans_parts = ["### Beyond the thesis: groups of more humans", "",
                    f"Configurations {', '.join(cfg.humans_configs)} only (a subset of the main study's), trained and "
                    "evaluated with K humans; baselines on the same K."]
    for group in humans:
        humans_parts += ["", *group_markdown(cfg, group), *curves_markdown(cfg, group)]
    update_section(path, f"{prefix}-humans", "\n".join(humans_parts if humans else ["No extra group sizes."]))
    update_section(path, f"{prefix}-ablation", ablation_markdown(cfg))
    update_section(path, f"{prefix}-trajectories", trajectories_markdown(cfg))
    update_section(path, f"{prefix}-sae", sae_markdown(cfg))
    log(f"[study] wrote sections {prefix}-* of {path}; figures in {figures_dir(cfg)}")
