"""A failure-gallery folder of any experiment: a static ``index.html`` and one PNG per case, in an owned folder.

The run-folder gallery (:mod:`dynlcd.viz.gallery`) writes inside ``RUN_DIR``;
experiments that are not ``dynlcd run`` folders (sequence matching, the
Bayes filter) write their gallery here instead: a results folder of its own,
marked with the project's ownership marker (:func:`dynlcd._io.mark_owned`,
tool :data:`TOOL`, listing every file the gallery wrote). :func:`write_page`
refuses a folder that exists, is not empty and is not marked by the gallery;
every file is written atomically; PNGs of an earlier gallery in the same
folder (listed in its marker) are removed, nothing else is.

:func:`show_page` displays a written page in a notebook as a collapsed
``<details>`` block with the images embedded (so the book shows it).
"""

from __future__ import annotations

import base64
import html
import json
import logging
import re
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["TOOL", "PageCase", "failure_cases", "write_page", "show_page", "embedded_block"]

log = logging.getLogger(__name__)

#: Owner name in the folder's marker.
TOOL = "dynlcd gallery"


@dataclass
class PageCase:
    """One case of a gallery page.

    Attributes
    ----------
    section : str
        Heading the case is listed under (``"Top false positives"``, ``"Worst misses"``).
    name : str
        PNG file name (``[A-Za-z0-9_.-]``, ending ``.png``).
    png : bytes
        The figure.
    facts : list of (str, str)
        The numbers shown beside it.
    """

    section: str
    name: str
    png: bytes
    facts: list = field(default_factory=list)


#: Section headings of a failure gallery, by case kind.
SECTIONS = {"false positive": "Top false positives", "miss": "Worst misses"}


def failure_cases(cases, label, figure, facts) -> list[PageCase]:
    """Page cases of false positives and misses, numbered per kind.

    Parameters
    ----------
    cases : list of dict
        Each with ``"kind"``: ``"false positive"`` or ``"miss"``.
    label, figure, facts : callable
        ``label(case) -> str`` ends the file name (``fp_00_<label>.png``),
        ``figure(case) -> bytes`` is the PNG, ``facts(case) -> list of (str, str)``.
    """
    out, count = [], {kind: 0 for kind in SECTIONS}
    for c in cases:
        tag = "fp" if c["kind"] == "false positive" else "miss"
        name = f"{tag}_{count[c['kind']]:02d}_{label(c)}.png"
        count[c["kind"]] += 1
        out.append(PageCase(SECTIONS[c["kind"]], name, figure(c), facts(c)))
    return out


def _check_name(name: str) -> None:
    ok = name.endswith(".png") and name.replace("_", "").replace("-", "").replace(".", "").isalnum()
    if not ok or name.startswith("."):
        raise ValueError(f"case name: expected [A-Za-z0-9_.-]+.png, got {name!r}")


def _html(title: str, head: str, sections: list[str], cases: list[PageCase], empty: dict) -> str:
    parts = ["<!DOCTYPE html><html><head><meta charset='utf-8'>", f"<title>{html.escape(title)}</title>",
             "<style>body{font-family:sans-serif;margin:1em;max-width:1100px}td{padding:1px 8px}</style>"
             "</head><body>", f"<h1>{html.escape(title)}</h1>", f"<p>{head}</p>"]
    for sec in sections:
        sel = [c for c in cases if c.section == sec]
        parts.append(f"<h2>{html.escape(sec)} ({len(sel)} shown)</h2>")
        if not sel:
            parts.append(f"<p>{html.escape(empty.get(sec, 'none'))}</p>")
        for c in sel:
            rows = "".join(f"<tr><td>{html.escape(str(k))}</td><td>{html.escape(str(v))}</td></tr>" for k, v in c.facts)
            parts.append(f"<div class='case' style='border:1px solid #ccc;margin:0.8em 0;padding:0.5em'>"
                         f"<img src='{c.name}' style='max-width:100%' alt='{html.escape(c.name)}'>"
                         f"<table style='font-size:0.9em'>{rows}</table></div>")
    parts.append("</body></html>")
    return "\n".join(parts)


#: File names a gallery writes (and in a folder of an older gallery, the only ones it adopts).
_GALLERY_NAME = re.compile(r"(?:fp|miss)_\d{2,}_[A-Za-z0-9_.-]+\.png|index\.html|gallery\.json")


def is_gallery_name(name: str) -> bool:
    return _GALLERY_NAME.fullmatch(name) is not None


def older_gallery(folder: Path) -> bool:
    """A folder an older gallery wrote (its ``gallery.json``, from before the marker listed files)."""
    man = folder / "gallery.json"
    return man.is_file() and not man.is_symlink()


def write_page(out_dir, title: str, head_html: str, cases: list[PageCase], *,
               sections=("Top false positives", "Worst misses"), empty: dict | None = None,
               manifest: dict | None = None, what: str = "gallery folder") -> Path:
    """Write ``out_dir/index.html`` and the cases' PNGs; return the page's path.

    The folder is an :class:`dynlcd._io.OwnedFolder` of :data:`TOOL`: every
    file name is listed in its marker before it is written, PNGs of an
    earlier gallery that the marker lists are removed, and nothing else is
    touched. In a folder of an older gallery (a ``gallery.json``, no marker)
    only files named like the gallery's own (``fp_NN_*.png``,
    ``miss_NN_*.png``, ``index.html``, ``gallery.json``) are adopted; the file
    list inside ``gallery.json`` is never trusted. A run interrupted half-way
    leaves a folder the next run recognises and completes.

    Parameters
    ----------
    out_dir : path
        A new folder, an empty one, or one this function wrote before.
    title : str
    head_html : str
        The summary paragraph (HTML; escape what you put in it).
    cases : list of PageCase
    sections : sequence of str
        Section order; every case's ``section`` must be one of them.
    empty : dict, optional
        Text shown for a section without cases.
    manifest : dict, optional
        Content of ``gallery.json`` (default: the title and every case's section, name and facts).
    what : str
        The folder's name in error messages.

    Raises
    ------
    dynlcd._io.OutputFolderError
        ``out_dir`` is a file, a symlink, or a non-empty folder the gallery did not write; or a
        file the page would write exists and is not one the gallery wrote.
    ValueError
        A case name that is not a plain PNG file name, a duplicate, or an unknown section.
    """
    from dynlcd._io import OwnedFolder, listdir_names

    out = Path(out_dir)
    names = [c.name for c in cases]
    for c in cases:
        _check_name(c.name)
        if c.section not in sections:
            raise ValueError(f"case {c.name}: section {c.section!r} is not one of {list(sections)}")
    if len(set(names)) != len(names):
        raise ValueError(f"cases: duplicate file names in {names}")
    folder = OwnedFolder(out, TOOL, what=what, legacy=older_gallery, adopt=is_gallery_name)
    folder.clean_stale()
    earlier = {n for n in folder.files if is_gallery_name(n)}
    if folder.legacy:
        earlier |= {n for n in listdir_names(out) if is_gallery_name(n)}
    page = set(names) | {"index.html", "gallery.json"}
    folder.claim(sorted(page | earlier))  # listed before anything is written (an interrupted run stays ours)
    for c in cases:
        folder.write(c.name, c.png)
    folder.write("index.html", _html(title, head_html, list(sections), cases, empty or {}))
    if manifest is None:
        manifest = {"title": title, "cases": [{"section": c.section, "name": c.name,
                                               "facts": [list(f) for f in c.facts]} for c in cases]}
    folder.write("gallery.json", json.dumps(manifest, indent=1, default=lambda x: None))
    stale = sorted(earlier - page)  # our own PNGs of an earlier gallery
    for name in stale:
        folder.remove(name)
    folder.release(stale)
    log.info("gallery: %s (%d cases)", out / "index.html", len(cases))
    return out / "index.html"


def embedded_block(page, summary: str, *, expanded: bool = False) -> str:
    """The page's body as a collapsed ``<details>`` block, PNGs re-encoded as embedded JPEGs."""
    from dynlcd._io import read_marker
    from dynlcd.viz.gallery import _jpeg

    page = Path(page)
    text = page.read_text()
    files = (read_marker(page.parent) or {}).get("files", [])
    for name in files if isinstance(files, list) else []:
        if isinstance(name, str) and name.endswith(".png") and is_gallery_name(name):  # inside the folder only
            data = base64.b64encode(_jpeg((page.parent / name).read_bytes())).decode()
            text = text.replace(f"src='{name}'", f"src='data:image/jpeg;base64,{data}'")
    body = text.split("<body>", 1)[-1].rsplit("</body>", 1)[0]
    body = body.split("</h1>", 1)[-1]
    return (f"<details{' open' if expanded else ''}><summary><b>{html.escape(summary)}</b> (static page: "
            f"{html.escape(str(page))})</summary>{body}</details>")


def show_page(page, summary: str = "Failure gallery", *, expanded: bool = False) -> Path:
    """Display a written page in a notebook, collapsed (images embedded); returns ``page``."""
    block = embedded_block(page, summary, expanded=expanded)
    try:
        from IPython.display import HTML, display

        display(HTML(block))
    except ImportError:  # outside IPython: the page on disk is the result
        pass
    return Path(page)
