"""gj_warp: a batched group-joining simulator in NVIDIA Warp, with SAE and PPO in torch.

Heavy submodules import lazily so that, e.g., ``import gj_warp.sae`` does not initialise Warp.
"""

from gj_warp.errors import (
    ActionError,
    CheckpointError,
    ConfigError,
    EpisodeLogError,
    GjWarpError,
    StateError,
    TrainingError,
)

__version__ = "0.1.0"

_LAZY = {
    "GroupJoinEnv": ("gj_warp.env", "GroupJoinEnv"),
    "EnvConfig": ("gj_warp.config", "EnvConfig"),
}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        module, attr = _LAZY[name]
        return getattr(importlib.import_module(module), attr)
    raise AttributeError(f"module 'gj_warp' has no attribute {name!r}")


__all__ = [
    "ActionError",
    "CheckpointError",
    "ConfigError",
    "EnvConfig",
    "EpisodeLogError",
    "GjWarpError",
    "GroupJoinEnv",
    "StateError",
    "TrainingError",
]
