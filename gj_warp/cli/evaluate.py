"""Evaluate trained checkpoints and baselines: success, return, relative performance and the social metrics
of SPEC §9, on random episodes and on the 8 demo starts (definitions: gj_warp/evaluation.py).

    python scripts/evaluate.py runs/quick-seed0 sfm straight random
    python scripts/evaluate.py runs/vector-ff-seed0 runs/vector-ff-seed0/best.pt    # final and best checkpoint
    python scripts/evaluate.py runs/camera-saev-ff-seed0 --vector-reference runs/vector-ff-seed0
    python scripts/evaluate.py runs/quick-seed0 sfm straight random --record eval-quick   # into RESULTS.md
    python scripts/evaluate.py straight@1 straight@2 straight@3 straight@5 random   # the reward's pace trade-off

Each checkpoint is scored on its own training env config (episode length, humans, reward preset, observation
mode), the baselines on the first checkpoint's (with no checkpoint: on EnvConfig's defaults);
--episode-steps, --num-humans and --reward-preset override those fields for every policy. The table headers
say which config each policy ran on. Relative performance needs a vector reference (a checkpoint); it and
random are measured on the same task and seeds as each policy.

    python scripts/evaluate.py runs/quick-seed0 sfm --episode-steps 300    # a 20 s checkpoint on 5 s episodes
"""

from __future__ import annotations

import datetime
import shlex
import sys
from dataclasses import dataclass

import tyro

from gj_warp.cli import command_prefix
from gj_warp.config import RewardPreset, checks_are_deferred, parse_checked
from gj_warp.errors import ConfigError, GjWarpError
from gj_warp.evaluation import check_episodes, describe_configs, evaluate_suite, results_table
from gj_warp.policies import BASELINE_NAMES
from gj_warp.ppo.policy import policy_source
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
    num_humans: int | None = None
    """Humans per group, for every policy (default: each checkpoint's own; the baselines the first one's)."""
    reward_preset: RewardPreset | None = None
    """Reward preset of SPEC §5, for every policy (default: each checkpoint's own; the baselines the first
    one's, or EnvConfig's default preset when no checkpoint is given)."""
    episode_steps: int | None = None
    """Episode limit in steps, for every policy (default: each checkpoint's own; the baselines the first one's)."""
    record: str = ""
    """Write the tables into this section of RESULTS.md (e.g. eval-quick)."""

    def __post_init__(self) -> None:
        if checks_are_deferred():
            return
        if not self.policies:
            raise ConfigError(f"EvaluateArgs.policies is empty; give at least one checkpoint (a run directory or a "
                              f"checkpoint file such as RUN/best.pt) or baseline ({', '.join(BASELINE_NAMES)})")
        check_episodes(self.episodes, "EvaluateArgs.episodes")
        if self.num_envs < 0:
            raise ConfigError(f"EvaluateArgs.num_envs = {self.num_envs!r} is out of range; allowed: 0 (one episode "
                              "per env) or an int >= 1")

    def overrides(self) -> dict:
        """The EnvConfig fields the flags set for every policy."""
        fields = {"num_humans": self.num_humans, "reward_preset": self.reward_preset,
                  "episode_steps": self.episode_steps}
        return {name: value for name, value in fields.items() if value is not None}


def config_origin(args: EvaluateArgs, policies) -> str:
    """Where the env configs came from, in words, for the tables' headers."""
    checkpoints = [policy.name for policy in policies if policy.env_config is not None]
    if not checkpoints:
        origin = "EnvConfig's defaults"
    elif len(checkpoints) < len(policies):
        origin = f"each checkpoint on its own training config, the baselines on {checkpoints[0]}'s"
    else:
        origin = "each checkpoint on its own training config"
    overridden = ", ".join(f"{name}={value!r}" for name, value in args.overrides().items())
    return origin + (f", overridden by the flags: {overridden}" if overridden else "")


def main(args: EvaluateArgs | None = None) -> str:
    args = args or parse_checked(tyro.cli, EvaluateArgs)
    policies = [policy_source(spec) for spec in args.policies]  # every name checked before any evaluation
    reference = policy_source(args.vector_reference) if args.vector_reference else None
    suite = evaluate_suite(policies, None, args.episodes, args.device, args.seed, args.num_envs, reference,
                           args.overrides())
    command = command_prefix("evaluate") + " " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    origin = config_origin(args, policies)
    parts = []
    for label, results in suite.items():
        parts += [f"**{label}** ({results[0].episodes} per policy, seed {args.seed}, {args.device}; env config: "
                  f"{origin}; {describe_configs(results)}):", results_table(results)]
    parts.append(f"Command: `{command}`  \nCommit: {git_commit()}, {datetime.date.today().isoformat()}; definitions "
                 "of the metrics in gj_warp/evaluation.py.")
    markdown = "\n\n".join(parts)
    print(markdown)
    if args.record:
        update_section("RESULTS.md", args.record, markdown, title="Results")
    return markdown


def cli() -> None:
    """``gj-warp evaluate`` and ``python scripts/evaluate.py``: main() as a program (bad input: one line, exit 1)."""
    try:
        main()
    except GjWarpError as err:  # bad input: say what was expected, without a traceback
        sys.exit(f"error: {type(err).__name__}: {err}")


if __name__ == "__main__":
    cli()
