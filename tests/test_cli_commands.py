"""The installed commands: pyproject's [project.scripts] entry resolves, every ``gj-warp`` subcommand answers --help,
the scripts/ shims run the same code, and the package never imports from scripts/ or tools/."""

import importlib
import re
import subprocess
import sys
import tomllib
from importlib.metadata import EntryPoint
from pathlib import Path

import pytest

from gj_warp import cli

REPO = Path(__file__).resolve().parents[1]
SCRIPTS = ("train", "evaluate", "rollout", "replay", "snapshot", "train_sae", "study", "bench")


def test_the_project_scripts_entry_point_is_the_dispatcher():
    """pyproject's [project.scripts] holds one command, gj-warp, and its entry point loads gj_warp.cli.main."""
    scripts = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts == {"gj-warp": "gj_warp.cli:main"}
    assert EntryPoint("gj-warp", scripts["gj-warp"], "console_scripts").load() is cli.main


def test_every_subcommand_is_a_module_with_a_cli_and_a_shim():
    """The 8 subcommands name the modules of gj_warp/cli; each has cli(), and scripts/<module>.py only calls it;
    scripts/ holds nothing else (the research tools and GPU-host scripts live in tools/)."""
    assert sorted(cli.COMMANDS.values()) == sorted(SCRIPTS) and set(cli.SUMMARIES) == set(cli.COMMANDS)
    held = sorted(p.name for p in (REPO / "scripts").iterdir() if p.name != "__pycache__")
    assert held == sorted(f"{module}.py" for module in SCRIPTS)
    for module in cli.COMMANDS.values():
        assert callable(importlib.import_module(f"gj_warp.cli.{module}").cli)
        shim = (REPO / "scripts" / f"{module}.py").read_text()
        code = shim.split('"""')[2].strip()
        assert code == f'from gj_warp.cli.{module} import cli\n\nif __name__ == "__main__":\n    cli()', module


@pytest.mark.parametrize("name", list(cli.COMMANDS))
def test_every_subcommand_answers_help(name, monkeypatch, capsys):
    """``gj-warp NAME --help`` ends with status 0 after a usage line naming ``gj-warp NAME`` (train: under a preset)."""
    monkeypatch.setattr(sys, "argv", ["gj-warp"])
    args = [name, "quick", "--help"] if name == "train" else [name, "--help"]
    try:
        cli.main(args)
    except SystemExit as done:  # argparse's exit after --help (train's @record returns from it instead)
        assert done.code in (0, None)
    assert re.search(rf"usage: gj-warp {name}\b", capsys.readouterr().out)


def test_the_dispatcher_lists_the_commands_and_refuses_an_unknown_one(monkeypatch, capsys):
    """``gj-warp --help`` lists every command with its summary; an unknown one is one error line, exit 1."""
    monkeypatch.setattr(sys, "argv", ["gj-warp"])
    cli.main(["--help"])
    listing = capsys.readouterr().out
    assert all(re.search(rf"^  {name} +{re.escape(cli.SUMMARIES[name])}$", listing, re.M) for name in cli.COMMANDS)
    with pytest.raises(SystemExit, match=re.escape("error: unknown command 'trian'; choose one of train, evaluate, "
                                                   "rollout, replay, snapshot, train-sae, study, bench")):
        cli.main(["trian"])


def test_command_lines_name_how_the_command_was_run(monkeypatch):
    """Recorded commands say ``gj-warp train`` under the dispatcher and ``python scripts/train.py`` from the shim."""
    monkeypatch.setattr(sys, "argv", ["gj-warp train", "quick"])
    assert cli.command_prefix("train") == "gj-warp train"
    monkeypatch.setattr(sys, "argv", ["scripts/train.py", "quick"])
    assert cli.command_prefix("train") == "python scripts/train.py"


def test_the_shim_and_the_module_print_the_same_help():
    """``python scripts/evaluate.py --help`` and ``python -m gj_warp.cli evaluate --help`` differ only in the program name."""
    env = {"PYTHONPATH": str(REPO)}
    shim = subprocess.run([sys.executable, "scripts/evaluate.py", "--help"], cwd=REPO, env=env, capture_output=True,
                          text=True, timeout=120, check=True).stdout
    module = subprocess.run([sys.executable, "-m", "gj_warp.cli", "evaluate", "--help"], cwd=REPO, env=env,
                            capture_output=True, text=True, timeout=120, check=True).stdout
    assert "usage: scripts/evaluate.py" in shim and module == shim.replace("scripts/evaluate.py", "gj-warp evaluate")


def test_the_package_never_imports_from_scripts_or_tools():
    """No module of gj_warp/ (nor kernels/) imports scripts/ or tools/, builds a path through them or opens a file there
    (the old ``REPO_ROOT / "scripts" / "train.py"`` of benchmarks/distributed.py is what this catches)."""
    reaches = [re.compile(r"^\s*(from|import)\s+(scripts|tools)\b"),  # an import
               re.compile(r"""["'](scripts|tools)["']"""),  # a path component: ROOT / "scripts" / ...
               re.compile(r"""(Path|open|run_path|spec_from_file_location)\(\s*f?["'](\./)?(scripts|tools)/""")]
    offenders = []
    for path in sorted([*(REPO / "gj_warp").rglob("*.py"), *(REPO / "kernels").rglob("*.py")]):
        for number, line in enumerate(path.read_text().splitlines(), 1):
            if any(reach.search(line) for reach in reaches):
                offenders.append(f"{path.relative_to(REPO)}:{number}: {line.strip()}")
    assert offenders == []
