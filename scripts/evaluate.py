"""``python scripts/evaluate.py ARGS`` in a checkout: the ``gj-warp evaluate`` command, whose code and options are
gj_warp/cli/evaluate.py (this shim keeps the commands quoted in RESULTS.md, BENCHMARKS.md and the job files working)."""

from gj_warp.cli.evaluate import cli

if __name__ == "__main__":
    cli()
