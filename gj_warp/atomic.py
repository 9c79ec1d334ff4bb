"""Atomic file writes: write to a temporary file beside the target, fsync, rename over it.

A reader (or a crash) then sees either the old file or the whole new one, never half of it.
"""

from __future__ import annotations

import contextlib
import errno
import glob
import os
import tempfile
from pathlib import Path

from gj_warp.errors import ConfigError, StorageError


@contextlib.contextmanager
def storing(path: str | os.PathLike):
    """Turn an OSError of the writes inside (a full disk, a read-only folder) into one StorageError naming
    ``path`` and the cause; a StorageError passes unchanged."""
    try:
        yield
    except StorageError:
        raise
    except OSError as exc:
        raise StorageError(path, exc) from exc


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = ".tmp"):
    """Yield a temporary path to write; on success it is fsynced and renamed to ``path`` (mode 0644). A failed
    write (the body's or the fsync's OSError) is a StorageError naming ``path``, with the old file untouched."""
    path = Path(path)
    with storing(path):
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
        os.fchmod(fd, 0o644)  # mkstemp makes private 0600 files; these are documents and checkpoints to share
        os.close(fd)
        try:
            yield tmp
            with open(tmp, "rb") as f:
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise


def write_bytes(path: str | os.PathLike, data) -> None:
    """Write ``data`` to ``path`` with plain file writes, so a full disk is an OSError naming ENOSPC (torch.save
    straight into a file turned it into "RuntimeError: [enforce fail at inline_container.cc] unexpected pos")."""
    with open(path, "wb") as f:
        f.write(data)


def refuse_to_replace(paths, overwrite: bool) -> None:
    """ConfigError naming those of ``paths`` that exist, unless ``overwrite`` (a script's --overwrite) allows
    replacing them: the scripts never replace a file the user did not ask them to."""
    found = [str(p) for p in paths if Path(p).exists()]
    if found and not overwrite:
        one = len(found) == 1
        raise ConfigError(f"{' and '.join(found)} already exist{'s' if one else ''}; pass --overwrite to replace "
                          f"{'it' if one else 'them'}, or another --out")


@contextlib.contextmanager
def writable_out(out: str | os.PathLike, expected: str = "a directory"):
    """Turn an OSError of the writes inside into one ConfigError naming a script's --out (``expected`` says what
    it must be): an --out with a file in the way, or in a directory that refuses new entries, is bad input."""
    try:
        yield
    except OSError as exc:
        if exc.errno in (errno.ENOSPC, errno.EDQUOT):  # a full disk is no fault of the --out given
            raise (exc if isinstance(exc, StorageError) else StorageError(exc.filename or out, exc)) from exc
        raise ConfigError(f"--out {str(out)!r} must be {expected} gj_warp can create or write to: "
                          f"{exc.strerror or exc}") from exc


def remove_stale_temporaries(directory: str | os.PathLike, names) -> list[Path]:
    """Remove the temporaries atomic_path left beside the files ``names`` of ``directory`` when a process was
    killed mid-write (SIGKILL skips the cleanup above); returns them. Only for a directory whose writer is
    this process: another process's temporary in flight would be removed too."""
    removed = []
    for name in names:
        for tmp in Path(directory).glob(f".{glob.escape(name)}.*.tmp*"):  # mkstemp's .<name>.<random><suffix>
            tmp.unlink(missing_ok=True)
            removed.append(tmp)
    return removed


def save_figure(fig, path: str | os.PathLike, **savefig_kwargs) -> Path:
    """Save a matplotlib figure atomically (the temporary keeps the extension matplotlib reads the format
    from) and close it."""
    import matplotlib.pyplot as plt

    path = Path(path)
    try:
        with atomic_path(path, suffix=f".tmp{path.suffix}") as tmp:
            fig.savefig(tmp, **savefig_kwargs)
    finally:
        plt.close(fig)
    return path
