"""tools/research/sweep.py: its stop at the budget, its jobs file and flags checked before training, its exit status."""

import json
import re
import signal
import sys
import time
from pathlib import Path

import pytest
from conftest import load_script

from gj_warp.errors import ConfigError

CHILD = """
import sys, time
open(sys.argv[1], "w").write("started")
try:
    time.sleep(60)
except KeyboardInterrupt:
    open(sys.argv[1], "w").write("interrupted")
"""


def test_the_budget_ctrl_c_reaches_a_run_started_with_sigint_ignored(tmp_path):
    """A run gets the budget's Ctrl-C (and can checkpoint) even when the sweep itself ignores SIGINT."""
    sweep = load_script("sweep")
    flag = tmp_path / "flag"
    # What a shell gives a job it starts in the background: SIGINT ignored, inherited by every child.
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        started = time.time()
        status, _ = sweep._train([sys.executable, "-c", CHILD, str(flag)], started + 3.0)
    finally:
        signal.signal(signal.SIGINT, previous)
    assert status is None and flag.read_text() == "interrupted"


def _sweep_into(tmp_path, monkeypatch, *flags, calls=None):
    """tools/research/sweep.py's main() on two jobs into tmp_path (unless jobs.txt exists), with run_one replaced by a
    recorder: (calls, exit)."""
    sweep = load_script("sweep")
    jobs = tmp_path / "jobs.txt"
    if not jobs.exists():
        jobs.write_text("# a comment\nquick-s0 quick --seed 0\nquick-s1 quick --seed 1\n")
    calls = [] if calls is None else calls
    monkeypatch.setattr(sweep, "run_one", lambda job, args, deadline, done: calls.append((job[0], args, done)) or "")
    monkeypatch.setattr(sys, "argv", ["sweep.py", str(jobs), "--out", str(tmp_path / "out"),
                                      "--runs", str(tmp_path / "runs"), *flags])
    try:
        sweep.main()
    except SystemExit as stop:
        return calls, str(stop.code)
    return calls, None


def _earlier_sweep(tmp_path):
    """What an earlier sweep left: quick-s0's run folder with a checkpoint and its row in results.jsonl."""
    run = tmp_path / "runs" / "quick-s0"
    run.mkdir(parents=True)
    (run / "checkpoint.pt").write_bytes(b"weights")
    (tmp_path / "out").mkdir()
    rows = [{"name": "quick-s0", "learned": {}}, {"name": "other-s0", "learned": {}}]
    (tmp_path / "out" / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    return run


def test_a_sweep_refuses_to_start_over_runs_an_earlier_sweep_left(tmp_path, monkeypatch):
    """Without --resume-runs or --overwrite a sweep onto earlier runs trains nothing and names them."""
    run = _earlier_sweep(tmp_path)
    calls, error = _sweep_into(tmp_path, monkeypatch)
    assert calls == []
    assert error == (f"error: jobs whose folder in {tmp_path / 'runs'} already holds a run: quick-s0\n"
                     f"       jobs already in {tmp_path / 'out'}/results.jsonl: quick-s0\n"
                     "       pass --resume-runs to continue them (and keep the rows), or --overwrite to start them over "
                     "(and drop their rows); nothing was trained")
    assert (run / "checkpoint.pt").read_bytes() == b"weights"
    assert len((tmp_path / "out" / "results.jsonl").read_text().splitlines()) == 2


def test_overwrite_drops_only_the_rows_of_the_jobs_it_starts_over(tmp_path, monkeypatch):
    """--overwrite runs every job and removes their earlier rows, keeping other runs' rows."""
    _earlier_sweep(tmp_path)
    calls, error = _sweep_into(tmp_path, monkeypatch, "--overwrite")
    assert error is None and [name for name, *_ in calls] == ["quick-s0", "quick-s1"]
    assert all(args.overwrite for _, args, _ in calls)
    rows = [json.loads(line) for line in (tmp_path / "out" / "results.jsonl").read_text().splitlines()]
    assert [row["name"] for row in rows] == ["other-s0"]


def test_resume_runs_skips_the_runs_already_evaluated(tmp_path, monkeypatch):
    """--resume-runs goes on without an error and hands run_one the names already in results.jsonl."""
    _earlier_sweep(tmp_path)
    calls, error = _sweep_into(tmp_path, monkeypatch, "--resume-runs")
    assert error is None and {name for name, *_ in calls} == {"quick-s0", "quick-s1"}
    assert calls[0][2] == {"quick-s0", "other-s0"}


def test_a_sweep_refuses_repeated_names_and_both_resume_and_overwrite(tmp_path, monkeypatch):
    """Two jobs of one NAME, or --resume-runs with --overwrite, stop the sweep with a pinned message."""
    calls, error = _sweep_into(tmp_path, monkeypatch, "--resume-runs", "--overwrite")
    assert calls == [] and error == ("error: --resume-runs continues earlier runs and --overwrite starts them over: "
                                     "pass one of them")
    (tmp_path / "jobs.txt").write_text("a quick\na quick --seed 1\n")
    sweep = load_script("sweep")
    args = sweep.SweepArgs(jobs=str(tmp_path / "jobs.txt"))
    jobs = [line.split() for line in (tmp_path / "jobs.txt").read_text().splitlines()]
    assert sweep.check_jobs(jobs, args) == [f"{tmp_path / 'jobs.txt'} names a more than once; each job needs its own "
                                            "NAME (its run folder)"]


def test_rows_appended_from_several_threads_all_land_whole(tmp_path):
    """append_row from 8 threads at once leaves 8 whole JSON lines in results.jsonl."""
    import threading

    sweep = load_script("sweep")
    results = tmp_path / "results.jsonl"
    threads = [threading.Thread(target=sweep.append_row, args=(results, {"name": f"r{i}", "pad": "x" * 5000}))
               for i in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(row["name"] for row in sweep.read_rows(results)) == [f"r{i}" for i in range(8)]


def test_every_committed_jobs_file_parses_as_train_py_would_and_a_name_means_one_command():
    """Each line of docs/learning/jobs-*.txt is a valid train.py command, and no run name stands for two commands."""
    sweep, train = load_script("sweep"), load_script("train")
    files = sorted((Path(__file__).resolve().parent.parent / "docs" / "learning").glob("jobs-*.txt"))
    assert files
    commands = {}
    for path in files:
        jobs = sweep.read_jobs(path)
        assert jobs, path.name
        for name, preset, *flags in jobs:
            # a GPU job parses here too: the device is checked at launch, not by the parser
            _, cfg = train.parse_args([preset, "--out", "/nonexistent", "--no-progress", *flags])
            assert cfg.preset == preset, (path.name, name)
            # two files may share one sweep folder (--out, --runs): a name there is one run
            assert commands.setdefault(name, (preset, flags)) == (preset, flags), (path.name, name)


def test_job_names_that_would_leave_their_folders_are_refused(tmp_path, monkeypatch):
    """'../../escape', '/abs/name' and a job setting --out stop the sweep before anything trains."""
    sweep = load_script("sweep")
    jobs = [["../../escape", "quick"], ["/abs/name", "quick"], ["ok-s0", "quick", "--out", "/elsewhere"]]
    lines = sweep.check_jobs(jobs, sweep.SweepArgs(jobs="jobs.txt"))
    assert lines == ["jobs.txt: job names '../../escape', '/abs/name' are not plain folder names (letters, digits, "
                     "'_', '.', '-', not starting with '.' or '-'): each names its run's folder under --runs",
                     "jobs.txt: jobs ok-s0 set --out/--resume/--overwrite, which the sweep sets (--runs, "
                     "--resume-runs, --overwrite)"]
    (tmp_path / "jobs.txt").write_text("../x quick\n")
    calls, error = _sweep_into(tmp_path, monkeypatch)
    assert calls == [] and error.startswith(f"error: {tmp_path / 'jobs.txt'}: job names '../x' are not plain folder")


def test_jobs_files_missing_binary_or_with_indented_comments(tmp_path):
    """A missing or binary jobs file is one ConfigError; an indented '#' line is a comment, not a job."""
    sweep = load_script("sweep")
    (tmp_path / "jobs.txt").write_text("  # an indented comment\n\ta-s0 quick --seed 0\n\t# another\n")
    assert sweep.read_jobs(tmp_path / "jobs.txt") == [["a-s0", "quick", "--seed", "0"]]
    with pytest.raises(ConfigError, match=re.escape(f"jobs file {str(tmp_path / 'none.txt')!r} cannot be read: No such "
                                                    "file or directory; expected a text file of lines")):
        sweep.read_jobs(tmp_path / "none.txt")
    (tmp_path / "jobs.bin").write_bytes(b"a quick\n\x00\x9f\x92")
    with pytest.raises(ConfigError, match=re.escape(f"jobs file {str(tmp_path / 'jobs.bin')!r} is not text (byte 8: "
                                                    "a NUL byte)")):
        sweep.read_jobs(tmp_path / "jobs.bin")


@pytest.mark.parametrize("flags,expected", [
    (("--parallel", "0"), "--parallel = 0 is out of range; allowed: integers in [1, 256]"),
    (("--episodes", "0"), "--episodes = 0 is out of range; allowed: integers in [1, 1,000,000]"),
    (("--budget-s", "nan"), "--budget-s = nan is out of range; allowed: (0, 604800] seconds"),
    (("--budget-s", "inf"), "--budget-s = inf is out of range; allowed: (0, 604800] seconds"),
])
def test_sweep_flags_out_of_range_are_refused_before_training(tmp_path, monkeypatch, flags, expected):
    """--parallel 0, --episodes 0, --budget-s nan or inf: ConfigError before any job runs."""
    calls = []
    with pytest.raises(ConfigError, match=re.escape(expected)):
        _sweep_into(tmp_path, monkeypatch, *flags, calls=calls)
    assert calls == []


def test_a_sweep_with_a_failed_job_exits_non_zero(tmp_path, monkeypatch):
    """One job of two failing: both messages printed, then exit with a line naming the failed job."""
    sweep = load_script("sweep")
    (tmp_path / "jobs.txt").write_text("a-s0 quick\nb-s0 nosuch\n")
    monkeypatch.setattr(sweep, "run_one", lambda job, args, deadline, done: (
        sweep.Failed(f"{job[0]}: training failed (1)") if job[1] == "nosuch" else f"{job[0]}: 1 s"))
    monkeypatch.setattr(sys, "argv", ["sweep.py", str(tmp_path / "jobs.txt"), "--out", str(tmp_path / "out"),
                                      "--runs", str(tmp_path / "runs")])
    with pytest.raises(SystemExit) as stop:
        sweep.main()
    assert stop.value.code == "error: 1 of 2 jobs failed: b-s0"
