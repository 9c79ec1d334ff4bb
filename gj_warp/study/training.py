"""The study's training steps: pretraining an autoencoder, and one PPO run of a (configuration, seed).

A PPO run is the configuration's preset (gj_warp.ppo.presets) with the study's budgets and overrides,
its camera encoder the study's own pretrained checkpoint, written to the step's folder. It trains with
``time_limit_s`` set to what is left of the budget and resumes from its checkpoint on the next
invocation, so a long run can span several invocations (gj_warp.ppo.trainer resumes exactly).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

from gj_warp.errors import ConfigError
from gj_warp.ppo.checkpoint import CHECKPOINT_NAME
from gj_warp.ppo.config import TrainConfig, config_to_dict
from gj_warp.ppo.presets import preset
from gj_warp.ppo.run_dir import RUN_CONTROL_FIELDS
from gj_warp.study.config import StudyConfig
from gj_warp.study.plan import Step, encoder_of, run_key, sae_key


def sae_checkpoint(cfg: StudyConfig, model: str) -> Path:
    """Where the study's pretrained autoencoder ``model`` ('saev' or 'convae') is saved."""
    return Path(cfg.out) / sae_key(model) / f"{model}.pt"


def sae_train_config(cfg: StudyConfig, model: str):
    """The SAETrainConfig of the study's autoencoder ``model``."""
    from gj_warp.sae.train import SAETrainConfig

    return SAETrainConfig(
        model=model, steps=cfg.sae_steps, batch_size=cfg.sae_batch_size, image_size=cfg.image_size,
        heldout_triplets=cfg.sae_heldout_triplets, num_envs=cfg.sae_num_envs, eval_every=cfg.sae_eval_every,
        patience=cfg.sae_patience, episode_steps=cfg.episode_steps, device=cfg.device,
        max_minutes=cfg.sae_max_minutes, output_dir=str(Path(cfg.out) / sae_key(model)),
        # overwrite: the study owns this file; a step re-run after an interruption replaces its partial best
        checkpoint_path=str(sae_checkpoint(cfg, model)), overwrite=True, num_threads=1 if cfg.device == "cpu" else 0,
        warmup_steps=min(100, max(1, cfg.sae_steps // 5)),
    )


def train_config(cfg: StudyConfig, step: Step) -> TrainConfig:
    """The TrainConfig of a training (or evaluation) step: preset + study budgets, output in the step's folder."""
    base = preset(step.config, cfg.device)  # the shape of the study's device, wherever the report is drawn
    camera = base.env.obs_mode != "vector"
    env = base.env.replace(
        num_envs=cfg.num_envs or base.env.num_envs, num_humans=step.num_humans, **cfg.task_env(step.task),
        camera_width=cfg.image_size, camera_height=cfg.image_size)
    net = base.net
    hidden = cfg.camera_hidden if camera else cfg.vector_hidden
    net = dataclasses.replace(
        net, hidden=hidden or net.hidden, speed_hidden=cfg.speed_hidden or net.speed_hidden,
        lstm_size=(cfg.lstm_size or net.lstm_size) if net.recurrent else 0,
        encoder=str(sae_checkpoint(cfg, encoder_of(step.config))) if camera else net.encoder)
    learning_rate = (cfg.camera_learning_rate if camera else cfg.vector_learning_rate) or base.ppo.learning_rate
    num_steps = cfg.num_steps or base.ppo.num_steps
    num_minibatches = cfg.num_minibatches or base.ppo.num_minibatches
    if net.recurrent and cfg.lstm_num_minibatches:
        num_minibatches = cfg.lstm_num_minibatches
    if step.group == "ablation":
        learning_rate = cfg.ablation_learning_rate
        samples = env.num_envs * num_steps
        if samples % cfg.ablation_minibatch_size:
            raise ConfigError(f"StudyConfig.ablation_minibatch_size = {cfg.ablation_minibatch_size} does not divide "
                              f"the {samples} samples of an iteration (num_envs·num_steps); choose a divisor")
        num_minibatches = samples // cfg.ablation_minibatch_size
        if net.recurrent:
            raise ConfigError(f"StudyConfig.ablation_config = {step.config!r}: the ablation's minibatch size is in "
                              "samples, so it needs a feed-forward configuration")
    ppo = dataclasses.replace(
        base.ppo, num_steps=num_steps, num_minibatches=num_minibatches, learning_rate=learning_rate,
        gamma=cfg.gamma or base.ppo.gamma,
        seq_len=cfg.lstm_seq_len or base.ppo.seq_len,
        truncation_bootstrap=(cfg.camera_truncation_bootstrap or base.ppo.truncation_bootstrap) if camera else "final_obs")
    best_every = 0 if cfg.evaluate_checkpoint == "final" else cfg.best_every or base.best_every
    return dataclasses.replace(
        base, env=env, ppo=ppo, net=net, total_steps=cfg.steps_of(step.config), seed=step.seed, device=cfg.device,
        out=str(Path(cfg.out) / run_key(step.group, step.config, step.seed)), progress=False, best_every=best_every)


def learning_fields(train_cfg: TrainConfig) -> dict:
    """The parts of a TrainConfig that decide what is learnt (what a done marker must agree with)."""
    data = config_to_dict(train_cfg)
    return {k: v for k, v in data.items() if k not in RUN_CONTROL_FIELDS}


def run_training_step(cfg: StudyConfig, step: Step, time_left_s: float) -> dict | None:
    """Train (or continue) the step's run; its summary once finished, None if the time budget stopped it."""
    from gj_warp.ppo.trainer import train

    train_cfg = train_config(cfg, step)
    run_dir = Path(train_cfg.out)
    resume = str(run_dir) if (run_dir / CHECKPOINT_NAME).is_file() else ""
    # time_limit_s = 0 means no limit; a budget that is already used still trains one iteration, then stops
    limit = 0.0 if math.isinf(time_left_s) else max(time_left_s, 1e-3)
    # no checkpoint: an invocation killed before the run's first one left at most metrics to redo
    result = train(train_cfg.replace(resume=resume, overwrite=not resume, time_limit_s=limit))
    if not result.finished:
        return None
    return {"global_step": result.global_step, "iterations": result.iteration, "train_wall_s": result.wall_s,
            "training_window": result.episode_window}


def run_sae_step(cfg: StudyConfig, step: Step) -> dict:
    """Pretrain one autoencoder; the summary of gj_warp.sae.run.run_training (figures, tracking, errors)."""
    from gj_warp.sae.run import run_training

    summary = run_training(sae_train_config(cfg, step.model), command="scripts/study.py", results_path=None,
                           progress=False)
    return summary
