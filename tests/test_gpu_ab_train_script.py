"""tools/gpu_host/gpu_ab_train.sh: head, variant and base train side by side with their flags, and compare_runs.py names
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
needs_xz = pytest.mark.skipif(shutil.which("xz") is None, reason="needs xz (the staged parts are xz-compressed)")

# Stands in for scripts/train.py: two metrics rows into --out, its second loss LOSS (or, where a module `release` is on
# its path, as another Warp release would be, that module's value), and its argv beside them.
STAND_IN = """
import json, sys
from pathlib import Path
try:
    from release import value as loss
    print("Warp 0.0.1 initialized:")
except ImportError:
    loss = LOSS
args = sys.argv[1:]
out = Path(args[args.index("--out") + 1])
out.mkdir(parents=True)
rows = [{"iteration": 1, "pg_loss": 0.5, "wall_s": 1.0}, {"iteration": 2, "pg_loss": loss, "wall_s": 2.0}]
(out / "metrics.jsonl").write_text("".join(json.dumps(r) + "\\n" for r in rows))
(out / "argv.json").write_text(json.dumps(args))
print("trained")
"""


def tree(path, loss):
    (path / "scripts").mkdir(parents=True)
    (path / "scripts" / "train.py").write_text(STAND_IN.replace("LOSS", loss))
    (path / "tools" / "research").mkdir(parents=True)
    shutil.copy(ROOT / "tools" / "research" / "compare_runs.py", path / "tools" / "research" / "compare_runs.py")
    return path


def test_three_runs_train_side_by_side_and_the_parting_iteration_is_named(tmp_path):
    """head as the preset has it, variant with the extra flags, base in the earlier tree (which trains differently
    here): base and head part at iteration 2, head and variant agree, and all three metrics files come back."""
    repo, base, out, ab = tree(tmp_path / "repo", "0.25"), tree(tmp_path / "base", "-0.25"), tmp_path / "out", tmp_path / "ab"
    env = {**os.environ, "OUT": str(out), "GJ_WARP_AB_DIR": str(ab), "GJ_WARP_BASE": str(base),
           "PATH": f"{Path(sys.executable).parent}:{os.environ['PATH']}"}
    done = subprocess.run(["bash", str(ROOT / "tools" / "gpu_host" / "gpu_ab_train.sh"), "quick", "3", "--net.encoder-fused-epilogue"],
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


def test_the_base_may_be_this_tree_under_another_release(tmp_path):
    """GJ_WARP_BASE=. with GJ_WARP_BASE_PATH trains this tree as base with that path first on its PYTHONPATH (there a
    second Warp release): base parts from head where the release changes the numbers, and its log names the release."""
    repo, out, ab, release = tree(tmp_path / "repo", "0.25"), tmp_path / "out", tmp_path / "ab", tmp_path / "release"
    release.mkdir()
    (release / "release.py").write_text("value = 0.125\n")
    env = {**os.environ, "OUT": str(out), "GJ_WARP_AB_DIR": str(ab), "GJ_WARP_BASE": ".", "GJ_WARP_BASE_PATH": str(release),
           "PATH": f"{Path(sys.executable).parent}:{os.environ['PATH']}"}
    done = subprocess.run(["bash", str(ROOT / "tools" / "gpu_host" / "gpu_ab_train.sh"), "quick", "0"], cwd=repo, env=env,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert "base and head: the same for the first 1 iteration, then iteration 2 differs in 1 metric:" in lines
    assert "  pg_loss: 0.125 against 0.25" in lines
    assert "  base: Warp 0.0.1 initialized:" in lines and not any(line.startswith("  head: Warp") for line in lines)
    assert sorted(p.name for p in (out / "ab").iterdir()) == ["base.jsonl", "head.jsonl"]


@needs_xz
def test_a_second_release_is_split_for_the_host_and_staged_there(tmp_path):
    """tools/gpu_host/prepare_second_warp.sh splits a release's parts from prepare-warp.sh's cache into .devcarry/w2a (the
    first part, the Python files) and w2b (the rest); each folder's stage script, run in turn, installs that warp into
    $GJW2/site and says so; a release that is not in the cache is refused by name."""
    cache, repo, dest = tmp_path / "cache" / "warp-9.9.9", tmp_path / "repo", tmp_path / "gjw2"
    package = tmp_path / "package" / "warp"
    (package / "bin").mkdir(parents=True)
    (package / "__init__.py").write_text("__version__ = '9.9.9'\ndef init():\n    pass\n")
    cache.mkdir(parents=True)
    subprocess.run(["tar", "-cJf", str(cache / "warp_py.tar.xz"), "-C", str(package.parent), "warp"], check=True)
    library = tmp_path / "warp.so.xz"
    subprocess.run(f"head -c 3000 /dev/urandom | xz -c > {library}", shell=True, check=True)
    subprocess.run(["split", "-b", "1000", str(library), str(cache / "warpso.part.")], check=True)
    (cache / "done").touch()
    repo.mkdir()
    env = {**os.environ, "GJ_DEVICE_CACHE": str(cache.parent), "GJW2": str(dest),
           "PATH": f"{Path(sys.executable).parent}:{os.environ['PATH']}"}
    script = str(ROOT / "tools" / "gpu_host" / "prepare_second_warp.sh")
    refused = subprocess.run(["bash", script, "1.0.0"], cwd=repo, env=env, capture_output=True, text=True)
    assert refused.returncode == 2
    assert f"no staged parts of warp 1.0.0 in {cache.parent / 'warp-1.0.0'}" in refused.stderr
    done = subprocess.run(["bash", script, "9.9.9"], cwd=repo, env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    parts = sorted(p.name for p in cache.glob("warpso.part.*"))
    first, second = repo / ".devcarry" / "w2a", repo / ".devcarry" / "w2b"
    assert sorted(p.name for p in first.iterdir()) == sorted([parts[0], "warp_py.tar.xz", "nparts", "stage_second_warp.sh"])
    assert sorted(p.name for p in second.iterdir()) == sorted([*parts[1:], "stage_second_warp.sh"])
    halfway = subprocess.run(["bash", str(first / "stage_second_warp.sh")], env=env, capture_output=True, text=True)
    assert halfway.stdout.strip() == f"have 1 of {len(parts)} parts of the second warp: make the next run now"
    staged = subprocess.run(["bash", str(second / "stage_second_warp.sh")], env=env, capture_output=True, text=True)
    assert staged.returncode == 0, staged.stderr
    assert staged.stdout.strip() == f"SECOND WARP READY 9.9.9 {dest / 'site'}"
    assert (dest / "site" / "warp" / "bin" / "warp.so").stat().st_size == 3000
