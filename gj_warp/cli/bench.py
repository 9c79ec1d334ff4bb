"""Benchmarks: ``gj-warp bench AREA [--options]`` (in a checkout also ``python scripts/bench.py AREA``) prints a
markdown table; ``--record`` also writes it into ./BENCHMARKS.md (run from the repo root; a section per area and
device, with date, commit, command); ``--record-as SECTION`` writes it into that section instead (another machine of
the same kind beside the first).

Areas are the modules of gj_warp/benchmarks (env, camera, sae, train, logging, ...).
"""

from __future__ import annotations

import datetime
import importlib
import os
import pkgutil
import shlex
import sys

import torch
import tyro

import gj_warp.benchmarks as benchmarks
from gj_warp.cli import command_prefix
from gj_warp.config import parse_checked
from gj_warp.errors import GjWarpError
from gj_warp.results import device_name, git_commit, markdown_table, update_section


def areas() -> dict:
    found = {}
    for info in pkgutil.iter_modules(benchmarks.__path__):
        module = importlib.import_module(f"gj_warp.benchmarks.{info.name}")
        if hasattr(module, "Config") and hasattr(module, "run"):
            found[info.name] = module
    return found


def main() -> None:
    modules = areas()
    if len(sys.argv) < 2 or sys.argv[1] not in modules:
        print(f"usage: {command_prefix('bench')} {{{','.join(sorted(modules))}}} [--record | --record-as SECTION] [--options]")
        sys.exit(0 if sys.argv[1:2] in (["-h"], ["--help"]) else 2)  # --help asked for this: not an error
    area = sys.argv[1]
    module = modules[area]
    argv = sys.argv[2:]
    record = "--record" in argv
    section = None
    if "--record-as" in argv:  # a section of its own, e.g. for a second CPU beside the one AREA-cpu describes
        at = argv.index("--record-as")
        if at + 1 >= len(argv) or argv[at + 1].startswith("-"):
            sys.exit("error: ConfigError: --record-as needs a section name, e.g. --record-as train-cpu-avx2")
        record, section = True, argv[at + 1]
        argv = argv[:at] + argv[at + 2:]
    argv = [a for a in argv if a != "--record"]
    cfg = parse_checked(tyro.cli, module.Config, args=argv, prog=f"{os.path.basename(sys.argv[0])} {area}")  # one-line ConfigErrors
    benchmarks.check_numbers(cfg, f"bench.py {area}")  # NaN, inf and counts without bound refused
    rows = module.run(cfg)
    table = markdown_table(rows)
    print(table)
    if record:
        device = getattr(cfg, "device", "cpu")
        kind = "cuda" if torch.device(device).type == "cuda" else "cpu"
        command = command_prefix("bench") + " " + " ".join(shlex.quote(a) for a in sys.argv[1:])
        header = (f"### {getattr(module, 'TITLE', area)} — {device_name(device)}\n\n"
                  f"{datetime.date.today().isoformat()}, commit `{git_commit()}`, `{command}`\n\n")
        section = section or f"{area}-{kind}"
        update_section("BENCHMARKS.md", section, header + table, title="Benchmarks")
        print(f"recorded in BENCHMARKS.md, section {section}")


def cli() -> None:
    """``gj-warp bench`` and ``python scripts/bench.py``: main() as a program (bad input: one line, exit 1)."""
    try:
        main()
    except GjWarpError as err:  # bad input: say what was expected, without a traceback
        sys.exit(f"error: {type(err).__name__}: {err}")


if __name__ == "__main__":
    cli()
