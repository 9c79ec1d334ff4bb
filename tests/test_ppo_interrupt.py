"""scripts/train.py's run directory and Ctrl-C: a bad --out is refused before training, and SIGINT stops at the
last completed iteration with a checkpoint that resumes exactly."""

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from gj_warp.errors import ConfigError
from gj_warp.ppo.checkpoint import load_checkpoint
from gj_warp.ppo.run_log import read_metrics, without_timing
from gj_warp.ppo.outcome import TrainingInterrupted
from gj_warp.ppo.trainer import train

from point_env import PointGoalEnv
from test_ppo_trainer import small_config

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "train.py"


def test_out_that_is_a_file_is_refused(tmp_path):
    """--out naming a file is a ConfigError naming TrainConfig.out, before any env is stepped."""
    (tmp_path / "file").write_text("x")
    cfg = small_config(tmp_path).replace(out=str(tmp_path / "file"))
    expected = f"TrainConfig.out = {str(tmp_path / 'file')!r} is a file; expected a directory"
    with pytest.raises(ConfigError, match=re.escape(expected)):
        train(cfg, env=PointGoalEnv(16, episode_steps=50))


def test_out_under_a_file_is_refused(tmp_path):
    """--out under a file names the file in the way."""
    (tmp_path / "file").write_text("x")
    cfg = small_config(tmp_path).replace(out=str(tmp_path / "file" / "run"))
    expected = f"is under {str(tmp_path / 'file')!r}, a file; expected a directory"
    with pytest.raises(ConfigError, match=re.escape(expected)):
        train(cfg, env=PointGoalEnv(16, episode_steps=50))


def test_out_in_an_unwritable_directory_is_refused(tmp_path, monkeypatch):
    """An existing directory this process may not write into is refused (os.access faked: tests may run as root)."""
    (tmp_path / "run").mkdir()
    monkeypatch.setattr(os, "access", lambda path, mode: False)
    cfg = small_config(tmp_path)
    with pytest.raises(ConfigError, match=re.escape("is a directory this process cannot write into")):
        train(cfg, env=PointGoalEnv(16, episode_steps=50))


def test_out_that_cannot_be_created_is_refused(tmp_path):
    """A directory that cannot be made (here under /proc) is refused with the OS's reason."""
    cfg = small_config(tmp_path).replace(out="/proc/gj_warp_no_such_run")
    with pytest.raises(ConfigError, match=re.escape("TrainConfig.out = '/proc/gj_warp_no_such_run' cannot be created")):
        train(cfg, env=PointGoalEnv(16, episode_steps=50))


TINY = ["quick", "--num-envs", "4", "--ppo.num-steps", "8", "--ppo.num-minibatches", "2", "--ppo.update-epochs", "1",
        "--best-every", "0", "--checkpoint-every", "1000", "--no-progress", "--final-eval-episodes", "0",
        "--cpu-threads", "1"]
TINY_ITERATIONS = 100


def run_train(*args, **popen):
    """scripts/train.py on the tiny config, SIGINT restored to Python's default (a background shell ignores it)."""
    command = [sys.executable, str(SCRIPT), *TINY, "--total-steps", str(4 * 8 * TINY_ITERATIONS), *args]
    return subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL), **popen)


def test_sigint_checkpoints_the_last_iteration_and_resumes_exactly(tmp_path):
    """Ctrl-C after a few iterations: exit 130, one line naming --resume, no traceback; resumed to the end, the
    weights and metrics equal an uninterrupted run's."""
    interrupted_dir, full_dir = tmp_path / "interrupted", tmp_path / "full"
    process = run_train("--out", str(interrupted_dir))
    metrics = interrupted_dir / "metrics.jsonl"
    while process.poll() is None and len(read_metrics(metrics)) < 3:
        time.sleep(0.02)
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 130, stderr
    assert "Traceback" not in stderr
    line = [ln for ln in stderr.splitlines() if ln.startswith("interrupted")]
    assert len(line) == 1 and f"continue with --resume {interrupted_dir}" in line[0], stderr
    stopped = load_checkpoint(interrupted_dir)["iteration"]
    assert 3 <= stopped < TINY_ITERATIONS and f"after iteration {stopped}," in line[0]
    assert len(read_metrics(metrics)) >= stopped  # rows past the checkpoint are cut on resume

    resumed = run_train("--resume", str(interrupted_dir))
    full = run_train("--out", str(full_dir))
    for p in (resumed, full):
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
    a, b = load_checkpoint(interrupted_dir), load_checkpoint(full_dir)
    assert a["iteration"] == b["iteration"] == TINY_ITERATIONS
    for name, tensor in b["agent"].items():
        assert torch.equal(a["agent"][name], tensor), name
    assert without_timing(read_metrics(interrupted_dir)) == without_timing(read_metrics(full_dir))


class InterruptedEnv(PointGoalEnv):
    """PointGoalEnv that raises KeyboardInterrupt (as Ctrl-C would) on one step of the run."""

    def __init__(self, *args, interrupt_at_step: int, **kwargs):
        super().__init__(*args, **kwargs)
        self.steps_left = interrupt_at_step

    def step(self, actions):
        self.steps_left -= 1
        if self.steps_left == 0:
            raise KeyboardInterrupt
        return super().step(actions)


@pytest.mark.parametrize("interrupt_at_step", [5, 2 * 16 + 7])
def test_interrupted_train_drops_the_partial_iteration_and_resumes_exactly(tmp_path, interrupt_at_step):
    """KeyboardInterrupt inside iteration 1 or 3 raises TrainingInterrupted after checkpointing iteration 0 or 2,
    and resuming from it ends where an uninterrupted run does."""
    cfg = small_config(tmp_path, iterations=4)
    with pytest.raises(TrainingInterrupted, match=re.escape(f"continue with --resume {cfg.run_dir}")) as caught:
        train(cfg, env=InterruptedEnv(16, episode_steps=50, interrupt_at_step=interrupt_at_step))
    stopped = (interrupt_at_step - 1) // 16
    assert caught.value.iteration == stopped == load_checkpoint(cfg.run_dir)["iteration"]
    resumed = train(cfg.replace(resume=cfg.run_dir), env=PointGoalEnv(16, episode_steps=50))
    full_cfg = cfg.replace(out=str(tmp_path / "full"))
    full = train(full_cfg, env=PointGoalEnv(16, episode_steps=50))
    assert resumed.finished and resumed.iteration == full.iteration == 4
    a, b = load_checkpoint(cfg.run_dir), load_checkpoint(full_cfg.run_dir)
    for name, tensor in b["agent"].items():
        assert torch.equal(a["agent"][name], tensor), name
    assert without_timing(read_metrics(cfg.run_dir)) == without_timing(read_metrics(full_cfg.run_dir))


def test_a_ctrl_c_inside_the_record_section_waits_for_its_end():
    """SIGINT inside DeferredInterrupt.section(): the section's remaining work runs, then KeyboardInterrupt is raised."""
    from gj_warp.ppo.interrupts import DeferredInterrupt

    # Python's own handler, whatever this process inherited: a shell that starts a job in the background
    # hands it SIGINT ignored, and then no Ctrl-C reaches it at all.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    done = []
    with pytest.raises(KeyboardInterrupt):
        with DeferredInterrupt().section():
            os.kill(os.getpid(), signal.SIGINT)
            done.append("row")
            done.append("checkpoint copy")
    assert done == ["row", "checkpoint copy"]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    signal.signal(signal.SIGINT, previous)


def test_a_second_ctrl_c_while_the_interrupt_checkpoints_is_ignored(tmp_path, monkeypatch):
    """A Ctrl-C inside iteration 3, then a second one while its checkpoint is being written: still TrainingInterrupted
    (not a bare KeyboardInterrupt), the checkpoint of iteration 2 whole, and SIGINT's handler put back."""
    import gj_warp.ppo.trainer as trainer_module

    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    real_save = trainer_module.save_checkpoint

    def save_during_a_second_ctrl_c(path, payload):
        os.kill(os.getpid(), signal.SIGINT)
        return real_save(path, payload)

    monkeypatch.setattr(trainer_module, "save_checkpoint", save_during_a_second_ctrl_c)
    cfg = small_config(tmp_path, iterations=4)
    try:
        with pytest.raises(TrainingInterrupted, match=re.escape("after iteration 2, checkpoint written")):
            train(cfg, env=InterruptedEnv(16, episode_steps=50, interrupt_at_step=2 * 16 + 7))
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, previous)
    assert load_checkpoint(cfg.run_dir)["iteration"] == 2


def test_a_ctrl_c_while_train_py_imports_is_one_line_and_exit_130(tmp_path):
    """SIGINT a moment after scripts/train.py starts (while torch and warp import): one line, exit 130, no traceback."""
    process = run_train("--out", str(tmp_path / "run"))
    time.sleep(0.3)
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 130 and "Traceback" not in stderr, stderr
    assert [line for line in stderr.splitlines() if line.startswith("interrupted")] == [
        "interrupted (Ctrl-C) before training began"], stderr
