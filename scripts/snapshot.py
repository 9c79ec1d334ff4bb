"""``python scripts/snapshot.py ARGS`` in a checkout: the ``gj-warp snapshot`` command, whose code and options are
gj_warp/cli/snapshot.py (this shim keeps the commands quoted in RESULTS.md, BENCHMARKS.md and the job files working)."""

from gj_warp.cli.snapshot import cli

if __name__ == "__main__":
    cli()
