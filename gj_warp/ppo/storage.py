"""Rollout storage, preallocated once on the env's device and overwritten every iteration ([T, N] layout), and the
carry from one rollout to the next."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from gj_warp.ppo.networks import Hidden


class RolloutStorage:
    """Everything one rollout of T steps over N envs produces, plus what GAE derives from it.

    ``inputs`` are the normalised network inputs the policy saw (for camera modes the frozen encoder's
    features, never images); ``raw_inputs`` the same before normalisation, for the normaliser update.
    Recurrent runs also keep, for every sequence of seq_len steps, both streams' LSTM state at its start.
    """

    def __init__(self, num_steps: int, num_envs: int, input_dim: int, action_dim: int, device: torch.device,
                 lstm_size: int = 0, seq_len: int = 1, keep_raw: bool = True):
        shape, dev = (num_steps, num_envs), device
        self.num_steps, self.num_envs, self.seq_len = num_steps, num_envs, seq_len
        self.inputs = torch.zeros(*shape, input_dim, device=dev)
        self.raw_inputs = torch.zeros(*shape, input_dim, device=dev) if keep_raw else None
        self.actions = torch.zeros(*shape, action_dim, device=dev)
        self.logprobs = torch.zeros(shape, device=dev)
        self.values = torch.zeros(shape, device=dev)
        self.rewards = torch.zeros(shape, device=dev)
        self.dones = torch.zeros(shape, device=dev)
        self.truncation_values = torch.zeros(shape, device=dev)
        self.episode_starts = torch.zeros(shape, device=dev)
        self.advantages = torch.zeros(shape, device=dev)
        self.returns = torch.zeros(shape, device=dev)
        # [S, 4, N, H]: (policy h, policy c, value h, value c) at the start of each of the S = T / seq_len sequences
        self.initial_hidden = (torch.zeros(num_steps // seq_len, 4, num_envs, lstm_size, device=dev)
                               if lstm_size else None)

    def write(self, at: int | torch.Tensor, **rows: torch.Tensor) -> None:
        """``self.<name>[at] = row`` for each name=row (a buffer that is off, raw_inputs without normalisation, is
        skipped). ``at`` is the step: an int, or a (1,) int64 tensor on the device, the captured rollout step's
        counter (a CUDA graph replays the addresses of its capture, so there the row is chosen on the device; eagerly
        the int, since on this CPU an indexed copy costs twice a row's copy)."""
        for name, row in rows.items():
            buffer = getattr(self, name)
            if buffer is None:
                continue
            if isinstance(at, torch.Tensor):
                buffer.index_copy_(0, at, row.unsqueeze(0))
            else:
                buffer[at] = row

    def store_initial_hidden(self, step: int, policy_hidden: Hidden, value_hidden: Hidden) -> None:
        """Keep the LSTM states at ``step`` if it opens a training sequence."""
        if self.initial_hidden is not None and step % self.seq_len == 0:
            self.initial_hidden[step // self.seq_len].copy_(torch.stack([*policy_hidden, *value_hidden]))

    def flat(self) -> dict[str, torch.Tensor]:
        """Feed-forward training: every tensor with [T, N] merged into [T·N]."""
        batch = self.num_steps * self.num_envs
        return {name: getattr(self, name).reshape(batch, *getattr(self, name).shape[2:])
                for name in ("inputs", "actions", "logprobs", "values", "advantages", "returns")}

    def fill(self, data: dict[str, torch.Tensor], recurrent: bool, in_place: bool) -> None:
        """The rollout into ``data`` as minibatches index it: flat() (views of the storage) or sequences() (copies),
        the sequences copied into data's own tensors when ``in_place``, where a captured update reads them."""
        rollout = self.sequences() if recurrent else self.flat()
        if data and in_place and recurrent:
            for name, tensor in rollout.items():
                data[name].copy_(tensor)
        else:
            data.update(rollout)

    def sequences(self) -> dict[str, torch.Tensor]:
        """Recurrent training: [T, N] split into S sequences per env → [L, S·N] (sequence index = s·N + env),
        with the initial states as [4, S·N, H]."""
        length, count = self.seq_len, (self.num_steps // self.seq_len) * self.num_envs
        out = {}
        for name in ("inputs", "actions", "logprobs", "values", "advantages", "returns", "episode_starts"):
            tensor = getattr(self, name)
            # [T, N, ...] → [S, L, N, ...] → [L, S, N, ...] → [L, S·N, ...]
            split = tensor.reshape(-1, length, *tensor.shape[1:]).transpose(0, 1)
            out[name] = split.reshape(length, count, *tensor.shape[2:])
        # [S, 4, N, H] → [4, S, N, H] → [4, S·N, H]
        out["initial_hidden"] = self.initial_hidden.transpose(0, 1).reshape(4, count, -1)
        return out


@dataclass
class RolloutCarry:
    """What a rollout hands to the next one (and a checkpoint keeps): the current raw network input of
    every env, whether it opens an episode, both LSTM states, and the running per-episode reward terms. The
    trainer's rollout step writes the tensors in place, since a captured CUDA graph of it reads them where they were."""

    raw: torch.Tensor
    episode_start: torch.Tensor
    policy_hidden: tuple | None
    value_hidden: tuple | None
    episode_terms: torch.Tensor | None = None
    term_names: tuple[str, ...] = ()
    feature_history: torch.Tensor | None = None
    """With NetConfig.feature_stack > 1: each env's past encoder features (ObservationTransform.initial_history)."""
