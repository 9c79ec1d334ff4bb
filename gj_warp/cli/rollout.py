"""Run a named policy on a batch of envs and print success rate, return, length and return per reward term.

    python scripts/rollout.py sfm --num-envs 64 --episodes 256
    python scripts/rollout.py straight --demo
    python scripts/rollout.py sfm --demo --log-envs 2 --log-frames --out runs/demo   # episodes of envs 0, 1

Baselines only: a PPO checkpoint is scored with scripts/evaluate.py (RUN or RUN/best.pt beside the baselines).
Bad input ends with one line, `error: <ErrorType>: <what was expected>`, and exit status 1.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Optional

import tyro

from gj_warp import ConfigError, EnvConfig, GroupJoinEnv
from gj_warp.atomic import writable_out
from gj_warp.errors import GjWarpError
from gj_warp.evaluation import check_episodes
from gj_warp.policies import make_policy
from gj_warp.rollout import run_episodes


@dataclass(frozen=True)
class RolloutArgs:
    policy: tyro.conf.Positional[str] = "sfm"
    """A baseline of gj_warp.policies: 'random', 'sfm', 'straight', 'straight@V', 'linger@D' (checkpoints:
    scripts/evaluate.py)."""
    num_envs: int = 64
    """Environments stepped together."""
    episodes: int = 256
    """Episodes to run (with --demo: one per demo start)."""
    demo: bool = False
    """Run the 8 demo starts of SPEC §1 instead of random episodes."""
    seed: int = 0
    """Seed of the env (and of the random policy)."""
    device: str = "cpu"
    """'cpu' or 'cuda[:N]'."""
    num_humans: int = 2
    """Humans per group."""
    log_envs: Annotated[int, tyro.conf.arg(aliases=("--log-episodes",))] = 0
    """Record the episodes of the first N envs (ids 0..N-1: N envs, not N episodes) to OUT/episodes.mcap: every
    episode they run, from the first step to the end of the rollout (one still running then is written as
    unfinished); 0: no log. --log-episodes is its old name."""
    out: Optional[str] = None
    """Output directory for --log-envs."""
    log_frames: bool = False
    """Also log each logged env's first-person frame (JPEG) every step."""
    overwrite: bool = False
    """Replace the OUT/episodes.mcap an earlier rollout left (without it such a log is refused before anything runs)."""


def log_path(args: RolloutArgs) -> Path:
    """Where --log-envs writes its episodes: OUT/episodes.mcap."""
    return Path(args.out) / "episodes.mcap"


def check_args(args: RolloutArgs) -> None:
    """Refuse bad flags before anything is built (tyro would wrap an error raised while parsing in a box)."""
    if Path(args.policy).exists():
        raise ConfigError(f"policy {args.policy!r} is a file or directory; rollout.py runs the baselines "
                          "('random', 'sfm', 'straight', 'straight@V', 'linger@D'): score a checkpoint with "
                          "scripts/evaluate.py")
    check_episodes(args.episodes, "--episodes")
    if args.log_envs < 0:
        raise ConfigError(f"--log-envs = {args.log_envs!r} is out of range; allowed: 0 (no log) or an "
                          "int >= 1")
    if args.log_envs > 0 and args.out is None:
        raise ConfigError("--log-envs needs --out DIR (the log is written to DIR/episodes.mcap)")
    if args.out is not None:
        out = Path(args.out)
        blocker = next((p for p in (out, *out.parents) if p.exists()), None)
        if blocker is not None and not blocker.is_dir():
            raise ConfigError(f"--out {args.out!r} must be a directory (or a new path); {str(blocker)!r} is a "
                              "file")
        log = log_path(args)
        if args.log_envs > 0 and log.exists() and not args.overwrite:
            raise ConfigError(f"{log} already holds an episode log; pass --overwrite to replace it, or another --out")


def open_recorder(args: RolloutArgs, env):
    """An episode recorder of envs 0..--log-envs − 1, started on the current state (or None)."""
    if args.log_envs <= 0:
        return None
    if args.out is None:
        raise ConfigError("--log-envs needs --out DIR (the log is written to DIR/episodes.mcap)")
    if args.log_envs > env.num_envs:
        raise ConfigError(f"--log-envs = {args.log_envs} is out of range; allowed: [0, {env.num_envs}] (the env count)")
    from gj_warp.episodes import EpisodeRecorder

    with writable_out(args.out):
        Path(args.out).mkdir(parents=True, exist_ok=True)
    recorder = EpisodeRecorder(log_path(args), env, env_ids=list(range(args.log_envs)),
                               frames=args.log_frames, metadata={"policy": args.policy, "source": "scripts/rollout.py"})
    recorder.start()
    return recorder


def main(args: RolloutArgs | None = None) -> None:
    args = args or tyro.cli(RolloutArgs)
    check_args(args)
    num_envs = 8 if args.demo else args.num_envs
    config = EnvConfig(num_envs=num_envs, num_humans=args.num_humans, spawn="demo" if args.demo else "random")
    env = GroupJoinEnv(config, device=args.device)
    env.reset(seed=args.seed)
    policy = make_policy(args.policy, env, **({"seed": args.seed} if args.policy == "random" else {}))
    recorder = open_recorder(args, env)
    start = time.perf_counter()
    summary = run_episodes(env, policy, 8 if args.demo else args.episodes, first_only=args.demo,
                           on_step=None if recorder is None else recorder.record_step)
    wall = time.perf_counter() - start
    if recorder is not None:
        recorder.close()
        c = recorder.counts
        print(f"episode log {log_path(args)}: produced {c['produced']:,}, written {c['written']:,}, "
              f"dropped {c['dropped']:,} env-steps")
    where = "the 8 demo starts" if args.demo else f"{num_envs} envs, seed {args.seed}"
    print(f"policy {args.policy} on {where} ({args.device}), {summary.env_steps:,} env-steps in {wall:.1f} s")
    print("\n".join(summary.lines()))


def cli() -> None:
    """``gj-warp rollout`` and ``python scripts/rollout.py``: main() as a program (bad input: one line, exit 1)."""
    try:
        main()
    except GjWarpError as err:  # bad input: say what was expected, without a traceback
        sys.exit(f"error: {type(err).__name__}: {err}")


if __name__ == "__main__":
    cli()
