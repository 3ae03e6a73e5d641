"""The viewer's modules import one way: no circle among scorepa_viz.app's modules, no import hidden in a function."""

from __future__ import annotations

import ast
from pathlib import Path

import scorepa_viz.app

APP = Path(scorepa_viz.app.__file__).parent


def module_name(path: Path) -> str:
    """A module's dotted name inside scorepa_viz.app: "session", "scene.stage", "capture" (a package)."""
    parts = list(path.relative_to(APP).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def module_imports(tree: ast.Module, name: str, is_package: bool) -> set[str]:
    """The app modules a module imports at its top level, by dotted name (relative imports resolved)."""
    here = name.split(".") if is_package else name.split(".")[:-1]
    found = set()
    for node in tree.body:
        targets: list[str] = []
        if isinstance(node, ast.ImportFrom):
            if node.level:
                up = node.level - 1
                if up > len(here):  # above scorepa_viz.app: not an app module
                    continue
                base = here[:len(here) - up] if up else here
                mod = base + (node.module.split(".") if node.module else [])
                targets = [".".join(mod)] if node.module else [".".join(mod + [a.name]) for a in node.names]
                if up == len(here) and not node.module:  # `from .. import x` at the top of app: x is outside
                    targets = [t for t in targets if (APP / f"{t}.py").exists() or (APP / t).is_dir()]
            elif (node.module or "").startswith("scorepa_viz.app."):
                targets = [node.module[len("scorepa_viz.app."):]]
        elif isinstance(node, ast.Import):
            targets = [a.name[len("scorepa_viz.app."):] for a in node.names if a.name.startswith("scorepa_viz.app.")]
        found |= {t.strip(".") for t in targets if t.strip(".")}
    return {t for t in found if t in ALL}


ALL = {module_name(p) for p in APP.rglob("*.py")}


def app_graph() -> dict[str, set[str]]:
    return {module_name(p): module_imports(ast.parse(p.read_text(), str(p)), module_name(p), p.stem == "__init__")
            for p in sorted(APP.rglob("*.py")) if module_name(p)}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle as a path [a, b, ..., a], or None."""
    state: dict[str, int] = {}  # 1 on the stack, 2 done

    def visit(node: str, path: list[str]) -> list[str] | None:
        state[node] = 1
        for dep in sorted(graph.get(node, ())):
            if state.get(dep) == 1:
                return path[path.index(dep):] + [dep] if dep in path else [node, dep]
            if dep not in state:
                cycle = visit(dep, path + [dep])
                if cycle:
                    return cycle
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state:
            cycle = visit(start, [start])
            if cycle:
                return cycle
    return None


def test_the_cycle_finder_finds_a_planted_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None


def test_app_modules_import_each_other_without_a_circle():
    graph = app_graph()
    assert {"session", "scene.stage", "controls.layout", "resources", "server"} <= set(graph)
    assert find_cycle(graph) is None, f"import cycle: {' -> '.join(find_cycle(graph))}"


def test_the_session_knows_nothing_of_videos_replays_or_the_server():
    graph = app_graph()
    reach, todo = set(), ["session"]
    while todo:
        for dep in graph[todo.pop()] - reach:
            reach.add(dep)
            todo.append(dep)
    assert not {m for m in reach if m.startswith("capture") or m == "server"}, reach


def test_no_app_module_imports_inside_a_function_or_behind_type_checking():
    hidden = []
    for p in sorted(APP.rglob("*.py")):
        tree = ast.parse(p.read_text(), str(p))
        for fn in ast.walk(tree):
            if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                hidden += [f"{module_name(p)}:{n.lineno}" for n in ast.walk(fn) if isinstance(n, (ast.Import, ast.ImportFrom))]
            if isinstance(fn, ast.If) and "TYPE_CHECKING" in ast.unparse(fn.test):
                hidden.append(f"{p.name}:{fn.lineno} (TYPE_CHECKING)")
    assert not hidden, f"imports hidden in functions: {hidden}"


def long_functions(tree: ast.Module, limit: int) -> list[tuple[str, int]]:
    """(name, lines) of every function or method in `tree` longer than `limit` lines, decorators excluded."""
    return [(node.name, node.end_lineno - node.lineno + 1) for node in ast.walk(tree)
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.end_lineno - node.lineno + 1 > limit]


def test_the_length_check_finds_a_planted_long_function():
    tree = ast.parse("def short():\n    pass\n\ndef long():\n" + "    x = 1\n" * 60)
    assert long_functions(tree, 60) == [("long", 61)]


def test_no_app_module_is_over_400_lines_and_no_function_over_60():
    too_long = {module_name(p): n for p in APP.rglob("*.py") if (n := len(p.read_text().splitlines())) > 400}
    assert not too_long, f"app modules over 400 lines: {too_long}"
    functions = {module_name(p): found for p in APP.rglob("*.py")
                 if (found := long_functions(ast.parse(p.read_text(), str(p)), 60))}
    assert not functions, f"app functions over 60 lines: {functions}"
