"""The package's rooms: no import circle among gj_warp's modules, no module over 400 lines, no symlink (issue 58)."""

import ast
import os
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "gj_warp"
MAX_LINES = 400

# Known offenders, to shrink to nothing: an entry goes as soon as its module is fixed (a stale entry fails below).
# gym_api <-> gym_single/gym_vector is being fixed on its own branch.
ALLOWED_CIRCLES: list[set[str]] = []
ALLOWED_LONG_MODULES: set[str] = set()  # paths relative to the repository, e.g. "gj_warp/env.py"


def module_files(root: Path = PACKAGE) -> dict[str, Path]:
    """Every module of the package by its dotted name."""
    modules = {}
    for folder, dirs, files in os.walk(root):
        dirs[:] = sorted(d for d in dirs if (Path(folder) / d / "__init__.py").exists())
        for name in files:
            if name.endswith(".py"):
                parts = list((Path(folder) / name).relative_to(root.parent).with_suffix("").parts)
                if parts[-1] == "__init__":
                    parts.pop()
                modules[".".join(parts)] = Path(folder) / name
    return modules


def imported_modules(name: str, path: Path, known: set[str]) -> set[str]:
    """The package's modules that ``name`` imports anywhere in its body, deferred imports inside functions too.

    ``from a import b`` names module a.b where that is a module, else a itself; relative imports are resolved. Imports
    through strings (importlib.import_module) are not seen.
    """
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    targets = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[:len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            for alias in node.names:
                targets.add(f"{base}.{alias.name}" if f"{base}.{alias.name}" in known else base)
    return {t for t in targets if t in known and t != name}


def import_graph() -> dict[str, set[str]]:
    """Module -> the package's modules it imports."""
    files = module_files()
    return {name: imported_modules(name, path, set(files)) for name, path in files.items()}


def import_circles(graph: dict[str, set[str]]) -> list[set[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm): each holds a circle."""
    index, low, stack, on_stack, circles = {}, {}, [], set(), []

    def visit(node):
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for target in sorted(graph[node]):
            if target not in index:
                visit(target)
                low[node] = min(low[node], low[target])
            elif target in on_stack:
                low[node] = min(low[node], index[target])
        if low[node] == index[node]:
            component = set()
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.add(member)
                if member == node:
                    break
            if len(component) > 1:
                circles.append(component)

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return circles


def test_import_circles_are_found_through_deferred_and_relative_imports(tmp_path):
    """A toy package whose circle closes only through an import inside a function, and one relative import, is seen."""
    root = tmp_path / "toy"
    (root / "sub").mkdir(parents=True)
    (root / "__init__.py").write_text("")
    (root / "sub" / "__init__.py").write_text("")
    (root / "a.py").write_text("from toy.sub import b\n")
    (root / "sub" / "b.py").write_text("def f():\n    from ..c import g\n")
    (root / "c.py").write_text("import os\n\ndef g():\n    import toy.a\n")
    (root / "d.py").write_text("from toy import a\n")
    files = module_files(root)
    graph = {name: imported_modules(name, path, set(files)) for name, path in files.items()}
    assert graph["toy.d"] == {"toy.a"} and graph["toy.sub.b"] == {"toy.c"}
    assert import_circles(graph) == [{"toy.a", "toy.sub.b", "toy.c"}]


def test_no_import_circles_but_the_allowed_ones():
    """No circle among gj_warp's modules, counting deferred imports inside functions, beyond the allow-list."""
    circles = import_circles(import_graph())
    assert [c for c in circles if c not in ALLOWED_CIRCLES] == []
    assert [c for c in ALLOWED_CIRCLES if c not in circles] == [], "a circle is gone: take it off ALLOWED_CIRCLES"


def test_no_module_over_400_lines_but_the_allowed_ones():
    """Every module of gj_warp (the kernels too) has at most 400 lines, beyond the allow-list."""
    lengths = {path.relative_to(PACKAGE.parent).as_posix(): len(path.read_text().splitlines())
               for path in module_files().values()}
    long = {name for name, lines in lengths.items() if lines > MAX_LINES}
    assert sorted(long - ALLOWED_LONG_MODULES) == []
    assert sorted(ALLOWED_LONG_MODULES - long) == [], "a module is short now: take it off ALLOWED_LONG_MODULES"


def test_the_package_holds_no_symlinks():
    """gj_warp/kernels is a real subpackage, not a symlink to ../kernels (git makes no symlinks on some systems)."""
    assert [p for p in PACKAGE.rglob("*") if p.is_symlink()] == []
    assert not (PACKAGE.parent / "kernels").exists()


def imports_warp(path: Path) -> bool:
    """Whether a module imports Warp anywhere in its body."""
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
            [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level else []
        if any(name == "warp" or name.startswith("warp.") for name in names):
            return True
    return False


def test_the_cameras_readers_reach_no_warp_even_through_deferred_imports():
    """The camera's geometry module, and the SAE transform, feature tracking, top-down view, Foxglove scene and study
    figures that read it, import no module that imports Warp, directly or through any chain of (deferred) imports."""
    files, graph = module_files(), import_graph()
    for start in ("gj_warp.camera_geometry", "gj_warp.sae.transform", "gj_warp.sae.tracking", "gj_warp.topdown",
                  "gj_warp.episodes.foxglove", "gj_warp.study.figures"):
        reached, todo = set(), [start]
        while todo:
            name = todo.pop()
            if name not in reached:
                reached.add(name)
                todo.extend(graph[name])
        assert sorted(name for name in reached if imports_warp(files[name])) == [], start
