"""``python scripts/bench.py ARGS`` in a checkout: the ``gj-warp bench`` command, whose code and options are
gj_warp/cli/bench.py (this shim keeps the commands quoted in RESULTS.md, BENCHMARKS.md and the job files working)."""

from gj_warp.cli.bench import cli

if __name__ == "__main__":
    cli()
