"""The public API (scorepa_viz/__init__.py) and the documentation's links."""

from __future__ import annotations

import ast
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

import scorepa_viz

ROOT = Path(__file__).resolve().parents[1]


def test_every_public_name_resolves_to_a_real_object():
    assert 10 <= len(scorepa_viz.__all__) <= 20
    for name in scorepa_viz.__all__:
        obj = getattr(scorepa_viz, name)
        assert getattr(obj, "__name__", name) == name, name
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        scorepa_viz.nope  # noqa: B018


def test_importing_the_package_loads_neither_torch_nor_viser():
    code = "import sys, scorepa_viz; print(sorted(m for m in ('torch', 'viser') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def _imports(source: str) -> list[str]:
    """The scorepa_viz modules a piece of source imports from."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("scorepa_viz"):
            found.append(node.module)
        elif isinstance(node, ast.Import):
            found += [a.name for a in node.names if a.name.startswith("scorepa_viz")]
    return found


def test_the_examples_and_the_notebook_use_only_the_public_api():
    sources = {p.name: p.read_text() for p in (ROOT / "examples").glob("*.py")}
    nb = json.loads((ROOT / "examples" / "notebook.ipynb").read_text())
    sources["notebook.ipynb"] = "\n".join("".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "code")
    assert len(sources) >= 4
    for name, source in sources.items():
        modules = _imports(source)
        assert modules and set(modules) == {"scorepa_viz"}, f"{name} imports from {modules}"


LINK = re.compile(r"\]\(([^)\s]+)\)")


@pytest.mark.parametrize("page", ["README.md", *sorted(p.relative_to(ROOT).as_posix() for p in (ROOT / "docs").glob("*.md"))])
def test_every_relative_link_of_the_documentation_resolves(page):
    path = ROOT / page
    targets = [t for t in LINK.findall(path.read_text()) if not re.match(r"(https?:|mailto:|#)", t)]
    missing = [t for t in targets if not (path.parent / t.split("#", 1)[0]).exists()]
    assert not missing, f"{page}: {missing}"


def test_the_readme_is_a_front_door_with_the_docs_pages_linked():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 150
    for page in ("viewer", "data", "results", "paper", "development"):
        assert f"(docs/{page}.md)" in readme
    assert "<!-- test-command" in readme  # .ci/run reads the test command after this marker
