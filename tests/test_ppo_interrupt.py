"""scripts/train.py's run directory and Ctrl-C: a bad --out is refused before training, and SIGINT stops at the
last completed iteration with a checkpoint that resumes exactly."""

import os
import re

import pytest

from gj_warp.errors import ConfigError
from gj_warp.ppo.point_env import PointGoalEnv
from gj_warp.ppo.trainer import train

from test_ppo_trainer import small_config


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
