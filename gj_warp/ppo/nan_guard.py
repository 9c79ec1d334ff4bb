"""Stop training at the first non-finite value, saying where it appeared, without a host sync per minibatch.

The guard records on the device the first minibatch whose loss or gradient was not finite (and its
values), and checks the rollout and the parameters once per iteration, together with the metrics read.
``check`` raises TrainingError before the trainer writes a checkpoint, so the last good one stays on disk.
"""

from __future__ import annotations

import torch

from gj_warp.errors import TrainingError

LOSS_TERMS = ("pg_loss", "v_loss", "entropy")


class NanGuard:
    """Watches the losses, gradients and parameters of ``named_params`` and the rollout data."""

    def __init__(self, named_params: list[tuple[str, torch.Tensor]], num_minibatches: int, device: torch.device):
        self.names = [name for name, _ in named_params]
        self.params = [param for _, param in named_params]
        self.num_minibatches = num_minibatches
        # the records are written in place (never rebound), and the guard counts the minibatches itself on the
        # device, so a minibatch replayed as a CUDA graph (gj_warp/ppo/cuda_graph.py) updates them too
        dev, count = device, len(self.params)
        self.minibatch = torch.zeros((), dtype=torch.long, device=dev)
        self.first_bad_loss = torch.full((), -1, dtype=torch.long, device=dev)
        self.loss_at_bad = torch.zeros(len(LOSS_TERMS), device=dev)
        self.first_bad_grad = torch.full((), -1, dtype=torch.long, device=dev)
        self.grad_norms_at_bad = torch.zeros(count, device=dev)

    def begin_iteration(self) -> None:
        """Forget the previous iteration's records; the next minibatch watched is number 0."""
        self.minibatch.zero_()
        self.first_bad_loss.fill_(-1)
        self.loss_at_bad.zero_()
        self.first_bad_grad.fill_(-1)
        self.grad_norms_at_bad.zero_()

    def watch_minibatch(self, loss_terms: torch.Tensor, grad_norms: torch.Tensor) -> None:
        """Record this minibatch (number epoch·num_minibatches + minibatch since begin_iteration) if it is the first
        with a non-finite loss term (pg_loss, v_loss, entropy) or a non-finite gradient norm (one per parameter)."""
        bad = ~torch.isfinite(loss_terms).all() & (self.first_bad_loss < 0)
        self.first_bad_loss.copy_(torch.where(bad, self.minibatch, self.first_bad_loss))
        self.loss_at_bad.copy_(torch.where(bad, loss_terms, self.loss_at_bad))
        bad = ~torch.isfinite(grad_norms).all() & (self.first_bad_grad < 0)
        self.first_bad_grad.copy_(torch.where(bad, self.minibatch, self.first_bad_grad))
        self.grad_norms_at_bad.copy_(torch.where(bad, grad_norms, self.grad_norms_at_bad))
        self.minibatch += 1

    def flags(self, observations: torch.Tensor, rewards: torch.Tensor) -> torch.Tensor:
        """A float vector to read with the metrics: [observations finite, rewards finite, parameters finite,
        first bad loss minibatch, first bad gradient minibatch]."""
        param_norms = torch.stack(torch._foreach_norm(self.params))
        return torch.stack([
            torch.isfinite(observations).all().float(), torch.isfinite(rewards).all().float(),
            torch.isfinite(param_norms).all().float(), self.first_bad_loss.float(), self.first_bad_grad.float(),
        ])

    def check(self, flags: list[float], iteration: int, observations: torch.Tensor, rewards: torch.Tensor) -> None:
        """Raise TrainingError naming the first non-finite value of this iteration, if any."""
        obs_ok, rewards_ok, params_ok, bad_loss, bad_grad = flags
        where = f"in the rollout of iteration {iteration}"
        if not obs_ok:
            raise TrainingError(f"non-finite observation from the environment {where} ({self._locate(observations)})")
        if not rewards_ok:
            raise TrainingError(f"non-finite reward from the environment {where} ({self._locate(rewards)})")
        if bad_loss >= 0 and (bad_grad < 0 or bad_loss <= bad_grad):
            values = ", ".join(f"{n}={v:.4g}" for n, v in zip(LOSS_TERMS, self.loss_at_bad.tolist()))
            raise TrainingError(f"non-finite loss in the update of iteration {iteration} "
                                f"({self._minibatch(bad_loss)}): {values}")
        if bad_grad >= 0:
            norms = self.grad_norms_at_bad.tolist()
            names = ", ".join(n for n, v in zip(self.names, norms) if not torch.isfinite(torch.tensor(v)))
            raise TrainingError(f"non-finite gradient in the update of iteration {iteration} "
                                f"({self._minibatch(bad_grad)}) in {names}")
        if not params_ok:
            names = ", ".join(n for n, p in zip(self.names, self.params) if not torch.isfinite(p).all())
            raise TrainingError(f"non-finite parameter after the update of iteration {iteration}: {names}")

    def _minibatch(self, index: float) -> str:
        epoch, minibatch = divmod(int(index), self.num_minibatches)
        return f"epoch {epoch}, minibatch {minibatch}"

    @staticmethod
    def _locate(data: torch.Tensor) -> str:
        bad = (~torch.isfinite(data.reshape(data.shape[0], data.shape[1], -1))).any(-1)
        step, env = torch.nonzero(bad)[0].tolist()
        return f"first at step {step}, env {env}"
