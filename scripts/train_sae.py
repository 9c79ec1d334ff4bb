"""``python scripts/train_sae.py ARGS`` in a checkout: the ``gj-warp train-sae`` command, whose code and options are
gj_warp/cli/train_sae.py (this shim keeps the commands quoted in RESULTS.md, BENCHMARKS.md and the job files working)."""

from gj_warp.cli.train_sae import cli

if __name__ == "__main__":
    cli()
