"""Save a PNG of a few envs, each first-person view beside its top-down view.

    python scripts/snapshot.py --demo --out docs/demo_snapshot.png
    python scripts/snapshot.py --seed 3 --num-envs 4 --steps 120 --policy sfm --out /tmp/snap.png
"""

import sys

import tyro

from gj_warp.errors import GjWarpError
from gj_warp.topdown import SnapshotConfig, take_snapshot, write_png


def main(cfg: SnapshotConfig) -> None:
    write_png(cfg.out, take_snapshot(cfg))
    print(f"wrote {cfg.out}")


if __name__ == "__main__":
    try:
        main(tyro.cli(SnapshotConfig))
    except GjWarpError as err:  # bad input: say what was expected, without a traceback
        sys.exit(f"error: {type(err).__name__}: {err}")
