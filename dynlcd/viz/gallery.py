"""A failure gallery of a run folder: the top false positives and the worst misses, with their evidence.

For a folder written by ``dynlcd run`` (:func:`dynlcd.pipeline.write_run`),
:func:`write_gallery` writes ``RUN_DIR/gallery/index.html`` and one PNG per
case: **query | retrieved | true match** side by side (camera image and BEV
where the dataset has both), and beside it the ground-truth distance between
query and retrieved place, the score and its rank among all queries, the
rank of the nearest true match in the retrieval list, the inlier counts, and
the share of moving and parked-vehicle LiDAR points in each frame (when the
dataset has SemanticKITTI-style labels). The page is static: open it in a
browser, no Jupyter needed.

Which cases:

* **false positives**: queries whose final candidate is not a true match,
  most confident first (the ones that end the run at 100 % precision);
* **misses**: queries with a true loop that are not recovered at the
  recall-at-100 %-precision threshold (and are not already false positives),
  worst first: the true match ranked lowest in the retrieval list (or not
  retrieved at all), then the lowest score.

The gallery writes only inside ``RUN_DIR/gallery/``, atomically (a fresh
temporary name, then ``os.replace``), and records what it wrote in
``gallery/gallery.json``; it refuses to write over a file it did not write.

In a notebook, ``dynlcd.viz.gallery.show(run_dir)`` writes the gallery and
displays it inline, collapsed (images embedded, so the book shows it too).
"""

from __future__ import annotations

import base64
import html
import io
import json
import logging
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["GalleryCase", "gallery_cases", "write_gallery", "show_gallery", "show_result", "PARKED_CLASSES", "GALLERY_DIR"]

log = logging.getLogger(__name__)

#: Sub-folder of the run folder the gallery is written to.
GALLERY_DIR = "gallery"
_MANIFEST = "gallery.json"
#: Most cases of one kind a gallery shows, and its PNG resolution range (dpi).
MAX_CASES = 500
MIN_DPI, MAX_DPI = 20, 600
#: SemanticKITTI classes of (static) vehicles: parked car, bicycle, bus, motorcycle, on-rails, truck, other vehicle.
PARKED_CLASSES = (10, 11, 13, 15, 16, 18, 20)


@dataclass
class GalleryCase:
    """One false positive or miss of a run.

    Attributes
    ----------
    kind : str
        ``"false positive"`` or ``"miss"``.
    query, retrieved, true_match : int
        Frame indices within the run (``-1``: none).
    retrieved_correct : bool
        The retrieved frame is a true match (a miss then only lacks the score to be accepted).
    distance_m : float
        Ground-truth distance between query and retrieved place (m; NaN if none).
    true_distance_m : float
        Between query and its nearest true match.
    score : float
        The query's final score; ``score_rank`` its rank among all queries (1 = most confident).
    score_rank : int
    true_rank : int or None
        1-based rank of the nearest true match in the retrieval list (None: not retrieved).
    inliers : int or None
        RANSAC inliers of the retrieved candidate (None: not checked).
    true_inliers : int or None
        Of the nearest true match, when it was among the geometrically checked candidates.
    tier : int
        Verification tier of the retrieved candidate (2 consistent, 1 verified, 0 unverified).
    shares : dict
        Frame index → ``{"moving": float, "parked": float}`` (only when labels exist).
    image : str
        File name of the PNG (set by :func:`write_gallery`).
    """

    kind: str
    query: int
    retrieved: int
    true_match: int
    retrieved_correct: bool
    distance_m: float
    true_distance_m: float
    score: float
    score_rank: int
    true_rank: int | None
    inliers: int | None
    true_inliers: int | None
    tier: int
    shares: dict = field(default_factory=dict)
    image: str = ""


def _truth(record: dict, arrays: dict):
    from dynlcd.groundtruth import loop_pairs

    conv = record.get("meta", {}).get("convention") or {}
    try:
        return loop_pairs(arrays["positions"], radius=conv["radius"], min_gap=conv["min_gap"],
                          causal=conv.get("causal", True), frame_ids=arrays.get("frame_ids"))
    except KeyError as exc:
        raise ValueError(f"run.json: meta.convention lacks {exc} (needed to rebuild the ground truth)") from None


def gallery_cases(run_dir, *, n_false: int = 8, n_miss: int = 8) -> tuple[list[GalleryCase], dict]:
    """The top false positives and worst misses of a run folder.

    Parameters
    ----------
    run_dir : path
        Folder written by ``dynlcd run`` (checked by :func:`dynlcd.pipeline.read_run`).
    n_false, n_miss : int
        How many of each.

    Returns
    -------
    cases : list of GalleryCase
    summary : dict
        ``record`` (run.json), ``threshold`` (of recall at 100 % precision),
        ``metrics`` (:func:`dynlcd.metrics.summary`), ``n_false_total``, ``n_miss_total``.
    """
    from dynlcd import metrics
    from dynlcd._checks import check_int
    from dynlcd.pipeline import read_run

    check_int(n_false, "n_false", minimum=0)
    check_int(n_miss, "n_miss", minimum=0)
    record, A = read_run(run_dir)
    truth = _truth(record, A)
    q, best, score = A["queries"], A["best"], A["score"]
    s, correct, has = metrics.per_query(best, score, truth, queries=q)
    r100, thr = metrics.recall_at_full_precision(s, correct, has, return_threshold=True)
    pos = np.asarray(A["positions"], float)
    finite = np.isfinite(s)
    order = np.argsort(-np.where(finite, s, -np.inf), kind="mergesort")
    score_rank = np.empty(len(s), np.int64)
    score_rank[order] = np.arange(1, len(s) + 1)

    def case(kind, r):
        qi, b = int(q[r]), int(best[r])
        tm = truth.matches(qi)
        t = int(tm[np.argmin(np.linalg.norm(pos[tm] - pos[qi], axis=1))]) if len(tm) else -1
        hits = np.flatnonzero(truth.is_match(np.full(A["indices"].shape[1], qi), A["indices"][r])) if len(tm) else np.zeros(0, np.int64)
        true_rank = int(hits[0]) + 1 if len(hits) else None
        ranked = A["ranked"][r]
        inl = int(A["inliers"][r, 0]) if b >= 0 and ranked[0] == b else None
        k_true = np.flatnonzero(truth.is_match(np.full(len(ranked), qi), ranked))
        t_inl = int(A["inliers"][r, k_true[0]]) if len(k_true) else None
        return GalleryCase(kind, qi, b, t, bool(correct[r]), float(np.linalg.norm(pos[b] - pos[qi])) if b >= 0 else float("nan"),
                           float(np.linalg.norm(pos[t] - pos[qi])) if t >= 0 else float("nan"),
                           float(s[r]), int(score_rank[r]), true_rank, inl, t_inl,
                           int(A["tiers"][r, 0]) if b >= 0 else -1)

    fp = np.flatnonzero(finite & ~correct)
    fp = fp[np.argsort(-s[fp], kind="mergesort")]
    shown_fp = fp[: int(n_false)]
    recovered = correct & (s >= thr)
    miss = np.flatnonzero(has & ~recovered & ~np.isin(np.arange(len(s)), shown_fp))
    cases = [case("false positive", r) for r in shown_fp]
    mc = [case("miss", r) for r in miss]
    mc.sort(key=lambda c: (-(c.true_rank if c.true_rank is not None else 10**9), c.score))
    cases += mc[: int(n_miss)]
    summary = dict(record=record, threshold=float(thr), metrics=metrics.summary(s, correct, has),
                   n_false_total=int(len(fp)), n_miss_total=int(len(miss)), recall_at_full_precision=float(r100))
    return cases, summary


# --------------------------------------------------------------------------- frames


class _Frames:
    """The run's dataset, opened again to draw frames (None fields when it cannot be read)."""

    def __init__(self, record: dict, dataset=None):
        self.ds = dataset
        meta = record.get("meta", {})
        self.start = int((meta.get("frames") or [0])[0])
        self.bev = record.get("config", {}).get("bev", "default")
        if self.ds is None:
            self.ds = self._open(meta)

    @staticmethod
    def _open(meta):
        name, root, seq = meta.get("dataset"), meta.get("root"), meta.get("sequence")
        if name == "in-memory":
            return None
        if not root or not Path(root).exists():
            log.warning("gallery: dataset root %r not found; drawing without images", root)
            return None
        try:
            if name == "kitti":
                from dynlcd.datasets.kitti import KittiOdometry

                return KittiOdometry(root, seq, strict=False)
            if name == "kitti360":
                from dynlcd.datasets.kitti360 import Kitti360

                return Kitti360(root, seq)
        except (OSError, ValueError) as exc:
            log.warning("gallery: cannot open %s %s (%s); drawing without images", name, root, exc)
            return None
        log.warning("gallery: unknown dataset %r; drawing without images", name)
        return None

    def get(self, i: int) -> dict:
        out: dict[str, Any] = {"camera": None, "bev": None, "shares": None}
        if self.ds is None or i < 0:
            return out
        try:
            f = self.ds[self.start + int(i)]
        except (OSError, ValueError, IndexError) as exc:
            log.warning("gallery: frame %d unreadable (%s)", i, exc)
            return out
        cam = getattr(f, "image_2", None)
        out["camera"] = cam if cam is not None else getattr(f, "image_0", None)
        scan = getattr(f, "scan", None)
        if scan is not None:
            from dynlcd.bev import BevConfig, point_cloud_to_bev

            try:
                out["bev"] = point_cloud_to_bev(scan, BevConfig.preset(self.bev)).image
            except KeyError:
                out["bev"] = point_cloud_to_bev(scan).image
        labels = getattr(f, "labels", None)
        if labels is not None and len(labels):
            sem = np.asarray(labels, np.uint32) & 0xFFFF
            out["shares"] = {"moving": float(np.mean((sem >= 252) & (sem <= 259))),
                             "parked": float(np.mean(np.isin(sem, PARKED_CLASSES)))}
        return out


# --------------------------------------------------------------------------- drawing and writing


def _fmt(v, unit="") -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return "–" if not np.isfinite(v) else f"{v:.2f}{unit}"
    return f"{v}{unit}"


def _figure(case: GalleryCase, frames: dict[int, dict], dpi: int) -> bytes:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    cols = [("query", case.query), ("retrieved", case.retrieved), ("true match", case.true_match)]
    rows = [k for k in ("camera", "bev") if any(frames[i][k] is not None for _, i in cols if i >= 0)] or ["none"]
    fig = Figure(figsize=(9.0, 2.4 * len(rows) + 0.4), dpi=dpi, constrained_layout=True)
    FigureCanvasAgg(fig)
    axs = np.asarray(fig.subplots(len(rows), 3, squeeze=False))
    for c, (label, i) in enumerate(cols):
        for r, kind in enumerate(rows):
            ax = axs[r, c]
            ax.set_xticks([])
            ax.set_yticks([])
            img = frames[i][kind] if i >= 0 and kind in ("camera", "bev") else None
            if img is not None:
                img = np.asarray(img)
                ax.imshow(np.clip(img, 0, 1) if img.dtype.kind == "f" else img,
                          cmap="gray" if img.ndim == 2 else None, aspect="auto" if kind == "camera" else "equal")
            else:
                ax.text(0.5, 0.5, "none" if i < 0 else "no image", ha="center", va="center", transform=ax.transAxes)
            if r == 0:
                sh = frames[i]["shares"] if i >= 0 else None
                extra = f"\nmoving {100 * sh['moving']:.1f} %, parked {100 * sh['parked']:.1f} %" if sh else ""
                ax.set_title(f"{label}: frame {i}{extra}", fontsize=9)
            if c == 0 and kind in ("camera", "bev"):
                ax.set_ylabel("camera" if kind == "camera" else "BEV", fontsize=9)
    ok = "a true match, scored too low" if case.retrieved_correct else "wrong"
    fig.suptitle(f"{case.kind}: query {case.query}, score {case.score:.3f} (rank {case.score_rank}), "
                 f"retrieved {_fmt(case.distance_m, ' m')} away ({ok})", fontsize=10)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def _facts(c: GalleryCase) -> list[tuple[str, str]]:
    out = [("retrieved frame is a true match", "yes (score below the threshold)" if c.retrieved_correct else "no"),
           ("ground-truth distance query ↔ retrieved", _fmt(c.distance_m, " m")),
           ("query ↔ nearest true match", _fmt(c.true_distance_m, " m")),
           ("score (rank among queries)", f"{c.score:.4f} ({c.score_rank})"),
           ("rank of the true match in retrieval", _fmt(c.true_rank) if c.true_match >= 0 else "no true match"),
           ("inliers: retrieved / true match", f"{_fmt(c.inliers)} / {_fmt(c.true_inliers)}"),
           ("verification tier of the retrieved", {2: "consistent", 1: "verified", 0: "unverified"}.get(c.tier, "–"))]
    for i, sh in c.shares.items():
        out.append((f"frame {i}: moving / parked points", f"{100 * sh['moving']:.1f} % / {100 * sh['parked']:.1f} %"))
    return out


def _head(summary) -> str:
    """The page's summary paragraph (HTML)."""
    rec = summary["record"]
    meta, m = rec.get("meta", {}), summary["metrics"]
    return (f"config <b>{html.escape(str(rec.get('config', {}).get('name')))}</b> · "
            f"{html.escape(str(meta.get('dataset')))} {html.escape(str(meta.get('sequence')))} frames "
            f"{html.escape(str(meta.get('frames')))} · {m['n_queries']} queries, {m['n_loops']} with a loop · "
            f"AP {m['average_precision']:.3f} · recall at 100 % precision {summary['recall_at_full_precision']:.3f} "
            f"(threshold {summary['threshold']:.3f}) · {summary['n_false_total']} false positives, "
            f"{summary['n_miss_total']} misses in all")


def write_gallery(run_dir, *, n_false: int = 8, n_miss: int = 8, dataset=None, dpi: int = 80) -> Path:
    """Write ``RUN_DIR/gallery/index.html`` and its PNGs; return the page's path.

    Parameters
    ----------
    run_dir : path
        Folder written by ``dynlcd run``.
    n_false, n_miss : int
        False positives and misses shown.
    dataset : optional
        The run's dataset (``len``, ``ds[i]`` with ``scan`` / ``image_2`` /
        ``image_0`` / ``labels``), indexed as in ``run.json``'s frame range;
        default: reopened from ``run.json`` (meta dataset, root, sequence).
        Without one, the page has the numbers and no images.
    dpi : int
        PNG resolution.

    Raises
    ------
    RunFolderError
        The run folder is incomplete or changed (see :func:`dynlcd.pipeline.read_run`).
    FileExistsError
        ``gallery/`` holds files the gallery did not write.
    """
    from dynlcd._io import OwnedFolder
    from dynlcd.viz.gallery_page import TOOL, PageCase, is_gallery_name, older_gallery, write_page

    check_gallery_args(n_false, n_miss, dpi)
    run_dir = Path(run_dir)
    cases, summary = gallery_cases(run_dir, n_false=n_false, n_miss=n_miss)
    out = run_dir / GALLERY_DIR
    count = {"false positive": 0, "miss": 0}
    for c in cases:
        c.image = f"{'fp' if c.kind == 'false positive' else 'miss'}_{count[c.kind]:02d}_q{c.query}.png"
        count[c.kind] += 1
    # the folder and every name are checked before the dataset is opened and the figures drawn
    OwnedFolder(out, TOOL, what="gallery folder", legacy=older_gallery, adopt=is_gallery_name).check(
        [c.image for c in cases] + ["index.html", _MANIFEST])
    fr = _Frames(summary["record"], dataset)
    need = sorted({i for c in cases for i in (c.query, c.retrieved, c.true_match) if i >= 0})
    frames = {i: fr.get(i) for i in need}
    frames[-1] = {"camera": None, "bev": None, "shares": None}
    page_cases = []
    for c in cases:
        c.shares = {i: frames[i]["shares"] for i in (c.query, c.retrieved, c.true_match)
                    if i >= 0 and frames[i]["shares"] is not None}
        section = "Top false positives" if c.kind == "false positive" else "Worst misses"
        page_cases.append(PageCase(section, c.image, _figure(c, frames, dpi), _facts(c)))
    manifest = {"files": sorted([c.image for c in cases] + ["index.html"]), "cases": [asdict(c) for c in cases]}
    return write_page(out, "Failure gallery", _head(summary), page_cases, manifest=manifest)


def check_gallery_args(n_false, n_miss, dpi) -> None:
    """The gallery's sizes, before any work: 0..500 cases of each kind, 20..600 dpi."""
    from dynlcd._checks import check_int

    for value, name in ((n_false, "--false (n_false)"), (n_miss, "--misses (n_miss)")):
        check_int(value, name, minimum=0, maximum=MAX_CASES)
    check_int(dpi, "--dpi (dpi)", minimum=MIN_DPI, maximum=MAX_DPI)


def _jpeg(png: bytes, quality: int = 80) -> bytes:
    """A PNG re-encoded as JPEG (a fifth of the size for camera images), to embed in a notebook."""
    from PIL import Image

    buf = io.BytesIO()
    Image.open(io.BytesIO(png)).convert("RGB").save(buf, format="JPEG", quality=quality)
    return buf.getvalue()


def show_gallery(run_dir, *, n_false: int = 6, n_miss: int = 6, dataset=None, dpi: int = 60, expanded: bool = False):
    """Write the gallery of a run folder and display it in a notebook, collapsed, images embedded.

    The one-line call for an experiment page: ``dynlcd.viz.gallery.show(run_dir)``
    (``expanded=True`` opens the block). Returns the path of ``index.html``.
    """
    page = write_gallery(run_dir, n_false=n_false, n_miss=n_miss, dataset=dataset, dpi=dpi)
    text = page.read_text()
    man = json.loads((page.parent / _MANIFEST).read_text())
    for c in man["cases"]:
        data = base64.b64encode(_jpeg((page.parent / c["image"]).read_bytes())).decode()
        text = text.replace(f"src='{c['image']}'", f"src='data:image/jpeg;base64,{data}'")
    body = text.split("<body>", 1)[-1].rsplit("</body>", 1)[0].replace("<h1>Failure gallery</h1>", "")
    block = (f"<details{' open' if expanded else ''}><summary><b>Failure gallery</b> (top false positives and worst "
             f"misses; static page: {html.escape(str(page))})</summary>{body}</details>")
    try:
        from IPython.display import HTML, display

        display(HTML(block))
    except ImportError:  # outside IPython: the page on disk is the result
        pass
    return page


def show_result(result, config, positions, *, dataset=None, radius: float = 4.0, min_gap: int = 50,
                causal: bool = True, out=None, **kw):
    """The gallery of an in-memory :class:`dynlcd.pipeline.RunResult` (a page that ran the pipeline itself).

    Writes the result as a run folder (:func:`dynlcd.pipeline.write_run`) to ``out`` (default: a new
    temporary folder), then :func:`show_gallery` on it.

    Parameters
    ----------
    result : RunResult
    config : PipelineConfig
    positions : ndarray, shape (F, 2|3)
        Ground-truth positions of the run's frames (m).
    dataset : optional
        The frames (``ds[i]`` for run frame ``i``), to draw images.
    radius, min_gap, causal
        The ground-truth convention (as ``dynlcd run``'s ``--radius`` / ``--min-gap``).
    out : path, optional
        A new or empty folder.
    **kw
        Passed to :func:`show_gallery`.
    """
    from dynlcd.groundtruth import loop_pairs
    from dynlcd.pipeline import write_run

    positions = np.asarray(positions, float)
    truth = loop_pairs(positions, radius=radius, min_gap=min_gap, causal=causal)
    out = Path(tempfile.mkdtemp(prefix="dynlcd-gallery-")) / "run" if out is None else Path(out)
    if out.exists() and any(out.iterdir()):
        raise FileExistsError(f"out: {out} is not empty; give a new folder")
    meta = dict(dataset="in-memory", root="", sequence="", frames=[0, len(positions)], convention=truth.convention)
    write_run(out, result, config, metrics=result.metrics(truth), positions=positions, meta=meta)
    return show_gallery(out, dataset=dataset, **kw)


#: The notebook one-liner: ``dynlcd.viz.gallery.show(run_dir)``.
show = show_gallery
