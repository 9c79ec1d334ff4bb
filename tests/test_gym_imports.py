"""The gymnasium modules import one way (gym_api -> gym_single / gym_vector -> gym_common), with no circle."""

import ast
from pathlib import Path

import gj_warp

PACKAGE = Path(gj_warp.__file__).parent


def imports_of(module: str) -> set[str]:
    """The gj_warp modules that ``module`` (e.g. 'gj_warp.gym_api') imports, at module level or inside functions."""
    tree = ast.parse((PACKAGE / (module.split(".", 1)[1].replace(".", "/") + ".py")).read_text())
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("gj_warp"):
            found.add(node.module)
        elif isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name.startswith("gj_warp"))
    return found


def test_gym_modules_import_one_way():
    """Neither env module imports gym_api, gym_common imports no gym module, and the gym graph has no cycle."""
    gym = sorted(f"gj_warp.{p.stem}" for p in PACKAGE.glob("gym_*.py"))
    graph = {m: {i for i in imports_of(m) if i in gym} for m in gym}
    assert graph["gj_warp.gym_single"] <= {"gj_warp.gym_common"}
    assert graph["gj_warp.gym_vector"] <= {"gj_warp.gym_common"}
    assert graph["gj_warp.gym_common"] == set()
    done, on_path = set(), []

    def visit(m):  # depth first: a module met again on the current path closes a circle
        assert m not in on_path, f"import circle: {' -> '.join(on_path + [m])}"
        if m in done:
            return
        on_path.append(m)
        for n in graph[m]:
            visit(n)
        on_path.pop()
        done.add(m)

    for m in gym:
        visit(m)
