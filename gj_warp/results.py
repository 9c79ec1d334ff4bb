"""Generated sections of RESULTS.md and BENCHMARKS.md.

Each script that measures something owns one named section of a markdown file and rewrites only that
section, between ``<!-- BEGIN name -->`` and ``<!-- END name -->`` markers, so several scripts can
contribute to one file and no number in it is typed by hand. The file is replaced atomically, and the
read-modify-write holds an exclusive lock on ``<file>.lock``, so processes recording at the same time
(parallel training runs, the study's workers) cannot drop each other's sections (gj_warp.sections). RESULTS.md
and BENCHMARKS.md are front pages whose sections live in topic files (gj_warp.results_index).
"""

from __future__ import annotations

import os
import platform
import subprocess
from pathlib import Path

from gj_warp.results_index import front_page, route, write_section
# atomic_write_text: callers have always imported it from here
from gj_warp.sections import atomic_write_text, check_name, replace_section  # noqa: F401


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


def update_section(path: str | os.PathLike, name: str, markdown: str, title: str | None = None) -> None:
    """Replace section ``name`` of the markdown file at ``path`` (appending it if absent).

    When ``path`` is a generated front page (RESULTS.md, BENCHMARKS.md: gj_warp.results_index), the section goes
    into the topic file that holds it, or that its name's prefix picks, and the front page is rewritten.
    """
    check_name(name)
    page = front_page(path)
    if page is None:
        replace_section(path, name, markdown, title)
    else:
        write_section(Path(path), page, name, markdown)


def section_path(path: str | os.PathLike, name: str) -> Path:
    """The file that ``update_section(path, name, ...)`` writes: ``path`` itself, or a front page's topic file."""
    page = front_page(path)
    return Path(path) if page is None else route(Path(path), page, name)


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
