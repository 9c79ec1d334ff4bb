"""Which envs can reach the episode limit at each step of a rollout, so the truncation bootstrap encodes only those.

A truncated episode's target is r + γ·V(final_obs) (PPOConfig.truncation_bootstrap = "final_obs"). In the
camera modes V(final_obs) needs the frozen encoder, so bootstrapping every env on every step ran the
encoder twice per step, while only about 1 env in episode_steps is truncated at a step (issue 16: at 4,096
envs more than half of each step went there).

An env truncates when its step counter reaches the limit, and a termination only restarts the counter, so
from the counters read once at the start of a rollout the host knows every (step, env) at which a
truncation can happen, provided the episodes are longer than the rollout (a restarted episode cannot then
reach the limit inside it). Otherwise, or for an env that does not report its counters, every env is
bootstrapped on every step as before. Either way ``missed`` counts truncations outside the plan on the
device, and the trainer fails loudly if one happens instead of silently learning a cut-off value.
"""

from __future__ import annotations

import torch

from gj_warp.errors import TrainingError


def steps_to_truncation(env) -> torch.Tensor | None:
    """(N,) steps until each env's current episode reaches the limit if it does not terminate first, or None."""
    report = getattr(env, "steps_to_truncation", None)
    return report() if callable(report) else None


def episode_limit(env) -> int | None:
    """The env's episode limit in steps (GroupJoinEnv's config, or an ``episode_steps`` attribute), or None."""
    config = getattr(env, "config", None)
    return getattr(config, "episode_steps", None) or getattr(env, "episode_steps", None)


class TruncationPlan:
    """Per rollout step: None (bootstrap every env), or the index tensor of the envs that may truncate there."""

    def __init__(self, env, num_steps: int, device: torch.device):
        self.env, self.num_steps, self.device = env, num_steps, device
        limit = episode_limit(env)
        self.enabled = limit is not None and limit > num_steps and steps_to_truncation(env) is not None
        self.ids: list[torch.Tensor | None] = [None] * num_steps
        self.missed = torch.zeros((), dtype=torch.int64, device=device)
        self._covered = torch.zeros(num_steps, env.num_envs, dtype=torch.bool, device=device) if self.enabled else None

    def plan(self) -> None:
        """Read the step counters (one host read per rollout) and list, per step, the envs that may truncate."""
        if not self.enabled:
            return
        left = steps_to_truncation(self.env).to(torch.int64).cpu()
        at = left - 1  # the rollout step (0-based) at which each env's episode reaches the limit
        envs = torch.nonzero((at >= 0) & (at < self.num_steps)).flatten()
        steps, order = torch.sort(at[envs], stable=True)
        counts = torch.bincount(steps, minlength=self.num_steps).tolist()
        envs, steps = envs[order].to(self.device), steps.to(self.device)
        self.ids = list(torch.split(envs, counts))
        self._covered.zero_()
        self._covered[steps, envs] = True
        self.missed.zero_()

    def bootstrap(self, out: torch.Tensor, step: int, truncated: torch.Tensor, final_obs, hidden, value_of) -> None:
        """Write into ``out`` (N,) V(final_obs) where ``truncated``; ``value_of(obs, hidden)`` is computed only for the
        envs that may truncate at ``step``. With the plan on, ``out`` must hold 0 already (the trainer zeroes the
        rollout's row once) and watch() must have counted this step; with it off every env is computed and written."""
        ids = self.ids[step]
        if ids is None:
            out.copy_(torch.where(truncated, value_of(final_obs, hidden), 0.0))
        elif len(ids):
            out[ids] = torch.where(truncated[ids], value_of(select_envs(final_obs, ids), select_envs(hidden, ids)), 0.0)

    def watch(self, step: int | torch.Tensor, truncated: torch.Tensor) -> None:
        """Count (on the device) truncations at ``step`` that the plan did not foresee; ``step`` may be a (1,) int64
        tensor on the device (the captured rollout step's counter), so that no host value enters the count."""
        if self.enabled:
            self.missed += (truncated & ~self._covered[step]).sum()

    def check(self, missed: float, iteration: int) -> None:
        """TrainingError if the env truncated an episode where its steps_to_truncation() said it could not."""
        if missed:
            raise TrainingError(
                f"iteration {iteration}: {int(missed)} episode(s) were truncated at a step the env's "
                "steps_to_truncation() did not foresee, so their value bootstrap would be lost; the env must report "
                "episode_steps minus its step counter (or not define steps_to_truncation)")


def select_envs(x, ids: torch.Tensor):
    """The rows ``ids`` of a tensor, of each tensor of a dict (camera observations) or of a tuple (LSTM state)."""
    if x is None:
        return None
    if isinstance(x, dict):
        return {k: v[ids] for k, v in x.items()}
    if isinstance(x, tuple):
        return tuple(v[ids] for v in x)
    return x[ids]
