"""Failure gallery of sequence matching (ROMS, Table II's protocol): which test queries fail, and their evidence.

``main(conf, table2=...)`` reads the Table II result (:mod:`dynlcd.experiments.roms_table2`,
its public output: the chosen features, each row's s and λ, the test
offsets), solves the chosen ROMS row again on the test part through the
very code path of the table's point (``roms_table2.solve_part``: same
solver, same warm-start chain, ``|A|`` kept), and keeps for every query its
decision (predicted centre, confidence), the rank of the true place among
the row's candidates (within the table's correctness window) and the
solve's certified gap; for
the shown cases also the difference matrix ``1 - cos`` between the query
frames and the map places around the match and around the truth, and
``|A|`` there. It checks that its per-query decisions give the table's
recall and accuracy for the row (``summary["agrees_with_table"]``).

Which cases (:func:`select_failures`): every query has a true match, so

* **false positives** are the wrong queries, most confident first (the ones
  that end the run at 100 % precision);
* **misses** are the queries not recovered at the recall-at-100 %-precision
  threshold that are not already shown as false positives, worst first: the
  wrong ones before the right-but-unconfident ones, then by confidence, lowest first.

The gallery itself (:func:`dynlcd.viz.gallery_sequences.write_sequence_gallery`)
goes to ``out_dir`` (default ``<cache>/gallery_sequences/<key>/``), an owned folder.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dynlcd import cache
from dynlcd._presets import Presets
from dynlcd.experiments._base import cached, resolve_conf

__all__ = ["SequenceGalleryConf", "confs", "main", "select_failures", "true_rank"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SequenceGalleryConf:
    """Settings of the sequence-matching gallery.

    Attributes
    ----------
    name : str
    row : str
        A ROMS row of the Table II test table (``"ROMS (full), paper"``: the paper's rule as written).
    part : {"test", "validation"}
        The part whose queries are shown, at the row's setting (chosen on validation).
    n_false, n_miss : int
        Cases shown.
    strip : int
        Frames drawn per sequence strip (evenly spaced over the s frames).
    window : int
        Map places either side of the match / the truth in the difference-matrix window.
    dpi : int
    """

    name: str = "full"
    row: str = "ROMS (full), paper"
    part: str = "test"
    n_false: int = 6
    n_miss: int = 6
    strip: int = 5
    window: int = 25
    dpi: int = 60


confs: Presets[SequenceGalleryConf] = Presets("sequence gallery", {
    "full": SequenceGalleryConf(),
    "smoke": SequenceGalleryConf(name="smoke", n_false=3, n_miss=3, strip=4, window=15, dpi=45),
})


def select_failures(correct, confidence, *, n_false: int, n_miss: int) -> tuple[np.ndarray, np.ndarray, float]:
    """The top false positives and worst misses of queries that all have a true match.

    Parameters
    ----------
    correct : array_like, shape (K,), bool
        The query's decision is right.
    confidence : array_like, shape (K,), float
        Higher = more confident.
    n_false, n_miss : int

    Returns
    -------
    fp : ndarray, shape (<= n_false,), int
        Wrong queries, most confident first (ties: lower index first).
    miss : ndarray, shape (<= n_miss,), int
        Queries not recovered at the threshold of recall at 100 % precision and not in ``fp``:
        wrong before right, then lowest confidence first.
    threshold : float
        The lowest confidence that keeps precision at 1 (``inf``: none does).
    """
    from dynlcd import metrics

    if int(n_false) < 0 or int(n_miss) < 0:
        raise ValueError(f"n_false, n_miss: expected >= 0, got {n_false}, {n_miss}")
    correct = np.asarray(correct, bool)
    conf = np.asarray(confidence, float)
    if correct.shape != conf.shape or correct.ndim != 1:
        raise ValueError(f"correct, confidence: expected equal 1-D shapes, got {correct.shape}, {conf.shape}")
    _, thr = metrics.recall_at_full_precision(conf, correct, np.ones_like(correct), return_threshold=True)
    wrong = np.flatnonzero(~correct)
    fp = wrong[np.argsort(-conf[wrong], kind="mergesort")][: int(n_false)]
    recovered = correct & (conf >= thr)
    rest = np.flatnonzero(~recovered & ~np.isin(np.arange(len(conf)), fp))
    miss = rest[np.lexsort((conf[rest], correct[rest]))][: int(n_miss)]
    return fp, miss, float(thr)


def true_rank(value, centre, truth: float, tolerance: float) -> int | None:
    """1-based rank (by value, highest first) of the best candidate within ``tolerance`` of ``truth``; None if none."""
    value, centre = np.asarray(value, float), np.asarray(centre, float)
    order = np.argsort(-value, kind="mergesort")
    hit = np.flatnonzero(np.abs(centre[order] - truth) <= tolerance)
    return int(hit[0]) + 1 if len(hit) else None


def _row(test, label):
    for r in test:
        if r["row"] == label:
            return r
    roms_rows = [r["row"] for r in test if r.get("score")]
    raise ValueError(f"row: expected a ROMS row of the Table II test table {roms_rows}, got {label!r}")


def _window(lo_hi, n):
    lo, hi = lo_hi
    return max(0, int(lo)), min(n, int(hi))


def _compute(conf, t2conf, t2, cache_dir):
    from dynlcd import roms
    from dynlcd.experiments import roms_table2

    r = _row(t2["test"], conf.row)
    s, score = int(r["s"]), r["score"]
    feats = t2["chosen_features"]
    n_val = int(t2["n_val"])
    if conf.part == "test":
        pc = roms_table2.PointConf(t2conf, feats["modalities"], int(feats["pca"]), float(r["f1"]), float(r["f2"]), s,
                                   "test")
        ref = r
    else:
        ch = next(c for c in t2["choices"] if c["row"] == conf.row)
        pc = roms_table2.PointConf(t2conf, feats["modalities"], int(feats["pca"]), float(ch["f1"]), float(ch["f2"]), s)
        ref = next((v for v in t2["validation"] if v["kind"] == "roms" and v["row"] == score and v["s"] == s
                    and v["f1"] == pc.f1 and v["f2"] == pc.f2), None)
    # the very solves of the table's point (same code path, same warm-start chain), with |A| kept
    m, starts, lam, _, M, Q = roms_table2.solve_part(pc, cache_dir, keep_weights=True)
    assert m.weights is not None
    off = n_val if conf.part == "test" else 0
    D = np.ascontiguousarray(M.T)
    gstart, gsize = roms.check_groups(roms.contiguous_groups(D.shape[1], s), D.shape[1])
    sc, cf = (score.split("+") + ["raw"])[:2]
    vel = roms.velocity_band(t2conf.band)
    win = {"paper": 1.5 * s, "diagonal": float(s)}[sc]
    tol = float(t2conf.windows[0])
    K = len(starts)
    centre, confd = np.asarray(m.centre[score]), np.asarray(m.confidence[score])
    second, ranks = np.empty(K), []
    for q in range(K):
        value, cen, anchor = roms.candidate_scores(m.weights[q], gstart, gsize, sc, vel)
        second[q] = roms.decide(value, cen, anchor, cf, window=win).second
        ranks.append(true_rank(value, cen, int(starts[q]) + (s - 1) / 2, tol))
    gaps = np.asarray(m.gap)
    ev = roms.evaluate_sequences(centre, confd, starts, s, tolerance=tol)
    correct = np.asarray(ev["correct"], bool)
    agrees = bool(ref is not None and np.isclose(ev["r100"], ref["r100"]) and np.isclose(ev["acc"], ref["acc"]))
    if not agrees:
        log.warning("gallery: re-solved %s (%s part) gives R@100P %.3f, accuracy %.3f; the table has %s",
                    conf.row, conf.part, ev["r100"], ev["acc"], None if ref is None else (ref["r100"], ref["acc"]))
    fp, miss, thr = select_failures(correct, confd, n_false=conf.n_false, n_miss=conf.n_miss)
    order = np.argsort(-confd, kind="mergesort")
    conf_rank = np.empty(K, np.intp)
    conf_rank[order] = np.arange(1, K + 1)
    Mn = M / np.maximum(np.linalg.norm(M, axis=1, keepdims=True), 1e-12)
    Qn = Q / np.maximum(np.linalg.norm(Q, axis=1, keepdims=True), 1e-12)
    cases = []
    for kind, rows in (("false positive", fp), ("miss", miss)):
        for q in rows:
            t = int(starts[q])
            truth = t + (s - 1) / 2
            pred = float(centre[q])
            one = abs(pred - truth) <= conf.window
            spans = ([(min(pred, truth) - conf.window, max(pred, truth) + conf.window + 1)] if one else
                     [(pred - conf.window, pred + conf.window + 1), (truth - conf.window, truth + conf.window + 1)])
            wins = []
            for lo, hi in (_window(w, len(M)) for w in spans):
                wins.append({"lo": lo, "diff": (1.0 - Mn[lo:hi] @ Qn[t:t + s].T).round(4).tolist(),
                             "absA": m.weights[q][lo:hi].round(5).tolist()})
            m0 = int(np.clip(round(pred - (s - 1) / 2), 0, len(M) - s))
            cases.append(dict(kind=kind, part=conf.part, query=int(q), start=t, place=off + t, s=s, pred_centre=pred,
                              true_centre=truth, offset=pred - truth, correct=bool(correct[q]),
                              confidence=float(confd[q]), second=float(second[q]), conf_rank=int(conf_rank[q]),
                              true_rank=ranks[q], gap=float(gaps[q]), certified=bool(gaps[q] <= t2conf.gap_tol),
                              query_frames=[off + t + i for i in range(s)],
                              matched_frames=[off + m0 + i for i in range(s)],
                              true_frames=[off + t + i for i in range(s)], windows=wins))
    summary = dict(row=conf.row, s=s, lam1=lam[0], lam2=lam[1], f1=pc.f1, f2=pc.f2, column=t2["column"],
                   places=int(t2["places"]), n_val=n_val, features=feats, n=int(K), k100=int(ev["k100"]),
                   n_correct=int(ev["n_correct"]), r100=float(ev["r100"]), acc=float(ev["acc"]), window=tol,
                   threshold=thr if np.isfinite(thr) else None, agrees_with_table=agrees,
                   part=conf.part, table_r100=None if ref is None else float(ref["r100"]),
                   table_acc=None if ref is None else float(ref["acc"]),
                   certified=int((gaps <= t2conf.gap_tol).sum()), n_solves=int(K), gap_tol=t2conf.gap_tol,
                   gap_max=float(gaps.max()) if K else None,
                   n_false_total=int((~correct).sum()), n_miss_total=int((~(correct & (confd >= thr))).sum()))
    return {"cases": cases, "summary": summary}


def main(conf: SequenceGalleryConf | str = "full", *, table2="full", cache_dir=None, out_dir=None,
         progress: bool = False, write: bool = True, use_cache: bool = True, gallery: dict | None = None,
         **table2_overrides) -> dict:
    """The failure cases of one ROMS row of Table II's test part, and (``write``) their gallery.

    Parameters
    ----------
    conf : SequenceGalleryConf or str
    table2 : roms_table2.Conf or str
        The Table II conf whose result is read (run first if not cached).
    cache_dir : path, optional
    out_dir : path, optional
        The gallery folder (default ``<cache>/gallery_sequences/<key>``).
    progress : bool
    write : bool
        Write the gallery (:func:`dynlcd.viz.gallery_sequences.write_sequence_gallery`).
    use_cache : bool
    gallery : dict, optional
        Fields of the gallery conf to replace (``{"part": "validation", "row": ...}``).
    **table2_overrides
        Fields of the Table II conf (``data_root``, ``source``, ``map_dir``, ...).

    Returns
    -------
    dict
        ``cases`` (list of dicts: kind, query, frames, decision, ranks, windows),
        ``summary`` (row, counts, threshold, ``agrees_with_table``), ``page`` (path or None).
    """
    from dynlcd.experiments import roms_table2

    conf = resolve_conf(conf, confs, **(gallery or {}))
    if conf.part not in ("test", "validation"):
        raise ValueError(f"part: expected 'test' or 'validation', got {conf.part!r}")
    t2conf = resolve_conf(table2, roms_table2.confs, **table2_overrides)
    t2 = roms_table2.main(t2conf, cache_dir=cache_dir, progress=progress)
    _row(t2["test"], conf.row)  # a clear error before any work
    out = cached("gallery_sequences", conf, lambda: _compute(conf, t2conf, t2, cache_dir),
                 cache_dir=cache_dir, use_cache=use_cache, inputs=roms_table2.inputs(t2conf), extra=[t2conf])
    page = None
    if write:
        from dynlcd.viz.gallery_sequences import write_sequence_gallery

        folder = Path(out_dir) if out_dir is not None else (
            cache.entry_dir(cache.key("gallery_sequences", conf, inputs=roms_table2.inputs(t2conf), extra=[t2conf]),
                            cache_dir))
        maps, queries = roms_table2.load_images(t2conf)
        page = write_sequence_gallery(folder, out["cases"], out["summary"], maps, queries, strip=conf.strip,
                                      dpi=conf.dpi)
    return dict(out, page=page)
