"""``python scripts/replay.py ARGS`` in a checkout: the ``gj-warp replay`` command, whose code and options are
gj_warp/cli/replay.py (this shim keeps the commands quoted in RESULTS.md, BENCHMARKS.md and the job files working)."""

from gj_warp.cli.replay import cli

if __name__ == "__main__":
    cli()
