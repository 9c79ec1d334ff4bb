"""The PPO loss: clipped surrogate, optionally clipped value loss, entropy bonus (CleanRL's formulation)."""

from __future__ import annotations

import torch

LOSS_METRICS = ("pg_loss", "v_loss", "entropy", "approx_kl", "clipfrac", "grad_norm")
"""What a metrics row reports of each update: ppo_loss's metrics, then the gradient norm before the clip."""


def ppo_loss(
    new_logprob: torch.Tensor,
    old_logprob: torch.Tensor,
    advantages: torch.Tensor,
    new_value: torch.Tensor,
    old_value: torch.Tensor,
    returns: torch.Tensor,
    entropy: torch.Tensor,
    clip_coef: float,
    ent_coef: float,
    vf_coef: float,
    clip_vloss: bool = True,
    norm_adv: bool = True,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Loss of one minibatch of B samples (any shape [B] or [L, B], all alike).

    new_logprob, old_logprob: log π(a|s) under the current and the rollout policy; advantages, returns,
    old_value: from the rollout; new_value: V(s) now; entropy: the policy's entropy (a scalar for a
    state-independent σ, or per sample). Returns (loss, metrics) with metrics as 0-d tensors (no host sync):
    pg_loss, v_loss, entropy, approx_kl (the k3 estimator), clipfrac.
    """
    logratio = new_logprob - old_logprob
    ratio = logratio.exp()
    with torch.no_grad():
        approx_kl = ((ratio - 1.0) - logratio).mean()
        clipfrac = ((ratio - 1.0).abs() > clip_coef).float().mean()

    if norm_adv:
        advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
    pg_loss = torch.max(-advantages * ratio, -advantages * ratio.clamp(1.0 - clip_coef, 1.0 + clip_coef)).mean()

    if clip_vloss:
        v_clipped = old_value + (new_value - old_value).clamp(-clip_coef, clip_coef)
        v_loss = 0.5 * torch.max((new_value - returns) ** 2, (v_clipped - returns) ** 2).mean()
    else:
        v_loss = 0.5 * ((new_value - returns) ** 2).mean()

    entropy_mean = entropy.mean()
    loss = pg_loss - ent_coef * entropy_mean + vf_coef * v_loss
    metrics = {"pg_loss": pg_loss.detach(), "v_loss": v_loss.detach(), "entropy": entropy_mean.detach(),
               "approx_kl": approx_kl, "clipfrac": clipfrac}
    return loss, metrics
