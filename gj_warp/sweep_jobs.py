"""A sweep's jobs file and flags (scripts/sweep.py), checked before anything trains: a bad line, a name that would
leave its folder, or a flag out of range stops the sweep with one line, having trained nothing.

A job's NAME is a folder under --runs and a file under --out/metrics, so it is one plain path component: before,
``../../escape`` or ``/abs/name`` wrote runs and rows outside both.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

from gj_warp.errors import ConfigError

NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")
"""A job NAME: letters, digits, '_', '.', '-', not starting with '.' or '-' (so never '..', a hidden file or a flag)."""
SWEEP_SETS = ("--out", "--resume", "--overwrite")
"""scripts/train.py flags the sweep passes itself: a job's own would send its run elsewhere."""
MAX_PARALLEL = 256
MAX_EPISODES = 1_000_000
"""Evaluation episodes per policy: 1000 take about a minute on a CPU, so a million is a day, not a hang."""
MAX_BUDGET_S = 7 * 24 * 3600.0


def read_jobs(path: str | Path) -> list[list[str]]:
    """The jobs of a file of lines 'NAME PRESET [flags...]', each split into words; blank lines and lines whose first
    word starts with '#' (indented or not) skipped. ConfigError for a file that is missing or not text."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as err:
        raise ConfigError(f"jobs file {str(path)!r} cannot be read: {err.strerror or err}; expected a text file of "
                          "lines 'NAME PRESET [train.py flags]'") from None
    try:
        if b"\0" in data:
            raise UnicodeDecodeError("utf-8", data, data.index(b"\0"), data.index(b"\0") + 1, "a NUL byte")
        text = data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ConfigError(f"jobs file {str(path)!r} is not text (byte {err.start}: {err.reason}); expected lines "
                          "'NAME PRESET [train.py flags]'") from None
    return [line.split() for line in text.splitlines() if line.strip() and not line.lstrip().startswith("#")]


def name_errors(jobs: list[list[str]], jobs_file: str) -> list[str]:
    """Error lines for job names that are no plain folder name, and for jobs that set a flag the sweep sets."""
    lines = []
    bad = [job[0] for job in jobs if not NAME_PATTERN.fullmatch(job[0])]
    if bad:
        lines.append(f"{jobs_file}: job names {', '.join(map(repr, bad))} are not plain folder names (letters, "
                     "digits, '_', '.', '-', not starting with '.' or '-'): each names its run's folder under --runs")
    setting = [job[0] for job in jobs if any(f.split("=")[0] in SWEEP_SETS for f in job[2:])]
    if setting:
        lines.append(f"{jobs_file}: jobs {', '.join(setting)} set {'/'.join(SWEEP_SETS)}, which the sweep sets "
                     "(--runs, --resume-runs, --overwrite)")
    return lines


def check_sweep_flags(parallel, episodes, budget_s) -> None:
    """ConfigError unless --parallel, --episodes and --budget-s are in range (finite, with upper bounds)."""
    for flag, value, high in (("--parallel", parallel, MAX_PARALLEL), ("--episodes", episodes, MAX_EPISODES)):
        if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= high:
            raise ConfigError(f"{flag} = {value!r} is out of range; allowed: integers in [1, {high:,}]")
    if not isinstance(budget_s, (int, float)) or not math.isfinite(budget_s) or not 0 < budget_s <= MAX_BUDGET_S:
        raise ConfigError(f"--budget-s = {budget_s!r} is out of range; allowed: (0, {MAX_BUDGET_S:g}] seconds")
