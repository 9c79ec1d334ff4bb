"""Evaluate trained checkpoints and baselines: success, return, relative performance and the social metrics
of SPEC §9, on random episodes and on the 8 demo starts (definitions: gj_warp/evaluation.py).

    python scripts/evaluate.py runs/quick-seed0 sfm straight random
    python scripts/evaluate.py runs/vector-ff-seed0 runs/vector-ff-seed0/best.pt    # final and best checkpoint
    python scripts/evaluate.py runs/camera-saev-ff-seed0 --vector-reference runs/vector-ff-seed0
    python scripts/evaluate.py runs/quick-seed0 sfm straight random --record eval-quick   # into RESULTS.md
    python scripts/evaluate.py straight@1 straight@2 straight@3 straight@5 random   # the reward's pace trade-off

Relative performance needs a vector reference (a checkpoint); random is always measured on the same
config and seeds. Checkpoints are evaluated in the observation mode they were trained in.
"""

from __future__ import annotations

import datetime
import shlex
import sys
from dataclasses import dataclass

import tyro

from gj_warp.config import EnvConfig
from gj_warp.errors import GjWarpError
from gj_warp.evaluation import evaluate_suite, results_table
from gj_warp.results import git_commit, update_section


@dataclass(frozen=True)
class EvaluateArgs:
    policies: tyro.conf.Positional[tuple[str, ...]]
    """Checkpoints (a run directory for its final checkpoint.pt, or a checkpoint file such as RUN/best.pt) and/or
    baselines: random, sfm, straight, straight@V (V m/s straight at C)."""
    episodes: int = 1000
    """Random episodes per policy (the demo starts are always 8)."""
    num_envs: int = 0
    """Envs stepped together for the random episodes (0: one episode per env, at most 1000 envs)."""
    seed: int = 12345
    """Seed of the evaluation episodes' starts (the same for every policy)."""
    device: str = "cpu"
    """Device of the envs and networks."""
    vector_reference: str = ""
    """A vector checkpoint whose mean return is 100% relative performance."""
    num_humans: int = 2
    """Humans per group (baselines; checkpoints use their own)."""
    reward_preset: str = "v0.2a"
    """Reward weights of SPEC §5."""
    episode_steps: int = 300
    """Episode limit in steps."""
    record: str = ""
    """Write the tables into this section of RESULTS.md (e.g. eval-quick)."""


def main() -> None:
    args = tyro.cli(EvaluateArgs)
    config = EnvConfig(num_humans=args.num_humans, reward_preset=args.reward_preset, episode_steps=args.episode_steps)
    suite = evaluate_suite(list(args.policies), config, args.episodes, args.device, args.seed, args.num_envs,
                           args.vector_reference)
    command = "python scripts/evaluate.py " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    parts = []
    for label, results in suite.items():
        parts += [f"**{label}** ({results[0].episodes} per policy, seed {args.seed}, {args.device}):", results_table(results)]
    parts.append(f"Command: `{command}`  \nCommit: {git_commit()}, {datetime.date.today().isoformat()}; definitions "
                 "of the metrics in gj_warp/evaluation.py.")
    markdown = "\n\n".join(parts)
    print(markdown)
    if args.record:
        update_section("RESULTS.md", args.record, markdown, title="Results")


if __name__ == "__main__":
    try:
        main()
    except GjWarpError as err:  # bad input: say what was expected, without a traceback
        sys.exit(f"error: {type(err).__name__}: {err}")
