"""A study's records on disk: each finished step's done marker and the log of invocations.

``<out>/<key>/done.json`` holds what a step measured, how long it took and the settings it ran with;
``<out>/invocations.jsonl`` one line per invocation of the study. The runner writes them and the report and
the aggregation read them, so both depend on this module and not on each other.
"""

from __future__ import annotations

import datetime
import json
import math
from dataclasses import asdict
from pathlib import Path

from gj_warp.errors import ConfigError
from gj_warp.results import atomic_write_text
from gj_warp.study.plan import Step

MARKER = "done.json"
INVOCATIONS = "invocations.jsonl"


def marker_path(out: str | Path, key: str) -> Path:
    return Path(out) / key / MARKER


def read_marker(out: str | Path, key: str) -> dict | None:
    """The done marker of a step, or None when the step has not finished."""
    path = marker_path(out, key)
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ConfigError(f"the done marker {path} is not valid JSON ({err}); delete it to run the step again") from err


def write_marker(out: str | Path, step: Step, fingerprint: dict, result: dict, wall_s: float) -> None:
    """Mark a step done (temp file + rename: a marker is either whole or absent)."""
    marker = {"key": step.key, "step": asdict(step), "fingerprint": fingerprint, "wall_s": wall_s,
              "finished": datetime.datetime.now().isoformat(timespec="seconds"), "result": result}
    atomic_write_text(marker_path(out, step.key), json.dumps(marker, indent=1, default=json_default) + "\n")


def json_default(value):
    """JSON for what a marker may hold: non-finite floats as null, paths as strings."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot store {type(value).__name__} in a done marker")


def read_invocations(out: str | Path) -> list[dict]:
    """The invocations recorded in <out>/invocations.jsonl, oldest first."""
    path = Path(out) / INVOCATIONS
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()] if path.is_file() else []
