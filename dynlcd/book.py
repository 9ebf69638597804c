"""Execute the book's notebooks with papermill and render them with jupyter-book.

The committed notebooks carry no outputs. :func:`execute_notebooks` runs each
notebook of the table of contents with the parameters of a *profile*
(``notebooks/params/<profile>.yml``) and writes the executed copy under
``_build/executed``; :func:`build_book` stages the book sources with those
executed copies and renders them without re-executing.

A profile file is a flat mapping of parameter names to values. A notebook
receives only the keys its ``parameters`` cell declares, so one file can
shrink every notebook (each key is commented with the notebooks that use it).
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

log = logging.getLogger(__name__)

#: Tag papermill puts on the cell it injects; the rendered page hides it.
INJECTED_TAG = "injected-parameters"
HIDE_TAG = "remove-cell"


class NotebookFailed(RuntimeError):
    """A notebook raised while being executed."""

    def __init__(self, notebook: Path, cell: int | None, reason: str):
        self.notebook, self.cell, self.reason = notebook, cell, reason
        where = f"cell {cell}" if cell is not None else "before any cell ran"
        super().__init__(f"{notebook}: failed at {where}: {reason}")

    def __reduce__(self):  # picklable across worker processes
        return (type(self), (self.notebook, self.cell, self.reason))


@dataclass
class RunResult:
    """Outcome of one notebook execution."""

    notebook: Path
    output: Path | None
    seconds: float
    parameters: dict[str, Any] = field(default_factory=dict)
    error: NotebookFailed | None = None
    #: CPU seconds (user + system) of the kernel and of papermill, None where not measurable
    cpu_seconds: float | None = None

    @property
    def ok(self) -> bool:
        return self.error is None


def project_root(start: str | os.PathLike | None = None) -> Path:
    """The folder holding ``_config.yml`` and ``_toc.yml``, searched upwards."""
    here = Path(start or Path.cwd()).resolve()
    for p in (here, *here.parents):
        if (p / "_config.yml").is_file() and (p / "_toc.yml").is_file():
            return p
    raise FileNotFoundError(f"no _config.yml and _toc.yml in {here} or its parents")


def _toc_files(node: Any) -> Iterable[str]:
    if isinstance(node, dict):
        if "file" in node:
            yield node["file"]
        for key in ("root",):
            if key in node:
                yield node[key]
        for key in ("parts", "chapters", "sections"):
            for child in node.get(key, []) or []:
                yield from _toc_files(child)
    elif isinstance(node, list):
        for child in node:
            yield from _toc_files(child)


def toc_notebooks(root: Path) -> list[Path]:
    """Notebooks listed in ``_toc.yml``, in reading order, relative to ``root``."""
    toc = yaml.safe_load((root / "_toc.yml").read_text())
    out = []
    for entry in _toc_files(toc):
        p = Path(entry)
        if p.suffix == "":
            found = [p.with_suffix(s) for s in (".ipynb", ".md") if (root / p.with_suffix(s)).is_file()]
            if not found:
                raise FileNotFoundError(f"_toc.yml lists {entry!r} but neither {entry}.ipynb nor {entry}.md exists in {root}")
            p = found[0]
        elif not (root / p).is_file():
            raise FileNotFoundError(f"_toc.yml lists {entry!r} but {root / p} does not exist")
        if p.suffix == ".ipynb":
            out.append(p)
    return out


def load_profile(root: Path, profile: str | os.PathLike) -> dict[str, Any]:
    """Read a parameters profile: a name under ``notebooks/params`` or a path."""
    p = Path(profile)
    if p.suffix not in (".yml", ".yaml"):
        p = root / "notebooks" / "params" / f"{profile}.yml"
    if not p.is_file():
        known = sorted(q.stem for q in (root / "notebooks" / "params").glob("*.yml"))
        raise FileNotFoundError(f"no parameters profile {str(profile)!r} (known: {', '.join(known)})")
    try:
        data = yaml.safe_load(p.read_text()) or {}
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ValueError(f"{p}: not a valid YAML parameters profile ({first})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{p}: expected a mapping of parameter names to values, got {type(data).__name__}")
    return data


def declared_parameters(notebook: Path) -> dict[str, Any]:
    """Names (and papermill's inferred info) declared in a notebook's ``parameters`` cell."""
    import papermill

    return dict(papermill.inspect_notebook(str(notebook)))


def _hide_injected(path: Path) -> None:
    import nbformat

    nb = nbformat.read(path, as_version=4)
    for cell in nb.cells:
        tags = cell.get("metadata", {}).get("tags", [])
        if INJECTED_TAG in tags and HIDE_TAG not in tags:
            tags.append(HIDE_TAG)
    nbformat.write(nb, path)


def _ipc_dir() -> str | None:
    """A short private folder for the kernel's sockets (POSIX), else None (TCP)."""
    if os.name != "posix":
        return None
    import tempfile

    return tempfile.mkdtemp(prefix="dynlcd-kernel-")


def _kernel_transport(sockets: str | None) -> dict[str, Any]:
    """papermill options that talk to the kernel over local IPC sockets.

    Local sockets in a private folder instead of TCP on localhost: nothing is
    exposed on the network, and the kernel does not warn about unencrypted TCP
    once per notebook. (Unix socket paths are limited to about 100 bytes, hence
    a folder under the temp directory, not the Jupyter runtime folder.)
    """
    if sockets is None:
        return {}
    from traitlets.config import Config

    return {"config": Config({"KernelManager": {"transport": "ipc", "ip": os.path.join(sockets, "k")}})}


def execute_notebook(
    root: Path,
    notebook: Path,
    out_dir: Path,
    parameters: dict[str, Any],
    *,
    timeout: int | None = None,
) -> RunResult:
    """Execute one notebook with papermill, keeping only declared parameters.

    The executed copy goes to ``out_dir / notebook`` (written to a fresh
    temporary name beside it and renamed, so a failed run never leaves a
    complete-looking file and a planted symlink is never followed; on failure
    the partial copy is kept as ``*.failed.ipynb`` for inspection). Only files
    listed in ``out_dir``'s marker (:func:`executed_folder`) are replaced.
    """
    import papermill
    from papermill.exceptions import PapermillExecutionError

    src = root / notebook
    declared = declared_parameters(src)
    params = {k: v for k, v in parameters.items() if k in declared}
    folder = executed_folder(root, out_dir)
    rel, failed = _output_names(notebook)
    folder.claim([rel, failed])  # nothing if execute_notebooks listed them already
    for stale in (rel, failed):
        folder.remove(stale)
    t0 = time.perf_counter()
    cpu0 = _cpu_seconds()
    error = None
    sockets = _ipc_dir()
    with folder.temp(rel, ".ipynb") as tmp:  # a fresh name beside the output, never a fixed one
        try:
            papermill.execute_notebook(
                str(src),
                str(tmp),
                parameters=params,
                cwd=str(src.parent),
                kernel_name="python3",
                progress_bar=False,
                log_output=False,
                execution_timeout=timeout,
                **_kernel_transport(sockets),
            )
        except PapermillExecutionError as exc:
            error = NotebookFailed(notebook, exc.exec_count, f"{exc.ename}: {exc.evalue}")
        except Exception as exc:  # kernel death, timeout, bad notebook
            error = NotebookFailed(notebook, None, f"{type(exc).__name__}: {exc}")
        finally:
            if sockets is not None:
                shutil.rmtree(sockets, ignore_errors=True)
        seconds = time.perf_counter() - t0
        cpu1 = _cpu_seconds()
        cpu = None if cpu0 is None or cpu1 is None else cpu1 - cpu0
        if error is not None:
            if tmp.stat().st_size:  # papermill wrote a partial copy: keep it for inspection
                folder.commit(tmp, failed)
            return RunResult(notebook, None, seconds, params, error, cpu)
        _hide_injected(tmp)
        dst = folder.commit(tmp, rel)
    return RunResult(notebook, dst, seconds, params, cpu_seconds=cpu)


#: Owner name in the marker of the folders ``dynlcd book execute`` writes executed notebooks into.
EXECUTE_OWNER = "dynlcd book execute"


def _output_names(notebook: Path) -> tuple[str, str]:
    """The executed copy and the kept partial copy of a failed run, relative to the executed folder."""
    rel = Path(notebook)
    return rel.as_posix(), rel.with_name(rel.stem + ".failed.ipynb").as_posix()


def executed_folder(root: Path, out_dir: str | os.PathLike):
    """The folder executed notebooks go to, as an :class:`dynlcd._io.OwnedFolder` of ``dynlcd book execute``.

    Absent, empty, marked by this command, or (written before markers listed
    files) inside the project's ``_build`` or a ``dynlcd book run`` folder;
    anything else is refused before a notebook runs.
    """
    from dynlcd._io import OwnedFolder, owner_of

    def older(p: Path) -> bool:
        return _inside_build(root, p) or owner_of(p.parent) == RUN_OWNER

    return OwnedFolder(out_dir, EXECUTE_OWNER, what="executed folder", legacy=older,
                       adopt=lambda name: name.endswith((".ipynb", TIMINGS_FILE)))


def _cpu_seconds() -> float | None:
    """User + system CPU seconds of this process and of its waited-for children (POSIX), else None.

    The kernel is a child process that papermill shuts down (and waits for)
    before returning, so the difference around one notebook is that
    notebook's CPU time, provided nothing else in this process runs
    children meanwhile (true in the book's workers and in the serial loop).
    """
    try:
        import resource
    except ImportError:  # Windows
        return None
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


#: File of :func:`execute_notebooks`' measured times, inside its output folder.
TIMINGS_FILE = "timings.json"


def read_timings(out_dir: Path, profile: str | os.PathLike) -> dict[str, dict[str, Any]]:
    """The last measured times per notebook for ``profile``: ``{"notebooks/x.ipynb": {"wall", "cpu", "ok"}}``.

    Empty when the file is missing or unreadable (a timing file is a hint,
    never a reason to fail).
    """
    path = Path(out_dir) / TIMINGS_FILE
    if not path.exists():
        return {}
    data = _timings_data(path)
    got = data.get("profiles", {}).get(_profile_key(profile), {})
    return {k: v for k, v in got.items() if isinstance(k, str) and isinstance(v, dict)}


def _timings_data(path: Path) -> dict:
    """``timings.json`` as ``{"profiles": {profile: {notebook: entry}}}``; a malformed file (hand-edited) is
    ignored with a warning, never a reason to fail."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        log.warning("%s: unreadable (%s); ignored (it only orders the notebooks)", path, type(exc).__name__)
        return {"profiles": {}}
    profiles = data.get("profiles") if isinstance(data, dict) else None
    if not isinstance(profiles, dict) or not all(isinstance(v, dict) for v in profiles.values()):
        log.warning("%s: not a {profiles: {profile: {notebook: times}}} mapping; ignored (it only orders the "
                    "notebooks)", path)
        return {"profiles": {}}
    return data


def _profile_key(profile: str | os.PathLike) -> str:
    p = Path(profile)
    return p.stem if p.suffix in (".yml", ".yaml") else str(profile)


def write_timings(out_dir: Path, profile: str | os.PathLike, results: Iterable[RunResult], *, folder=None) -> Path:
    """Merge ``results``' times into ``out_dir/timings.json`` (atomically), keyed by profile and notebook.

    Notebooks not in ``results`` keep their earlier entry, so running one
    notebook does not forget the others' times. A malformed file is replaced
    (with a warning). ``folder``: the :func:`executed_folder` of ``out_dir``.
    """
    if folder is None:
        from dynlcd._io import OwnedFolder

        folder = OwnedFolder(out_dir, EXECUTE_OWNER, what="executed folder")
    path = Path(out_dir) / TIMINGS_FILE
    data = _timings_data(path) if path.exists() else {"profiles": {}}
    prof = data["profiles"].setdefault(_profile_key(profile), {})
    for r in results:
        prof[r.notebook.as_posix()] = {"wall": round(r.seconds, 3),
                                       "cpu": None if r.cpu_seconds is None else round(r.cpu_seconds, 3),
                                       "ok": r.ok}
    data["note"] = "seconds per notebook of the last `dynlcd book execute` of each profile (wall; cpu = kernel + papermill)"
    return folder.write(TIMINGS_FILE, json.dumps(data, indent=1, sort_keys=True) + "\n")


def expected_seconds(root: Path, notebook: Path, timings: dict[str, dict[str, Any]], profile: str | os.PathLike) -> float | None:
    """A notebook's expected cost: the previous run's CPU (else wall) seconds, else its metadata hint.

    The hint is ``metadata.dynlcd.expected_seconds``, a number or a mapping
    from profile name to number. None when neither is known.
    """
    t = timings.get(notebook.as_posix())
    if isinstance(t, dict) and t.get("ok", True):
        for k in ("cpu", "wall"):
            v = t.get(k)
            if isinstance(v, (int, float)) and v >= 0:
                return float(v)
    try:
        hint = json.loads((root / notebook).read_text()).get("metadata", {}).get("dynlcd", {}).get("expected_seconds")
    except (OSError, ValueError, AttributeError):
        return None
    if isinstance(hint, dict):
        hint = hint.get(_profile_key(profile))
    return float(hint) if isinstance(hint, (int, float)) and not isinstance(hint, bool) and hint >= 0 else None


def longest_first(notebooks: list[Path], expected: dict[Path, float | None]) -> list[Path]:
    """Longest-processing-time order: notebooks by expected cost, longest first.

    A notebook without an estimate counts as the median of the known ones
    (a new notebook is neither assumed free nor the longest) and follows the
    known ones of that cost; other ties and the no-estimate case keep the
    TOC order.
    """
    known = sorted(v for v in expected.values() if v is not None)
    fill = known[len(known) // 2] if known else 0.0
    cost: dict[Path, tuple[float, int]] = {}
    for nb in notebooks:
        v = expected.get(nb)
        # on a tie a measured estimate goes first: with one hint, that notebook leads
        cost[nb] = (-fill, 1) if v is None else (-v, 0)
    return sorted(notebooks, key=lambda nb: cost[nb])   # sorted is stable: TOC order among ties


#: Environment variables that cap the threads of BLAS, OpenMP and torch.
THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS")


def threads_per_job(jobs: int, cpus: int | None = None) -> int:
    """CPU threads each of ``jobs`` concurrent kernels may use (at least 1)."""
    cpus = cpus or os.cpu_count() or 1
    return max(1, cpus // max(1, jobs))


def limit_threads(n: int) -> None:
    """Cap BLAS/OpenMP threads of this process's future children at ``n``.

    Run in each worker before papermill starts a kernel: the kernel inherits
    the environment, so numpy, OpenCV and torch in it start with ``n`` threads
    instead of one per core each, which oversubscribes the cores when several
    kernels run at once. A variable the user has already set is left alone.
    """
    for name in THREAD_ENV:
        os.environ.setdefault(name, str(n))


def execute_notebooks(
    root: Path,
    profile: str | os.PathLike = "full",
    *,
    out_dir: Path | None = None,
    only: Iterable[str] | None = None,
    overrides: dict[str, Any] | None = None,
    timeout: int | None = None,
    jobs: int = 1,
    on_start: Callable[[int, int, Path], None] | None = None,
    on_result: Callable[[int, int, RunResult], None] | None = None,
) -> list[RunResult]:
    """Execute every notebook of the TOC (or those named in ``only``).

    Parameters
    ----------
    root : Path
        Project root (see :func:`project_root`).
    profile : str or path
        Parameters profile name or YAML path.
    out_dir : Path, optional
        Where executed copies go; default ``root / "_build" / "executed"``.
    only : iterable of str, optional
        Notebook stems or paths to restrict to.
    overrides : dict, optional
        Parameters that take precedence over the profile.
    jobs : int
        Notebooks executed at once (each in its own kernel, with
        :func:`threads_per_job` BLAS/OpenMP threads). Notebooks marked
        ``after_all`` in their metadata run afterwards, one at a time.
        With several jobs the notebooks start longest first
        (:func:`longest_first` on :func:`expected_seconds`: the previous
        run's times in ``out_dir/timings.json``, else the notebook's
        ``metadata.dynlcd.expected_seconds``, else TOC order), so a long
        notebook does not start last and leave one core idle.
    on_start, on_result : callable, optional
        Progress callbacks ``(index, total, notebook_or_result)``.

    Returns
    -------
    list of RunResult
        One per notebook (TOC order); all notebooks are attempted even after a
        failure. Their wall and CPU seconds are merged into
        ``out_dir/timings.json`` (:func:`write_timings`).
    """
    from dynlcd._checks import check_int

    check_int(jobs, "jobs", minimum=1)
    if timeout is not None:
        check_int(timeout, "timeout", minimum=1, maximum=MAX_TIMEOUT)
    params = load_profile(root, profile)
    params.update(overrides or {})
    out_dir = out_dir or root / "_build" / "executed"
    notebooks = select_notebooks(root, only)
    check_overrides(root, notebooks, overrides or {})
    # the output folder and every name written into it are checked (and listed) before a notebook runs
    folder = executed_folder(root, out_dir)
    names = [n for nb in notebooks for n in _output_names(nb)] + [TIMINGS_FILE]
    folder.check(names)
    folder.clean_stale()
    folder.claim(names)
    index = {nb: i for i, nb in enumerate(notebooks, 1)}

    def started(nb: Path) -> None:
        if on_start:
            on_start(index[nb], len(notebooks), nb)

    def finished(res: RunResult) -> RunResult:
        log.info("%s: %s in %.1f s", res.notebook, "ok" if res.ok else "FAILED", res.seconds)
        if on_result:
            on_result(index[res.notebook], len(notebooks), res)
        return res

    # Notebooks that read the others' executed copies (the scorecard) run last.
    late = {nb for nb in notebooks if runs_after_all(root / nb)}
    first = [nb for nb in notebooks if nb not in late]
    last = [nb for nb in notebooks if nb in late]
    done: dict[Path, RunResult] = {}
    if jobs > 1 and len(first) > 1:
        previous = read_timings(out_dir, profile)
        first = longest_first(first, {nb: expected_seconds(root, nb, previous, profile) for nb in first})
        log.info("order (longest first): %s", ", ".join(nb.stem for nb in first))
        # Worker processes, not threads: papermill changes the process's working
        # directory while a notebook runs.
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        ctx = multiprocessing.get_context("spawn")
        threads = threads_per_job(jobs)
        log.info("%d notebooks at a time, %d thread(s) each", jobs, threads)
        with ProcessPoolExecutor(
            max_workers=jobs, mp_context=ctx, initializer=limit_threads, initargs=(threads,)
        ) as pool:
            futures = {}
            for nb in first:
                futures[pool.submit(execute_notebook, root, nb, out_dir, params, timeout=timeout)] = nb
            pending = list(first)
            for nb in pending[:jobs]:
                started(nb)
            announced = min(jobs, len(pending))
            for fut in as_completed(futures):
                res = finished(fut.result())
                done[res.notebook] = res
                if announced < len(pending):
                    started(pending[announced])
                    announced += 1
    else:
        for nb in first:
            started(nb)
            done[nb] = finished(execute_notebook(root, nb, out_dir, params, timeout=timeout))
    for nb in last:
        started(nb)
        done[nb] = finished(execute_notebook(root, nb, out_dir, params, timeout=timeout))
    results = [done[nb] for nb in notebooks]
    write_timings(out_dir, profile, results, folder=folder)
    return results


#: Longest per-cell timeout accepted (seconds): a week.
MAX_TIMEOUT = 7 * 24 * 3600


def select_notebooks(root: Path, only: Iterable[str] | None = None) -> list[Path]:
    """The TOC notebooks, or those whose stems ``only`` names (an unknown one is refused)."""
    notebooks = toc_notebooks(root)
    if only:
        wanted = {Path(o).stem for o in only}
        unknown = wanted - {n.stem for n in notebooks}
        if unknown:
            raise ValueError(f"not in _toc.yml: {', '.join(sorted(unknown))}")
        notebooks = [n for n in notebooks if n.stem in wanted]
    return notebooks


def check_overrides(root: Path, notebooks: Iterable[Path], overrides: dict[str, Any], what: str = "-p") -> None:
    """Refuse an override that none of ``notebooks`` declares (a typo would silently run on defaults)."""
    if not overrides:
        return
    notebooks = list(notebooks)
    declared: set[str] = set()
    for nb in notebooks:
        declared |= set(declared_parameters(root / nb))
    unknown = [k for k in overrides if k not in declared]
    if unknown:
        import difflib

        close = difflib.get_close_matches(unknown[0], sorted(declared), n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        which = ", ".join(nb.stem for nb in notebooks[:3]) + (" ..." if len(notebooks) > 3 else "")
        raise ValueError(f"{what} {unknown[0]}: no parameter of that name in {which} (see `dynlcd book params`){hint}")


def runs_after_all(notebook: Path) -> bool:
    """True when the notebook's metadata says ``{"dynlcd": {"after_all": true}}``."""
    meta = json.loads(notebook.read_text()).get("metadata", {})
    return bool(meta.get("dynlcd", {}).get("after_all", False))


#: Owner name of the staged sources folder (``_build/src``).
STAGE_OWNER = "dynlcd book build"


def stage_sources(root: Path, executed_dir: Path, stage_dir: Path) -> Path:
    """Copy the book sources into ``stage_dir``, notebooks replaced by executed copies.

    ``stage_dir`` is replaced only when it is this step's own (its marker, or the staged layout of a build made
    before markers: ``_config.yml``, ``_toc.yml`` and ``book/``); any other non-empty folder is refused.
    """
    from dynlcd._io import mark_owned, remove_owned

    def staged_before(folder: Path) -> bool:
        return (folder / "_config.yml").is_file() and (folder / "_toc.yml").is_file() and (folder / "book").is_dir()

    remove_owned(stage_dir, STAGE_OWNER, legacy=staged_before)
    stage_dir.mkdir(parents=True)
    mark_owned(stage_dir, STAGE_OWNER)
    for name in ("_config.yml", "_toc.yml"):
        shutil.copy2(root / name, stage_dir / name)
    shutil.copytree(root / "book", stage_dir / "book")
    for nb in toc_notebooks(root):
        executed = executed_dir / nb
        if not executed.is_file():
            raise FileNotFoundError(
                f"{nb} has not been executed ({executed} missing): run `dynlcd book execute` first"
            )
        (stage_dir / nb).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(executed, stage_dir / nb)
    return stage_dir


def _jupyter_book() -> Path:
    exe = Path(sys.executable).with_name("jupyter-book")
    if exe.is_file():
        return exe
    found = shutil.which("jupyter-book")
    if found is None:
        raise FileNotFoundError("jupyter-book is not installed: pip install -e '.[book]'")
    return Path(found)


def build_book(root: Path, *, strict: bool = True, executed_dir: Path | None = None) -> Path:
    """Render the executed notebooks into ``root/_build/html`` with jupyter-book.

    ``strict`` turns every Sphinx warning (a broken reference, a missing
    citation) into an error, as the QuantEcon lectures do.
    """
    executed_dir = executed_dir or root / "_build" / "executed"
    stage = stage_sources(root, executed_dir, root / "_build" / "src")
    exe = _jupyter_book()
    cmd = [str(exe), "build", str(stage), "--path-output", str(root)]
    if strict:
        cmd += ["-W", "-n", "--keep-going"]
    log.info("running %s", " ".join(cmd))
    proc = subprocess.run(cmd, cwd=root)
    if proc.returncode != 0:
        raise RuntimeError(f"jupyter-book build failed (exit {proc.returncode})")
    index = root / "_build" / "html" / "index.html"
    if not index.is_file():
        raise RuntimeError(f"jupyter-book finished but {index} is missing")
    return index


#: Owner name in the marker of the folders ``dynlcd book run`` writes.
RUN_OWNER = "dynlcd book run"


def _inside_build(root: Path, path: Path) -> bool:
    """``path`` lies inside the project's own ``_build`` folder."""
    try:
        Path(path).resolve().relative_to((Path(root) / "_build").resolve())
    except ValueError:
        return False
    return True


def prepare_run_dir(root: Path, out: str | os.PathLike | None, stem: str) -> Path:
    """The output folder of ``dynlcd book run``, checked and marked before anything runs.

    Default ``root/_build/run/STEM``. An explicit ``out`` must be absent,
    empty, or a folder this command wrote earlier (its marker); a file or
    another non-empty folder is refused (``dynlcd._io.OutputFolderError``)
    so nothing of the user's is ever replaced.
    """
    from dynlcd._io import check_output_dir, mark_owned

    out = Path(out) if out else Path(root) / "_build" / "run" / stem
    check_output_dir(out, RUN_OWNER, what="--out", replace=False, legacy=lambda p: _inside_build(root, p))
    out.mkdir(parents=True, exist_ok=True)
    mark_owned(out, RUN_OWNER)
    return out


def render_page(root: Path, executed: Path, out_dir: Path) -> Path:
    """Render one executed notebook as a standalone HTML page (no re-execution).

    The page uses the book's ``_config.yml`` (offline MathJax, citations).
    Returns the path of the page's HTML file.
    """
    from dynlcd._io import mark_owned, owner_of, remove_owned

    exe = _jupyter_book()
    stage = out_dir / "src"
    # replaced only when this command wrote it (its marker, or an unmarked copy inside a run folder of ours)
    remove_owned(stage, RUN_OWNER, legacy=lambda p: owner_of(p.parent) == RUN_OWNER or _inside_build(root, p))
    (stage / "book").mkdir(parents=True)
    mark_owned(stage, RUN_OWNER)
    shutil.copy2(root / "book" / "references.bib", stage / "book" / "references.bib")
    page = stage / executed.name
    shutil.copy2(executed, page)
    cmd = [str(exe), "build", str(page), "--config", str(root / "_config.yml"), "--path-output", str(out_dir)]
    proc = subprocess.run(cmd, cwd=stage, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"rendering {executed.name} failed:\n{proc.stdout[-2000:]}{proc.stderr[-2000:]}")
    pages = sorted((out_dir / "_build" / "_page").glob(f"*{page.stem}/html/{page.stem}.html"))
    if not pages:
        raise RuntimeError(f"jupyter-book finished but no {page.stem}.html under {out_dir / '_build' / '_page'}")
    return pages[-1]


def notebook_parameters(root: Path) -> dict[str, dict[str, dict[str, str]]]:
    """Every TOC notebook's parameters: ``{stem: {name: {"default", "type", "help"}}}``.

    Read from the ``parameters`` cells (papermill's inspection), so the list
    cannot go stale.
    """
    out = {}
    for nb in toc_notebooks(root):
        params = declared_parameters(root / nb)
        out[nb.stem] = {
            name: {"default": str(p.get("default", "")), "type": str(p.get("inferred_type_name", "")),
                   "help": str(p.get("help", ""))}
            for name, p in params.items()
        }
    return out
