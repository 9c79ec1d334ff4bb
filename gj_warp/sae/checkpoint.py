"""Autoencoder checkpoints: one torch file holding the model's name, its constructor arguments,
its weights and free-form metadata (how it was trained, its held-out error).

Saving goes through a temporary file in the target folder and ``os.replace``, so a crash mid-write
never leaves a half checkpoint under the real name. Loading reads with ``weights_only=True`` (no
pickled code runs) and turns every way a file can be wrong into a CheckpointError that says what.
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import torch

from gj_warp.atomic import atomic_path, write_bytes
from gj_warp.errors import CheckpointError, ConfigError
from gj_warp.sae.models import MODELS

FORMAT = "gj_warp.sae"
VERSION = 1


def save_checkpoint(path: str | os.PathLike, model: torch.nn.Module, metadata: dict | None = None) -> Path:
    """Write model (a SAEV, ConvAE or Finn) and metadata to path atomically; returns the path."""
    name = getattr(model, "name", None)
    if name not in MODELS or not isinstance(model, MODELS[name]):
        raise CheckpointError(f"save_checkpoint needs a SAEV, ConvAE or Finn model; got {type(model).__name__}")
    payload = {
        "format": FORMAT,
        "version": VERSION,
        "model": name,
        "config": model.config(),
        "state_dict": {k: v.detach().cpu().clone() for k, v in model.state_dict().items()},
        "metadata": dict(metadata or {}),
    }
    path = Path(path)
    buffer = io.BytesIO()  # serialised in memory, then written: a full disk is then an OSError that says so
    torch.save(payload, buffer)
    with atomic_path(path) as tmp:
        write_bytes(tmp, buffer.getbuffer())
    return path


def _read_payload(path: Path) -> dict:
    if not path.is_file():
        raise CheckpointError(f"checkpoint not found: {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a damaged file; all mean the same here
        raise CheckpointError(f"checkpoint {path} is corrupt or not a torch file: {type(exc).__name__}: {exc}") from exc
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a gj_warp autoencoder checkpoint (no format tag {FORMAT!r})")
    if payload.get("version") != VERSION:
        raise CheckpointError(f"checkpoint {path} has format version {payload.get('version')!r}; this code reads {VERSION}")
    if payload.get("model") not in MODELS:
        raise CheckpointError(f"checkpoint {path} names an unknown model {payload.get('model')!r}; known: {', '.join(MODELS)}")
    return payload


def load_checkpoint(
    path: str | os.PathLike, device: str | torch.device = "cpu", expect_model: str | None = None
) -> tuple[torch.nn.Module, dict]:
    """Rebuild the model saved at path, in eval mode on device; returns (model, metadata).

    expect_model ('saev', 'convae', 'finn') makes a checkpoint of another model an error.
    """
    path = Path(path)
    payload = _read_payload(path)
    name = payload["model"]
    if expect_model is not None and name != expect_model:
        raise CheckpointError(f"checkpoint {path} holds a {name!r} model; expected {expect_model!r}")
    try:
        model = MODELS[name](**payload["config"])
    except (TypeError, ConfigError) as exc:
        raise CheckpointError(f"checkpoint {path} has a config that does not build a {name!r}: {exc}") from exc
    state = payload["state_dict"]
    own = model.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    wrong_shape = [k for k in own if k in state and tuple(state[k].shape) != tuple(own[k].shape)]
    if missing or unexpected or wrong_shape:
        details = []
        if missing:
            details.append(f"missing {missing[:5]}")
        if unexpected:
            details.append(f"unexpected {unexpected[:5]}")
        if wrong_shape:
            k = wrong_shape[0]
            details.append(f"shape of {k!r} is {tuple(state[k].shape)}, the model needs {tuple(own[k].shape)}")
        raise CheckpointError(f"checkpoint {path} does not fit a {name!r} model: " + "; ".join(details))
    model.load_state_dict(state)
    return model.to(device).eval(), payload.get("metadata", {})
