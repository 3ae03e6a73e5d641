"""The viewer's modules import one way: no circle among scorepa_viz.app's modules, no import hidden in a function."""

from __future__ import annotations

import ast
from pathlib import Path

import scorepa_viz.app

APP = Path(scorepa_viz.app.__file__).parent


def module_imports(tree: ast.Module) -> set[str]:
    """The app modules a module imports at its top level (relative `.x` or absolute scorepa_viz.app.x)."""
    found = set()
    for node in tree.body:
        if isinstance(node, ast.ImportFrom):
            if node.level == 1:
                found |= {node.module.split(".")[0]} if node.module else {a.name for a in node.names}
            elif node.level == 0 and (node.module or "").startswith("scorepa_viz.app."):
                found.add(node.module.split(".")[2])
        elif isinstance(node, ast.Import):
            found |= {a.name.split(".")[2] for a in node.names if a.name.startswith("scorepa_viz.app.")}
    return found


def app_graph() -> dict[str, set[str]]:
    return {p.stem: module_imports(ast.parse(p.read_text(), str(p)))
            for p in sorted(APP.glob("*.py")) if p.stem != "__init__"}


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
    assert {"session", "stage", "panels", "resources", "server"} <= set(graph)
    assert find_cycle(graph) is None, f"import cycle: {' -> '.join(find_cycle(graph))}"


def test_the_session_knows_nothing_of_videos_replays_or_the_server():
    graph = app_graph()
    reach, todo = set(), ["session"]
    while todo:
        for dep in graph[todo.pop()] - reach:
            reach.add(dep)
            todo.append(dep)
    assert not reach & {"video", "replay", "recorder", "headless", "server"}


def test_no_app_module_imports_inside_a_function_or_behind_type_checking():
    hidden = []
    for p in sorted(APP.glob("*.py")):
        tree = ast.parse(p.read_text(), str(p))
        for fn in ast.walk(tree):
            if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                hidden += [f"{p.name}:{n.lineno}" for n in ast.walk(fn) if isinstance(n, (ast.Import, ast.ImportFrom))]
            if isinstance(fn, ast.If) and "TYPE_CHECKING" in ast.unparse(fn.test):
                hidden.append(f"{p.name}:{fn.lineno} (TYPE_CHECKING)")
    assert not hidden, f"imports hidden in functions: {hidden}"
