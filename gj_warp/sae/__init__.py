"""The learnt state representation of SPEC §7: SAEV, ConvAE and Finn autoencoders, their folded
inference encoder, checkpoints, and the frozen encoder as an observation transform for PPO.

    model = load_pretrained("saev-small", device="cpu")      # a SAEV in eval mode
    encoder = FrozenEncoder(model, obs_mode="camera_speed")  # env obs dict -> [N, 48 + 2] features

Training (data streamed from the simulator) lives in gj_warp.sae.data and gj_warp.sae.train, which
import the env (and Warp) and so are not imported here.
"""

from __future__ import annotations

from pathlib import Path

import torch

from gj_warp.errors import CheckpointError
from gj_warp.sae.checkpoint import load_checkpoint, save_checkpoint
from gj_warp.sae.fold import InferenceEncoder
from gj_warp.sae.models import MODELS, SAEV, ConvAE, Finn, build_model
from gj_warp.sae.transform import FrozenEncoder

CHECKPOINT_DIR = Path(__file__).resolve().parent.parent / "checkpoints"
"""Where the shipped checkpoints live: gj_warp/checkpoints/<name>.pt."""


def pretrained_names() -> list[str]:
    """Names of the checkpoints shipped with the package."""
    return sorted(p.stem for p in CHECKPOINT_DIR.glob("*.pt"))


def load_pretrained(name: str, device: str | torch.device = "cpu") -> SAEV | ConvAE | Finn:
    """A shipped checkpoint by name (e.g. 'saev-small'), in eval mode on device; an encoder too large to ship
    ('convae-small') is trained on first use and loaded from the user's cache after (gj_warp.sae.first_use)."""
    from gj_warp.sae.first_use import FIRST_USE, train_on_first_use

    path = CHECKPOINT_DIR / f"{name}.pt"
    if not path.is_file() and name in FIRST_USE:
        path = train_on_first_use(name, device)
    if not path.is_file():
        available = ", ".join(map(repr, pretrained_names() + sorted(FIRST_USE))) or "none"
        raise CheckpointError(f"no pretrained checkpoint named {name!r} in {CHECKPOINT_DIR}; available: {available}")
    model, _ = load_checkpoint(path, device)
    return model


def load_encoder(name: str, device: str | torch.device = "cpu") -> SAEV | ConvAE | Finn:
    """A shipped checkpoint by name, or the one at a path written by scripts/train_sae.py (a name ending in .pt,
    or an existing file): what NetConfig.encoder names."""
    is_path = name.endswith(".pt") or Path(name).is_file()
    return load_checkpoint(name, device)[0] if is_path else load_pretrained(name, device)


__all__ = [
    "CHECKPOINT_DIR",
    "MODELS",
    "SAEV",
    "ConvAE",
    "Finn",
    "FrozenEncoder",
    "InferenceEncoder",
    "build_model",
    "load_checkpoint",
    "load_encoder",
    "load_pretrained",
    "pretrained_names",
    "save_checkpoint",
]
