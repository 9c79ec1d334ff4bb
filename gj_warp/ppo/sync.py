"""Where a data-parallel trainer exchanges data between processes: the single-process implementation.

The trainer calls these hooks at the points where ranks must agree: at the start (device, seeds, the
initial parameters), after every backward pass (gradients) and before every loss (advantage
normalisation), when the observation normaliser folds in a rollout (its moments), when an iteration's
metrics are read and it decides whether to stop, and at checkpoints (every rank's own state). In one
process they return their input unchanged. gj_warp.ppo.distributed.DistributedSync (issue 8) answers
them with torch.distributed collectives, so the trainer reads the same either way.
"""

from __future__ import annotations

from typing import Callable

import torch

from gj_warp.errors import CheckpointError

# Rank r seeds its envs, action noise and minibatch order with seed + r·stride (mod 2**31 for seeds below it): far enough apart
# that rank r of seed s stays clear of rank 0 of the nearby seeds a study uses (the initial weights come
# from the seed itself, the same on every rank).
RANK_SEED_STRIDE = 100_003


class LocalSync:
    """One process: nothing to exchange."""

    rank = 0
    world_size = 1

    @property
    def is_main(self) -> bool:
        """Whether this process writes checkpoints, metrics and logs."""
        return self.rank == 0

    def gradients(self, params: list[torch.Tensor]) -> None:
        """Average the gradients of ``params`` over ranks (in place)."""

    def moments(self, count: torch.Tensor, total: torch.Tensor, total_sq: torch.Tensor):
        """Sum normaliser moments (count, sum, sum of squares) over ranks."""
        return count, total, total_sq

    def statistics(self, stats: torch.Tensor) -> torch.Tensor:
        """Sum an iteration's episode statistics (counts and sums) over ranks."""
        return stats

    def torch_device(self, requested: str) -> torch.device:
        """The device this process trains on (a distributed run takes cuda:LOCAL_RANK)."""
        return torch.device(requested)

    def rank_seed(self, seed: int) -> int:
        """The seed of this rank's envs, action noise and minibatch order."""
        offset = seed + RANK_SEED_STRIDE * self.rank
        # Seeds below 2**31 wrap as they always have (their ranks keep their streams); larger seeds need no
        # wrap, the env folds them (gj_warp/seeding.py), and a wrap would give rank 0 of 2**31 + s seed s's streams.
        return offset % 2**31 if seed < 2**31 else offset

    def broadcast_parameters(self, params: list[torch.Tensor]) -> None:
        """Make every rank start from rank 0's parameters (in place)."""

    def normalize_advantages(self, advantages: torch.Tensor) -> torch.Tensor:
        """A minibatch's advantages normalised with the mean and std of the minibatch over all ranks."""
        return (advantages - advantages.mean()) / (advantages.std() + 1e-8)

    def average(self, values: torch.Tensor) -> torch.Tensor:
        """The mean over ranks of per-rank metrics (for the log)."""
        return values

    def any_rank(self, flag: bool) -> bool:
        """Whether ``flag`` holds on any rank (so that all stop together)."""
        return flag

    def gather_rank_states(self, rank_state: Callable[[], dict]) -> dict:
        """Extra checkpoint fields holding every rank's ``rank_state()`` (called on every rank); none here."""
        return {}

    def own_state(self, saved: dict) -> dict:
        """The part of a loaded checkpoint that is this rank's own: its "rng", "env" and "carry"."""
        if saved.get("world_size", 1) != 1:
            raise CheckpointError(f"the checkpoint was written by a distributed run of {saved['world_size']} "
                                  f"processes; resume it with torchrun --nproc-per-node=... scripts/train.py ... "
                                  f"--distributed and as many processes")
        return saved
