"""scripts/bench_gpu_camera.sh: each step's benchmark command, the naive reference around the render rows, and
BENCHMARKS.md copied into $OUT after the steps."""

import os
import shutil
import subprocess
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parent.parent / "scripts" / "bench_gpu_camera.sh"
pytestmark = pytest.mark.skipif(shutil.which("bash") is None or shutil.which("timeout") is None,
                                reason="needs bash and coreutils")

# Stands in for scripts/bench.py --record: each call adds its arguments to BENCHMARKS.md.
BENCH = "import sys\nopen('BENCHMARKS.md', 'a').write(' '.join(sys.argv[1:]) + '\\n')\n"
NAIVE = "import sys\nopen('BENCHMARKS.md', 'a').write('naive ' + ' '.join(sys.argv[1:]) + '\\n')\n"


def test_steps_run_their_benchmarks_and_benchmarks_md_comes_back(tmp_path):
    """camera: naive, render rows, fast-math rows, naive; sae, train (own section), profile: their flags; bad step."""
    repo, out = tmp_path / "repo", tmp_path / "out"
    (repo / "scripts").mkdir(parents=True)
    (repo / "scripts" / "bench.py").write_text(BENCH)
    (repo / "naive.py").write_text(NAIVE)
    (repo / "BENCHMARKS.md").write_text("")
    done = subprocess.run(["bash", str(SCRIPT), "naive.py", "camera", "sae", "train", "nope", "profile"], cwd=repo,
                          env={**os.environ, "OUT": str(out)}, capture_output=True, text=True, check=True)
    assert "unknown step nope (camera sae train profile)" in done.stdout
    assert (out / "BENCHMARKS.md").read_text().splitlines() == [
        "naive 16384",
        "camera --device cuda --layouts pixel column strip --record",
        "camera --device cuda --layouts pixel column strip --fast-math --step-num-envs "
        "--record-as camera-cuda-fast-math",
        "naive 16384",
        "sae --device cuda --explore --cudnn-benchmark --compile --record",
        "train --device cuda --presets camera_speed-saev-ff camera_speed-saev-ff@4096 --encoder-forms eager compiled "
        "--encoder-layouts direct space_to_depth --updates eager graph --record-as train-cuda-camera",
        "train --device cuda --presets camera_speed-saev-ff camera_speed-saev-ff@4096 --encoder-forms compiled "
        f"--encoder-layouts space_to_depth --updates graph --profile {out}/profile",
    ]
