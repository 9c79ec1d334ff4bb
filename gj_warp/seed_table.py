"""Seed tables of learning runs (RESULTS.md seeds-*): each seed's final checkpoint beside straight and sfm
on the same 1000 evaluation episodes, the mean ± std and the worst seed, and the issue's bar for a polite
learner checked row by row.

Rows come from tools/research/sweep.py's results.jsonl: {"name": "<config>-s<seed>", "learned": {...},
"straight": {...}, "sfm": {...}, "train_wall_s": ..., "cmd": ...}, each metric dict holding success, ret,
t (time to join, s), intr (personal-space intrusion steps), disp (human displacement, m).
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

from gj_warp.errors import ConfigError
from gj_warp.results import markdown_table

METRICS = (("success", "success"), ("ret", "return"), ("t", "time to join s"), ("intr", "intrusion steps"),
           ("disp", "displacement m"))


def read_rows(paths, complete: bool = True) -> list[dict]:
    """Every row of the given results.jsonl files, in order; ConfigError naming the file (and line) for a file that
    is missing or not JSON lines, and for a row without a name or (``complete``) the fields the tables read."""
    rows = []
    for path in paths:
        try:
            text = Path(path).read_text()
        except (OSError, UnicodeDecodeError) as err:
            raise ConfigError(f"cannot read results file {str(path)!r}: {getattr(err, 'strerror', None) or err}; "
                              "expected scripts/sweep.py's results.jsonl") from None
        for number, line in enumerate(text.splitlines(), 1):
            if not line.strip():
                continue
            where = f"{path} line {number}"
            try:
                row = json.loads(line)
            except json.JSONDecodeError as err:
                raise ConfigError(f"{where} is not JSON ({err.msg}); expected one row of scripts/sweep.py's "
                                  "results.jsonl per line") from None
            if complete:
                check_row(row, where)
            elif not isinstance(row, dict) or not isinstance(row.get("name"), str):
                raise ConfigError(f"{where} has no 'name'; expected a row of scripts/sweep.py's results.jsonl")
            rows.append(row)
    return rows


def check_row(row, where: str) -> None:
    """ConfigError unless ``row`` has a name, a cmd and numeric METRICS for learned, straight and sfm (NaN is a
    number: time to join when no episode joined; None is not)."""
    if not isinstance(row, dict) or not isinstance(row.get("name"), str) or not isinstance(row.get("cmd"), str):
        raise ConfigError(f"{where} lacks 'name' or 'cmd' (strings); expected a row of scripts/sweep.py's results.jsonl")
    for policy in ("learned", "straight", "sfm"):
        values = row.get(policy)
        bad = [key for key, _ in METRICS if not isinstance(values, dict) or isinstance(values.get(key), bool)
               or not isinstance(values.get(key), (int, float))]
        if bad:
            raise ConfigError(f"{where} ({row['name']}): {policy} has no number for {', '.join(bad)}; expected "
                              f"{', '.join(key for key, _ in METRICS)} as numbers")


def group_of(name: str) -> tuple[str, int]:
    """('<config>', seed) of a run named '<config>-s<seed>' (or '<config>-seed<seed>')."""
    match = re.fullmatch(r"(.+?)-s(?:eed)?(\d+)", name)
    if not match:
        raise ValueError(f"run name {name!r} does not end in -s<seed>")
    return match.group(1), int(match.group(2))


def polite_check(row: dict) -> list[str]:
    """What a run misses of the bar: fewer intrusion steps than straight and sfm, less displacement than sfm,
    a higher return than sfm's (the reward it trained on); [] when it meets all three."""
    learned, straight, sfm = row["learned"], row["straight"], row["sfm"]
    misses = []
    if not learned["intr"] < min(straight["intr"], sfm["intr"]):
        misses.append("intrusion")
    if not learned["disp"] < sfm["disp"]:
        misses.append("displacement")
    if not learned["ret"] > sfm["ret"]:
        misses.append("return")
    return misses


def _mean_std(values: list[float]) -> tuple[float, float]:
    mean = sum(values) / len(values)
    var = sum((v - mean) ** 2 for v in values) / (len(values) - 1) if len(values) > 1 else 0.0
    return mean, math.sqrt(var)


def seed_table(rows: list[dict], config: str) -> str:
    """Markdown: one row per seed of ``config``, mean ± std, the worst seed, the baselines and the verdict."""
    runs = sorted((group_of(r["name"])[1], r) for r in rows if group_of(r["name"])[0] == config)
    if not runs:
        raise ValueError(f"no runs of {config!r} among {sorted({group_of(r['name'])[0] for r in rows})}")
    table = []
    for seed, row in runs:
        misses = polite_check(row)
        table.append({"seed": seed, **{label: row["learned"][key] for key, label in METRICS},
                      "train s": row.get("train_wall_s", math.nan), "beats straight and sfm": ", ".join(misses) or "yes"})
    columns = [label for _, label in METRICS]
    stats = {key: _mean_std([row["learned"][key] for _, row in runs]) for key, _ in METRICS}
    table.append({"seed": "mean ± std", **{label: f"{stats[key][0]:.3g} ± {stats[key][1]:.2g}" for key, label in METRICS},
                  "train s": "", "beats straight and sfm": ""})
    worst = {"success": min, "ret": min, "t": max, "intr": max, "disp": max}
    table.append({"seed": "worst", **{label: worst[key](row["learned"][key] for _, row in runs) for key, label in METRICS},
                  "train s": "", "beats straight and sfm": ""})
    first = runs[0][1]
    for baseline in ("straight", "sfm"):
        table.append({"seed": baseline, **{label: first[baseline][key] for key, label in METRICS},
                      "train s": "", "beats straight and sfm": ""})
    successes = [row["learned"]["success"] for _, row in runs]
    spread = 100 * (max(successes) - min(successes))
    met = sum(not polite_check(row) for _, row in runs)
    verdict = (f"{len(runs)} seeds; success {100 * min(successes):.1f} % at worst, spread {spread:.1f} points; "
               f"{met} of {len(runs)} seeds intrude less than straight and sfm, displace less than sfm and "
               f"out-earn sfm.")
    return markdown_table(table, ["seed", *columns, "train s", "beats straight and sfm"]) + "\n\n" + verdict


def strip_flags(command: str, drop: tuple[str, ...] = ("--out", "--final-eval-episodes", "--best-every"),
                drop_flags: tuple[str, ...] = ("--no-progress", "--overwrite")) -> str:
    """A training command from its preset on, less the bookkeeping flags: ``drop`` with their values,
    ``drop_flags`` alone."""
    words = command.split()
    kept, skip = [], False
    for word in words[words.index("scripts/train.py") + 1:] if "scripts/train.py" in words else words:
        if skip:
            skip = False
        elif word in drop:
            skip = True
        elif word not in drop_flags:
            kept.append(word)
    return " ".join(kept)


def command_without_seed(command: str) -> str:
    """The training command of a run less its --out and --seed (the same for every seed of a configuration), and
    less how the sweep got it there: --resume DIR (a run continued after a call's budget; resume is exact) and
    --overwrite (a run started over)."""
    return "python scripts/train.py " + strip_flags(command, drop=("--out", "--seed", "--resume"),
                                                    drop_flags=("--overwrite",))


def ablation_table(rows: list[dict]) -> str:
    """Markdown: every run in order, its preset and flags (strip_flags) and its metrics beside straight's and
    sfm's intrusion steps."""
    table = [{"run": row["name"], "preset and flags": strip_flags(row["cmd"]),
              **{label: row["learned"][key] for key, label in METRICS},
              "straight intrusion": row["straight"]["intr"], "sfm intrusion": row["sfm"]["intr"],
              "beats straight and sfm": ", ".join(polite_check(row)) or "yes"} for row in rows]
    return markdown_table(table, ["run", "preset and flags", *(label for _, label in METRICS), "straight intrusion",
                                  "sfm intrusion", "beats straight and sfm"])
