"""Running mean/variance normalisation of network inputs, clipped to ±clip (the original trainer's, SPEC §6).

Statistics are kept in float64 on the device and merged once per iteration from a whole rollout with
Chan et al.'s parallel update, so a data-parallel trainer only has to all-reduce (count, sum, sum of
squares) before ``merge`` (see sync.py). During a rollout the statistics are frozen: every observation of
one iteration is normalised the same way, and the update epochs train on exactly what the policy saw.
"""

from __future__ import annotations

import torch


class RunningNormalizer:
    """``(x − mean) / sqrt(var + eps)`` clipped to ±clip, with mean and var tracked over all inputs seen."""

    def __init__(self, dim: int, device: torch.device | str, clip: float = 5.0, eps: float = 1e-8):
        self.dim, self.clip, self.eps = dim, clip, eps
        self.device = torch.device(device)
        self.count = torch.zeros((), dtype=torch.float64, device=self.device)
        self.mean = torch.zeros(dim, dtype=torch.float64, device=self.device)
        self.var = torch.ones(dim, dtype=torch.float64, device=self.device)
        self._mean32 = torch.empty(dim, device=self.device)
        self._inv_std32 = torch.empty(dim, device=self.device)
        self._refresh()

    def _refresh(self) -> None:
        # float32 copies used per step, so the hot path never touches float64; written in place, because a rollout
        # step captured as a CUDA graph (TrainConfig.rollout_graph) reads them at the addresses of its capture
        self._mean32.copy_(self.mean)
        self._inv_std32.copy_(torch.rsqrt(self.var + self.eps))

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        """Normalise x (..., dim) with the current statistics."""
        return ((x - self._mean32) * self._inv_std32).clamp_(-self.clip, self.clip)

    @staticmethod
    def moments(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(count, sum, sum of squares) of a batch x (B, dim), in float64: the all-reducible summary."""
        x = x.double()
        return (torch.tensor(float(x.shape[0]), dtype=torch.float64, device=x.device),
                x.sum(dim=0), (x * x).sum(dim=0))

    def merge(self, count: torch.Tensor, total: torch.Tensor, total_sq: torch.Tensor) -> None:
        """Fold a batch summarised by moments() into the running statistics (Chan's parallel update)."""
        batch_mean = total / count
        batch_var = (total_sq / count - batch_mean * batch_mean).clamp_(min=0.0)
        new_count = self.count + count
        delta = batch_mean - self.mean
        self.mean = self.mean + delta * (count / new_count)
        m2 = self.var * self.count + batch_var * count + delta * delta * (self.count * count / new_count)
        self.var = m2 / new_count
        self.count = new_count
        self._refresh()

    def update(self, x: torch.Tensor) -> None:
        """Fold the batch x (B, dim) into the running statistics."""
        self.merge(*self.moments(x.reshape(-1, self.dim)))

    def state_dict(self) -> dict:
        return {"count": self.count.clone(), "mean": self.mean.clone(), "var": self.var.clone(),
                "clip": self.clip, "eps": self.eps}

    def load_state_dict(self, state: dict) -> None:
        self.count = state["count"].to(self.device, torch.float64)
        self.mean = state["mean"].to(self.device, torch.float64)
        self.var = state["var"].to(self.device, torch.float64)
        self.clip, self.eps = state["clip"], state["eps"]
        self._refresh()


class IdentityNormalizer(RunningNormalizer):
    """The same interface with normalisation off (PPOConfig.normalize_obs = False)."""

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        return x

    def merge(self, count, total, total_sq) -> None:
        pass
