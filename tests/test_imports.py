"""The import graph of dynlcd and data_synth: no import-time cycles, and the layering of book/conventions.md.

An edge ``a -> b`` is an import that runs when ``a`` is first imported (module
level, outside ``if TYPE_CHECKING:``; imports inside functions are lazy and
run later). ``from pkg import name`` reads ``name`` from ``pkg/__init__`` unless
``pkg.name`` is itself a module, so that is an edge to the package; a
package's parents are being imported already and are not edges.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("dynlcd", "data_synth")


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


MODULES = _modules()


def _is_package(name: str) -> bool:
    return MODULES[name].name == "__init__.py"


def _top_level_imports(tree: ast.Module):
    """Import nodes that run at import time (module level, also inside if/try/with, not under TYPE_CHECKING)."""
    todo = list(tree.body)
    while todo:
        node = todo.pop(0)
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        elif isinstance(node, ast.If):
            test = ast.unparse(node.test)
            if "TYPE_CHECKING" not in test:
                todo.extend(node.body)
            todo.extend(node.orelse)
        elif isinstance(node, ast.Try):
            todo.extend(node.body + node.orelse + node.finalbody + [s for h in node.handlers for s in h.body])
        elif isinstance(node, ast.With):
            todo.extend(node.body)


def imports_at_import_time(name: str, source: str | None = None) -> set[str]:
    """First-party modules ``name`` needs initialised (see the module docstring for what counts)."""
    tree = ast.parse(MODULES[name].read_text() if source is None else source)
    here = name if _is_package(name) else name.rpartition(".")[0]
    out: set[str] = set()
    for node in _top_level_imports(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name in MODULES)
            continue
        if node.level:
            base = here.rsplit(".", node.level - 1)[0] if node.level > 1 else here
            src = f"{base}.{node.module}" if node.module else base
        else:
            src = node.module or ""
        if src not in MODULES:
            continue
        for alias in node.names:
            sub = f"{src}.{alias.name}"
            out.add(sub if sub in MODULES else src)
    out.discard(name)
    # `import a.b.c` initialises a and a.b first; inside a.b they are initialising already, so
    # an edge to a parent counts only when a name is read from it (added above), not for `import`
    parents = {m for m in out if name.startswith(m + ".")}
    read = {src for node in _top_level_imports(tree) if isinstance(node, ast.ImportFrom) and not node.level
            for src in [node.module] if src in parents and any(f"{src}.{a.name}" not in MODULES for a in node.names)}
    return (out - parents) | read


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` as a list of nodes (first repeated at the end), or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n: str) -> list[str] | None:
        state[n] = 1
        stack.append(n)
        for m in sorted(graph.get(n, ())):
            if state.get(m) == 1:
                return stack[stack.index(m):] + [m]
            if m not in state and (c := visit(m)) is not None:
                return c
        stack.pop()
        state[n] = 2
        return None

    for n in sorted(graph):
        if n not in state and (c := visit(n)) is not None:
            return c
    return None


def test_find_cycle_on_hand_made_graphs():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"a"}}) == ["a", "a"]


def test_the_graph_sees_a_cycle_through_a_package_init():
    # the shape of the former data_synth cycle: __init__ imports build, build reads a name from __init__
    src = "import os\nfrom data_synth import __version__\nfrom data_synth.config import SynthConfig\n"
    assert imports_at_import_time("data_synth.build", src) == {"data_synth", "data_synth.config"}
    # a submodule read through its package, a lazy import and a TYPE_CHECKING import are not edges to the package
    src = ("from typing import TYPE_CHECKING\nfrom data_synth import presets\nif TYPE_CHECKING:\n"
           "    from data_synth import SynthConfig\ndef f():\n    from data_synth import generate\n")
    assert imports_at_import_time("data_synth.build", src) == {"data_synth.presets"}


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    return {name: imports_at_import_time(name) for name in MODULES}


def test_every_module_is_seen(graph):
    assert {"dynlcd", "dynlcd.experiments", "data_synth", "data_synth.build"} <= set(graph)
    assert "data_synth.build" in graph["data_synth"]


def test_no_import_time_cycles(graph):
    cycle = find_cycle(graph)
    assert cycle is None, "import-time cycle: " + " -> ".join(cycle or [])


# The layering stated in book/conventions.md ("Layers"): the library below the
# experiments may not import data_synth at all, at import time or lazily
# (dynlcd.cli runs it as a program, `python -m data_synth`).
MAY_IMPORT_DATA_SYNTH = ("dynlcd.experiments",)
HELPERS = {"dynlcd._checks", "dynlcd._io", "dynlcd._presets", "dynlcd.paths", "dynlcd.cache", "dynlcd.parallel",
           "dynlcd.datasets.formats"}


def _imports_anywhere(name: str) -> set[str]:
    tree = ast.parse(MODULES[name].read_text())
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            out.add(node.module.split(".")[0])
    return out


def test_only_the_experiments_and_the_entry_points_import_data_synth():
    offenders = sorted(n for n in MODULES if n.startswith("dynlcd") and "data_synth" in _imports_anywhere(n)
                       and not any(n == p or n.startswith(p + ".") for p in MAY_IMPORT_DATA_SYNTH))
    assert not offenders, f"modules below dynlcd.experiments import data_synth: {offenders}"


def test_data_synth_uses_only_the_io_and_cache_helpers_of_dynlcd():
    # files, caches, presets, the KITTI formats it writes and the worker pool; never a method of dynlcd
    allowed = HELPERS
    used = set()
    for n in MODULES:
        if n.startswith("data_synth"):
            tree = ast.parse(MODULES[n].read_text())
            used |= {node.module for node in ast.walk(tree)
                     if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("dynlcd")}
            used |= {a.name for node in ast.walk(tree) if isinstance(node, ast.Import)
                     for a in node.names if a.name.startswith("dynlcd")}
    assert used <= allowed, f"data_synth imports {sorted(used - allowed)} of dynlcd"


def test_the_helpers_import_only_helpers(graph):
    # layer 1 at import time: the helpers, the package inits they sit in, nothing of the methods
    for name in sorted(HELPERS):
        above = {m for m in graph[name] if m.startswith("dynlcd") and m not in HELPERS
                 and m not in ("dynlcd", "dynlcd.datasets", "dynlcd._version", "dynlcd._threads")}
        assert not above, f"{name} imports {sorted(above)} at import time"


def test_the_online_detector_calls_nothing_private_of_the_pipeline():
    # OnlineDetector and LoopPipeline share a public per-frame API (conventions, "One pipeline without hidden state")
    import dynlcd.pipeline as pipeline

    tree = ast.parse(MODULES["dynlcd.pipeline.online"].read_text())
    names = {"pipe", "pipeline"}
    private = sorted({node.attr for node in ast.walk(tree) if isinstance(node, ast.Attribute) and node.attr.startswith("_")
                      and not node.attr.startswith("__")
                      and ((isinstance(node.value, ast.Name) and node.value.id in names)
                           or (isinstance(node.value, ast.Attribute) and node.value.attr == "pipe"))})
    assert not private, f"OnlineDetector uses private LoopPipeline members {private}"
    for name in ("frame_features", "camera_input", "rotated_features", "query_rotations", "query_rotation_at",
                 "odometry_angle", "verify_query", "rotation_angles"):
        assert callable(getattr(pipeline.LoopPipeline, name)) and getattr(pipeline.LoopPipeline, name).__doc__
