"""``python scripts/study.py ARGS`` in a checkout: the ``gj-warp study`` command, whose code and options are
gj_warp/cli/study.py (this shim keeps the commands quoted in RESULTS.md, BENCHMARKS.md and the job files working)."""

from gj_warp.cli.study import cli

if __name__ == "__main__":
    cli()
