"""Train a state-representation autoencoder (SPEC §7) on frames streamed from the simulator.

    python scripts/train_sae.py --model saev                          # GPU: converges in minutes
    python scripts/train_sae.py --model convae --batch-size 64
    python scripts/train_sae.py --model saev --device cpu --max-minutes 14 --batch-size 16 \
        --checkpoint-path gj_warp/checkpoints/saev-small.pt --overwrite --record --results-section sae-saev-small

Writes the best checkpoint (atomically; a path that already holds one, like the shipped saev-small.pt above,
is refused before training unless --overwrite), a loss-curve PNG, a figure of inputs, reconstructions and
feature points, and with --record the run's section of RESULTS.md (never without it). The options and their defaults are
gj_warp.sae.train.SAETrainConfig (its module docstring says why the defaults are what they are).
"""

from __future__ import annotations

import json
import shlex
import sys

import tyro

from gj_warp.cli import command_prefix
from gj_warp.config import parse_checked
from gj_warp.errors import GjWarpError
from gj_warp.sae.run import run_training
from gj_warp.sae.train import SAETrainConfig


def main() -> None:
    cfg = parse_checked(tyro.cli, SAETrainConfig)
    command = command_prefix("train_sae") + " " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    summary = run_training(cfg, command=command.strip(), results_path="RESULTS.md")
    print(json.dumps(summary, indent=2, default=float))


def cli() -> None:
    """``gj-warp train-sae`` and ``python scripts/train_sae.py``: main() as a program (bad input: one line, exit 1)."""
    try:
        main()
    except GjWarpError as err:  # bad input: say what was expected, without a traceback
        sys.exit(f"error: {type(err).__name__}: {err}")


if __name__ == "__main__":
    cli()
