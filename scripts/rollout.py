"""``python scripts/rollout.py ARGS`` in a checkout: the ``gj-warp rollout`` command, whose code and options are
gj_warp/cli/rollout.py (this shim keeps the commands quoted in RESULTS.md, BENCHMARKS.md and the job files working)."""

from gj_warp.cli.rollout import cli

if __name__ == "__main__":
    cli()
