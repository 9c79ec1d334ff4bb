"""A run folder's one writer (RunDirLock, taken by train() and resume): a second writer is refused naming the first,
and a writer that died leaves no lock behind."""

import json
import os
import re
import signal
import subprocess
import sys

import pytest

from gj_warp.errors import RunInUseError
from gj_warp.ppo.point_env import PointGoalEnv
from gj_warp.ppo.run_dir import LOCK_NAME, RunDirLock
from gj_warp.ppo.trainer import train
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
