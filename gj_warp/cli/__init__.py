"""The user's commands: ``gj-warp COMMAND [ARGS]`` once installed (``pip install .``), or in a checkout
``python scripts/NAME.py [ARGS]`` (thin shims over the modules here) and ``python -m gj_warp.cli COMMAND``.

Each command is the module ``gj_warp.cli.<NAME>`` with a ``cli()`` that runs it as a program: bad input ends
with one line, ``error: <ErrorType>: <what was expected>``, and exit status 1. This module imports only the
one command asked for, so ``gj-warp --help`` loads neither torch nor Warp.
"""

from __future__ import annotations

import importlib
import sys

PROG = "gj-warp"
COMMANDS = {
    "train": "train",
    "evaluate": "evaluate",
    "rollout": "rollout",
    "replay": "replay",
    "snapshot": "snapshot",
    "train-sae": "train_sae",
    "study": "study",
    "bench": "bench",
}
"""Subcommand -> module of gj_warp.cli (and of scripts/: scripts/<module>.py)."""

SUMMARIES = {
    "train": "train PPO from a named preset (every field can be overridden)",
    "evaluate": "score checkpoints and baselines: success, return, social metrics",
    "rollout": "run a baseline policy on a batch of envs, optionally logging episodes to MCAP",
    "replay": "list, render and re-simulate the episodes of an episode log",
    "snapshot": "save a PNG of first-person and top-down views",
    "train-sae": "train a state-representation autoencoder on simulator frames",
    "study": "run the study of SPEC §8: pretraining, training over seeds, evaluation, report",
    "bench": "run a benchmark area and print (or record) its table",
}


def command_prefix(module: str) -> str:
    """The words that invoked the running command, for the command lines it prints and records:
    ``gj-warp train`` under this dispatcher, else (a script of the checkout) ``python scripts/train.py``."""
    if sys.argv and sys.argv[0].startswith(PROG + " "):
        return sys.argv[0]
    return f"python scripts/{module}.py"


def usage() -> str:
    width = max(map(len, COMMANDS))
    lines = [f"usage: {PROG} COMMAND [ARGS]   ({PROG} COMMAND --help: the command's options)", "", "commands:"]
    lines += [f"  {name:<{width}}  {SUMMARIES[name]}" for name in COMMANDS]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    """``gj-warp COMMAND [ARGS]``: run that command with ARGS, as ``python scripts/<module>.py ARGS`` would."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] in (["-h"], ["--help"]):
        print(usage())
        return
    if not argv or argv[0] not in COMMANDS:
        given = f"unknown command {argv[0]!r}; " if argv else ""
        print(usage(), file=sys.stderr)
        sys.exit(f"error: {given}choose one of {', '.join(COMMANDS)}")
    name = argv[0]
    module = importlib.import_module(f"{__name__}.{COMMANDS[name]}")
    # argv[0] is what argparse and tyro print as the program ("usage: gj-warp train ...").
    sys.argv = [f"{PROG} {name}", *argv[1:]]
    module.cli()
