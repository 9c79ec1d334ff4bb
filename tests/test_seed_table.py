"""Seed tables (gj_warp/seed_table.py) on hand-written results rows."""

import json
import math
import re

import pytest

from gj_warp.errors import ConfigError
from gj_warp.seed_table import ablation_table, command_without_seed, group_of, polite_check, read_rows, seed_table

STRAIGHT = dict(success=1.0, ret=0.8, t=2.4, intr=10.9, disp=0.26, path=7.5)
SFM = dict(success=1.0, ret=-0.26, t=5.6, intr=15.7, disp=0.54, path=7.4)


def row(name, success, ret, intr, disp):
    learned = dict(success=success, ret=ret, t=2.5, intr=intr, disp=disp, path=8.0)
    return {"name": name, "learned": learned, "straight": STRAIGHT, "sfm": SFM, "train_wall_s": 100.0,
            "cmd": f"python scripts/train.py quick --out runs/{name} --no-progress --seed {group_of(name)[1]}"}


def test_group_of_reads_config_and_seed():
    """'<config>-s<seed>' and '<config>-seed<seed>' split into the configuration and the seed."""
    assert group_of("vector-ff-s3") == ("vector-ff", 3) and group_of("quick-seed12") == ("quick", 12)
    with pytest.raises(ValueError, match="does not end in -s<seed>"):
        group_of("quick")


def test_polite_check_names_what_a_run_misses():
    """A run must beat straight's and sfm's intrusions, sfm's displacement and sfm's return; misses are named."""
    assert polite_check(row("q-s0", 1.0, 2.0, 1.5, 0.05)) == []
    assert polite_check(row("q-s0", 1.0, -1.0, 12.0, 0.6)) == ["intrusion", "displacement", "return"]
    assert polite_check(row("q-s0", 1.0, 2.0, 10.9, 0.05)) == ["intrusion"]  # equal to straight's is not fewer


def test_seed_table_mean_std_worst_and_verdict():
    """Mean ± std (sample std) and the worst seed per metric; the verdict counts the seeds that meet the bar."""
    rows = [row("q-s0", 1.0, 2.0, 1.0, 0.04), row("q-s1", 0.96, 1.0, 3.0, 0.08), row("other-s0", 0.0, -9, 0, 0)]
    table = seed_table(rows, "q")
    # success 1.0 and 0.96: mean 0.98, sample std 0.028; intrusion 1 and 3: mean 2, std 1.4; worst success 0.96
    assert "| mean ± std | 0.98 ± 0.028 | 1.5 ± 0.71 | 2.5 ± 0 | 2 ± 1.4 | 0.06 ± 0.028 |" in table
    assert "| worst | 0.96 | 1 | 2.5 | 3 | 0.08 |" in table
    assert "2 seeds; success 96.0 % at worst, spread 4.0 points; 2 of 2 seeds" in table
    assert "other" not in table
    with pytest.raises(ValueError, match="no runs of 'missing'"):
        seed_table(rows, "missing")


def test_ablation_table_lists_flags_without_bookkeeping():
    """Every run is a row with its preset and flags, less --out DIR and --no-progress."""
    table = ablation_table([row("q-s0", 1.0, 2.0, 1.0, 0.04)])
    assert "| q-s0 | quick --seed 0 | 1 | 2 | 2.5 | 1 | 0.04 | 10.9 | 15.7 | yes |" in table


def test_command_without_seed_is_one_command_for_fresh_resumed_and_restarted_runs():
    """A seed's command less --out and --seed; a run the sweep resumed (--resume DIR) or started over (--overwrite)
    gives the same command as a fresh one."""
    fresh = "python scripts/train.py quick --out runs/q-s0 --no-progress --seed 0 --num-envs 8"
    resumed = "python scripts/train.py quick --resume runs/q-s1 --no-progress --seed 1 --num-envs 8"
    restarted = "python scripts/train.py quick --out runs/q-s2 --overwrite --no-progress --seed 2 --num-envs 8"
    assert {command_without_seed(c) for c in (fresh, resumed, restarted)} == {
        "python scripts/train.py quick --no-progress --num-envs 8"}


def test_results_files_missing_damaged_or_incomplete_are_one_config_error(tmp_path):
    """A missing file, a line that is not JSON, a row without 'cmd' and a None metric: ConfigError naming the
    file and line (scripts/seed_table.py prints it as one line)."""
    with pytest.raises(ConfigError, match=re.escape(f"cannot read results file {str(tmp_path / 'none.jsonl')!r}: "
                                                    "No such file or directory")):
        read_rows([tmp_path / "none.jsonl"])
    good = row("q-s0", 1.0, 2.0, 1.0, 0.04)
    cases = {
        "{not json\n": "line 2 is not JSON (Expecting property name enclosed in double quotes)",
        json.dumps({k: v for k, v in good.items() if k != "cmd"}) + "\n": "line 2 lacks 'name' or 'cmd' (strings)",
        json.dumps({**good, "learned": {**good["learned"], "t": None}}) + "\n":
            "line 2 (q-s0): learned has no number for t; expected success, ret, t, intr, disp as numbers",
    }
    for line, expected in cases.items():
        path = tmp_path / "results.jsonl"
        path.write_text(json.dumps(good) + "\n" + line)
        with pytest.raises(ConfigError, match=re.escape(f"{path} {expected}")):
            read_rows([path])
    path.write_text(json.dumps({**good, "learned": {**good["learned"], "t": float("nan")}}) + "\n")
    assert math.isnan(read_rows([path])[0]["learned"]["t"])  # NaN: no episode joined, still a number
