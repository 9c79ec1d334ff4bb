"""tools/gpu_host/bench_gpu_camera.sh: each step's benchmark command, the naive reference around the render rows, and
BENCHMARKS.md copied into $OUT after the steps."""

import os
import shutil
import subprocess
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parent.parent / "tools" / "gpu_host" / "bench_gpu_camera.sh"
pytestmark = pytest.mark.skipif(shutil.which("bash") is None or shutil.which("timeout") is None,
                                reason="needs bash and coreutils")

# Stands in for scripts/bench.py --record: each call adds its arguments to BENCHMARKS.md.
BENCH = "import sys\nopen('BENCHMARKS.md', 'a').write(' '.join(sys.argv[1:]) + '\\n')\n"
NAIVE = "import sys\nopen('BENCHMARKS.md', 'a').write('naive ' + ' '.join(sys.argv[1:]) + '\\n')\n"


def test_steps_run_their_benchmarks_and_benchmarks_md_comes_back(tmp_path):
    """camera: naive, render rows, fast-math rows, naive; sae, train (own section), rollout, precision, profile, update,
    epilogue: their flags; bad step; docs/benchmarks comes back beside BENCHMARKS.md."""
    repo, out = tmp_path / "repo", tmp_path / "out"
    (repo / "scripts").mkdir(parents=True)
    (repo / "scripts" / "bench.py").write_text(BENCH)
    (repo / "naive.py").write_text(NAIVE)
    (repo / "BENCHMARKS.md").write_text("")
    (repo / "docs" / "benchmarks").mkdir(parents=True)  # where a generated front page's sections live
    (repo / "docs" / "benchmarks" / "training.md").write_text("a topic file")
    done = subprocess.run(["bash", str(SCRIPT), "naive.py", "camera", "sae", "train", "nope", "rollout",
                           "precision", "profile", "update", "epilogue"], cwd=repo,
                          env={**os.environ, "OUT": str(out)}, capture_output=True, text=True, check=True)
    assert "unknown step nope (camera sae train rollout precision profile update epilogue ab)" in done.stdout
    assert (out / "benchmarks" / "training.md").read_text() == "a topic file"
    assert (out / "BENCHMARKS.md").read_text().splitlines() == [
        "naive 16384",
        "camera --device cuda --layouts pixel column strip --record",
        "camera --device cuda --layouts pixel column strip --fast-math --step-num-envs "
        "--record-as camera-cuda-fast-math",
        "naive 16384",
        "sae --device cuda --explore --cudnn-benchmark --compile --record",
        "train --device cuda --presets camera_speed-saev-ff camera_speed-saev-ff@4096 --encoder-forms eager compiled "
        "--encoder-layouts direct space_to_depth --updates eager graph --record-as train-cuda-camera",
        "train --device cuda --presets camera_speed-saev-ff camera_speed-saev-ff@4096 --encoder-forms eager compiled "
        "--encoder-layouts direct space_to_depth --updates graph --rollouts eager graph --record-as train-cuda-rollout",
        "train --device cuda --presets camera_speed-saev-ff camera_speed-saev-ff@4096 --encoder-forms compiled "
        "--encoder-layouts space_to_depth --network-precisions fp32 bf16 --camera-layouts pixel column --updates graph "
        "--rollouts graph --record-as train-cuda-precision",
        "sae --device cuda --batch-sizes 4096 --train-batch 0 --explore --cudnn-benchmark --compile "
        "--record-as sae-cuda-precision",
        "train --device cuda --presets camera_speed-saev-ff camera_speed-saev-ff@4096 --encoder-forms compiled "
        f"--encoder-layouts space_to_depth --updates graph --profile {out}/profile",
        "update --device cuda --presets camera_speed-saev-ff@4096 --num-minibatches 32 --record-as update-cuda",
        "train --device cuda --presets camera_speed-saev-ff --encoder-forms eager eager-fused --updates graph "
        "--rollouts graph --record-as train-cuda-epilogue",
        "train --device cuda --presets camera_speed-saev-ff@4096 --encoder-forms eager eager-fused --updates graph "
        "--rollouts graph --record-as train-cuda-epilogue-4096",
        "sae --device cuda --models saev --batch-sizes 256 4096 --train-batch 0 --explore --record-as sae-cuda-epilogue",
        "train --device cuda --presets camera_speed-saev-ff --encoder-forms eager-fused --updates graph --rollouts graph "
        f"--profile {out}/profile",
    ]


def test_ab_step_alternates_the_earlier_tree_and_this_one(tmp_path):
    """ab: the same pixel and column rows, default and fast math, from GJ_WARP_BASE (its commit, its own code first on
    the path) and from this tree, alternately, twice; without GJ_WARP_BASE it stops and says why."""
    repo, base, out = tmp_path / "repo", tmp_path / "base", tmp_path / "out"
    log = tmp_path / "calls"
    bench = ("import os, sys\nopen(%r, 'a').write(os.getcwd() + ' ' + os.environ.get('GJ_WARP_COMMIT', '-') + ' '"
             " + os.environ['PYTHONPATH'].split(':')[0] + ' ' + ' '.join(sys.argv[1:]) + '\\n')\n" % str(log))
    for tree in (repo, base):
        (tree / "scripts").mkdir(parents=True)
        (tree / "scripts" / "bench.py").write_text(bench)
    (repo / "BENCHMARKS.md").write_text("")
    env = {**os.environ, "OUT": str(out), "GJ_WARP_COMMIT": "new", "PYTHONPATH": "/site"}
    subprocess.run(["bash", str(SCRIPT), "naive.py", "ab"], cwd=repo, check=True, capture_output=True, text=True,
                   env={**env, "GJ_WARP_BASE": str(base), "GJ_WARP_BASE_COMMIT": "old"})
    rows = "camera --device cuda --num-envs 16384 --traversals analytic --layouts pixel column --step-num-envs"
    expected = []
    for _ in range(2):
        for math in ("", " --fast-math"):
            expected += [f"{base} old {base} {rows}{math}", f"{repo} new /site {rows}{math}"]
    assert log.read_text().splitlines() == expected
    missing = subprocess.run(["bash", str(SCRIPT), "naive.py", "ab"], cwd=repo, capture_output=True, text=True, env=env)
    assert "GJ_WARP_BASE names the earlier tree" in missing.stderr
