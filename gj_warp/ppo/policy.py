"""A trained checkpoint as a policy callable ``policy(obs) -> actions``, like the baselines of gj_warp.policies.

The policy acts with the mean of its Gaussian (deterministic), normalises its input with the frozen
training statistics and, when recurrent, keeps an LSTM state per env that ``episode_ended(done)`` zeroes
for the envs whose episode just ended (gj_warp.evaluation calls it after every step). CheckpointSource and
policy_source() hand checkpoints to gj_warp.evaluation, which knows no checkpoints itself.
"""

from __future__ import annotations

import os

import torch

from gj_warp.errors import ConfigError
from gj_warp.evaluation import Baseline
from gj_warp.policies import BASELINE_NAMES, is_baseline
from gj_warp.ppo.checkpoint import checkpoint_path, load_checkpoint, load_weights
from gj_warp.ppo.networks import Agent
from gj_warp.ppo.normalizer import IdentityNormalizer, RunningNormalizer
from gj_warp.ppo.observations import make_observation_transform


class LearnedPolicy:
    """Deterministic actions of a trained agent on a batch of envs."""

    def __init__(self, agent: Agent, normalizer, transform, num_envs: int, device: torch.device, name: str = ""):
        self.agent, self.normalizer, self.transform = agent.eval(), normalizer, transform
        self.num_envs, self.device, self.name = num_envs, device, name
        self.hidden = agent.policy.initial_state(num_envs, device)
        self.history = transform.initial_history(num_envs, device)  # stacked features (NetConfig.feature_stack)
        self.starting = torch.ones(num_envs, dtype=torch.bool, device=device)  # envs whose next obs opens an episode

    def __call__(self, obs) -> torch.Tensor:
        with torch.no_grad():
            inputs = self.normalizer(self.transform(obs, self.history, self.starting))
            self.starting.zero_()
            mean, self.hidden = self.agent.policy.step(inputs, self.hidden)
            return mean.clamp(-1.0, 1.0)

    def episode_ended(self, done: torch.Tensor) -> None:
        """Start a fresh LSTM state (and feature history) in the envs where ``done``."""
        self.starting |= done.to(torch.bool)
        if self.hidden is not None:
            keep = (~done).float().unsqueeze(-1)
            self.hidden = (self.hidden[0] * keep, self.hidden[1] * keep)


def load_policy(path: str | os.PathLike, env) -> LearnedPolicy:
    """The policy saved in a checkpoint (file or run directory), acting on ``env``, which must have the
    checkpoint's observation mode and number of humans."""
    saved = load_checkpoint(path, map_location=env.device)
    cfg = saved["config"]
    env_config = getattr(env, "config", None)
    if env_config is not None:
        for name in ("obs_mode", "num_humans"):
            if getattr(env_config, name) != getattr(cfg.env, name):
                raise ConfigError(f"the checkpoint {path} was trained with {name} = {getattr(cfg.env, name)!r}; "
                                  f"this env has {name} = {getattr(env_config, name)!r}")
    transform = make_observation_transform(env, cfg.net)
    agent = Agent(transform.input_dim, int(env.single_action_space.shape[0]), cfg.net, speed_dim=transform.speed_dim)
    load_weights(agent, saved["agent"], checkpoint_path(path))
    agent = agent.to(env.device)
    normalizer = (RunningNormalizer if cfg.ppo.normalize_obs else IdentityNormalizer)(
        transform.input_dim, env.device, clip=cfg.ppo.obs_clip)
    normalizer.load_state_dict(saved["normalizer"])
    return LearnedPolicy(agent, normalizer, transform, env.num_envs, env.device, name=str(path))


class CheckpointSource:
    """A checkpoint as gj_warp.evaluation builds it (a PolicySource): its name, the env config it was
    trained on, and its policy on a given env. Reads the checkpoint at once, so a bad path fails early."""

    def __init__(self, path: str | os.PathLike):
        self.path, self.name = path, str(path)
        self.env_config = load_checkpoint(path)["config"].env

    def make(self, env) -> LearnedPolicy:
        return load_policy(self.path, env)


def policy_source(spec: str):
    """A baseline by name (gj_warp.policies) or a checkpoint (a run directory or a checkpoint file), for
    gj_warp.evaluation; a name that is neither is refused with both kinds listed."""
    if is_baseline(spec):
        return Baseline(spec)
    if not os.path.exists(spec):
        raise ConfigError(f"policy {spec!r} is neither a baseline ({', '.join(BASELINE_NAMES)}) nor a checkpoint "
                          "(a run directory or a checkpoint file such as RUN/best.pt): no such file or directory")
    return CheckpointSource(spec)
