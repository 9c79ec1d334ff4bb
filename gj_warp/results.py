"""Generated sections of RESULTS.md and BENCHMARKS.md.

Each script that measures something owns one named section of a markdown file and rewrites only that
section, between ``<!-- BEGIN name -->`` and ``<!-- END name -->`` markers, so several scripts can
contribute to one file and no number in it is typed by hand. The file is replaced atomically, and the
read-modify-write holds an exclusive lock on ``<file>.lock``, so processes recording at the same time
(parallel training runs, the study's workers) cannot drop each other's sections.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import platform
import re
import subprocess
from pathlib import Path

from gj_warp.atomic import atomic_path, storing

REPO_ROOT = Path(__file__).resolve().parent.parent


def git_commit(short: bool = True) -> str:
    """The checkout's commit (with ``+dirty`` when the tree has changes), or ``unknown`` outside git.

    ``GJ_WARP_COMMIT`` overrides it, for copies of the tree without .git (the GPU host).
    """
    if os.environ.get("GJ_WARP_COMMIT"):
        return os.environ["GJ_WARP_COMMIT"]
    try:
        args = ["git", "rev-parse", "--short" if short else "--verify", "HEAD"]
        commit = subprocess.run(args, cwd=REPO_ROOT, capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=REPO_ROOT, capture_output=True, text=True, check=True,
        ).stdout.strip()
        return commit + ("+dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def cpu_model() -> str:
    """The CPU's model name (Linux /proc/cpuinfo), else the platform's word for it: CPU rows differ by CPU."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return f"{platform.processor() or platform.machine()} CPU"


def device_name(device) -> str:
    """The readable name of the device a number was measured on, for every result and benchmark row.

    CUDA: the card's name. CPU: the model, the instruction set torch dispatches to and torch's thread count,
    since CPU rows differ by all three.
    """
    import torch  # here, not at the top: writing markdown sections needs no torch

    dev = torch.device(device)
    if dev.type == "cuda" and torch.cuda.is_available():
        return torch.cuda.get_device_name(dev)
    return f"{cpu_model()} ({torch.backends.cpu.get_cpu_capability()}), {torch.get_num_threads()} torch threads"


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename, so readers never see half a file."""
    with atomic_path(path) as tmp, open(tmp, "w") as f:
        f.write(text)


def update_section(path: str | os.PathLike, name: str, markdown: str, title: str | None = None) -> None:
    """Replace section ``name`` of the markdown file at ``path`` (appending it if absent)."""
    if not re.fullmatch(r"[A-Za-z0-9_.-]+", name):
        raise ValueError(f"section name must be letters, digits, '_', '.', '-'; got {name!r}")
    path = Path(path)
    begin, end = f"<!-- BEGIN {name} -->", f"<!-- END {name} -->"
    block = f"{begin}\n{markdown.strip()}\n{end}"
    pattern = re.compile(re.escape(begin) + r".*?" + re.escape(end), re.DOTALL)
    with storing(path), _locked(path):  # a folder that refuses the lock file: one StorageError line
        text = path.read_text() if path.exists() else (f"# {title}\n\n" if title else "")
        if pattern.search(text):
            text = pattern.sub(lambda _: block, text)
        else:
            text = text.rstrip("\n") + "\n\n" + block + "\n"
        atomic_write_text(path, text)


@contextlib.contextmanager
def _locked(path: Path):
    """An exclusive advisory lock beside ``path`` (the file itself is replaced by rename, so it cannot hold
    one); closing the lock file releases it."""
    with open(path.with_name(path.name + ".lock"), "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        yield


def markdown_table(rows: list[dict], columns: list[str] | None = None) -> str:
    """A GitHub markdown table of ``rows`` (dicts), columns in the given order."""
    if not rows:
        return "(no rows)"
    columns = columns or list(rows[0].keys())

    def fmt(v):
        if isinstance(v, float):
            return f"{v:.4g}" if abs(v) < 1e4 else f"{v:,.0f}"
        if isinstance(v, int) and not isinstance(v, bool):
            return f"{v:,}"
        return str(v)

    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(fmt(r.get(c, "")) for c in columns) + " |" for r in rows]
    return "\n".join(lines)
