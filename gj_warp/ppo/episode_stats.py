"""Statistics of the episodes that end during a rollout, summed on the device (read once per iteration).

Per ended episode: a count, its return, success and length, and the sum of each reward term over the episode
(the running per-env sums live in the rollout carry, so a checkpoint keeps episodes in progress).
"""

from __future__ import annotations

import torch


def add_finished_episodes(totals: torch.Tensor | None, carry, done: torch.Tensor, info: dict) -> torch.Tensor:
    """``totals`` plus [count, return, success, length, *reward terms] summed over the envs that ended (``done``
    as float), added in place (a captured rollout step keeps adding into the same tensor) or, with None, a new
    tensor; ``carry.episode_terms`` gathers this step's reward terms and restarts where an episode ended."""
    terms = info.get("reward_terms") or {}
    if carry.episode_terms is None:
        carry.term_names = tuple(terms)
        carry.episode_terms = torch.zeros(done.shape[0], len(terms), device=done.device)
    if terms:
        carry.episode_terms += torch.stack([terms[name] for name in carry.term_names], dim=1)
    per_env = torch.cat([
        torch.ones_like(done)[:, None], info["episode_return"].float()[:, None],
        info["episode_success"].float()[:, None], info["episode_length"].float()[:, None],
        carry.episode_terms,
    ], dim=1)
    ended = done @ per_env
    carry.episode_terms *= (1.0 - done)[:, None]
    return ended if totals is None else totals.add_(ended)
