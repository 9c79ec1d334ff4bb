"""tools/research/compare_runs.py and run_log.first_difference on hand-written metrics rows: where two runs part."""

import json
import subprocess
import sys
from pathlib import Path

from gj_warp.ppo.run_log import TIMING_METRICS, first_difference, read_metrics

SCRIPT = Path(__file__).resolve().parent.parent / "tools" / "research" / "compare_runs.py"


def rows(losses, wall=1.0):
    return [{"iteration": i + 1, "global_step": 64 * (i + 1), "pg_loss": loss, "episodes": 2, "return_mean": None,
             **{k: wall * (i + 1) for k in TIMING_METRICS}} for i, loss in enumerate(losses)]


def write(path, run_rows):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(json.dumps(r) + "\n" for r in run_rows))
    return path


def test_first_difference_ignores_timing_and_names_the_metrics_that_part():
    """Timing alone never differs; the first row with another metric apart is returned with both values; a metric
    only one run has differs too; rows beyond the shorter run are not compared."""
    assert first_difference(rows([0.5, 0.25]), rows([0.5, 0.25], wall=7.0)) is None
    assert first_difference(rows([0.5, 0.25, 0.125]), rows([0.5, 0.25])) is None
    assert first_difference(rows([0.5, 0.25, 0.125]), rows([0.5, 0.25, 0.1251])) == (2, {"pg_loss": (0.125, 0.1251)})
    extra = rows([0.5])
    extra[0]["clipfrac"] = 0.0
    assert first_difference(rows([0.5]), extra) == (0, {"clipfrac": (None, 0.0)})
    assert first_difference(rows([float.fromhex("0x1.0000000000001p-1")]), rows([0.5])) is not None  # one ulp apart


def test_the_script_reports_agreement_the_parting_iteration_and_missing_runs(tmp_path):
    """Run folders or files; exit 0 and the iteration count where they agree, 1 and the parting metric where they do
    not, and a named error for a path without metrics."""
    same = write(tmp_path / "a" / "metrics.jsonl", rows([0.5, 0.25]))
    write(tmp_path / "b" / "metrics.jsonl", rows([0.5, 0.25], wall=3.0))
    parted = write(tmp_path / "c.jsonl", rows([0.5, -0.25]))
    run = lambda *paths: subprocess.run([sys.executable, str(SCRIPT), *map(str, paths)], capture_output=True, text=True)
    done = run(tmp_path / "a", tmp_path / "b")
    assert done.returncode == 0
    assert done.stdout == "a and b: the same metrics, timing aside, for all 2 iterations both have (2 and 2 in all)\n"
    done = run(same, parted)
    assert done.returncode == 1
    assert done.stdout == ("metrics.jsonl and c.jsonl: the same for the first 1 iteration, then iteration 2 differs in "
                           "1 metric:\n  pg_loss: 0.25 against -0.25\n")
    done = run(tmp_path / "missing", same)
    assert done.returncode == 1 and done.stderr.strip() == (
        f"error: ConfigError: no metrics at {tmp_path / 'missing'}: expected a run folder holding metrics.jsonl, "
        "or such a file")


def test_a_file_that_holds_no_metrics_has_no_rows(tmp_path):
    """A checkpoint-like binary file and a JSON file of non-objects read as no rows (compare_runs.py then prints its
    one 'no metrics at' line), and rows before a binary tail are kept."""
    (tmp_path / "checkpoint.pt").write_bytes(b"PK\x03\x04\x00\x9f\x92\xff" * 64)
    (tmp_path / "numbers.jsonl").write_text("1\n2\n")
    write(tmp_path / "torn.jsonl", rows([0.5]))
    with open(tmp_path / "torn.jsonl", "ab") as f:
        f.write(b"\x00\x9f\xff\n")
    assert read_metrics(tmp_path / "checkpoint.pt") == [] and read_metrics(tmp_path / "numbers.jsonl") == []
    assert len(read_metrics(tmp_path / "torn.jsonl")) == 1
