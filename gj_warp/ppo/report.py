"""What a training run achieved: the short evaluation scripts/train.py prints at the end (final policy next to
straight and sfm), and the RESULTS.md section of a run: how it was made (device, steps, wall time, seed,
command, commit) and its evaluation next to the baselines on the same config."""

from __future__ import annotations

import datetime
import math
from pathlib import Path

from gj_warp.evaluation import describe_configs, evaluate_policies, evaluate_suite, results_table
from gj_warp.ppo.best import BEST_NAME
from gj_warp.ppo.checkpoint import load_checkpoint
from gj_warp.ppo.config import TrainConfig
from gj_warp.ppo.policy import CheckpointSource, policy_source
from gj_warp.results import device_name, git_commit, markdown_table, update_section

BASELINES = ("sfm", "straight", "random")
FINAL_COLUMNS = ("policy", "episodes", "success_rate", "mean_return", "intrusion_steps", "time_to_join_s",
                 "human_displacement_m")


def training_summary(cfg: TrainConfig, result, command: str) -> str:
    """A small markdown table of how the run went."""
    window = result.episode_window
    row = {"preset": cfg.preset, "device": device_name(cfg.device), "env steps": result.global_step,
           "iterations": result.iteration, "wall time (s)": round(result.wall_s, 1),
           "env-steps/s": round(result.global_step / max(result.wall_s, 1e-9)), "seed": cfg.seed,
           "num_envs": cfg.env.num_envs, "training success (last iters)": window.get("success_rate", math.nan),
           "training return (last iters)": window.get("return_mean", math.nan)}
    return markdown_table([row]) + f"\n\nCommand: `{command}`  \nCommit: {git_commit()}, " \
                                   f"{datetime.date.today().isoformat()}"


def record_training(cfg: TrainConfig, result, command: str, results_path: str = "RESULTS.md",
                    episodes: int = 1000, vector_reference: str = "") -> str:
    """Evaluate the run's final checkpoint, its best.pt when kept, and the baselines on the run's env config
    (1000 random episodes and the 8 demo starts) and write section ``train-<preset>`` of RESULTS.md; returns
    the markdown."""
    best = Path(result.run_dir) / BEST_NAME
    final = CheckpointSource(str(result.run_dir))
    policies = [final, *([CheckpointSource(str(best))] if best.is_file() else []), *BASELINES]
    reference = final if cfg.env.obs_mode == "vector" else None
    if vector_reference:
        reference = policy_source(vector_reference)
    suite = evaluate_suite(policies, cfg.env, episodes=episodes, device=cfg.device, vector_reference=reference)
    parts = [f"### Training run `{cfg.preset}`", training_summary(cfg, result, command)]
    if best.is_file():
        kept = load_checkpoint(best)["best"]
        parts.append(f"`{BEST_NAME}` (gj_warp/ppo/best.py): taken at env step {kept['global_step']:,} (iteration "
                     f"{kept['iteration']}), where the deterministic policy joined in {kept['success_rate']:.3f} of "
                     f"{cfg.best_episodes} episodes (seed {cfg.best_seed}) with mean return {kept['return_mean']:.3f}.")
    for label, results in suite.items():
        parts += [f"**Evaluation, {label}** (deterministic policy; relative performance against random and "
                  f"{'this run' if not vector_reference else vector_reference} on the same config; "
                  f"{describe_configs(results)}):",
                  results_table(results)]
    markdown = "\n\n".join(parts)
    update_section(results_path, f"train-{cfg.preset}", markdown, title="Results")
    return markdown


def final_evaluation(cfg: TrainConfig, run_dir, episodes: int = 200, seed: int = 12345) -> str:
    """The run's final checkpoint, acting deterministically, next to straight and sfm on ``episodes`` random
    episodes of the run's own env config: a short markdown table for the end of scripts/train.py."""
    results = evaluate_policies([CheckpointSource(str(run_dir)), "straight", "sfm"], episodes=episodes,
                                device=cfg.device, seed=seed)
    return (f"Final policy (deterministic) next to the baselines, {episodes} random episodes (seed {seed}) of the "
            f"run's own config, {describe_configs(results)}:\n\n{results_table(results, FINAL_COLUMNS)}")
