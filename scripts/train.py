"""``python scripts/train.py ARGS`` in a checkout: the ``gj-warp train`` command, whose code and options are
gj_warp/cli/train.py (this shim keeps the commands quoted in RESULTS.md, BENCHMARKS.md and the job files working)."""

from gj_warp.cli.train import cli

if __name__ == "__main__":
    cli()
