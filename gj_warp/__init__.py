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
    UnknownKeywordError,
)

__version__ = "0.1.0"

_LAZY = {
    "GroupJoinEnv": ("gj_warp.env", "GroupJoinEnv"),
    "EnvConfig": ("gj_warp.config", "EnvConfig"),
}


def _register_gymnasium() -> None:
    """Make gymnasium.make("gj_warp/GroupJoin-v0") work without importing Warp until it is called."""
    try:
        import gymnasium
    except ImportError:  # pragma: no cover - gymnasium is a dependency
        return
    if "gj_warp/GroupJoin-v0" not in gymnasium.registry:
        # No max_episode_steps here: the env truncates at its own episode_steps and its spec reports that limit
        # (gj_warp/gym_single.py). reward_threshold: the mean return of the best hand-written baseline, `straight`
        # (full speed at the group's centre), on the default task: 0.8003 over 1000 random episodes (RESULTS.md
        # reward-polite); a policy above it beats every baseline measured (docs/ecosystem.md). It holds for
        # EnvConfig()'s task only: another reward or limit has other returns.
        gymnasium.register(
            id="gj_warp/GroupJoin-v0",
            entry_point="gj_warp.gym_single:make_single_env",
            vector_entry_point="gj_warp.gym_vector:GroupJoinVectorEnv",
            reward_threshold=0.8003,
            disable_env_checker=True,
        )


_register_gymnasium()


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
    "UnknownKeywordError",
]
