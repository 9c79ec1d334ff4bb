"""Save a PNG of a few envs, each first-person view beside its top-down view.

    python scripts/snapshot.py --demo --out docs/demo_snapshot.png
    python scripts/snapshot.py --seed 3 --num-envs 4 --steps 120 --policy sfm --out /tmp/snap.png
"""

import tyro

from gj_warp.topdown import SnapshotConfig, take_snapshot, write_png


def main(cfg: SnapshotConfig) -> None:
    write_png(cfg.out, take_snapshot(cfg))
    print(f"wrote {cfg.out}")


if __name__ == "__main__":
    main(tyro.cli(SnapshotConfig))
