"""Batched PPO for the group-joining task (SPEC §8): configs, presets, networks, trainer, checkpoints."""

from gj_warp.ppo.config import NetConfig, PPOConfig, TrainConfig
from gj_warp.ppo.presets import PRESETS, preset


def train(cfg: TrainConfig, env=None):
    """Train as configured (see gj_warp.ppo.trainer.train)."""
    from gj_warp.ppo.trainer import train as _train

    return _train(cfg, env=env)


__all__ = ["NetConfig", "PPOConfig", "PRESETS", "TrainConfig", "preset", "train"]
