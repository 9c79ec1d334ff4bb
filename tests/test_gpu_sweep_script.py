"""tools/gpu_host/gpu_sweep.sh: the sweep's flags reach sweep.py, and its results and metrics, not its checkpoints, come back."""

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parent.parent / "tools" / "gpu_host" / "gpu_sweep.sh"
pytestmark = pytest.mark.skipif(shutil.which("bash") is None, reason="needs bash")

# Stands in for tools/research/sweep.py: one evaluated run, its checkpoint and metrics, the way the real sweep lays them out.
STAND_IN = """
import json, sys
from pathlib import Path
args = sys.argv[1:]
out, runs = Path(args[args.index("--out") + 1]), Path(args[args.index("--runs") + 1])
(runs / "a-s0").mkdir(parents=True, exist_ok=True)
(runs / "a-s0" / "checkpoint.pt").write_bytes(b"weights")
(runs / "a-s0" / "metrics.jsonl").write_text('{"wall_s": 1.0}\\n')
(out / "metrics").mkdir(parents=True, exist_ok=True)
(out / "metrics" / "a-s0.jsonl").write_text('{"wall_s": 1.0}\\n')
(out / "results.jsonl").write_text(json.dumps({"name": "a-s0", "argv": args}) + "\\n")
print("a-s0: 1 s")
"""


def test_flags_reach_the_sweep_and_only_results_and_metrics_come_back(tmp_path):
    """JOBS, the budget and extra flags reach sweep.py; $OUT gets results.jsonl and metrics, no checkpoint."""
    repo, out, sw = tmp_path / "repo", tmp_path / "out", tmp_path / "sw"
    (repo / "tools" / "research").mkdir(parents=True)
    (repo / "tools" / "research" / "sweep.py").write_text(STAND_IN)
    env = {**os.environ, "OUT": str(out), "GJ_WARP_SWEEP_DIR": str(sw)}
    done = subprocess.run(["bash", str(SCRIPT), "jobs.txt", "480", "--resume-runs", "--parallel", "3"], cwd=repo,
                          env=env, capture_output=True, text=True, check=True)
    assert "a-s0: 1 s" in done.stdout and f"{sw}/runs/a-s0/metrics.jsonl: 1 iterations" in done.stdout
    row = json.loads((out / "sweep" / "out" / "results.jsonl").read_text())
    assert row["argv"] == ["jobs.txt", "--out", f"{sw}/out", "--runs", f"{sw}/runs", "--budget-s", "480",
                           "--resume-runs", "--parallel", "3"]
    came_back = sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file())
    assert came_back == ["sweep/metrics/a-s0.jsonl", "sweep/out/results.jsonl"]  # two folders deep at most
    assert (sw / "runs" / "a-s0" / "checkpoint.pt").exists()  # stays on the machine for the next --resume-runs
