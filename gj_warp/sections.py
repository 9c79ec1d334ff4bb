"""Named sections of a markdown file: the blocks between ``<!-- BEGIN name -->`` and ``<!-- END name -->``.

The low level of gj_warp.results: reading the sections of a text, and replacing one in a file atomically under an
exclusive lock on ``<file>.lock``, so processes recording at the same time (parallel training runs, the study's
workers) cannot drop each other's sections. It knows nothing of front pages or topics (gj_warp.results_index).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import re
from pathlib import Path

from gj_warp.atomic import atomic_path, storing

NAME = re.compile(r"[A-Za-z0-9_.-]+")
SECTION = re.compile(r"<!-- BEGIN ([A-Za-z0-9_.-]+) -->\n?(.*?)\n?<!-- END \1 -->", re.DOTALL)


def check_name(name: str) -> None:
    """Refuse a section name the markers could not hold unambiguously."""
    if not NAME.fullmatch(name):
        raise ValueError(f"section name must be letters, digits, '_', '.', '-'; got {name!r}")


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename, so readers never see half a file."""
    with atomic_path(path) as tmp, open(tmp, "w") as f:
        f.write(text)


def sections(text: str) -> dict[str, str]:
    """Every section of ``text``, name -> body (without its markers), in the order they stand."""
    return {m.group(1): m.group(2) for m in SECTION.finditer(text)}


def anchor(name: str) -> str:
    """The HTML anchor that stands before a section in a topic file, so ``file.md#name`` finds it."""
    return f'<a id="{name}"></a>'


def replace_section(path: str | os.PathLike, name: str, markdown: str, title: str | None = None,
                    with_anchor: bool = False) -> None:
    """Replace section ``name`` of the file at ``path``, or append it (after its anchor when ``with_anchor``)."""
    check_name(name)
    path = Path(path)
    begin, end = f"<!-- BEGIN {name} -->", f"<!-- END {name} -->"
    block = f"{begin}\n{markdown.strip()}\n{end}"
    pattern = re.compile(re.escape(begin) + r".*?" + re.escape(end), re.DOTALL)
    with storing(path), locked(path):  # a folder that refuses the lock file: one StorageError line
        text = path.read_text() if path.exists() else (f"# {title}\n\n" if title else "")
        if pattern.search(text):
            text = pattern.sub(lambda _: block, text)
        else:
            text = text.rstrip("\n") + "\n\n" + (anchor(name) + "\n" if with_anchor else "") + block + "\n"
        atomic_write_text(path, text)


@contextlib.contextmanager
def locked(path: Path):
    """An exclusive advisory lock beside ``path`` (the file itself is replaced by rename, so it cannot hold
    one); closing the lock file releases it."""
    with open(path.with_name(path.name + ".lock"), "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        yield
