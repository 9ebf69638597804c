"""Failure gallery of the RTAB-Map-style Bayes filter: accepted wrong loops and missed true ones, with the evidence.

:func:`replay` runs :class:`dynlcd.bayes_filter.RtabmapDetector` frame by
frame (its own ``process``, so the decisions are the detector's) and keeps,
for every frame, the state the decision came from: the hypothesis and the
acceptance score ``1 - p(new)``, the posterior and the likelihood of the
hypothesis, of the best true match and of "new place", the number of visual
words the frame shares with each, and the rank of the true match by
posterior among the searched locations.

:func:`select_cases` picks, among the evaluated frames,

* **false positives**: accepted loops whose hypothesis is not a true match,
  most confident first;
* **misses**: frames with a true loop that were not accepted with a right
  hypothesis (and are not shown as false positives), worst first: the true
  match ranked lowest (or not searched at all), then the lowest score.

:func:`main` serves two pages: ``page="memory"`` (the detector page: the
corridor or the toy route as one sequence, mapping mode, no memory limit)
and ``page="table1"`` (Table I: the chosen setting of one method on the
real corridor, the reference traversal mapped, the query traversal
localised, the test queries shown; the replay's counts are checked against
the table's). The cases are cached; the page is written by
:func:`dynlcd.viz.gallery_bayes.write_bayes_gallery` into an owned folder.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dynlcd import cache
from dynlcd._presets import Presets
from dynlcd.experiments._base import cached, resolve_conf

__all__ = ["BayesGalleryConf", "confs", "main", "Replay", "replay", "select_cases"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class BayesGalleryConf:
    """Settings of the Bayes-filter gallery.

    Attributes
    ----------
    name : str
    n_false, n_miss : int
        Cases shown.
    dpi : int
    """

    name: str = "full"
    n_false: int = 6
    n_miss: int = 6
    dpi: int = 60


confs: Presets[BayesGalleryConf] = Presets("Bayes-filter gallery", {
    "full": BayesGalleryConf(),
    "smoke": BayesGalleryConf(name="smoke", n_false=4, n_miss=4, dpi=45),
})


@dataclass
class Replay:
    """Per-frame state of a detector run (arrays of shape (T,); ``-1`` / NaN where not defined).

    Attributes
    ----------
    hypothesis, score, accepted, p_new
        As :class:`dynlcd.bayes_filter.LcdResult`.
    posterior, likelihood, shared
        Of the hypothesis: its posterior, its likelihood, the visual words it shares with the frame.
    true_match, true_posterior, true_likelihood, true_shared, true_rank
        Of the true match with the highest posterior among the searched locations (``true_rank``:
        its 1-based rank by posterior; 0 when no true match was searched).
    l_new : float
        Likelihood of "new place".
    n_words, n_searched : int
        Words of the frame; locations searched.
    """

    hypothesis: np.ndarray
    score: np.ndarray
    accepted: np.ndarray
    p_new: np.ndarray
    posterior: np.ndarray
    likelihood: np.ndarray
    shared: np.ndarray
    true_match: np.ndarray
    true_posterior: np.ndarray
    true_likelihood: np.ndarray
    true_shared: np.ndarray
    true_rank: np.ndarray
    l_new: np.ndarray
    n_words: np.ndarray
    n_searched: np.ndarray


def _shared(a, b) -> int:
    return int(np.intersect1d(a.words, b.words, assume_unique=True).size)


def replay(detector, frames, truth, *, rows=None, extractor=None, localize: bool = False) -> Replay:
    """Process ``frames`` with ``detector`` and keep the evidence of every decision.

    Parameters
    ----------
    detector : RtabmapDetector
        Fresh, or holding a map (``localize=True``). Use no time budget: a
        budget moves locations by wall-clock time, and the replay would differ from run to run.
    frames : sequence of ndarray
        Descriptor arrays, or images with ``extractor``.
    truth : LoopTruth
        True matches; row ``rows[k]`` for frame k (default k, or ``detector``'s next id).
    rows : array_like of int, optional
    extractor : optional
        ``extractor.extract(img).descriptors``.
    localize : bool

    Returns
    -------
    Replay
    """
    if detector.config.time_budget_ms:
        raise ValueError("detector: expected time_budget_ms=None (a time budget makes the replay irreproducible)")
    T = len(frames)
    rows = np.arange(T) if rows is None else np.asarray(rows, np.int64)
    out = {k: np.full(T, -1, np.int64) for k in ("hypothesis", "shared", "true_match", "true_shared", "true_rank",
                                                   "n_words", "n_searched")}
    out.update({k: np.full(T, np.nan) for k in ("score", "p_new", "posterior", "likelihood", "true_posterior",
                                                 "true_likelihood", "l_new")})
    out["accepted"] = np.zeros(T, bool)
    for k, f in enumerate(frames):
        if extractor is not None:
            feat = extractor.extract(f)
            row = detector.process(feat.descriptors, scores=feat.scores, localize=localize)
        else:
            row = detector.process(f, localize=localize)
        out["hypothesis"][k], out["score"][k], out["accepted"][k] = row["hypothesis"], row["score"], row["accepted"]
        out["p_new"][k] = row["p_new"]
        last = detector.last  # what the detector searched (empty: a bad signature or an empty WM)
        if not last:
            out["n_words"][k], out["n_searched"][k] = 0, 0
            continue
        sig, ids, p, lik = last["signature"], last["ids"], last["posterior"], last["likelihood"]
        locs = last["locations"]
        out["n_words"][k], out["n_searched"][k] = len(sig), len(ids)
        out["l_new"][k] = last["l_new"]
        h = row["hypothesis"]
        if h >= 0:
            b = int(np.searchsorted(ids, h))
            out["posterior"][k], out["likelihood"][k] = p[b], lik[b]
            out["shared"][k] = _shared(sig, detector.signatures[locs[b]])
        # a location is a true match when any of its frames is
        members = _members(detector, ids)
        tm = np.array([i for i, m in enumerate(members) if truth.is_match(np.full(len(m), rows[k]), m).any()], np.int64)
        if len(tm):
            order = np.argsort(-p, kind="mergesort")
            rank = np.empty(len(ids), np.int64)
            rank[order] = np.arange(1, len(ids) + 1)
            t = int(tm[np.argmax(p[tm])])
            out["true_match"][k], out["true_posterior"][k], out["true_likelihood"][k] = ids[t], p[t], lik[t]
            out["true_shared"][k], out["true_rank"][k] = _shared(sig, detector.signatures[locs[t]]), rank[t]
        elif len(truth.matches(int(rows[k]))):
            out["true_rank"][k] = 0  # a true match exists but was not searched (STM, LTM or not yet mapped)
    return Replay(**out)


def _members(detector, ids) -> list[np.ndarray]:
    """The mapped frames of each location (named by its first frame)."""
    fl = detector.frame_locations
    if np.all(fl == np.arange(len(fl))):
        return [np.array([j]) for j in ids.tolist()]
    return [np.flatnonzero(fl == j) for j in ids.tolist()]


def select_cases(rep: Replay, correct, has_loop, frames, *, n_false: int, n_miss: int) -> tuple[list, list]:
    """Frame indices (into ``frames``' positions of the replay) of the top false positives and worst misses.

    Parameters
    ----------
    rep : Replay
    correct, has_loop : array_like, shape (F,), bool
        Of the evaluated frames (:func:`dynlcd.metrics.per_query`).
    frames : array_like, shape (F,), int
        Replay positions of the evaluated frames.
    n_false, n_miss : int

    Returns
    -------
    fp, miss : list of int
        Replay positions.
    """
    if int(n_false) < 0 or int(n_miss) < 0:
        raise ValueError(f"n_false, n_miss: expected >= 0, got {n_false}, {n_miss}")
    f = np.asarray(frames, np.int64)
    c, h = np.asarray(correct, bool), np.asarray(has_loop, bool)
    acc, sc = rep.accepted[f], rep.score[f]
    fp = np.flatnonzero(acc & ~c)
    fp = fp[np.argsort(-sc[fp], kind="mergesort")][: int(n_false)]
    miss = np.flatnonzero(h & ~(acc & c) & ~np.isin(np.arange(len(f)), fp))
    rank = np.where(rep.true_rank[f] > 0, rep.true_rank[f], np.iinfo(np.int64).max)[miss]
    miss = miss[np.lexsort((np.nan_to_num(sc[miss], nan=-np.inf), -rank))][: int(n_miss)]
    return f[fp].tolist(), f[miss].tolist()


def _plain(v):
    """A JSON-ready scalar: numpy scalars as Python ones, NaN / inf as None (what the cache gives back too)."""
    v = v.item() if hasattr(v, "item") else v
    return None if isinstance(v, float) and not np.isfinite(v) else v


def _cases(rep, fp, miss, correct_at: dict, score_rank, n_frames):
    out = []
    for kind, sel in (("false positive", fp), ("miss", miss)):
        for k in sel:
            g = {n: getattr(rep, n)[k] for n in Replay.__dataclass_fields__}
            out.append(dict({n: _plain(v) for n, v in g.items()}, kind=kind, pos=int(k),
                            frame=int(k), correct=bool(correct_at[int(k)]), score_rank=int(score_rank[k]), n_frames=n_frames))
    return out


def _score_rank(score, frames):
    s = np.where(np.isfinite(score[frames]), score[frames], -np.inf)
    order = np.argsort(-s, kind="mergesort")
    r = np.zeros(len(score), np.int64)
    r[np.asarray(frames)[order]] = np.arange(1, len(frames) + 1)
    return r


def _memory(conf, c) -> dict:
    from dynlcd import metrics
    from dynlcd.bayes_filter import RtabmapDetector
    from dynlcd.experiments import bayes_memory

    descs, truth, data = bayes_memory.load_sequence(c)
    rep = replay(RtabmapDetector(64, c.detector), descs, truth)
    f = np.arange(len(descs))
    s, cor, has = metrics.per_query(rep.hypothesis, rep.score, truth, queries=f)
    fp, miss = select_cases(rep, cor, has, f, n_false=conf.n_false, n_miss=conf.n_miss)
    cases = _cases(rep, fp, miss, dict(zip(f.tolist(), cor.tolist(), strict=True)), _score_rank(rep.score, f), len(f))
    acc = rep.accepted
    summary = dict(data=data, mode="mapping (one sequence), no memory limit, no time budget", frames=len(f),
                   n_loops=int(has.sum()), accepted=int(acc.sum()), tp=int((acc & cor).sum()),
                   n_false_total=int((acc & ~cor).sum()), n_miss_total=int((has & ~(acc & cor)).sum()),
                   threshold=float(RtabmapDetector(64).config.loop_threshold),
                   r100=float(metrics.recall_at_full_precision(s, cor, has)))
    return dict(cases=cases, summary=summary)


def _memory_images(c):
    from dynlcd import paths
    from dynlcd.experiments import partition_surface

    root = paths.data_root(c.data_root)
    if root is None or not (root / "corridor").is_dir():
        return None  # the toy route: random descriptors, no images
    ref, qry, _ = partition_surface.load_corridor(partition_surface.Conf(data_root=c.data_root,
                                                                          corridor_truth=c.corridor_truth))
    return list(ref) + list(qry)


def _table1_setting(c, rules, method, cache_dir):
    """Table I's row of ``method`` on the real corridor, the surface conf of ``rules``, and the test frames
    of the folds that used the row's main setting (None when the corridor was not found)."""
    from dataclasses import replace

    from dynlcd.experiments import partition_surface, place_cv, table1

    res = table1.main(c, cache_dir=cache_dir)
    row = next((r for r in res.table if r["rules"] == rules and r["dataset"] == "real corridor"
                and r["method"] == method), None)
    sc = replace(c.surface, detector=rules)
    if row is None:
        return None, sc, None
    info = partition_surface.places(c.surface)["real corridor"]
    fold = place_cv.place_folds(info["places"], c.n_folds, info["order"])
    used = [ch["fold"] for ch in res.choices if ch["rules"] == rules and ch["dataset"] == "real corridor"
            and ch["method"] == method and ch["setting"] == row["main_setting"]]
    frames = np.flatnonzero(np.isin(fold, used))
    return row, sc, frames


def _table1(conf, c, rules, method, cache_dir) -> dict | None:
    from dynlcd import metrics
    from dynlcd.experiments import partition_surface, place_cv
    from dynlcd.rtabmap import RtabmapDetector
    from dynlcd.rtabmap_eval import traversals_truth

    row, sc, f = _table1_setting(c, rules, method, cache_dir)
    data = partition_surface.load_corridor(sc)
    if row is None or data is None or f is None:
        log.info("table1 gallery: no real-corridor row for %s / %s", rules, method)
        return None
    ref, qry, truth = data
    label = row["main_setting"]
    ex = next(e for m, lab, e in partition_surface.extractors(sc, ref[0].shape) if m == method and lab == label)
    det = RtabmapDetector(ex.dim, rules, time_budget_ms=None)
    det.run(ref, extractor=ex)
    rep = replay(det, qry, traversals_truth(truth), rows=len(ref) + np.arange(len(qry)), extractor=ex, localize=True)
    hyp = rep.hypothesis.copy()  # first frames of locations: the frame of the location that is a true match
    ml = det.frame_locations
    for k in f.tolist():
        if hyp[k] >= 0:
            m = np.flatnonzero(ml == hyp[k])
            hit = m[truth.is_match(np.full(len(m), k), m)]
            hyp[k] = hit[0] if len(hit) else hyp[k]
    s, cor, has = metrics.per_query(hyp[f], rep.score[f], truth, queries=f)
    fp, miss = select_cases(rep, cor, has, f, n_false=conf.n_false, n_miss=conf.n_miss)
    cases = _cases(rep, fp, miss, dict(zip(f.tolist(), cor.tolist(), strict=True)), _score_rank(rep.score, f), len(f))
    for cs in cases:  # the query frame is a query-traversal index, the others reference frames
        cs["query_traversal"] = True
    acc = rep.accepted[f]
    surface = partition_surface.main(sc, cache_dir=cache_dir)
    expect = place_cv.scores(next(r for r in surface if r["dataset"] == "real corridor" and r["setting"] == label), f)
    summary = dict(data=f"VPR-Bench corridor: reference mapped ({len(ref)} frames), query traversal localised; "
                        f"the {len(f)} test queries of the folds that used {method} '{label}' (chosen on "
                        f"{row['chosen_folds']}/{row['folds']} folds), detector {rules!r}",
                   mode="localisation, no time budget", frames=len(f), n_loops=int(has.sum()),
                   accepted=int(acc.sum()), tp=int((acc & cor).sum()), n_false_total=int((acc & ~cor).sum()),
                   n_miss_total=int((has & ~(acc & cor)).sum()), threshold=float(det.config.loop_threshold),
                   r100=float(metrics.recall_at_full_precision(s, cor, has)),
                   table_tp=int(expect["tp"]), table_accepted=int(expect["accepted"]))
    summary["agrees_with_table"] = bool(summary["tp"] == expect["tp"] and summary["accepted"] == expect["accepted"])
    return dict(cases=cases, summary=summary)


def main(conf: BayesGalleryConf | str = "full", *, page: str = "memory", experiment="smoke", rules: str = "rtabmap",
         method: str = "fixed", cache_dir=None, out_dir=None, progress: bool = False, write: bool = True,
         use_cache: bool = True, **experiment_overrides) -> dict | None:
    """The failure cases of one page's detector run, and (``write``) their gallery.

    Parameters
    ----------
    conf : BayesGalleryConf or str
    page : {"memory", "table1"}
        ``"memory"``: the detector page (:mod:`dynlcd.experiments.bayes_memory`'s sequence, mapping
        mode, no memory limit); ``"table1"``: Table I's chosen setting of ``method`` on the real
        corridor (reference mapped, query traversal localised, test queries shown).
    experiment : conf or str
        The page's conf (``bayes_memory`` or ``table1``), with ``experiment_overrides``.
    rules : str
        Table I: a detector preset of the conf's ``rules`` (:data:`dynlcd.rtabmap.PRESETS`).
    method : {"fixed", "salient"}
        Table I's method.
    cache_dir, out_dir : path, optional
        Result cache; the gallery folder (default ``<cache>/gallery_bayes/<key>``).
    progress : bool
        Unused (the replay is one pass); kept for the protocol.
    write, use_cache : bool

    Returns
    -------
    dict or None
        ``cases``, ``summary`` (counts, threshold, ``agrees_with_table`` for Table I) and ``page``;
        None for Table I without the real corridor.
    """
    from dynlcd.experiments import bayes_memory, table1

    conf = resolve_conf(conf, confs)
    compute: Callable[[], dict | None]
    if page == "memory":
        c = resolve_conf(experiment, bayes_memory.confs, **experiment_overrides)
        compute = lambda: _memory(conf, c)  # noqa: E731
    elif page == "table1":
        c = resolve_conf(experiment, table1.confs, **experiment_overrides)
        if rules not in c.rules:
            raise ValueError(f"rules: expected one of the conf's rules {list(c.rules)}, got {rules!r}")
        if method not in ("fixed", "salient"):
            raise ValueError(f"method: expected 'fixed' or 'salient', got {method!r}")
        compute = lambda: _table1(conf, c, rules, method, cache_dir)  # noqa: E731
    else:
        raise ValueError(f"page: expected 'memory' or 'table1', got {page!r}")
    key = [page, c, rules, method]
    from dynlcd.experiments import partition_surface

    read = (partition_surface.inputs(c.surface) if page == "table1"
            else partition_surface.inputs(partition_surface.Conf(data_root=c.data_root, corridor_truth=c.corridor_truth,
                                                                 synth_frames=0)))
    out = cached("gallery_bayes", conf, compute, inputs=read, cache_dir=cache_dir, use_cache=use_cache, extra=key)
    if out is None:
        return None
    out["page"] = None
    if write:
        from dynlcd.viz.gallery_bayes import write_bayes_gallery

        if page == "memory":
            images = _memory_images(c)
        else:
            _, sc, _ = _table1_setting(c, rules, method, cache_dir)
            ref, qry, _ = partition_surface.load_corridor(sc)
            images = {"query": list(qry), "map": list(ref)}
        folder = Path(out_dir) if out_dir is not None else cache.entry_dir(
            cache.key("gallery_bayes", conf, inputs=read, extra=key), cache_dir)
        out["page"] = write_bayes_gallery(folder, out["cases"], out["summary"], images, dpi=conf.dpi)
    return out
