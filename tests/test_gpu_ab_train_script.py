"""scripts/gpu_ab_train.sh: head, variant and base train side by side with their flags, and compare_runs.py names
where each pair parts; their metrics come back."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.skipif(shutil.which("bash") is None, reason="needs bash")

# Stands in for scripts/train.py: two metrics rows into --out, its second loss LOSS, and its argv beside them.
STAND_IN = """
import json, sys
from pathlib import Path
args = sys.argv[1:]
out = Path(args[args.index("--out") + 1])
out.mkdir(parents=True)
rows = [{"iteration": 1, "pg_loss": 0.5, "wall_s": 1.0}, {"iteration": 2, "pg_loss": LOSS, "wall_s": 2.0}]
(out / "metrics.jsonl").write_text("".join(json.dumps(r) + "\\n" for r in rows))
(out / "argv.json").write_text(json.dumps(args))
print("trained")
"""


def tree(path, loss):
    (path / "scripts").mkdir(parents=True)
    (path / "scripts" / "train.py").write_text(STAND_IN.replace("LOSS", loss))
    shutil.copy(ROOT / "scripts" / "compare_runs.py", path / "scripts" / "compare_runs.py")
    return path


def test_three_runs_train_side_by_side_and_the_parting_iteration_is_named(tmp_path):
    """head as the preset has it, variant with the extra flags, base in the earlier tree (which trains differently
    here): base and head part at iteration 2, head and variant agree, and all three metrics files come back."""
    repo, base, out, ab = tree(tmp_path / "repo", "0.25"), tree(tmp_path / "base", "-0.25"), tmp_path / "out", tmp_path / "ab"
    env = {**os.environ, "OUT": str(out), "GJ_WARP_AB_DIR": str(ab), "GJ_WARP_BASE": str(base),
           "PATH": f"{Path(sys.executable).parent}:{os.environ['PATH']}"}
    done = subprocess.run(["bash", str(ROOT / "scripts" / "gpu_ab_train.sh"), "quick", "3", "--net.encoder-fused-epilogue"],
                          cwd=repo, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert "base and head: the same for the first 1 iteration, then iteration 2 differs in 1 metric:" in lines
    assert "  pg_loss: -0.25 against 0.25" in lines
    assert "head and variant: the same metrics, timing aside, for all 2 iterations both have (2 and 2 in all)" in lines
    assert sorted(p.name for p in (out / "ab").iterdir()) == ["base.jsonl", "head.jsonl", "variant.jsonl"]
    (runs,) = ab.iterdir()
    common = ["quick", "--device", "cuda", "--seed", "3", "--no-progress", "--final-eval-episodes", "0"]
    assert json.loads((runs / "head" / "argv.json").read_text()) == [*common, "--out", str(runs / "head")]
    assert json.loads((runs / "variant" / "argv.json").read_text()) == [
        *common, "--net.encoder-fused-epilogue", "--out", str(runs / "variant")]
    assert json.loads((runs / "base" / "argv.json").read_text()) == [*common, "--out", str(runs / "base")]
