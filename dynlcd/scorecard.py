"""Claims of the papers beside our numbers, recorded by the executed notebooks.

A notebook calls :func:`claim` for each paper number it reproduces. The call
displays one line in the notebook (so the reader sees it where it is computed)
and attaches a machine-readable copy to the cell's output under the
:data:`MIME` type. :func:`collect` reads those copies back from executed
notebooks, so the book's scorecard is generated from what ran, never typed.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from pathlib import Path

__all__ = ["Claim", "claim", "collect", "counts", "to_markdown", "load_inventory", "unmeasured", "STATUSES", "MIME",
           "paper_value", "result_box"]

#: MIME type of the machine-readable copy of a claim in a cell's output.
MIME = "application/vnd.dynlcd.claim+json"
#: The verdicts a claim can have ("inconclusive": the interval of a difference spans zero, or nothing to judge).
STATUSES = ("reproduced", "differs", "inconclusive", "not reproducible here")
#: The papers, by their numbers (seed 001, 002 and 004).
PAPERS = ("001", "002", "004")


@dataclass(frozen=True)
class Claim:
    """One claim of a paper and what we measured.

    Attributes
    ----------
    paper : str
        ``"001"``, ``"002"`` or ``"004"`` (the paper's number).
    item : str
        Where the claim is, e.g. ``"Table 3, fused, AP"`` or ``"Eq. 2"``.
    paper_value : str
        The paper's number or statement, as printed.
    ours : str
        Our number or finding.
    data : str
        The data ours ran on.
    settings : str
        The exact settings (profile, sizes, seeds).
    status : str
        One of :data:`STATUSES`.
    why : str
        Required unless ``status == "reproduced"``: why it differs or cannot run.
    notebook : str
        Filled by :func:`collect` from the notebook the claim came from.
    """

    paper: str
    item: str
    paper_value: str
    ours: str
    data: str
    settings: str
    status: str
    why: str = ""
    notebook: str = ""

    def __post_init__(self):
        if self.paper not in PAPERS:
            raise ValueError(f"paper: expected '001', '002' or '004', got {self.paper!r}")
        if self.status not in STATUSES:
            raise ValueError(f"status: expected one of {STATUSES}, got {self.status!r}")
        if self.status != "reproduced" and not self.why.strip():
            raise ValueError(f"why: required when status is {self.status!r} ({self.item})")


def _fmt(value) -> str:
    if isinstance(value, float):
        return "nan" if math.isnan(value) else f"{value:.4g}"
    return str(value)


def claim(paper: str, item: str, *, paper_value, ours, data: str, settings: str, status: str, why: str = "") -> Claim:
    """Record one claim: display it, and attach it to the cell output for :func:`collect`.

    Numbers are formatted with 4 significant digits; pass strings to control
    the text. Returns the :class:`Claim`.
    """
    c = Claim(paper, item, _fmt(paper_value), _fmt(ours), data, settings, status, why)
    text = f"**[{c.paper} · {c.item}]** paper: {c.paper_value} · ours: {c.ours} · {c.status}"
    if c.why:
        text += f" ({c.why})"
    try:
        from IPython.display import display

        display({"text/markdown": text, "text/plain": text, MIME: asdict(c)}, raw=True)
    except ImportError:  # outside IPython: nothing to attach to
        pass
    return c


def collect(notebooks: Iterable[Path]) -> list[Claim]:
    """Read every claim attached to the outputs of executed notebooks, in order."""
    out = []
    for path in notebooks:
        nb = json.loads(Path(path).read_text())
        for cell in nb.get("cells", []):
            for output in cell.get("outputs", []):
                data = output.get("data", {}).get(MIME)
                if data is not None:
                    fields = dict(data)
                    fields["notebook"] = Path(path).stem
                    out.append(Claim(**fields))
    return out


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def to_markdown(claims: Iterable[Claim]) -> str:
    """A Markdown table of claims: item, paper, ours, status (with why), data, settings, notebook."""
    rows = ["| item | paper | ours | status | data | settings | notebook |", "|---|---|---|---|---|---|---|"]
    for c in claims:
        status = c.status if not c.why else f"{c.status}: {c.why}"
        rows.append("| " + " | ".join(_cell(x) for x in (
            c.item, c.paper_value, c.ours, status, c.data, c.settings, f"{{doc}}`{c.notebook}`")) + " |")
    return "\n".join(rows)


def counts(claims: Iterable[Claim]) -> dict[str, dict[str, int]]:
    """``{paper: {status: count}}`` over the claims."""
    out: dict[str, dict[str, int]] = {}
    for c in claims:
        per = out.setdefault(c.paper, {s: 0 for s in STATUSES})
        per[c.status] += 1
    return out


def load_inventory(path: str | Path) -> list[dict]:
    """Read the papers' claim inventory (``book/claims.yml``).

    Each entry has ``paper``, ``item``, ``paper_value`` and ``match``, a
    regular expression on the ``item`` of recorded claims.
    """
    import re

    import yaml

    path = Path(path)
    entries = yaml.safe_load(path.read_text()) or []
    if not isinstance(entries, list):
        raise ValueError(f"{path}: expected a list of claims, got {type(entries).__name__}")
    for k, e in enumerate(entries):
        missing = {"paper", "item", "paper_value", "match"} - set(e)
        if missing:
            raise ValueError(f"{path}: entry {k} lacks {sorted(missing)}")
        if e["paper"] not in PAPERS:
            raise ValueError(f"{path}: entry {k}: paper must be '001', '002' or '004', got {e['paper']!r}")
        try:
            re.compile(e["match"])
        except re.error as exc:
            raise ValueError(f"{path}: entry {k}: bad match pattern {e['match']!r}: {exc}") from exc
    return entries


def unmeasured(inventory: list[dict], claims: Iterable[Claim]) -> list[dict]:
    """Inventory entries that no recorded claim of the same paper matches."""
    import re

    claims = list(claims)
    return [e for e in inventory
            if not any(c.paper == e["paper"] and re.search(e["match"], c.item) for c in claims)]


def paper_value(paper: str, item: str, *, path: str | Path | None = None) -> str:
    """The paper's value of one entry of the claim inventory (``book/claims.yml``).

    Parameters
    ----------
    paper : str
        ``"001"``, ``"002"`` or ``"004"``.
    item : str
        The entry's ``item`` text, or a prefix that picks exactly one entry.
    path : path, optional
        The inventory; default ``<project>/book/claims.yml``.

    Raises
    ------
    ValueError
        No entry, or more than one, of ``paper`` starts with ``item``.
    """
    if path is None:
        from dynlcd.book import project_root

        path = project_root() / "book" / "claims.yml"
    entries = [e for e in load_inventory(path) if e["paper"] == paper]
    exact = [e for e in entries if e["item"] == item]
    hits = exact or [e for e in entries if e["item"].startswith(item)]
    if len(hits) != 1:
        raise ValueError(f"item: expected one claim of paper {paper} in {path} starting with {item!r}, "
                         f"found {len(hits)}")
    return str(hits[0]["paper_value"])


def result_box(claims: Iterable[Claim], *, title: str = "Result", note: str = "") -> str:
    """A page's opening "Result" box: per claim the paper's value, ours, the verdict and why.

    Displays a MyST admonition (rendered by the book) and returns its text.
    """
    lines = [f":::{{admonition}} {title}", ":class: tip", ""]
    for c in claims:
        why = f" — {c.why}" if c.why else ""
        lines.append(f"- **{c.item}** — paper: {c.paper_value}; ours: {c.ours}; **{c.status}**{why}")
    if note:
        lines += ["", note]
    lines.append(":::")
    text = "\n".join(lines)
    try:
        from IPython.display import Markdown, display

        display(Markdown(text))
    except ImportError:
        pass
    return text
