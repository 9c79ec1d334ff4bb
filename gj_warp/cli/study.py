"""Run the study of issue 7: pretrain SAEV and ConvAE, train every configuration of SPEC §8 over seeds,
evaluate them and the baselines (logged to MCAP), and write the RESULTS.md sections with figures.

    python scripts/study.py --quick                                   # this CPU, ~30 min (labelled as such)
    python scripts/study.py --quick --tiny --out /tmp/s --results-path /tmp/s/RESULTS.md   # the test size
    python scripts/study.py --device cuda --max-minutes 9 --figures-dir docs/study    # one GPU; rerun to resume
    python scripts/study.py --quick --report-only                     # redraw the report from runs/study

Sizes: full (default), --quick, --quick --tiny; every budget is a flag (see --help; defaults are the
size's). A study resumes where it stopped: finished steps have a done.json marker under --out.
"""

from __future__ import annotations

import shlex
import sys

import tyro

from gj_warp.cli import command_prefix
from gj_warp.config import parse_checked
from gj_warp.errors import GjWarpError
from gj_warp.study import StudyConfig, run_study, study_size

SIZE_FLAGS = ("--quick", "--tiny")


def main(argv: list[str] | None = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    base = study_size(quick="--quick" in argv, tiny="--tiny" in argv)
    cfg = parse_checked(tyro.cli, StudyConfig, default=base, args=[a for a in argv if a not in SIZE_FLAGS], description=__doc__)
    run_study(cfg, command=command_prefix("study") + " " + " ".join(shlex.quote(a) for a in argv))


def cli() -> None:
    """``gj-warp study`` and ``python scripts/study.py``: main() as a program (bad input: one line, exit 1)."""
    try:
        main()
    except GjWarpError as err:  # bad input: say what was expected, without a traceback
        sys.exit(f"error: {type(err).__name__}: {err}")


if __name__ == "__main__":
    cli()
