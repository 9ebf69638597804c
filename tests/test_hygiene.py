"""Project hygiene: the licence, the conventions page, no citations of files outside the repository."""

import dataclasses
import importlib
import importlib.util
import inspect
import re
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]

#: Strings that would cite files outside the repository: the design notes kept beside it and the
#: papers' folder. Built from pieces so that this file, which is checked too, cites nothing; the
#: decisions they held are on the book's conventions page (book/conventions.md).
FORBIDDEN = tuple("".join(parts) for parts in (("DESIGN", ".md"), ("..", "/", "shared"), ("shared", "/", "papers")))


def _tracked_files() -> list[Path]:
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    return [ROOT / p for p in out.decode().split("\0") if p]


def test_license_is_bsd3_as_the_metadata_says():
    text = (ROOT / "LICENSE").read_text()
    assert text.startswith("BSD 3-Clause License")
    assert "Copyright (c) 2026, the dynlcd developers" in text
    assert "Neither the name of the copyright holder" in text  # the third clause
    meta = (ROOT / "pyproject.toml").read_text()
    assert 'license = { text = "BSD-3-Clause" }' in meta


def test_no_tracked_file_cites_files_outside_the_repository():
    offenders = []
    for path in _tracked_files():
        if not path.is_file():
            continue
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue
        for lineno, line in enumerate(text.splitlines(), 1):
            for bad in FORBIDDEN:
                if bad in line:
                    offenders.append(f"{path.relative_to(ROOT)}:{lineno}: {bad}")
    assert not offenders, "cite book/conventions.md instead:\n" + "\n".join(offenders)


def _toc_files(node):
    if isinstance(node, dict):
        for key in ("file", "root"):
            if key in node:
                yield node[key]
        for key in ("parts", "chapters", "sections"):
            for child in node.get(key, []) or []:
                yield from _toc_files(child)


def test_reference_pages_are_in_the_toc():
    files = set(_toc_files(yaml.safe_load((ROOT / "_toc.yml").read_text())))
    assert {"book/conventions", "book/api"} <= files


def _resolve(dotted: str):
    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ModuleNotFoundError:
            continue
        for j, attr in enumerate(parts[i:], i):
            if hasattr(obj, attr):
                obj = getattr(obj, attr)
            elif dataclasses.is_dataclass(obj) and attr in {f.name for f in dataclasses.fields(obj)} and j == len(parts) - 1:
                return None  # a dataclass field without a default
            else:
                raise AttributeError(f"{dotted}: {'.'.join(parts[:j])} has no attribute {attr!r}")
        return obj
    raise ModuleNotFoundError(dotted)


#: `dynlcd.x.y` or `dynlcd.x.y(a=, b=)` in the page's code spans.
NAME = re.compile(r"`(dynlcd(?:\.\w+)+)(?:\(([^`]*)\))?`")


def test_every_name_on_the_conventions_page_exists():
    text = (ROOT / "book" / "conventions.md").read_text()
    found = NAME.findall(text)
    assert len(found) >= 20, "the page should name the functions and parameters it describes"
    for dotted, args in found:
        obj = _resolve(dotted)
        params = [a.strip()[:-1] for a in args.split(",") if a.strip().endswith("=")]
        if params:
            sig = inspect.signature(obj)
            missing = [p for p in params if p not in sig.parameters]
            assert not missing, f"{dotted} has no parameter(s) {missing}"


def test_conventions_page_records_the_default_convention():
    from dynlcd.groundtruth import loop_pairs
    from dynlcd.retrieval import search

    text = (ROOT / "book" / "conventions.md").read_text()
    assert "4 m" in text and "more than 50 frames" in text
    sig = inspect.signature(loop_pairs).parameters
    assert (sig["radius"].default, sig["min_gap"].default, sig["causal"].default) == (4.0, 50, True)
    sig = inspect.signature(search).parameters
    assert (sig["exclusion"].default, sig["causal"].default) == (50, True)


def _api_ext():
    spec = importlib.util.spec_from_file_location("dynlcd_sphinx", ROOT / "book" / "_ext" / "dynlcd_sphinx.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_api_page_describes_each_public_name_once():
    pytest.importorskip("sphinx")
    ext = _api_ext()
    modules = ext._public_modules("dynlcd")
    assert {"dynlcd.groundtruth", "dynlcd.metrics", "dynlcd.features.surf", "dynlcd.roms"} <= set(modules)
    assert not [m for m in modules if any(p.startswith("_") for p in m.split("."))]
    where: dict[str, list[str]] = {}
    for name in modules:
        for member, _kind in ext._members(importlib.import_module(name)):
            where.setdefault(member, []).append(name)
    # a re-export is described where it is defined, not in the package that re-exports it
    assert where["Features"] == ["dynlcd.features.base"]
    assert where["loop_pairs"] == ["dynlcd.groundtruth"]
    assert "get_extractor" in where and where["get_extractor"] == ["dynlcd.features"]
    # constants only with a doc comment (a bare dict would show dict's docstring)
    assert "PRESETS" in {m for m, _ in ext._members(importlib.import_module("dynlcd.roms.matching"))}


def test_scorecard_page_hides_its_code_and_its_claims_table_fits():
    import json

    cells = json.loads((ROOT / "notebooks" / "90_scorecard.ipynb").read_text())["cells"]
    code = [c for c in cells if c["cell_type"] == "code"]
    assert code and all("hide-input" in c["metadata"].get("tags", []) for c in code)
    tables = [c for c in code if "scorecard.to_markdown" in "".join(c["source"])]
    assert tables and all("scorecard-claims" in c["metadata"]["tags"] for c in tables)
    config = yaml.safe_load((ROOT / "_config.yml").read_text())["sphinx"]["config"]
    assert "dynlcd.css" in config["html_css_files"]
    css = (ROOT / config["html_static_path"][0] / "dynlcd.css").read_text()
    assert "div.cell.tag_scorecard-claims table" in css and "table-layout: fixed" in css
    assert "overflow-wrap: anywhere" in css


def test_conventions_page_states_the_defaults_the_code_has():
    from dynlcd.dynamics import SUPPRESSOR_PRESETS, run_sequence
    from dynlcd.netvlad import WEIGHTINGS, NetVLADConfig
    from dynlcd.pipeline import PIPELINE_PRESETS

    text = (ROOT / "book" / "conventions.md").read_text()
    # pseudo-count scale: the literal reading is one preset, the default scales by 10
    assert SUPPRESSOR_PRESETS["literal"].strength_scale == 1.0 and "`strength_scale = 1`" in text
    assert SUPPRESSOR_PRESETS["default"].strength_scale == 10.0 and "the default preset uses 10" in text
    assert SUPPRESSOR_PRESETS["neutral-prior"].init_exposure == 1.0
    # soft weights: both readings, the paper's by default
    assert set(WEIGHTINGS) == {"scale", "contribution"} and NetVLADConfig().weighting == "scale"
    assert PIPELINE_PRESETS["fused-contribution"].weighting == "contribution"
    # exposure counts only frames in the field of view, by default
    assert inspect.signature(run_sequence).parameters["exposure"].default == "fov"
