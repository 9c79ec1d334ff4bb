"""Save a PNG of a few envs, each first-person view beside its top-down view (a file already at --out is kept,
exit 1, unless --overwrite).

    python scripts/snapshot.py --demo --out docs/demo_snapshot.png --overwrite
    python scripts/snapshot.py --seed 3 --num-envs 4 --steps 120 --policy sfm --out /tmp/snap.png
"""

import sys

import tyro

from gj_warp.atomic import refuse_to_replace, writable_out
from gj_warp.config import parse_checked
from gj_warp.errors import GjWarpError
from gj_warp.topdown import SnapshotConfig, take_snapshot, write_png


def main(cfg: SnapshotConfig) -> None:
    refuse_to_replace([cfg.out], cfg.overwrite)
    snapshot = take_snapshot(cfg)
    with writable_out(cfg.out, "a PNG path"):
        write_png(cfg.out, snapshot)
    print(f"wrote {cfg.out}")


def cli() -> None:
    """``gj-warp snapshot`` and ``python scripts/snapshot.py``: main() as a program (bad input: one line, exit 1)."""
    try:
        main(parse_checked(tyro.cli, SnapshotConfig))  # a bad value: its one-line ConfigError, no tyro box
    except GjWarpError as err:  # bad input: say what was expected, without a traceback
        sys.exit(f"error: {type(err).__name__}: {err}")


if __name__ == "__main__":
    cli()
