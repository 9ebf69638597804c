import subprocess
import sys

import pytest

import dynlcd
from dynlcd.paths import DATA_ROOT_ENV, data_root


def test_version_matches_cli():
    out = subprocess.run([sys.executable, "-m", "dynlcd.cli", "--version"], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == f"dynlcd {dynlcd.__version__}"


def test_import_is_light_and_independent_of_data_synth():
    code = (
        "import sys, dynlcd, dynlcd.cli, dynlcd.viz;"
        "heavy = [m for m in ('torch', 'papermill', 'cvxpy', 'data_synth', 'matplotlib') if m in sys.modules];"
        "print(','.join(heavy))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_cli_without_command_prints_help():
    from dynlcd.cli import main

    assert main([]) == 2


def test_data_root_explicit_missing_names_the_path(tmp_path):
    missing = tmp_path / "nope"
    with pytest.raises(FileNotFoundError, match="nope"):
        data_root(missing)


def test_data_root_env(tmp_path, monkeypatch):
    monkeypatch.setenv(DATA_ROOT_ENV, str(tmp_path))
    assert data_root() == tmp_path.resolve()
    monkeypatch.setenv(DATA_ROOT_ENV, str(tmp_path / "gone"))
    with pytest.raises(FileNotFoundError, match=DATA_ROOT_ENV):
        data_root()


def test_data_root_searches_parents(tmp_path, monkeypatch):
    monkeypatch.delenv(DATA_ROOT_ENV, raising=False)
    (tmp_path / "shared" / "data").mkdir(parents=True)
    work = tmp_path / "repo" / "notebooks"
    work.mkdir(parents=True)
    monkeypatch.chdir(work)
    assert data_root() == (tmp_path / "shared" / "data").resolve()


def test_docstring_examples_run_with_the_tests(project_root):
    import re
    import tomllib

    cfg = tomllib.loads((project_root / "pyproject.toml").read_text())["tool"]["pytest"]["ini_options"]
    assert "--doctest-modules" in cfg["addopts"].split()
    assert {"tests", "dynlcd", "data_synth"} <= set(cfg["testpaths"])
    # and there are examples to run: every module with one is collected from those folders
    with_examples = [p for p in (project_root / "dynlcd").rglob("*.py") if re.search(r"^\s*>>> ", p.read_text(), re.M)]
    assert len(with_examples) >= 11
