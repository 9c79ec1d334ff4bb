"""A run folder's one writer (RunDirLock, taken by train() and resume): a second writer is refused naming the first,
and a writer that died leaves no lock behind; a full disk or read-only folder is one StorageError naming the file,
with the run resumable from its last checkpoint."""

import errno
import json
import os
import re
import signal
import subprocess
import sys

import pytest

from gj_warp.atomic import atomic_path
from gj_warp.errors import CheckpointError, RunInUseError, StorageError
from gj_warp.ppo.checkpoint import load_checkpoint
from point_env import PointGoalEnv
from gj_warp.ppo.run_dir import LOCK_NAME, RunDirLock
from gj_warp.ppo.run_log import MetricsLog, read_metrics
from gj_warp.ppo.trainer import train
from gj_warp.results import atomic_write_text
from tests.test_ppo_trainer import run_files, small_config


def test_a_second_writer_is_refused_naming_the_first_and_changes_nothing(tmp_path):
    """While another writer holds the run folder, train() and a resume raise RunInUseError naming its pid and
    command; the folder's files keep their bytes; once it lets go, the resume runs."""
    cfg = small_config(tmp_path, iterations=2)
    train(cfg.replace(stop_after_iterations=1), env=PointGoalEnv(16))
    run = tmp_path / "run"
    before = run_files(run)
    with RunDirLock(run):
        holder = json.loads((run / LOCK_NAME).read_text())
        expected = (f"{run} is in use by another writer (pid {os.getpid()} on {holder['host']} since "
                    f"{holder['since']}: {holder['command']}); wait for it to finish, or choose another --out")
        with pytest.raises(RunInUseError, match=re.escape(expected)):
            train(cfg.replace(resume=str(run)), env=PointGoalEnv(16))
        with pytest.raises(RunInUseError, match=re.escape(expected)):
            train(cfg.replace(overwrite=True), env=PointGoalEnv(16))
        assert {k: v for k, v in run_files(run).items() if k != LOCK_NAME} == {
            k: v for k, v in before.items() if k != LOCK_NAME}
    assert train(cfg.replace(resume=str(run)), env=PointGoalEnv(16)).iteration == 2


def test_a_fresh_run_into_a_held_empty_folder_is_refused(tmp_path):
    """Two fresh runs into one new --out: the one that comes second is refused before it writes anything."""
    cfg = small_config(tmp_path, iterations=1)
    (tmp_path / "run").mkdir()
    with RunDirLock(tmp_path / "run"):
        with pytest.raises(RunInUseError, match=re.escape(f"{tmp_path / 'run'} is in use by another writer (pid")):
            train(cfg, env=PointGoalEnv(16))
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == [LOCK_NAME]


def test_a_killed_writer_leaves_no_lock(tmp_path):
    """A process that took the lock and was SIGKILLed holds nothing: the kernel dropped its flock."""
    code = ("import sys, time; from gj_warp.ppo.run_dir import RunDirLock; RunDirLock(sys.argv[1]).__enter__(); "
            "print('held', flush=True); time.sleep(60)")
    child = subprocess.Popen([sys.executable, "-c", code, str(tmp_path)], stdout=subprocess.PIPE, text=True,
                             cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    assert child.stdout.readline().strip() == "held"
    with pytest.raises(RunInUseError, match=re.escape(f"(pid {child.pid} on ")):
        RunDirLock(tmp_path).__enter__()
    child.send_signal(signal.SIGKILL)
    child.wait()
    with RunDirLock(tmp_path):
        assert json.loads((tmp_path / LOCK_NAME).read_text())["pid"] == os.getpid()


def fail_fsync_of(monkeypatch, name, from_call, error=errno.ENOSPC):
    """os.fsync raises OSError(error) for temporaries of ``name`` from its ``from_call``-th such call on (a full
    disk, as the kernel reports it at the write's end)."""
    real, calls = os.fsync, []

    def fsync(fd):
        if f".{name}." in os.readlink(f"/proc/self/fd/{fd}"):
            calls.append(fd)
            if len(calls) >= from_call:
                raise OSError(error, os.strerror(error))
        return real(fd)

    monkeypatch.setattr(os, "fsync", fsync)


@pytest.mark.skipif(not os.path.isdir("/proc/self/fd"), reason="names an fd's file through Linux's /proc")
def test_a_full_disk_at_a_checkpoint_is_one_error_and_the_run_resumes(tmp_path, monkeypatch):
    """ENOSPC while writing iteration 2's checkpoint: a StorageError naming checkpoint.pt, the disk's word for it and
    how to resume; iteration 1's checkpoint stands, and resuming finishes with every metrics row once."""
    cfg = small_config(tmp_path, iterations=3).replace(checkpoint_every=1)
    run = tmp_path / "run"
    fail_fsync_of(monkeypatch, "checkpoint.pt", from_call=2)
    expected = (f"cannot write {run / 'checkpoint.pt'}: No space left on device; the run's last checkpoint "
                f"{run / 'checkpoint.pt'} is intact: continue with --resume {run} once it can be written")
    with pytest.raises(StorageError, match=re.escape(expected)):
        train(cfg, env=PointGoalEnv(16))
    monkeypatch.undo()
    assert load_checkpoint(run)["iteration"] == 1
    assert not list(run.glob(".checkpoint.pt.*"))
    train(cfg.replace(resume=str(run)), env=PointGoalEnv(16))
    assert [r["iteration"] for r in read_metrics(run)] == [1, 2, 3]


@pytest.mark.skipif(not os.path.isdir("/proc/self/fd"), reason="names an fd's file through Linux's /proc")
def test_a_read_only_file_system_before_the_first_checkpoint_says_nothing_is_resumable(tmp_path, monkeypatch):
    """EROFS at the first checkpoint: the StorageError says no checkpoint was written and to start over."""
    cfg = small_config(tmp_path, iterations=2).replace(checkpoint_every=1)
    run = tmp_path / "run"
    fail_fsync_of(monkeypatch, "checkpoint.pt", from_call=1, error=errno.EROFS)
    expected = (f"cannot write {run / 'checkpoint.pt'}: Read-only file system; no checkpoint of this run was written "
                f"yet; start it over with --overwrite once {run} can be written")
    with pytest.raises(StorageError, match=re.escape(expected)):
        train(cfg, env=PointGoalEnv(16))


def test_a_metrics_row_the_disk_refuses_is_a_storage_error(tmp_path):
    """A metrics.jsonl append that hits ENOSPC: StorageError naming the file, and close() raises nothing more."""
    log = MetricsLog(tmp_path, keep_until_iteration=0)

    class FullDisk:
        def write(self, data):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

        def close(self):
            pass

    log._file.close()
    log._file = FullDisk()
    expected = f"cannot write {tmp_path / 'metrics.jsonl'}: No space left on device; files written before it are unchanged"
    with pytest.raises(StorageError, match=re.escape(expected)):
        log.append({"iteration": 1, "global_step": 1})
    log.close()


def test_atomic_writes_into_a_folder_that_refuses_them_name_the_file(tmp_path):
    """A file where a folder should be (EEXIST/ENOTDIR for every write below it) is a StorageError naming the
    target, and an existing file keeps its bytes when its new contents cannot be written."""
    (tmp_path / "file").write_text("x")
    with pytest.raises(StorageError, match=re.escape(f"cannot write {tmp_path / 'file' / 'a.txt'}: ")):
        atomic_write_text(tmp_path / "file" / "a.txt", "new")
    (tmp_path / "kept.txt").write_text("old")
    with pytest.raises(StorageError, match=re.escape(f"cannot write {tmp_path / 'kept.txt'}: No space left on device")):
        with atomic_path(tmp_path / "kept.txt") as tmp:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    assert (tmp_path / "kept.txt").read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == [
        "file", "kept.txt"]


def test_a_resume_onto_cut_or_deleted_metrics_is_refused_and_changes_them_not(tmp_path):
    """metrics.jsonl cut to 1 of the checkpoint's 3 rows, or deleted: the resume raises CheckpointError naming the
    gap (no silent hole in the metrics) and leaves the file as it was."""
    cfg = small_config(tmp_path, iterations=4)
    run = tmp_path / "run"
    train(cfg.replace(stop_after_iterations=3), env=PointGoalEnv(16))
    metrics = run / "metrics.jsonl"
    cut = metrics.read_text().splitlines(keepends=True)[0]
    metrics.write_text(cut)
    fix = "resuming would leave a gap in the run's metrics: put the file back, or start the run over with --overwrite"
    with pytest.raises(CheckpointError, match=re.escape(
            f"the checkpoint continues from iteration 3 but {metrics} holds 1 of its 3 rows (missing: iterations 2-3); "
            f"{fix}")):
        train(cfg.replace(resume=str(run)), env=PointGoalEnv(16))
    assert metrics.read_text() == cut
    metrics.unlink()
    with pytest.raises(CheckpointError, match=re.escape(
            f"the checkpoint continues from iteration 3 but {metrics} is missing; {fix}")):
        train(cfg.replace(resume=str(run)), env=PointGoalEnv(16))
    assert not metrics.exists()
