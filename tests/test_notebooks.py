"""Rules every committed notebook follows (see README and book/conventions.md)."""

from __future__ import annotations

import ast
import json
import re
from pathlib import Path

import pytest
import yaml

from dynlcd.book import toc_notebooks

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
PROFILES = sorted((ROOT / "notebooks" / "params").glob("*.yml"))


def _code_cells(path):
    nb = json.loads(path.read_text())
    return [c for c in nb["cells"] if c["cell_type"] == "code"]


def _source(cell):
    src = cell["source"]
    return "".join(src) if isinstance(src, list) else src


def declared(path) -> set[str]:
    cell = _code_cells(path)[1]
    tree = ast.parse(_source(cell))
    return {t.id for node in tree.body if isinstance(node, ast.Assign) for t in node.targets if isinstance(t, ast.Name)}


def test_there_are_notebooks():
    assert NOTEBOOKS


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_committed_without_outputs(path):
    for i, cell in enumerate(_code_cells(path)):
        assert not cell.get("outputs"), f"{path.name}: code cell {i} has outputs; strip them before committing"
        assert cell.get("execution_count") is None, f"{path.name}: code cell {i} has an execution count"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_imports_then_one_parameters_cell(path):
    cells = _code_cells(path)
    assert len(cells) >= 2, f"{path.name}: needs an imports cell and a parameters cell"
    tree = ast.parse(_source(cells[0]))
    assert tree.body and all(isinstance(n, (ast.Import, ast.ImportFrom)) for n in tree.body), (
        f"{path.name}: the first code cell must hold only imports"
    )
    tagged = [i for i, c in enumerate(cells) if "parameters" in c.get("metadata", {}).get("tags", [])]
    assert tagged == [1], f"{path.name}: expected exactly one 'parameters' cell right after the imports, got {tagged}"
    tree = ast.parse(_source(cells[1]))
    assert all(isinstance(n, ast.Assign) for n in tree.body), f"{path.name}: the parameters cell holds only assignments"


def test_every_notebook_is_in_the_toc():
    listed = {p.name for p in toc_notebooks(ROOT)}
    assert listed == {p.name for p in NOTEBOOKS}


@pytest.mark.parametrize("profile", PROFILES, ids=lambda p: p.stem)
def test_profile_keys_name_the_notebooks_that_use_them(profile):
    users = {}
    for nb in NOTEBOOKS:
        for name in declared(nb):
            users.setdefault(name, set()).add(nb.stem)
    values = yaml.safe_load(profile.read_text()) or {}
    comments = {}
    for line in profile.read_text().splitlines():
        m = re.match(r"^(\w+):.*#\s*used by:\s*(.+)$", line)
        if m:
            comments[m.group(1)] = {s.strip() for s in m.group(2).split(",")}
    for key in values:
        assert key in users, f"{profile.name}: {key!r} is declared by no notebook's parameters cell"
        assert comments.get(key) == users[key], (
            f"{profile.name}: {key!r} should say 'used by: {', '.join(sorted(users[key]))}', got {comments.get(key)}"
        )


def test_ruff_lints_the_notebooks():
    import shutil
    import subprocess
    import sys
    import tomllib

    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["ruff"]
    excluded = cfg.get("exclude", []) + cfg.get("extend-exclude", [])
    assert not any("notebooks" in e or e.endswith(".ipynb") for e in excluded), excluded
    ruff = shutil.which("ruff", path=str(Path(sys.executable).parent)) or shutil.which("ruff")
    if ruff is None:
        pytest.skip("ruff is not installed")
    out = subprocess.run([ruff, "check", "--no-cache", "--output-format", "concise", "notebooks"], cwd=ROOT,
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr
