"""Checkpoints: everything a run needs to continue exactly, written atomically (temp file + os.replace).

A checkpoint holds the config, the policy and value networks (and log σ), the optimiser, the observation
normaliser, every random generator (torch, numpy, Python, the trainer's own device generator, and the
env's state with its RNG and episode counters), the rollout carry (current inputs, LSTM states, episode
accumulators) and the counters. Loading checks the format and names what is missing.

Loading unpickles with ``weights_only=True``: tensors and plain Python values only, so a planted file cannot
run code (it is refused with a CheckpointError). Checkpoints store numpy's RNG state as plain lists; older ones
stored its key as a numpy array, which is why numpy's array reconstruction (and nothing else) is allow-listed.
"""

from __future__ import annotations

import copy
import io
import os
import pickle
import random
import re
from pathlib import Path

import numpy as np
import torch

from gj_warp.atomic import atomic_path, write_bytes
from gj_warp.errors import CheckpointError
from gj_warp.ppo.config import TrainConfig, config_from_dict, config_to_dict

FORMAT = "gj_warp.ppo.checkpoint/1"
CHECKPOINT_NAME = "checkpoint.pt"
REQUIRED = ("format", "config", "iteration", "global_step", "agent", "optimizer", "normalizer", "rng", "env", "carry")


def _numpy_array_globals() -> list:
    """What unpickling a numpy array needs (older checkpoints' numpy RNG key), under numpy 2's and 1's names."""
    core = getattr(np, "_core", None) or np.core
    reconstruct = core.multiarray._reconstruct
    return [np.ndarray, np.dtype, type(np.dtype(np.uint32)), reconstruct,
            (reconstruct, "numpy.core.multiarray._reconstruct"), (reconstruct, "numpy._core.multiarray._reconstruct")]


def checkpoint_path(path: str | os.PathLike) -> Path:
    """A run directory's checkpoint file, or the file itself."""
    path = Path(path)
    return path / CHECKPOINT_NAME if path.is_dir() else path


def rng_state(generator: torch.Generator) -> dict:
    """The state of every random generator the trainer draws from."""
    name, key, pos, has_gauss, cached_gaussian = np.random.get_state()
    numpy_state = (name, key.tolist(), int(pos), int(has_gauss), float(cached_gaussian))  # no arrays: weights_only
    state = {"torch": torch.get_rng_state(), "numpy": numpy_state, "python": random.getstate(),
             "generator": generator.get_state(), "generator_device": str(generator.device)}
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def restore_rng(state: dict, generator: torch.Generator) -> None:
    """Put every random generator back to a saved rng_state() (states are CPU byte tensors, whatever
    map_location the checkpoint was loaded with)."""
    torch.set_rng_state(state["torch"].cpu())
    name, key, *rest = state["numpy"]  # key: a list, or a uint32 array in older checkpoints
    np.random.set_state((name, np.asarray(key, dtype=np.uint32), *rest))
    random.setstate(state["python"])
    if state["generator_device"] != str(generator.device):
        raise CheckpointError(f"the checkpoint's generator lived on {state['generator_device']}, this run is on "
                              f"{generator.device}; resume on the device the run was made on")
    generator.set_state(state["generator"].cpu())
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all([s.cpu() for s in state["cuda"]])


def env_state_dict(env) -> dict:
    """Everything that decides an env's future. GroupJoinEnv keeps its whole simulation state (positions,
    velocities, cached forces, step and episode counters, per-env seeds: its counter-based RNG) in the
    ``env.state`` tensors, plus the seed of unseeded resets; envs with their own state_dict() use that."""
    if hasattr(env, "state_dict"):
        return {"kind": "state_dict", "state": env.state_dict()}
    return {"kind": "tensors", "state": {name: t.clone() for name, t in env.state.items()}, "seed": env.seed}


def load_env_state(env, saved: dict) -> None:
    """Put an env back to an env_state_dict(); CheckpointError when it does not fit."""
    if saved["kind"] == "state_dict":
        env.load_state_dict(saved["state"])
        return
    mine = dict(env.state.items())
    if set(mine) != set(saved["state"]) or any(mine[k].shape != v.shape for k, v in saved["state"].items()):
        shapes = {k: tuple(v.shape) for k, v in saved["state"].items()}
        raise CheckpointError(f"the checkpoint's env state {shapes} does not fit this env "
                              f"{ {k: tuple(v.shape) for k, v in mine.items()} }")
    for name, tensor in saved["state"].items():
        mine[name].copy_(tensor)
    env.seed = saved["seed"]


_SHARED = frozenset({type(None), bool, int, float, str, bytes})  # immutable: a snapshot may share them


def map_tensors(value, fn):
    """``value`` with ``fn`` applied to every tensor in its nested dicts, lists and tuples: containers rebuilt with
    their type (a state_dict keeps its ``_metadata``), numpy arrays copied, immutable values shared, anything else
    deep-copied."""
    if type(value) in _SHARED:  # first: numpy's RNG state alone is a list of 624 ints
        return value
    if isinstance(value, torch.Tensor):
        return fn(value)
    if isinstance(value, np.ndarray):
        return value.copy()
    if isinstance(value, dict):
        mapped = type(value)((k, map_tensors(v, fn)) for k, v in value.items())
        if hasattr(value, "_metadata"):  # nn.Module.state_dict's per-module versions, read by load_state_dict
            mapped._metadata = copy.deepcopy(value._metadata)
        return mapped
    if isinstance(value, list):
        return list(value) if all(type(v) in _SHARED for v in value) else [map_tensors(v, fn) for v in value]
    if type(value) is tuple:
        return tuple(map_tensors(v, fn) for v in value)
    return copy.deepcopy(value)


def _cloned(tensor: torch.Tensor) -> torch.Tensor:
    return tensor.detach().clone()


def snapshot(payload):
    """A copy of a checkpoint payload that later in-place updates cannot change (map_tensors with clones).

    The trainer keeps one after every iteration that writes no checkpoint, for Ctrl-C. ``copy.deepcopy`` gave
    the same values at ~3.1 ms a call for quick's payload (74 tensors, 167 kB), nearly all its per-tensor
    bookkeeping; this gives them at ~0.6 ms (BENCHMARKS.md's notes).
    """
    return map_tensors(payload, _cloned)


def save_checkpoint(path: str | os.PathLike, payload: dict) -> Path:
    """Write ``payload`` (with the keys of REQUIRED except format) atomically to ``path``."""
    path = Path(path)
    missing = [k for k in REQUIRED if k != "format" and k not in payload]
    if missing:
        raise CheckpointError(f"checkpoint payload lacks {', '.join(missing)}")
    buffer = io.BytesIO()  # serialised in memory, then written: a full disk is then an OSError that says so
    torch.save({"format": FORMAT, **payload}, buffer)
    with atomic_path(path) as tmp:
        write_bytes(tmp, buffer.getbuffer())
    return path


def load_checkpoint(path: str | os.PathLike, map_location: str | torch.device = "cpu") -> dict:
    """Read a checkpoint (a file or a run directory); CheckpointError when missing, corrupt or foreign.
    The returned dict has ``config`` as a TrainConfig."""
    file = checkpoint_path(path)
    if not file.is_file():
        raise CheckpointError(f"no checkpoint at {file}")
    try:
        with torch.serialization.safe_globals(_numpy_array_globals()):
            data = torch.load(file, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as err:
        refused = re.search(r"GLOBAL (\S+) was not an allowed global", str(err))
        if refused or "Weights only load failed" in str(err):
            what = refused.group(1) if refused else "objects other than tensors and plain Python values"
            raise CheckpointError(f"{file} refers to {what}, which no gj_warp PPO checkpoint holds; not loaded, "
                                  "since unpickling it could run code") from None
        raise CheckpointError(f"cannot read checkpoint {file}: {type(err).__name__}: {err}") from err
    except Exception as err:  # torch raises many kinds for a damaged file
        raise CheckpointError(f"cannot read checkpoint {file}: {type(err).__name__}: {err}") from err
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        found = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise CheckpointError(f"{file} is not a gj_warp PPO checkpoint (format {found!r}, expected {FORMAT!r})")
    missing = [k for k in REQUIRED if k not in data]
    if missing:
        raise CheckpointError(f"checkpoint {file} lacks {', '.join(missing)}")
    missing = missing_config_fields(data["config"]) if isinstance(data["config"], dict) else []
    if missing:  # not filled in with today's defaults: the run would silently continue as another one
        raise CheckpointError(f"checkpoint {file}'s config lacks {', '.join(missing)} (written by an older gj_warp, "
                              "or edited); today's defaults could change the run silently, so it is not loaded")
    data["config"] = config_from_dict(data["config"])
    return data


def load_weights(module: torch.nn.Module, state: dict, file, what: str = "weights") -> None:
    """``module.load_state_dict(state)``, with one CheckpointError line instead of torch's multi-line RuntimeError
    when the saved tensors do not fit the networks the config describes (names, shapes), and when any of them is
    NaN or infinite (such a policy acts NaN: before, the env's 'actions must be finite' was the first word of it)."""
    mine = module.state_dict()
    missing = [k for k in mine if k not in state]
    unexpected = [k for k in state if k not in mine]
    wrong = [f"{k} is {'x'.join(map(str, state[k].shape)) or 'a scalar'} in the file, "
             f"{'x'.join(map(str, v.shape)) or 'a scalar'} for the config"
             for k, v in mine.items() if k in state and tuple(state[k].shape) != tuple(v.shape)]
    if missing or unexpected or wrong:
        parts = [*wrong[:2], *([f"and {len(wrong) - 2} more of other shapes"] if len(wrong) > 2 else []),
                 *([f"missing {', '.join(missing[:3])}{' ...' if len(missing) > 3 else ''}"] if missing else []),
                 *([f"not in the config {', '.join(unexpected[:3])}{' ...' if len(unexpected) > 3 else ''}"]
                   if unexpected else [])]
        raise CheckpointError(f"{file}: the saved {what} do not fit the networks its config describes ("
                              f"{'; '.join(parts)}); was the file edited, or copied from another run?")
    bad = [k for k, v in state.items() if torch.is_tensor(v) and v.is_floating_point() and not torch.isfinite(v).all()]
    if bad:
        raise CheckpointError(f"{file}: the saved {what} hold NaN or infinite values ({', '.join(bad[:3])}"
                              f"{' ...' if len(bad) > 3 else ''}); no policy can act on them: resume or evaluate an "
                              "earlier checkpoint")
    module.load_state_dict(state)


ADDED_AS_BEFORE = {"net.feature_stack": 1, "net.feature_stack_stride": 1, "net.lstm_replay": "fused"}
"""Fields added since checkpoints were first written whose default is what every run did before them: a saved config
without one ran as that default, so it loads (any other missing field is refused)."""


def missing_config_fields(saved: dict) -> list[str]:
    """The fields of today's TrainConfig that a saved config (config_to_dict's form) lacks, as 'section.field',
    but those of ADDED_AS_BEFORE."""
    today = config_to_dict(TrainConfig())
    missing = []
    for key, value in today.items():
        if key not in saved:
            missing.append(key)
        elif isinstance(value, dict) and isinstance(saved[key], dict):
            missing += [f"{key}.{k}" for k in value if k not in saved[key] and f"{key}.{k}" not in ADDED_AS_BEFORE]
    return missing


def config_payload(cfg: TrainConfig) -> dict:
    """The config as stored in a checkpoint."""
    return config_to_dict(cfg)
