"""Local Sphinx fixes for the book, so pages load without console errors.

- sphinx-thebe (pulled in by jupyter-book) adds its inline configuration
  script twice to notebook pages ("Identifier 'THEBE_JS_URL' has already been
  declared"): drop exact duplicates from each page's script list after every
  other extension ran.
- pydata-sphinx-theme reads the colour mode from localStorage and logs
  "Got invalid theme mode" for a first-time visitor, whose storage is empty:
  default the mode to "auto" before the theme's deferred script runs.
- ``dynlcd-api``: the API reference of a package, generated from the code.
  Every public module (no ``_`` in its dotted name) gets a section with its
  docstring, an autosummary table and the autodoc entry of each public name
  it defines (or re-exports from a private module), so the page follows the
  code without a hand-kept list and no object is described twice.
- Short cross-references across a split module: a docstring of
  ``dynlcd.pipeline`` that says :meth:`LoopPipeline.run` means the one
  object documented as ``dynlcd.pipeline.detector.LoopPipeline.run``. A
  ``py`` reference that Sphinx cannot resolve is matched, as a dotted suffix,
  against the ``dynlcd`` objects documented on the API page; exactly one
  match resolves it, none or several leave Sphinx's warning in place.
"""

import ast
import importlib
import inspect
import logging
import pkgutil
from pathlib import Path

from docutils import nodes
from docutils.statemachine import StringList
from sphinx.errors import PycodeError
from sphinx.pycode import ModuleAnalyzer
from sphinx.util.docutils import SphinxDirective
from sphinx.util.nodes import make_refnode, nested_parse_with_titles

_DEFAULT_MODE = "if (!document.documentElement.dataset.mode) { document.documentElement.dataset.mode = 'auto'; }"


def _key(js):
    attrs = getattr(js, "attributes", {}) or {}
    return (getattr(js, "filename", None) or None, getattr(js, "priority", None), tuple(sorted((k, str(v)) for k, v in attrs.items())))


def _dedup_scripts(app, pagename, templatename, context, doctree):
    scripts = context.get("script_files")
    if not scripts:
        return
    seen, unique = set(), []
    for js in scripts:
        k = _key(js)
        if k not in seen:
            seen.add(k)
            unique.append(js)
    context["script_files"] = unique


def _public_modules(package: str) -> list[str]:
    pkg = importlib.import_module(package)
    names = [package]
    for info in pkgutil.walk_packages(pkg.__path__, package + "."):
        if not any(part.startswith("_") for part in info.name.split(".")):
            names.append(info.name)
    return sorted(names)


def _defined_names(module) -> set[str]:
    """Top-level names bound in the module's own source (defs, classes, assignments)."""
    path = getattr(module, "__file__", None)
    if not path or not Path(path).is_file():
        return set()
    out = set()
    for node in ast.parse(Path(path).read_text(encoding="utf-8")).body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            out.add(node.name)
        elif isinstance(node, ast.Assign):
            out.update(t.id for t in node.targets if isinstance(t, ast.Name))
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            out.add(node.target.id)
    return out


def _members(module) -> list[tuple[str, str]]:
    """(name, autodoc directive) of the public names a module documents, in ``__all__`` order."""
    names = getattr(module, "__all__", None)
    if names is None:
        names = [n for n in vars(module) if not n.startswith("_")]
    own = _defined_names(module)
    try:
        documented = {name for scope, name in ModuleAnalyzer.for_module(module.__name__).find_attr_docs() if scope == ""}
    except PycodeError:
        documented = set()
    out = []
    for name in names:
        if name.startswith("_") or not hasattr(module, name):
            continue
        obj = getattr(module, name)
        if isinstance(obj, logging.Logger) or inspect.ismodule(obj):
            continue
        home = getattr(obj, "__module__", None) if (inspect.isclass(obj) or callable(obj)) else None
        if home is not None:
            here = home == module.__name__ or (
                any(p.startswith("_") for p in home.split(".")) and home.rsplit(".", 1)[0] == module.__name__)
        else:
            here = name in own
        if not here:
            continue  # documented in the module that defines it
        if inspect.isclass(obj):
            kind = "autoexception" if issubclass(obj, BaseException) else "autoclass"
        elif callable(obj):
            kind = "autofunction"
        elif name in documented:
            kind = "autodata"  # constants with a ``#:`` comment; others would show their type's docstring
        else:
            continue
        out.append((name, kind))
    return out


class ApiDirective(SphinxDirective):
    """``dynlcd-api PACKAGE``: the reference of every public module of PACKAGE."""

    required_arguments = 1

    def run(self):
        lines = []
        for modname in _public_modules(self.arguments[0]):
            module = importlib.import_module(modname)
            members = _members(module)
            lines += [f"``{modname}``", "-" * (len(modname) + 4), "",
                      f".. automodule:: {modname}", "   :no-members:", ""]
            if members:
                lines += [".. autosummary::", ""] + [f"   {n}" for n, _ in members] + [""]
            for name, kind in members:
                lines += [f".. {kind}:: {modname}.{name}"]
                if kind == "autoclass":
                    lines += ["   :members:"]
                lines += [""]
        container = nodes.section()
        nested_parse_with_titles(self.state, StringList(lines, source=self.get_source_info()[0]), container)
        return container.children


def _canonical(target: str) -> str | None:
    """``dynlcd.pkg.name`` of a re-exported object -> where it is defined (``dynlcd.pkg.mod.name``)."""
    parts = target.split(".")
    for cut in range(len(parts) - 1, 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        try:
            for attr in parts[cut:]:
                obj = getattr(obj, attr)
        except AttributeError:
            return None
        home, qual = getattr(obj, "__module__", None), getattr(obj, "__qualname__", None)
        if isinstance(home, str) and isinstance(qual, str) and (inspect.isclass(obj) or callable(obj)):
            return f"{home}.{qual}"
        return None
    return None


def _resolve_suffix(app, env, node, contnode):
    """Resolve a reference the plain lookup missed: a re-exported full path, or a short name.

    A full path (``dynlcd.pipeline.write_run``) resolves to where the object
    is defined, or to the one documented name under that package with the
    same last part; a short name (``LoopPipeline.run``, ``table3.confs``)
    resolves when exactly one documented dynlcd name ends with it, looked for
    first next to the referring module.
    """
    if node.get("refdomain") != "py":
        return None
    target = node.get("reftarget", "").lstrip(".~")
    if not target:
        return None
    objects = env.get_domain("py").objects

    def ref(name):
        entry = objects[name]
        return make_refnode(app.builder, node["refdoc"], entry.docname, entry.node_id, contnode, name)

    if target.startswith("dynlcd."):
        canon = _canonical(target)
        if canon in objects:
            return ref(canon)
        package, last = target.rsplit(".", 1)
        matches = [n for n in objects if n.startswith(package + ".") and n.endswith("." + last)]
        return ref(matches[0]) if len(matches) == 1 else None
    here = node.get("py:module") or ""
    while here:
        if f"{here}.{target}" in objects:
            return ref(f"{here}.{target}")
        here = here.rpartition(".")[0]
    matches = [name for name in objects if name.startswith("dynlcd.") and name.endswith("." + target)]
    return ref(matches[0]) if len(matches) == 1 else None


def setup(app):
    app.add_directive("dynlcd-api", ApiDirective)
    app.connect("missing-reference", _resolve_suffix)
    app.add_js_file(None, body=_DEFAULT_MODE, priority=1)
    app.connect("html-page-context", _dedup_scripts, priority=900)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
