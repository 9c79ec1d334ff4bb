"""A run's directory: whether train() may start in it, and whether a resumed config continues the saved one.

A directory holding a run is never overwritten unless the user asks (TrainConfig.overwrite); a bad --out is
refused before any training, so it costs nothing. A run folder has one writer at a time: train() holds its lock
file (RunDirLock) from before it looks at the folder until it returns, so two runs started into one --out within a
second cannot both write there (before, both exited 0 and one run was silently gone).
"""

from __future__ import annotations

import datetime
import errno
import fcntl
import functools
import inspect
import json
import os
import socket
import sys
from pathlib import Path

from gj_warp.errors import ConfigError, RunInUseError, StorageError
from gj_warp.ppo.best import BEST_NAME
from gj_warp.ppo.checkpoint import CHECKPOINT_NAME
from gj_warp.ppo.config import TrainConfig, config_to_dict
from gj_warp.ppo.run_log import CURVE_NAME, METRICS_NAME

# Fields that may differ between a run and its resumption: they steer this process, not the learning.
RUN_CONTROL_FIELDS = ("resume", "overwrite", "stop_after_iterations", "time_limit_s", "progress", "record",
                      "checkpoint_every", "cpu_threads", "update_graph", "rollout_graph", "out", "distributed_timeout_s")
# A directory holding one of these holds a run: a fresh run there needs TrainConfig.overwrite.
RUN_FILES = (CHECKPOINT_NAME, BEST_NAME, METRICS_NAME)


def check_resume_config(cfg: TrainConfig, saved: TrainConfig) -> None:
    """ConfigError unless ``cfg`` continues ``saved``: the same learning fields, total_steps the same or raised."""
    if cfg.total_steps < saved.total_steps:
        raise ConfigError(f"--resume may raise TrainConfig.total_steps but not lower it: {cfg.total_steps} here, "
                          f"{saved.total_steps} saved (pass --total-steps {saved.total_steps} or more; "
                          "--stop-after-iterations stops a run early)")
    mine, theirs = config_to_dict(cfg), config_to_dict(saved)
    differ = []
    for section in theirs:
        if section in RUN_CONTROL_FIELDS or section == "total_steps":
            continue
        if isinstance(theirs[section], dict):
            differ += [f"{section}.{k} ({mine[section][k]!r} here, {v!r} saved)"
                       for k, v in theirs[section].items() if mine[section][k] != v]
        elif mine[section] != theirs[section]:
            differ.append(f"{section} ({mine[section]!r} here, {theirs[section]!r} saved)")
    if differ:
        raise ConfigError("--resume continues the saved run exactly, so its config must match; differs: "
                          + "; ".join(differ))


def check_writable_dir(cfg: TrainConfig, run_dir: Path) -> None:
    """ConfigError unless ``run_dir`` is, or can be made, a directory this process can write into (checked before
    any training, so a bad --out costs nothing)."""
    field_name = "TrainConfig.resume" if cfg.resume else "TrainConfig.out"
    where = f"{field_name} = {str(run_dir)!r}"
    expected = "expected a directory this process can write into (or a new path under one)"
    existing = next(p for p in (run_dir, *run_dir.parents) if p.exists() or p == Path(p.anchor or "."))
    if existing.exists() and not existing.is_dir():
        what = "is a file" if existing == run_dir else f"is under {str(existing)!r}, a file"
        raise ConfigError(f"{where} {what}; {expected}")
    if existing == run_dir and not os.access(run_dir, os.W_OK | os.X_OK):
        raise ConfigError(f"{where} is a directory this process cannot write into; {expected}")
    try:
        if not cfg.resume:  # a missing resume directory is load_checkpoint's error, with no directory left behind
            run_dir.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ConfigError(f"{where} cannot be created ({err.strerror or err}); {expected}") from None


def claim_run_dir(cfg: TrainConfig, run_dir: Path, is_main: bool) -> None:
    """A fresh run into a directory that holds a run: ConfigError, or with overwrite its files removed (main rank)."""
    check_writable_dir(cfg, run_dir)
    found = [name for name in RUN_FILES if (run_dir / name).exists()]
    if cfg.resume or not found:
        return
    if not cfg.overwrite:
        hint = f"continue it with --resume {run_dir}, or" if CHECKPOINT_NAME in found else "it has no checkpoint.pt;"
        raise ConfigError(f"{run_dir} already holds a run ({', '.join(found)}); {hint} start it over with --overwrite "
                          "(TrainConfig.overwrite)")
    if is_main:
        logs = [p.name for p in run_dir.glob("episodes*.mcap*")]
        for name in (*RUN_FILES, CURVE_NAME, *logs):
            (run_dir / name).unlink(missing_ok=True)


LOCK_NAME = ".lock"
"""The run folder's lock file: flock()ed by its writer, so the kernel releases it when that process ends however it
ends (a SIGKILL leaves no stale lock); inside, who holds it, for the refusal's message."""


class RunDirLock:
    """``with RunDirLock(run_dir):`` holds the run folder for this process; RunInUseError naming the writer that holds
    it already."""

    def __init__(self, run_dir: str | os.PathLike):
        self.path = Path(run_dir) / LOCK_NAME
        self._fd: int | None = None

    def __enter__(self) -> RunDirLock:
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            os.close(fd)
            if err.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise RunInUseError(f"{self.path.parent} is in use by another writer ({self.holder()}); wait for it "
                                    "to finish, or choose another --out") from None
            if err.errno in (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS):  # a file system without locks
                return self
            raise
        writer = {"pid": os.getpid(), "host": socket.gethostname(), "command": " ".join(sys.argv),
                  "since": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")}
        os.ftruncate(fd, 0)
        os.write(fd, (json.dumps(writer) + "\n").encode())
        self._fd = fd
        return self

    def holder(self) -> str:
        """Who holds the lock, as its file says (it may not have written it yet)."""
        try:
            writer = json.loads(self.path.read_text())
            return f"pid {writer['pid']} on {writer['host']} since {writer['since']}: {writer['command']}"
        except (OSError, ValueError, KeyError, TypeError):
            return f"its lock {self.path} names no writer yet"

    def __exit__(self, *exc) -> None:
        if self._fd is not None:
            os.ftruncate(self._fd, 0)  # before the unlock: the next writer's details are never cut
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None


def resumable(run_dir: Path) -> str:
    """What a failed write left of a run: its last checkpoint, intact, or none yet."""
    if (run_dir / CHECKPOINT_NAME).is_file():
        return (f"the run's last checkpoint {run_dir / CHECKPOINT_NAME} is intact: continue with --resume {run_dir} "
                "once it can be written")
    return f"no checkpoint of this run was written yet; start it over with --overwrite once {run_dir} can be written"


def owns_run_dir(train_fn):
    """Decorates train(cfg, ..., sync=...): the main process holds the run folder's RunDirLock for the whole call
    (ranks other than the main one write nothing there). The folder is checked, and made, first: the lock lives
    in it."""
    signature = inspect.signature(train_fn)

    @functools.wraps(train_fn)
    def train(*args, **kwargs):
        arguments = signature.bind(*args, **kwargs).arguments
        cfg, sync = arguments["cfg"], arguments.get("sync")
        if (sync is None and cfg.distributed) or (sync is not None and not sync.is_main):
            return train_fn(*args, **kwargs)
        run_dir = Path(cfg.resume or cfg.run_dir)
        check_writable_dir(cfg, run_dir)
        if not run_dir.is_dir():  # a resume of no directory: load_checkpoint's error, nothing to hold
            return train_fn(*args, **kwargs)
        with RunDirLock(run_dir):
            try:
                return train_fn(*args, **kwargs)
            except StorageError as err:  # say what a full disk left: checkpoints are atomic, so the last one stands
                raise StorageError(err.filename, err.cause, resumable(run_dir)) from err

    return train
