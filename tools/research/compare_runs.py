"""Do two training runs train the same? The first iteration where their metrics differ, timing aside.

    python tools/research/compare_runs.py runs/a runs/b            # run folders, or their metrics.jsonl files
    python tools/research/compare_runs.py FILES_AT/sweep/metrics/x-s0.jsonl FILES_AT/sweep/metrics/y-s0.jsonl

Prints how many iterations agree and, where they part, the metrics of that iteration that differ (at most --show of
them). Exit status 0 where the runs agree on every iteration both have, 1 where they differ. Runs of one config and
seed that should be the same bit for bit (a fused kernel against ATen's, one card against another) part here first.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import tyro

from gj_warp.errors import ConfigError, GjWarpError
from gj_warp.ppo.run_log import first_difference, read_metrics


@dataclass(frozen=True)
class CompareArgs:
    runs: tyro.conf.Positional[tuple[str, str]]
    """Two run folders or metrics.jsonl files."""
    show: int = 8
    """At most this many differing metrics of the first differing iteration are printed."""


def main() -> int:
    args = tyro.cli(CompareArgs)
    rows = []
    for path in args.runs:
        found = read_metrics(path)
        if not found:
            raise ConfigError(f"no metrics at {path}: expected a run folder holding metrics.jsonl, or such a file")
        rows.append(found)
    a, b = rows
    both = min(len(a), len(b))
    names = " and ".join(Path(p).name for p in args.runs)
    parted = first_difference(a, b)
    if parted is None:
        print(f"{names}: the same metrics, timing aside, for all {both} iterations both have "
              f"({len(a)} and {len(b)} in all)")
        return 0
    index, differing = parted
    print(f"{names}: the same for the first {index} iteration{'' if index == 1 else 's'}, then iteration "
          f"{a[index].get('iteration', index)} differs in {len(differing)} metric{'' if len(differing) == 1 else 's'}:")
    for key, (left, right) in list(differing.items())[:args.show]:
        print(f"  {key}: {left!r} against {right!r}")
    return 1


if __name__ == "__main__":
    try:
        sys.exit(main())
    except GjWarpError as err:  # bad input: say what was expected, without a traceback
        sys.exit(f"error: {type(err).__name__}: {err}")
