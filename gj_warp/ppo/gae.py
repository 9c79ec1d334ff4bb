"""Generalised advantage estimation with terminated and truncated episodes told apart.

A terminated episode's value after the last step is 0. A truncated one did not end: its target is
``r + γ·V(final_obs)``, where final_obs is the true last observation (the env auto-resets in the same step,
so ``values[t + 1]`` belongs to the next episode). The rollout computes ``truncation_values = V(final_obs)``
where truncated (0 elsewhere); both kinds of ending stop the recursion from reaching into the next episode.
"""

from __future__ import annotations

import torch


def compute_gae(
    rewards: torch.Tensor,
    values: torch.Tensor,
    dones: torch.Tensor,
    truncation_values: torch.Tensor,
    next_value: torch.Tensor,
    gamma: float,
    gae_lambda: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """GAE(γ, λ) over a rollout.

    rewards, values, dones, truncation_values: [T, N] float (dones = terminated | truncated at step t;
    truncation_values = V(final_obs_t) where truncated at t, else 0); next_value: [N], the value of the
    observation after the last step. Returns (advantages [T, N], returns [T, N] = advantages + values).
    """
    num_steps = rewards.shape[0]
    advantages = torch.empty_like(rewards)
    lastgaelam = torch.zeros_like(next_value)
    for t in reversed(range(num_steps)):
        nextvalues = next_value if t == num_steps - 1 else values[t + 1]
        nextnonterminal = 1.0 - dones[t]
        delta = rewards[t] + gamma * (nextvalues * nextnonterminal + truncation_values[t]) - values[t]
        lastgaelam = delta + gamma * gae_lambda * nextnonterminal * lastgaelam
        advantages[t] = lastgaelam
    return advantages, advantages + values
