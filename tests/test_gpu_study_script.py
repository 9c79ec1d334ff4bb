"""tools/gpu_host/gpu_study.sh: a call packs what the repository keeps of the live state, unpack lays it into docs/study."""

import os
import shutil
import subprocess
import tarfile
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parent.parent / "tools" / "gpu_host" / "gpu_study.sh"
pytestmark = pytest.mark.skipif(shutil.which("bash") is None or shutil.which("tar") is None,
                                reason="needs bash and tar")


def _touch(root: Path, *paths: str) -> None:
    for path in paths:
        (root / path).parent.mkdir(parents=True, exist_ok=True)
        (root / path).write_text(path)


def _run(cwd: Path, out: Path, *args: str) -> str:
    env = {**os.environ, "OUT": str(out)}
    done = subprocess.run(["bash", str(SCRIPT), *args], cwd=cwd, env=env, capture_output=True, text=True, check=True)
    return done.stdout


def _files(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_file())


def test_a_call_seeds_the_live_state_from_the_committed_one_and_packs_it_without_checkpoints(tmp_path):
    """The first call copies docs/study/state to runs/study-live; the pack holds markers, metrics, demo logs and the
    study's SAEV, no other .pt and no random-episode log; a later call keeps the live state (its checkpoints)."""
    host, out = tmp_path / "host", tmp_path / "out"
    (host / "scripts").mkdir(parents=True)
    out.mkdir()
    # stands in for the study: writes a checkpoint and a marker into the folder it is given
    (host / "scripts" / "study.py").write_text(
        "import sys, pathlib\nout = pathlib.Path(sys.argv[sys.argv.index('--out') + 1])\n"
        "(out / 'train/main/vector-ff/seed1').mkdir(parents=True, exist_ok=True)\n"
        "(out / 'train/main/vector-ff/seed1/checkpoint.pt').write_text('weights')\n"
        "(out / 'train/main/vector-ff/seed1/metrics.jsonl').write_text('{}')\n"
        "pathlib.Path('docs/study.md').write_text('report')\nprint('study ran')\n")
    s = "docs/study/state"
    _touch(host, "docs/study/curves-main.png", f"{s}/sae/saev/done.json", f"{s}/sae/saev/saev.pt",
           f"{s}/sae/convae/done.json", f"{s}/train/main/vector-ff/seed0/done.json",
           f"{s}/eval/main/vector-ff/seed0/done.json", f"{s}/eval/main/vector-ff/seed0/demo_starts.mcap",
           f"{s}/eval/main/vector-ff/seed0/random_episodes.mcap")
    assert "study ran" in _run(host, out, "run", "1")
    assert (host / "runs/study-live/train/main/vector-ff/seed1/checkpoint.pt").is_file()
    with tarfile.open(out / "state.tgz") as tar:
        packed = sorted(m.name.removeprefix("./") for m in tar.getmembers() if m.isfile())
    assert packed == ["eval/main/vector-ff/seed0/demo_starts.mcap", "eval/main/vector-ff/seed0/done.json",
                      "sae/convae/done.json", "sae/saev/done.json", "sae/saev/saev.pt",
                      "train/main/vector-ff/seed0/done.json", "train/main/vector-ff/seed1/metrics.jsonl"]
    with tarfile.open(out / "report.tgz") as tar:
        assert sorted(m.name for m in tar.getmembers() if m.isfile()) == ["docs/study.md", "docs/study/curves-main.png"]
    _touch(host, "RESULTS.md", "docs/results/study.md")  # sections written through the front page come back too
    _run(host, out, "run", "1")
    with tarfile.open(out / "report.tgz") as tar:
        assert {"RESULTS.md", "docs/results/study.md"} <= {m.name for m in tar.getmembers() if m.isfile()}

    (host / f"{s}/sae/saev/done.json").unlink()  # a later call of the same lease works on the live copy, not on this
    _run(host, out, "run", "1")
    assert (host / "runs/study-live/sae/saev/done.json").is_file()

    checkout = tmp_path / "checkout"
    _touch(checkout, f"{s}/stale/done.json")
    printed = _run(checkout, out, "unpack", str(out))
    assert "unpacked: 4 done steps in docs/study/state" in printed
    assert _files(checkout / s) == packed and (checkout / "docs/study.md").read_text() == "report"


def test_unpack_changes_nothing_when_a_pack_is_damaged(tmp_path):
    """A truncated state.tgz is refused before the committed state is touched."""
    (tmp_path / "out").mkdir()
    (tmp_path / "out/state.tgz").write_bytes(b"\x1f\x8b\x08\x00broken")
    (tmp_path / "out/report.tgz").write_bytes(b"")
    _touch(tmp_path, "docs/study/state/sae/saev/done.json")
    done = subprocess.run(["bash", str(SCRIPT), "unpack", str(tmp_path / "out")], cwd=tmp_path, capture_output=True,
                          text=True)
    assert done.returncode != 0 and (tmp_path / "docs/study/state/sae/saev/done.json").is_file()
