"""The papermill runner: parameters filtering, hidden injected cell, failure reporting."""

from __future__ import annotations

import json

import pytest

from dynlcd import book


def _nb(path, cells):
    nb = {
        "cells": [
            {"cell_type": "code", "execution_count": None, "id": f"c{i}", "metadata": meta, "outputs": [], "source": src}
            for i, (src, meta) in enumerate(cells)
        ],
        "metadata": {"kernelspec": {"name": "python3", "display_name": "Python 3", "language": "python"}},
        "nbformat": 4,
        "nbformat_minor": 5,
    }
    path.write_text(json.dumps(nb))


@pytest.fixture
def mini_project(tmp_path):
    (tmp_path / "notebooks" / "params").mkdir(parents=True)
    (tmp_path / "_config.yml").write_text("title: t\n")
    (tmp_path / "intro.md").write_text("# intro\n")
    (tmp_path / "_toc.yml").write_text(
        "format: jb-book\nroot: intro\nchapters:\n  - file: notebooks/good\n  - file: notebooks/bad\n"
    )
    (tmp_path / "notebooks" / "params" / "smoke.yml").write_text("n: 3\nunused: 1\n")
    _nb(tmp_path / "notebooks" / "good.ipynb", [("import math", {}), ("n = 1", {"tags": ["parameters"]}), ("print(n * 2)", {})])
    _nb(tmp_path / "notebooks" / "bad.ipynb", [("import math", {}), ("n = 1", {"tags": ["parameters"]}), ("x = 1", {}), ("raise ValueError('boom')", {})])
    return tmp_path


def test_toc_lists_notebooks(mini_project):
    assert [p.stem for p in book.toc_notebooks(mini_project)] == ["good", "bad"]


def test_unknown_profile_names_known_ones(mini_project):
    with pytest.raises(FileNotFoundError, match="smoke"):
        book.load_profile(mini_project, "nope")


def test_execute_passes_only_declared_parameters_and_hides_injected(mini_project):
    out = mini_project / "_build" / "executed"
    res = book.execute_notebook(mini_project, book.toc_notebooks(mini_project)[0], out, {"n": 3, "unused": 1})
    assert res.ok and res.parameters == {"n": 3}
    nb = json.loads(res.output.read_text())
    injected = [c for c in nb["cells"] if book.INJECTED_TAG in c["metadata"].get("tags", [])]
    assert len(injected) == 1 and book.HIDE_TAG in injected[0]["metadata"]["tags"]
    texts = [o.get("text", "") for c in nb["cells"] for o in c.get("outputs", [])]
    printed = "".join("".join(t) if isinstance(t, list) else t for t in texts)
    assert printed.strip() == "6"


def test_failure_names_notebook_and_cell_and_leaves_no_output(mini_project):
    results = book.execute_notebooks(mini_project, "smoke")
    good, bad = results
    assert good.ok and not bad.ok
    assert "bad.ipynb" in str(bad.error) and "ValueError" in str(bad.error) and "boom" in str(bad.error)
    assert bad.error.cell is not None
    out = mini_project / "_build" / "executed" / "notebooks"
    assert not (out / "bad.ipynb").exists() and (out / "bad.failed.ipynb").exists()


def test_only_rejects_unknown_notebook(mini_project):
    with pytest.raises(ValueError, match="missing"):
        book.execute_notebooks(mini_project, "smoke", only=["missing"])


def test_parallel_jobs_keep_order_and_run_after_all_last(mini_project):
    late = mini_project / "notebooks" / "late.ipynb"
    _nb(late, [("import math", {}), ("n = 1", {"tags": ["parameters"]})])
    nb = json.loads(late.read_text())
    nb["metadata"]["dynlcd"] = {"after_all": True}
    late.write_text(json.dumps(nb))
    toc = mini_project / "_toc.yml"
    toc.write_text("format: jb-book\nroot: intro\nchapters:\n  - file: notebooks/late\n  - file: notebooks/good\n  - file: notebooks/bad\n")
    events = []
    results = book.execute_notebooks(
        mini_project, "smoke", jobs=2,
        on_start=lambda i, n, p: events.append(("start", p.stem)),
        on_result=lambda i, n, r: events.append(("end", r.notebook.stem)),
    )
    assert [r.notebook.stem for r in results] == ["late", "good", "bad"]
    assert [r.ok for r in results] == [True, True, False]
    assert events.index(("start", "late")) > max(events.index(("end", "good")), events.index(("end", "bad")))


def test_parallel_execution_leaves_the_working_directory_alone(mini_project, monkeypatch):
    import os

    here = os.getcwd()
    book.execute_notebooks(mini_project, "smoke", jobs=2)
    assert os.getcwd() == here


def test_threads_per_job_splits_the_cores():
    assert book.threads_per_job(2, cpus=2) == 1
    assert book.threads_per_job(2, cpus=8) == 4
    assert book.threads_per_job(3, cpus=2) == 1


def test_parallel_kernels_get_capped_blas_threads(mini_project, monkeypatch):
    for name in book.THREAD_ENV:
        monkeypatch.delenv(name, raising=False)
    _nb(mini_project / "notebooks" / "good.ipynb", [
        ("import os", {}), ("n = 1", {"tags": ["parameters"]}),
        ("print(os.environ.get('OMP_NUM_THREADS'), os.environ.get('OPENBLAS_NUM_THREADS'))", {}),
    ])
    results = book.execute_notebooks(mini_project, "smoke", jobs=2)
    nb = json.loads(results[0].output.read_text())
    text = "".join("".join(o.get("text", "")) for c in nb["cells"] for o in c.get("outputs", []))
    want = str(book.threads_per_job(2))
    assert text.split() == [want, want]


@pytest.mark.skipif(__import__("os").name != "posix", reason="IPC sockets are POSIX only")
def test_kernel_talks_over_local_ipc_sockets_and_they_are_removed(mini_project, monkeypatch, tmp_path):
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "t"))
    (tmp_path / "t").mkdir()
    _nb(mini_project / "notebooks" / "good.ipynb", [
        ("import json", {}), ("n = 1", {"tags": ["parameters"]}),
        ("from ipykernel.connect import get_connection_info\nprint(json.loads(get_connection_info())['transport'])", {}),
    ])
    res = book.execute_notebook(mini_project, book.toc_notebooks(mini_project)[0], mini_project / "_build" / "x", {})
    assert res.ok, res.error
    nb = json.loads(res.output.read_text())
    text = "".join("".join(o.get("text", "")) for c in nb["cells"] for o in c.get("outputs", []))
    assert text.strip() == "ipc"
    assert list((tmp_path / "t").iterdir()) == []


def test_limit_threads_respects_a_users_setting(monkeypatch):
    for name in book.THREAD_ENV:  # set, then removed: monkeypatch restores each at teardown (what limit_threads sets)
        monkeypatch.setenv(name, "0")
        monkeypatch.delenv(name)
    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    book.limit_threads(1)
    import os

    assert os.environ["OMP_NUM_THREADS"] == "3" and os.environ["OPENBLAS_NUM_THREADS"] == "1"


# --------------------------------------------------------------------------- timings and longest-first order

def test_execute_records_wall_and_cpu_seconds_in_timings_json(mini_project):
    _nb(mini_project / "notebooks" / "good.ipynb", [
        ("import time", {}), ("n = 1", {"tags": ["parameters"]}),
        ("t = time.process_time()\nwhile time.process_time() - t < 0.5: pass", {}),
    ])
    results = book.execute_notebooks(mini_project, "smoke", only=["good"])
    res = results[0]
    assert res.ok and res.cpu_seconds is not None
    assert res.cpu_seconds >= 0.5          # the kernel's busy loop is counted (a child process)
    data = json.loads((mini_project / "_build" / "executed" / book.TIMINGS_FILE).read_text())
    entry = data["profiles"]["smoke"]["notebooks/good.ipynb"]
    assert entry["ok"] and entry["cpu"] == pytest.approx(res.cpu_seconds, abs=1e-3)
    assert entry["wall"] == pytest.approx(res.seconds, abs=1e-3)
    # a later run of another notebook keeps this entry
    book.execute_notebooks(mini_project, "smoke", only=["bad"])
    prof = book.read_timings(mini_project / "_build" / "executed", "smoke")
    assert set(prof) == {"notebooks/good.ipynb", "notebooks/bad.ipynb"} and prof["notebooks/bad.ipynb"]["ok"] is False


def test_longest_first_orders_by_expected_cost_unknown_as_median():
    a, b, c, d = (book.Path(f"notebooks/{x}.ipynb") for x in "abcd")
    assert book.longest_first([a, b, c], {a: 1.0, b: 30.0, c: 5.0}) == [b, c, a]
    # d unknown: counts as the median of the known (5), after the measured c on the tie
    assert book.longest_first([a, d, b, c], {a: 1.0, b: 30.0, c: 5.0, d: None}) == [b, c, d, a]
    # one hint among unknowns (a clean clone): the hinted notebook leads, the rest keep TOC order
    assert book.longest_first([a, b, c, d], {a: None, b: None, c: 9.0, d: None}) == [c, a, b, d]
    assert book.longest_first([a, b], {a: None, b: None}) == [a, b]


def test_expected_seconds_prefers_previous_run_then_metadata_hint(mini_project):
    nb = book.Path("notebooks/good.ipynb")
    path = mini_project / nb
    assert book.expected_seconds(mini_project, nb, {}, "smoke") is None
    data = json.loads(path.read_text())
    data["metadata"]["dynlcd"] = {"expected_seconds": {"smoke": 12, "full": 600}}
    path.write_text(json.dumps(data))
    assert book.expected_seconds(mini_project, nb, {}, "full") == 600
    assert book.expected_seconds(mini_project, nb, {}, "smoke") == 12
    prev = {nb.as_posix(): {"wall": 40.0, "cpu": 33.0, "ok": True}}
    assert book.expected_seconds(mini_project, nb, prev, "smoke") == 33.0
    prev[nb.as_posix()]["ok"] = False      # a failed run's time is not its cost
    assert book.expected_seconds(mini_project, nb, prev, "smoke") == 12


def test_parallel_jobs_start_the_longest_notebook_first(mini_project):
    toc = mini_project / "_toc.yml"
    for x in ("n1", "n2", "n3"):
        _nb(mini_project / "notebooks" / f"{x}.ipynb", [("import math", {}), ("n = 1", {"tags": ["parameters"]})])
    toc.write_text("format: jb-book\nroot: intro\nchapters:\n" + "".join(f"  - file: notebooks/{x}\n" for x in ("n1", "n2", "n3")))
    out = mini_project / "_build" / "executed"
    out.mkdir(parents=True)
    (out / book.TIMINGS_FILE).write_text(json.dumps({"profiles": {"smoke": {
        "notebooks/n1.ipynb": {"wall": 1, "cpu": 1, "ok": True},
        "notebooks/n3.ipynb": {"wall": 50, "cpu": 40, "ok": True}}}}))
    nb2 = json.loads((mini_project / "notebooks" / "n2.ipynb").read_text())
    nb2["metadata"]["dynlcd"] = {"expected_seconds": 20}
    (mini_project / "notebooks" / "n2.ipynb").write_text(json.dumps(nb2))
    starts = []
    results = book.execute_notebooks(mini_project, "smoke", jobs=2, on_start=lambda i, n, p: starts.append(p.stem))
    assert starts == ["n3", "n2", "n1"]
    assert [r.notebook.stem for r in results] == ["n1", "n2", "n3"]     # results stay in TOC order
    prof = book.read_timings(out, "smoke")
    assert all(prof[f"notebooks/{x}.ipynb"]["cpu"] is not None for x in ("n1", "n2", "n3"))


def test_unreadable_timings_file_is_only_a_missing_hint(mini_project):
    out = mini_project / "_build" / "executed"
    out.mkdir(parents=True)
    (out / book.TIMINGS_FILE).write_text("{not json")
    assert book.read_timings(out, "smoke") == {}
    book.execute_notebooks(mini_project, "smoke", only=["good"])
    assert "notebooks/good.ipynb" in book.read_timings(out, "smoke")


def test_cli_summary_shows_wall_and_cpu_longest_first(mini_project, capsys):
    from dynlcd import cli

    _nb(mini_project / "notebooks" / "bad.ipynb", [("import math", {}), ("n = 1", {"tags": ["parameters"]})])
    assert cli.main(["book", "execute", "--profile", "smoke", "--root", str(mini_project)]) == 0
    out = capsys.readouterr().out
    assert "times (longest first; wall, CPU = kernel + papermill):" in out
    lines = [ln for ln in out.splitlines() if ln.startswith("  ") and "cpu" in ln]
    assert {ln.split()[0] for ln in lines} == {"good", "bad"}
    cpus = [float(ln.split("cpu")[1].split()[0]) for ln in lines]
    assert cpus == sorted(cpus, reverse=True) and "CPU s)" in out


def test_stage_sources_replaces_only_its_own_folder(tmp_path):
    """The staged sources folder is replaced when it is the build's own, never a user's folder of that name."""
    from dynlcd._io import OutputFolderError

    root = tmp_path / "proj"
    (root / "book").mkdir(parents=True)
    (root / "_config.yml").write_text("title: t\n")
    (root / "_toc.yml").write_text("format: jb-book\nroot: book/intro\n")
    (root / "book" / "intro.md").write_text("# intro\n")
    stage = root / "_build" / "src"
    stage.mkdir(parents=True)
    (stage / "notes.txt").write_text("a user's notes")
    with pytest.raises(OutputFolderError, match="did not write"):
        book.stage_sources(root, root / "_build" / "executed", stage)
    assert (stage / "notes.txt").read_text() == "a user's notes"
    (stage / "notes.txt").unlink()
    book.stage_sources(root, root / "_build" / "executed", stage)      # empty: staged and marked
    (stage / "leftover.md").write_text("from the last build")
    book.stage_sources(root, root / "_build" / "executed", stage)      # its own: replaced
    assert not (stage / "leftover.md").exists() and (stage / "book" / "intro.md").is_file()
