"""Seed tables from tools/research/sweep.py's results (each seed, mean ± std, the worst seed, straight and sfm).

    python tools/research/seed_table.py runs/sweep/results.jsonl vector-ff vector-lstm --record seeds-gpu --note "one H100"
"""

from __future__ import annotations

import datetime
import shlex
import sys
from dataclasses import dataclass

import tyro

from gj_warp.errors import ConfigError, GjWarpError
from gj_warp.results import git_commit, update_section
from gj_warp.seed_table import ablation_table, command_without_seed, read_rows, seed_table


@dataclass(frozen=True)
class SeedTableArgs:
    results: tyro.conf.Positional[tuple[str, ...]]
    """results.jsonl files, then the configurations (run names without -s<seed>) to tabulate."""
    record: str = ""
    """Write the tables into this section of RESULTS.md."""
    note: str = ""
    """Where and how the runs were made (device, commit), printed above the tables."""
    ablation: bool = False
    """Instead of seed tables, one row per run of the files (every configuration tried), in order."""


def main() -> None:
    args = tyro.cli(SeedTableArgs)
    files = [a for a in args.results if a.endswith(".jsonl")]
    configs = [a for a in args.results if not a.endswith(".jsonl")]
    if not files or not (configs or args.ablation):
        raise ConfigError("give results.jsonl files and then at least one configuration name (or --ablation)")
    rows = read_rows(files)
    parts = [args.note] if args.note else []
    if args.ablation:
        parts.append(ablation_table(rows))
    for config in configs:
        commands = sorted({command_without_seed(r["cmd"]) for r in rows if r["name"].startswith(config + "-s")})
        parts += [f"**{config}** (final checkpoints, 1000 random episodes of each run's own config, seed 12345; "
                  f"`{'`, `'.join(commands)} --seed S`):", seed_table(rows, config)]
    command = "python tools/research/seed_table.py " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    parts.append(f"Command: `{command}`  \nTabulated at {git_commit()}, {datetime.date.today().isoformat()}.")
    markdown = "\n\n".join(parts)
    print(markdown)
    if args.record:
        update_section("RESULTS.md", args.record, markdown, title="Results")


if __name__ == "__main__":
    try:
        main()
    except (GjWarpError, ValueError) as err:  # bad input: say what was expected, without a traceback
        sys.exit(f"error: {type(err).__name__}: {err}")
