"""tools/gpu_host/gpu_study.sh: what it packs for a fresh GPU machine and what its restore removes so the study goes on."""

import os
import shutil
import subprocess
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parent.parent / "tools" / "gpu_host" / "gpu_study.sh"
pytestmark = pytest.mark.skipif(shutil.which("bash") is None or shutil.which("split") is None,
                                reason="needs bash and coreutils")


def _touch(root: Path, *paths: str) -> None:
    for path in paths:
        (root / path).parent.mkdir(parents=True, exist_ok=True)
        (root / path).write_text(path)


def _run(cwd: Path, out: Path, *args: str) -> str:
    env = {**os.environ, "OUT": str(out)}
    done = subprocess.run(["bash", str(SCRIPT), *args], cwd=cwd, env=env, capture_output=True, text=True, check=True)
    return done.stdout


def test_pack_then_restore_keeps_markers_and_retrains_only_what_lost_its_checkpoint(tmp_path):
    """Packed: markers, logs, SAEV's checkpoint; no other .pt. Restored: unevaluated runs and ConvAE redo."""
    lost, fresh, parts = tmp_path / "lost", tmp_path / "fresh", tmp_path / "parts"
    for folder in (lost / "scripts", fresh, parts):
        folder.mkdir(parents=True)
    (lost / "scripts" / "study.py").write_text("print('study ran')\n")  # stands in for the study itself
    s = "runs/study"
    _touch(lost, "RESULTS.md", "docs/study/trajectories.png",
           f"{s}/sae/saev/done.json", f"{s}/sae/saev/saev.pt", f"{s}/sae/convae/done.json", f"{s}/sae/convae/convae.pt",
           f"{s}/train/main/vector-ff/seed0/done.json", f"{s}/train/main/vector-ff/seed0/checkpoint.pt",
           f"{s}/train/main/vector-ff/seed0/metrics.csv", f"{s}/eval/main/vector-ff/seed0/done.json",
           f"{s}/eval/main/vector-ff/seed0/random_episodes.mcap",
           f"{s}/train/main/vector-ff/seed1/done.json", f"{s}/train/main/vector-ff/seed1/checkpoint.pt",
           f"{s}/train/main/vector-ff/seed2/checkpoint.pt", f"{s}/train/main/vector-ff/seed2/metrics.csv")
    printed = _run(lost, parts, "run", "1")
    assert "study ran" in printed and sorted(p.name for p in parts.iterdir()) == ["state.tgz.part.aa"]

    printed = _run(fresh, parts, "restore", str(parts))
    kept = sorted(str(p.relative_to(fresh)) for p in fresh.rglob("*") if p.is_file())
    assert kept == ["RESULTS.md", "docs/study/trajectories.png", f"{s}/eval/main/vector-ff/seed0/done.json",
                    f"{s}/eval/main/vector-ff/seed0/random_episodes.mcap", f"{s}/sae/saev/done.json",
                    f"{s}/sae/saev/saev.pt", f"{s}/study-1.log", f"{s}/train/main/vector-ff/seed0/done.json",
                    f"{s}/train/main/vector-ff/seed0/metrics.csv"]
    assert "restart runs/study/train/main/vector-ff/seed2 (stopped mid-run)" in printed
    assert "retrain runs/study/train/main/vector-ff/seed1 (no checkpoint, not evaluated)" in printed
    assert "sae/convae: its checkpoint stayed on the lost machine; pretrain it again" in printed
