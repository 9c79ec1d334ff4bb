"""Policy and value networks of SPEC §8: separate, the same shape, a Gaussian policy with a state-independent log σ.

Each network is a ``Stream``: hidden layers on the network input (for camera_speed, a main branch on
the encoder features beside a branch on the two speeds, concatenated), then optionally an LSTM, then a
linear head. The thesis' shapes are presets (vector 3×512 tanh; camera 3×2048 tanh without bias; speeds
3×512 tanh; LSTM 64 per stream); NetConfig's defaults are smaller and faster.

Recurrent state is a pair ``(h, c)`` of (N, lstm_size) tensors per stream. ``sequence`` replays stored
sequences from their initial states, zeroing the state where a new episode starts, which is what the
rollout did step by step; the replay is one fused LSTM call (``replay_lstm``).
"""

from __future__ import annotations

import contextlib
import math

import torch
from torch import nn

from gj_warp.ppo.config import NetConfig

ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU}
Hidden = tuple[torch.Tensor, torch.Tensor]


def _mlp(input_dim: int, widths: tuple[int, ...], bias: bool, activation: str) -> nn.Sequential:
    layers: list[nn.Module] = []
    for width in widths:
        linear = nn.Linear(input_dim, width, bias=bias)
        nn.init.orthogonal_(linear.weight, math.sqrt(2.0))
        if bias:
            nn.init.zeros_(linear.bias)
        layers += [linear, ACTIVATIONS[activation]()]
        input_dim = width
    return nn.Sequential(*layers)


def reset_where(hidden: Hidden | None, done: torch.Tensor) -> Hidden | None:
    """Zero the LSTM state of envs whose episode just ended (done (N,) float, 1 where it ended)."""
    if hidden is None:
        return None
    keep = (1.0 - done).unsqueeze(-1)
    return hidden[0] * keep, hidden[1] * keep


def reset_into(held: Hidden | None, new: Hidden | None, done: torch.Tensor) -> None:
    """Write the LSTM state ``new`` into ``held`` in place, zeroed for the envs whose episode just ended: reset_where
    without new tensors (the trainer's carry stays where a captured CUDA graph of its rollout step reads it)."""
    if held is None:
        return
    for target, value in zip(held, reset_where(new, done)):
        target.copy_(value)


def replay_lstm(cell: nn.LSTMCell, z: torch.Tensor, episode_starts: torch.Tensor, hidden: Hidden) -> torch.Tensor:
    """The hidden states h [L, B, H] that ``cell`` steps through over inputs z [L, B, D] from ``hidden``, its
    state zeroed before each step t where episode_starts[t] is 1, in one fused torch.lstm call.

    Stepping the cell once per step costs a Python call and a dozen autograd nodes per step, a third of
    quick-camera's CPU training time. The fused LSTM cannot zero its state mid-sequence, so the sequences are
    cut where episodes start and each piece becomes its own column, starting from zero (the first piece of a
    column from ``hidden``), shifted to t = 0 and padded at its end. Padding after a piece cannot change its
    outputs, so this is the same recurrence; only the summation order of the matmuls may differ (~1e-7).
    """
    length, batch = episode_starts.shape
    opens = episode_starts > 0
    opens[0] = True  # every column opens a piece at t = 0
    pieces_per_column = opens.sum(0)
    first_piece = torch.cumsum(pieces_per_column, 0) - pieces_per_column
    piece = first_piece + torch.cumsum(opens.long(), 0) - 1  # [L, B]: which piece step t of column b is in
    steps = torch.arange(length, device=z.device).unsqueeze(1).expand(length, batch)
    opened_at = torch.cummax(torch.where(opens, steps, torch.zeros_like(steps)), 0).values
    at = steps - opened_at  # its step within that piece
    num_pieces = int(pieces_per_column.sum())
    packed = z.new_zeros(length, num_pieces, z.shape[-1]).index_put((at, piece), z)
    first_h, first_c = reset_where(hidden, episode_starts[0])  # a column that opens an episode at t = 0 starts from zero
    h0 = z.new_zeros(num_pieces, cell.hidden_size).index_put((first_piece,), first_h)
    c0 = z.new_zeros(num_pieces, cell.hidden_size).index_put((first_piece,), first_c)
    out = torch.lstm(packed, (h0.unsqueeze(0), c0.unsqueeze(0)),
                     [cell.weight_ih, cell.weight_hh, cell.bias_ih, cell.bias_hh],
                     True, 1, 0.0, cell.training, False, False)[0]
    return out[at, piece]


def step_lstm(cell: nn.LSTMCell, z: torch.Tensor, episode_starts: torch.Tensor, hidden: Hidden) -> torch.Tensor:
    """replay_lstm's recurrence as one LSTMCell call per step: more launches, but every shape is static, so a CUDA
    graph can capture the recurrent update (NetConfig.lstm_replay = 'stepwise')."""
    h, c = hidden
    steps = []
    for t in range(z.shape[0]):
        keep = (1.0 - episode_starts[t]).unsqueeze(-1)
        h, c = cell(z[t], (h * keep, c * keep))
        steps.append(h)
    return torch.stack(steps)


class Stream(nn.Module):
    """Input (…, input_dim) → head (…, head_dim); the last ``speed_dim`` inputs go through their own branch."""

    def __init__(self, input_dim: int, speed_dim: int, head_dim: int, head_gain: float, net: NetConfig):
        super().__init__()
        self.speed_dim = speed_dim
        self.bf16 = net.networks_bf16
        self.body = _mlp(input_dim - speed_dim, net.hidden, net.bias, net.activation)
        width = net.hidden[-1]
        if speed_dim:
            self.speed_body = _mlp(speed_dim, net.speed_hidden, True, net.activation)
            width += net.speed_hidden[-1]
        self.lstm = nn.LSTMCell(width, net.lstm_size) if net.lstm_size else None
        self.replay = step_lstm if net.lstm_replay == "stepwise" else replay_lstm
        self.head = nn.Linear(net.lstm_size or width, head_dim)
        nn.init.orthogonal_(self.head.weight, head_gain)
        nn.init.zeros_(self.head.bias)

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """The hidden layers (before any LSTM), on inputs of any leading shape; float32 out, computed in bf16 under
        NetConfig.networks_bf16."""
        # no autocast weight cache: a CUDA graph capturing this must cast the weights inside the graph, every replay
        with (torch.autocast(x.device.type, dtype=torch.bfloat16, cache_enabled=False) if self.bf16
              else contextlib.nullcontext()):
            if not self.speed_dim:
                z = self.body(x)
            else:
                z = torch.cat([self.body(x[..., : -self.speed_dim]), self.speed_body(x[..., -self.speed_dim:])], dim=-1)
        return z.float()

    def step(self, x: torch.Tensor, hidden: Hidden | None) -> tuple[torch.Tensor, Hidden | None]:
        """One step for a batch x (N, input_dim) from the state ``hidden`` → (head (N, head_dim), next state)."""
        z = self.encode(x)
        if self.lstm is None:
            return self.head(z), None
        h, c = self.lstm(z, hidden)
        return self.head(h), (h, c)

    def sequence(self, x: torch.Tensor, episode_starts: torch.Tensor, hidden: Hidden | None) -> torch.Tensor:
        """Replay sequences: x [L, B, input_dim], episode_starts [L, B] (1 where obs t opens an episode),
        hidden ((B, H), (B, H)) at the first step → head [L, B, head_dim]."""
        z = self.encode(x)
        if self.lstm is None:
            return self.head(z)
        return self.head(self.replay(self.lstm, z, episode_starts, hidden))

    def initial_state(self, batch: int, device: torch.device) -> Hidden | None:
        """Zero LSTM state for ``batch`` envs (None when feed-forward)."""
        if self.lstm is None:
            return None
        zeros = torch.zeros(batch, self.lstm.hidden_size, device=device)
        return zeros, zeros.clone()


class Agent(nn.Module):
    """Separate policy and value streams; the policy is N(mean(x), exp(log_std)) with a learned log_std vector."""

    def __init__(self, input_dim: int, action_dim: int, net: NetConfig, speed_dim: int = 0):
        super().__init__()
        self.input_dim, self.action_dim, self.speed_dim = input_dim, action_dim, speed_dim
        self.policy = Stream(input_dim, speed_dim, action_dim, 0.01, net)
        self.value = Stream(input_dim, speed_dim, 1, 1.0, net)
        self.log_std = nn.Parameter(torch.full((action_dim,), float(net.init_log_std)))

    @property
    def recurrent(self) -> bool:
        return self.policy.lstm is not None

    def log_prob(self, mean: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Log density of actions (…, A) under N(mean, σ²), summed over the action dimensions → (…)."""
        z = (actions - mean) * torch.exp(-self.log_std)
        return (-0.5 * z * z - self.log_std - 0.5 * math.log(2.0 * math.pi)).sum(dim=-1)

    def entropy(self) -> torch.Tensor:
        """Entropy of the Gaussian (state-independent), a scalar."""
        return (0.5 + 0.5 * math.log(2.0 * math.pi) + self.log_std).sum()

    def sample(self, mean: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
        """Actions mean + σ·ε with ε from ``generator`` (so a resumed run draws the same noise)."""
        noise = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
        return mean + torch.exp(self.log_std) * noise
