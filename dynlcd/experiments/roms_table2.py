"""Table II of ROMS (seed 002) under a protocol that can choose its settings.

Every matcher sees the **same features**: ROMS (three regulariser versions
× the paper's score and an order-aware score × raw and calibrated
confidence), SeqSLAM and single-image nearest neighbour; SeqSLAM on its own
patch-normalised images is the literature row. The protocol, fixed before
the test part is scored:

1. a **stretch** of the route (places ``first … first + places - 1``) is
   split: its first ``val_fraction`` is the validation part, the rest the
   test part; in each part the map is the map traversal's frames, grouped
   in fixed runs of ``s`` templates, and the queries are sequences of the
   query traversal starting at **random offsets** (never aligned to the
   groups; offsets leave room for the longest ``s`` the search may reach,
   ``s_limit``, so a validation query never touches a test place);
2. the features (a modality set and a PCA size) are chosen on validation by
   single-image nearest-neighbour accuracy, a criterion that favours no
   sequence matcher;
3. λ is a **fraction of λ_max** (:func:`dynlcd.roms.lambda_max`, the
   median over the validation queries at each ``s``): ℓ2,1-only searches
   λ1/λ1_max, G1-only λ2/λ2_max, the full version both, on the log-spaced
   grid ``lambda_fractions``; a row's choice that lands on a grid edge
   **extends the grid** by one log step on that side (at most
   ``max_extensions`` times, never below ``lambda_floor`` nor above
   λ_max), and the extensions are recorded;
4. per row, λ is chosen at ``s_ref`` and then ``s`` at that λ (grid
   ``seq_lens``, doubled or halved at an edge up to ``s_limit``), by
   recall at 100 % precision, ties broken by AP (then grid order) and
   **reported as tie-breaks**;
5. the test part is run once with the chosen settings.

A query is correct when its predicted centre is within ``windows[0]``
places of the truth, the same window for every row; every number is also
given at ``windows[1]``. Every ROMS solve is certified by its duality gap
(``gap_tol``); the counts of certified solves go with every row, and a
row's numbers on its certified solves only are kept beside the others.
"""

from __future__ import annotations

import functools
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dynlcd._presets import Presets
from dynlcd.experiments._base import Table, cached, resolve_conf
from dynlcd.experiments._search import Axis, round_sig, search

__all__ = ["Conf", "PointConf", "confs", "main", "load_images", "raw_features", "roms_point", "points",
           "inputs", "lambda_scale", "paper_values", "verdicts", "claims", "result_box", "fraction_grid",
           "VARIANT_ROWS", "solve_part"]

log = logging.getLogger(__name__)

#: ROMS versions: the regulariser kept, and their names in Table II.
VARIANT_ROWS = {"l21": "ROMS (l2,1 only)", "g1": "ROMS (G1 only)", "full": "ROMS (full)"}


def fraction_grid(lo: float = 0.01, hi: float = 0.5, steps: int = 6) -> tuple[float, ...]:
    """``steps`` log-spaced fractions of λ_max from ``lo`` to ``hi`` (4 significant digits)."""
    if not (0 < lo < hi <= 1) or steps < 2:
        raise ValueError(f"lo, hi, steps: expected 0 < lo < hi <= 1 and steps >= 2, got {lo}, {hi}, {steps}")
    return tuple(float(f"{x:.4g}") for x in np.geomspace(lo, hi, int(steps)))


@dataclass(frozen=True)
class Conf:
    """Settings of the Table II experiment (all fixed before the test part runs).

    Attributes
    ----------
    source : {"nordland", "images"}
        The shared Nordland subset (``data_root``/nordland, summer map vs
        winter queries), or two aligned image folders (``map_dir``, ``query_dir``).
    data_root, map_dir, query_dir : str, optional
    column : str
        Table II column the result stands for ("Nordland", "St Lucia", "CMU-VL").
    first, places : int
        The stretch: aligned places ``first … first + places - 1`` (fewer if
        the data ends sooner).
    val_fraction : float
        Share of the stretch (its beginning) that validates.
    modality_sets : tuple of tuple of str
        Candidate feature sets (see :mod:`dynlcd.descriptors`).
    pca_grid : tuple of int
        Candidate PCA sizes.
    seq_lens : tuple of int
        Candidate sequence lengths s (= templates per group).
    s_ref : int
        Sequence length at which λ is chosen.
    s_limit : int
        Longest s the edge extension of ``seq_lens`` may reach; query offsets
        leave room for it.
    lambda_fractions : tuple of float
        λ / λ_max values, increasing (see :func:`fraction_grid`); ℓ2,1-only
        and G1-only search it, the full version its square.
    lambda_floor : float
        Smallest fraction a lower-edge extension may add.
    max_extensions : int
        Extensions per grid axis and side.
    windows : tuple of int
        Correctness windows in places: settings are chosen at the first,
        every number is given at both.
    band : float
        Velocity band of the order-aware score (1 ± band).
    n_val_queries, n_test_queries : int
        Random query offsets per part.
    solver : {"fast", "active", "irls"}
        The solver of :func:`dynlcd.roms.match_sequences` (``"fast"``: ADMM
        stopped at the certified gap ``gap_tol``).
    tol, gap_tol, max_iter : float, float, int
        Stopping rule and budget (``tol``: the certified-gap target of
        ``"active"``, the relative decrease of ``"irls"``; unused by
        ``"fast"``); a solve counts as certified when its duality gap is at
        most ``gap_tol``.
    seed : int
        Query offsets and learned modalities (ORB vocabulary).
    """

    source: str = "nordland"
    data_root: str | None = None
    map_dir: str | None = None
    query_dir: str | None = None
    column: str = "Nordland"
    first: int = 0
    places: int = 1788
    val_fraction: float = 0.3
    modality_sets: tuple = (("intensity", "ldb", "gist", "hog"), ("hog",), ("intensity", "hog"))
    pca_grid: tuple = (16, 32)
    seq_lens: tuple = (5, 10, 20)
    s_ref: int = 10
    s_limit: int = 40
    lambda_fractions: tuple = field(default_factory=fraction_grid)
    lambda_floor: float = 1e-3
    max_extensions: int = 2
    windows: tuple = (10, 5)
    band: float = 0.2
    n_val_queries: int = 120
    n_test_queries: int = 120
    solver: str = "fast"
    tol: float = 1e-4
    gap_tol: float = 1e-4
    max_iter: int = 20000
    seed: int = 0


confs = Presets("roms_table2 experiment", {
    "full": Conf(),
    "smoke": Conf(places=150, modality_sets=(("hog",), ("intensity", "hog")), pca_grid=(16,), seq_lens=(5, 10),
                  s_ref=5, s_limit=10, lambda_fractions=fraction_grid(0.03, 0.3, 3), max_extensions=1,
                  n_val_queries=16, n_test_queries=24),
})


def _check_conf(conf: Conf) -> None:
    """Clear errors before any work."""
    if conf.source not in ("nordland", "images"):
        raise ValueError(f"source: expected 'nordland' or 'images', got {conf.source!r}")
    if not (0 < conf.val_fraction < 1):
        raise ValueError(f"val_fraction: expected a value in (0, 1), got {conf.val_fraction}")
    if conf.s_ref not in conf.seq_lens:
        raise ValueError(f"s_ref: expected one of seq_lens {conf.seq_lens}, got {conf.s_ref}")
    if min(conf.seq_lens) < 2 or conf.s_limit < max(conf.seq_lens):
        raise ValueError(f"seq_lens, s_limit: expected lengths >= 2 and s_limit >= {max(conf.seq_lens)}, got "
                         f"{conf.seq_lens}, {conf.s_limit}")
    fr = list(conf.lambda_fractions)
    if not fr or fr != sorted(set(fr)) or fr[0] <= 0 or fr[-1] > 1:
        raise ValueError(f"lambda_fractions: expected increasing values in (0, 1], got {conf.lambda_fractions}")
    if not (0 < conf.lambda_floor <= fr[0]):
        raise ValueError(f"lambda_floor: expected 0 < floor <= {fr[0]}, got {conf.lambda_floor}")
    if len(conf.windows) != 2 or min(conf.windows) <= 0:
        raise ValueError(f"windows: expected two positive windows (choice, second), got {conf.windows}")
    from dynlcd.roms.matching import SOLVERS

    if conf.solver not in SOLVERS:
        raise ValueError(f"solver: expected one of {tuple(SOLVERS)}, got {conf.solver!r}")
    if conf.first < 0 or conf.places < 4:
        raise ValueError(f"first, places: expected first >= 0 and places >= 4, got {conf.first}, {conf.places}")
    if conf.max_extensions < 0:
        raise ValueError(f"max_extensions: expected >= 0, got {conf.max_extensions}")


# ------------------------------------------------------------------ data


def _sequences(conf: Conf):
    """The map and query image sequences and the stretch's frame indices."""
    from dynlcd.datasets import get_dataset

    if conf.source == "nordland":
        from dynlcd.paths import data_root

        root = data_root(conf.data_root)
        folder = Path(root) / "nordland" if root is not None else None
        if folder is None or not (folder / "summer").is_dir():
            raise FileNotFoundError(f"data_root: no nordland/summer under {root!r}")
        ds = get_dataset("nordland", folder)
        a, b, total = ds["summer"], ds["winter"], len(ds)
    elif conf.source == "images":
        if not conf.map_dir or not conf.query_dir:
            raise ValueError("map_dir, query_dir: both required when source = 'images'")
        a, b = get_dataset("images", conf.map_dir), get_dataset("images", conf.query_dir)
        total = min(len(a), len(b))
    else:
        raise ValueError(f"source: expected 'nordland' or 'images', got {conf.source!r}")
    if conf.first >= total:
        raise ValueError(f"first: the data has {total} aligned places, got first = {conf.first}")
    idx = range(int(conf.first), min(int(conf.first) + int(conf.places), total))
    return a, b, idx


def load_images(conf: Conf) -> tuple[list, list]:
    """The map and query images of the stretch (``places`` aligned places from ``first``)."""
    a, b, idx = _sequences(conf)
    return [a.image(i) for i in idx], [b.image(i) for i in idx]


def inputs(conf: Conf) -> list[Path]:
    """The folders the experiment reads, resolved (map and query traversal): every cache key of this module holds
    their content (:func:`dynlcd.cache.fingerprint`), so another folder or edited images never get another's results.
    """
    a, b, _ = _sequences(conf)
    return [Path(a.folder).resolve(), Path(b.folder).resolve()]


def raw_features(conf: Conf, name: str, images_map, images_query, *, cache_dir=None) -> tuple[np.ndarray, np.ndarray]:
    """One modality's raw rows for the map and query images of the stretch (:func:`dynlcd.cache.cached_arrays`).

    Learned modalities (ORB-BoW) are fitted on the validation map frames only,
    with ``conf.seed``. The key holds the folders read (:func:`inputs`, by
    content), the stretch, the validation share, the seed, the modality and
    the code.
    """
    from dynlcd import cache
    from dynlcd import descriptors as dd

    def compute():
        d = dd.get_descriptor(name)
        if hasattr(d, "fit"):
            n_val = int(round(conf.val_fraction * len(images_map)))
            d.fit(images_map[:n_val], seed=conf.seed)
        return {"map": d.describe(images_map), "query": d.describe(images_query)}

    key = {"modality": name, "source": conf.source, "first": int(conf.first), "places": int(conf.places),
           "n": [len(images_map), len(images_query)], "val_fraction": conf.val_fraction, "seed": conf.seed}
    z = cache.cached_arrays("roms_features", key, compute, inputs=inputs(conf), cache_dir=cache_dir)
    return z["map"], z["query"]


def _features(raw, mods, pca, n_val):
    from dynlcd import descriptors as dd

    mm = dd.Multimodal([dd.get_descriptor(k) for k in mods], pca=min(int(pca), n_val,
                                                                     sum(raw[k][0].shape[1] for k in mods)))
    mm.fit(raw=[raw[k][0][:n_val] for k in mods])
    return mm.transform([raw[k][0] for k in mods]), mm.transform([raw[k][1] for k in mods])


def _starts(n_part, s_max, k, rng):
    return np.sort(rng.choice(n_part - s_max + 1, size=min(k, n_part - s_max + 1), replace=False))


def _part_starts(conf: Conf, N: int) -> tuple[int, dict, dict]:
    """``n_val``, the parts' ``(lo, hi)`` and their random query offsets (the first draws of ``conf.seed``)."""
    rng = np.random.default_rng(conf.seed)
    n_val = int(round(conf.val_fraction * N))
    parts = {"validation": (0, n_val), "test": (n_val, N)}
    for p, (lo, hi) in parts.items():
        if hi - lo < conf.s_limit:
            raise ValueError(f"places: the {p} part has {hi - lo} places, fewer than s_limit = {conf.s_limit}")
    starts = {p: _starts(hi - lo, conf.s_limit, k, rng) for (p, (lo, hi)), k in
              zip(parts.items(), (conf.n_val_queries, conf.n_test_queries), strict=True)}
    return n_val, parts, starts


# ------------------------------------------------------------ evaluation


def _curve(ev):
    pr = ev["pr"]
    return {"precision": np.asarray(pr.precision).round(4).tolist(), "recall": np.asarray(pr.recall).round(4).tolist()}


def _summary(centre, confidence, starts, s, windows, gap=None, gap_tol=None) -> dict:
    """Recall at 100 % precision, AP and accuracy at ``windows[0]`` (and ``alt_`` at ``windows[1]``).

    With ``gap``: the certified solves (``gap <= gap_tol``), their gaps, and
    ``cert_`` numbers on the certified queries only.
    """
    from dynlcd import roms

    centre, confidence, starts = np.asarray(centre, float), np.asarray(confidence, float), np.asarray(starts)
    ev = roms.evaluate_sequences(centre, confidence, starts, s, tolerance=windows[0])
    out = {"r100": ev["r100"], "k100": ev["k100"], "n": ev["n"], "ci_lo": ev["r100_ci"][0], "ci_hi": ev["r100_ci"][1],
           "ap": ev["ap"], "acc": ev["acc"], "n_correct": ev["n_correct"], "curve": _curve(ev)}
    alt = roms.evaluate_sequences(centre, confidence, starts, s, tolerance=windows[1])
    out.update(alt_r100=alt["r100"], alt_k100=alt["k100"], alt_ci_lo=alt["r100_ci"][0], alt_ci_hi=alt["r100_ci"][1],
               alt_acc=alt["acc"])
    if gap is not None:
        gap = np.asarray(gap, float)
        cert = gap <= gap_tol
        out.update(certified=int(cert.sum()), n_solves=int(len(gap)), gap_median=float(np.median(gap)),
                   gap_max=float(np.max(gap)))
        if cert.all():
            c = ev
        elif cert.any():
            c = roms.evaluate_sequences(centre[cert], confidence[cert], starts[cert], s, tolerance=windows[0])
        else:
            c = {"r100": float("nan"), "k100": 0, "n": 0, "r100_ci": (0.0, 1.0)}
        out.update(cert_r100=c["r100"], cert_k100=c["k100"], cert_n=c["n"], cert_ci_lo=c["r100_ci"][0],
                   cert_ci_hi=c["r100_ci"][1])
    return out


# -------------------------------------------------------------- matchers


def _seqslam(Pm, Pq, starts, s, windows):
    from dynlcd import seqslam

    r = seqslam.seqslam(Pm, Pq, seqslam.SeqSlamConfig(ds=s, trajectory="end"), queries=starts + s - 1)
    return _summary(r.match - (s - 1) / 2, r.confidence, starts, s, windows)


def _nn(Xm, Xq, starts, s, calibrated, windows):
    """Cosine nearest neighbour of each sequence's centre frame (calibrated: minus the best rival beyond the window)."""
    Mn = Xm / np.maximum(np.linalg.norm(Xm, axis=1, keepdims=True), 1e-12)
    c = starts + s // 2
    Qn = Xq[c] / np.maximum(np.linalg.norm(Xq[c], axis=1, keepdims=True), 1e-12)
    S = Qn @ Mn.T
    match = np.argmax(S, axis=1)
    best = S[np.arange(len(c)), match]
    conf = best.copy()
    if calibrated:
        far = np.abs(np.arange(len(Xm))[None, :] - match[:, None]) > windows[0]
        conf = best - np.where(far, S, -np.inf).max(axis=1)
    return _summary(match + (s - 1) / 2 - s // 2, conf, starts, s, windows)


# ------------------------------------------------------------ ROMS points


@dataclass(frozen=True)
class PointConf:
    """One ROMS run on a part of the stretch: a point of the λ and sequence-length studies.

    Attributes
    ----------
    table2 : Conf
        The Table II conf (data, parts, query offsets, solver, windows).
    modalities : str
        Feature set, ``"+"``-joined.
    pca : int
        PCA size (at most the validation part's size and the raw dimension).
    f1, f2 : float
        λ1 / λ1_max and λ2 / λ2_max (zero turns a regulariser off); λ_max is
        :func:`lambda_scale` at ``s`` on the validation part, for either part.
    s : int
        Sequence length (= templates per group).
    part : {"validation", "test"}
    stride : int
        0: the part's random query offsets; k > 0: offsets ``0, k, 2k, …``
        (block-aligned queries, for the overlap study).
    """

    table2: Conf
    modalities: str
    pca: int
    f1: float
    f2: float
    s: int
    part: str = "validation"
    stride: int = 0


def _point_data(conf: Conf, modalities: str, pca: int, cache_dir) -> dict:
    """Features ``Xm, Xq`` (N, d) of the stretch (fitted on validation), ``n_val``, parts and query offsets.

    Made once per process and inputs (:func:`dynlcd.cache.memo`; a swapped folder is loaded again).
    """
    from dynlcd import cache

    def compute():
        maps, queries = load_images(conf)
        n_val, parts, starts = _part_starts(conf, len(maps))
        mods = modalities.split("+")
        raw = {k: raw_features(conf, k, maps, queries, cache_dir=cache_dir) for k in mods}
        Xm, Xq = _features(raw, mods, pca, n_val)
        return {"Xm": Xm, "Xq": Xq, "n_val": n_val, "parts": parts, "starts": starts}

    return cache.memo("roms_point_data", {"conf": conf, "modalities": modalities, "pca": int(pca)}, compute,
                      inputs=inputs(conf))


def lambda_scale(map_feats, query_feats, starts, s: int) -> tuple[float, float]:
    """Median over the query sequences of :func:`dynlcd.roms.lambda_max` (λ1_max, λ2_max) for groups of ``s``.

    Parameters
    ----------
    map_feats : array_like, shape (N, m)
    query_feats : array_like, shape (Q, m)
    starts : array_like of int, shape (K,)
        First frame of each query sequence (``seq_len = s``).
    s : int
    """
    from dynlcd import roms

    M = np.asarray(map_feats, float)
    Q = np.asarray(query_feats, float)
    starts = np.asarray(starts, np.intp)
    if M.ndim != 2 or Q.ndim != 2 or M.shape[1] != Q.shape[1]:
        raise ValueError(f"map_feats, query_feats: expected (N, m) and (Q, m), got {M.shape}, {Q.shape}")
    if starts.size == 0 or starts.min() < 0 or starts.max() + s > len(Q):
        raise ValueError(f"starts: expected offsets with a full sequence of {s} inside {len(Q)} query frames")
    D = np.ascontiguousarray(M.T)
    g = roms.contiguous_groups(D.shape[1], s)
    lm = np.array([roms.lambda_max(D, Q[t:t + s].T, g) for t in starts])
    return float(np.median(lm[:, 0])), float(np.median(lm[:, 1]))


def _lmax(d: dict, s: int) -> tuple[float, float]:
    """:func:`lambda_scale` on the validation part of ``d`` (its random query offsets)."""
    n_val = d["n_val"]
    return lambda_scale(d["Xm"][:n_val], d["Xq"][:n_val], d["starts"]["validation"], s)


def solve_part(conf: PointConf, cache_dir=None, keep_weights: bool = False):
    """The point's solves: ``(SequenceMatches, starts, (lam1, lam2), (lam1_max, lam2_max), map, query)``."""
    from dynlcd import roms

    c = conf.table2
    if conf.part not in ("validation", "test"):
        raise ValueError(f"part: expected 'validation' or 'test', got {conf.part!r}")
    d = _point_data(c, conf.modalities, conf.pca, cache_dir)
    lo, hi = d["parts"][conf.part]
    s = int(conf.s)
    lmax = _lmax(d, s)
    lam1, lam2 = float(conf.f1) * lmax[0], float(conf.f2) * lmax[1]
    starts = (d["starts"][conf.part] if conf.stride == 0 else np.arange(0, hi - lo - s + 1, int(conf.stride)))
    M, Q = d["Xm"][lo:hi], d["Xq"][lo:hi]
    m = roms.match_sequences(M, Q, starts, s, s, lam1, lam2, solver=c.solver, tol=c.tol, gap_tol=c.gap_tol,
                             max_iter=c.max_iter, velocities=roms.velocity_band(c.band), keep_weights=keep_weights)
    return m, starts, (lam1, lam2), lmax, M, Q


def roms_point(conf: PointConf, *, cache_dir=None, use_cache: bool = True) -> list[dict]:
    """ROMS at one (λ1/λ1_max, λ2/λ2_max, s) on one part: one row per score, cached by ``conf`` and the inputs.

    A module-level ``main`` of one point, so :func:`dynlcd.experiments.sweep`
    can run a grid of them as Dask tasks, and an interrupted grid resumes.
    Rows: ``score``, ``lam1``, ``lam2`` (absolute), ``lam1_max``,
    ``lam2_max``, the query ``starts`` and per query ``centre``,
    ``confidence``, ``gap``, ``iterations``; and the summary of
    ``_summary`` (``r100``, ``k100``, ``n``, ``ci_lo``, ``ci_hi``, ``ap``,
    ``alt_…``, ``certified``, ``n_solves``, ``cert_…``, ``curve``).
    """
    from dynlcd import roms

    def compute():
        m, starts, lam, lmax, _, _ = solve_part(conf, cache_dir)
        c = conf.table2
        rows = []
        for name in roms.score_names():
            rows.append({"score": name, "lam1": lam[0], "lam2": lam[1], "lam1_max": lmax[0], "lam2_max": lmax[1],
                         "starts": starts.tolist(), "centre": m.centre[name].tolist(),
                         "confidence": m.confidence[name].tolist(), "gap": m.gap.tolist(),
                         "iterations": m.iterations.tolist(),
                         **_summary(m.centre[name], m.confidence[name], starts, conf.s, c.windows, m.gap, c.gap_tol)})
        return rows

    return cached("roms_point", conf, compute, cache_dir=cache_dir, use_cache=use_cache,
                  inputs=inputs(conf.table2))


def points(point_confs, *, client=None, cache_dir=None, use_cache: bool = True, progress: bool = False,
           desc: str = "ROMS points") -> list[dict]:
    """:func:`roms_point` for each conf (Dask tasks with a client), as ``{score: row}`` per conf, in order."""
    from dynlcd.parallel import map_ordered

    pcs = list(point_confs)
    done = map_ordered(functools.partial(roms_point, cache_dir=cache_dir, use_cache=use_cache), pcs, client=client,
                       progress=progress, desc=desc)
    return [{r["score"]: r for r in rows} for rows in done]


# ------------------------------------------------------------ the run


def _choose_features(conf: Conf, raw: dict, n_val: int):
    """Feature rows (single-image NN accuracy on every validation frame) and the chosen ``(mods, pca)``."""
    from dynlcd import roms

    rows: list[dict] = []
    best: tuple[float, tuple, int] | None = None
    for ms in conf.modality_sets:
        for pca in conf.pca_grid:
            Xm, Xq = _features(raw, ms, pca, n_val)
            # one frame, the nearest place only: a criterion of its own, independent of the sequence windows
            allv = np.arange(n_val)
            Mn = Xm[:n_val] / np.maximum(np.linalg.norm(Xm[:n_val], axis=1, keepdims=True), 1e-12)
            Qn = Xq[:n_val] / np.maximum(np.linalg.norm(Xq[:n_val], axis=1, keepdims=True), 1e-12)
            hit = np.abs(np.argmax(Qn @ Mn.T, axis=1) - allv) <= 1
            k = int(hit.sum())
            pca_used = int(min(pca, n_val, sum(raw[m][0].shape[1] for m in ms)))
            row = {"modalities": "+".join(ms), "pca": pca_used, "nn_acc": k / n_val, "n": int(n_val),
                   "n_correct": k, "acc_ci": roms.wilson(k, n_val)}
            rows.append(row)
            if best is None or k / n_val > best[0]:
                best = (k / n_val, ms, pca_used)
    assert best is not None  # modality_sets and pca_grid are non-empty
    return rows, "+".join(best[1]), best[2]


def _brief(r: dict) -> dict:
    """A summary without the per-query arrays."""
    drop = ("starts", "centre", "confidence", "gap", "iterations", "curve")
    return {k: v for k, v in r.items() if k not in drop}


def _run(conf: Conf, progress: bool, cache_dir, client=None, use_cache: bool = True) -> dict:
    from dynlcd import roms, seqslam

    maps, queries = load_images(conf)
    N = len(maps)
    n_val, parts, starts = _part_starts(conf, N)
    mods_all = sorted({k for ms in conf.modality_sets for k in ms})
    raw = {k: raw_features(conf, k, maps, queries, cache_dir=cache_dir) for k in mods_all}

    # 1. features on validation
    feat_rows, mods, pca = _choose_features(conf, raw, n_val)
    d = _point_data(conf, mods, pca, cache_dir)
    Xm, Xq = d["Xm"], d["Xq"]
    P = (seqslam.preprocess(maps), seqslam.preprocess(queries))
    names = roms.score_names()
    W = conf.windows
    seen: dict = {"validation": {}, "test": {}}  # every point's results, once

    def run_points(pcs):
        todo = [pc for pc in dict.fromkeys(pcs) if pc not in seen[pc.part]]
        for pc, res in zip(todo, points(todo, client=client, cache_dir=cache_dir, use_cache=use_cache,
                                        progress=progress), strict=True):
            seen[pc.part][pc] = res
        return [seen[pc.part][pc] for pc in pcs]

    def point(f1, f2, s, part="validation"):
        return PointConf(conf, mods, pca, round_sig(f1), round_sig(f2), int(s), part)

    # 2. λ per variant at s_ref (every score picks its own), with edge extension
    fr = [float(x) for x in conf.lambda_fractions]

    def lam_axes(variant):
        mk = functools.partial(Axis, floor=conf.lambda_floor, cap=1.0, kind="lambda", budget=conf.max_extensions)
        return {"f1": mk(fr)} if variant == "l21" else {"f2": mk(fr)} if variant == "g1" else \
            {"f1": mk(fr), "f2": mk(fr)}

    def lam_eval(variant, keys):
        fs = [(k[0], 0.0) if variant == "l21" else (0.0, k[0]) if variant == "g1" else k for k in keys]
        res = run_points([point(a, b, conf.s_ref) for a, b in fs])
        return dict(zip(keys, res, strict=True))

    # every variant's first grid in one batch (Dask tasks with a client)
    run_points([point(a, 0.0, conf.s_ref) for a in fr] + [point(0.0, b, conf.s_ref) for b in fr]
               + [point(a, b, conf.s_ref) for a in fr for b in fr])
    lam_choice, grids = {}, {}
    for v in VARIANT_ROWS:
        axes = lam_axes(v)
        picks = search(axes, functools.partial(lam_eval, v), names)
        grids[v] = {f: list(a.values) for f, a in axes.items()}
        for name, (key, how, tied, _, res) in picks.items():
            f1, f2 = (key[0], 0.0) if v == "l21" else (0.0, key[0]) if v == "g1" else key
            edges = {f: axes[f].describe(val) for f, val in zip(axes, key, strict=True)}
            zero = all(res[k][name]["r100"] == 0 for k in res)
            lam_choice[v, name] = dict(f1=f1, f2=f2, how=how, tied=tied, grid_points=len(res), zero_everywhere=zero,
                                       steps=min(e[0] for e in edges.values()),
                                       edge="; ".join(f"{f}: {e[1]}" for f, e in edges.items()),
                                       extended="; ".join(f"{f} {x}" for f, a in axes.items() for x in a.log) or "none",
                                       grid={f: list(a.values) for f, a in axes.items()})

    # 3. s per row at its λ, with edge extension
    def s_axis():
        return {"s": Axis(conf.seq_lens, floor=2, cap=conf.s_limit, kind="s", budget=conf.max_extensions)}

    run_points([point(c["f1"], c["f2"], s) for c in lam_choice.values() for s in conf.seq_lens])
    chosen: dict = {}
    for (v, name), c in lam_choice.items():
        ax = s_axis()

        def s_eval(keys, c=c):
            res = run_points([point(c["f1"], c["f2"], k[0]) for k in keys])
            return dict(zip(keys, res, strict=True))

        key, how, tied, r, _ = search(ax, s_eval, [name])[name]
        steps, edge = ax["s"].describe(key[0])
        chosen[f"{VARIANT_ROWS[v]}, {name}"] = dict(
            kind="roms", variant=v, score=name, s=key[0], f1=c["f1"], f2=c["f2"], lam1=r["lam1"], lam2=r["lam2"],
            lam_how=c["how"], lam_tied=c["tied"], lam_steps=c["steps"], lam_edge=c["edge"],
            lam_extended=c["extended"], lam_zero_everywhere=c["zero_everywhere"], s_how=how, s_tied=tied,
            s_steps=steps, s_edge=edge, s_extended="; ".join(ax["s"].log) or "none", s_grid=list(ax["s"].values),
            val_r100=r["r100"], val_k100=r["k100"], val_n=r["n"], val_ap=r["ap"])

    # baselines: SeqSLAM's s (same rule), single-image NN has no setting (centre frame at s_ref)
    def part_of(p, X):
        lo, hi = parts[p]
        return X[lo:hi]

    def baseline(kind, p, s):
        st = starts[p]
        if kind == "seqslam-same":
            return {"SeqSLAM (same features)": _seqslam(part_of(p, Xm), part_of(p, Xq), st, s, W)}
        if kind == "seqslam-own":
            return {"SeqSLAM (own images)": _seqslam(part_of(p, P[0]), part_of(p, P[1]), st, s, W)}
        return {"single image (NN)": _nn(part_of(p, Xm), part_of(p, Xq), st, s, False, W),
                "single image (NN)+calibrated": _nn(part_of(p, Xm), part_of(p, Xq), st, s, True, W)}

    val_rows = []
    for kind, label in (("seqslam-same", "SeqSLAM (same features)"), ("seqslam-own", "SeqSLAM (own images)")):
        ax = s_axis()
        memo: dict = {}

        def b_eval(keys, kind=kind, memo=memo):
            for k in keys:
                if k not in memo:
                    memo[k] = baseline(kind, "validation", k[0])
            return {k: memo[k] for k in keys}

        key, how, tied, r, _ = search(ax, b_eval, [label])[label]
        steps, edge = ax["s"].describe(key[0])
        chosen[label] = dict(kind=kind, variant="", score=None, s=key[0], s_how=how, s_tied=tied, s_steps=steps,
                             s_edge=edge, s_extended="; ".join(ax["s"].log) or "none", s_grid=list(ax["s"].values),
                             val_r100=r["r100"], val_k100=r["k100"], val_n=r["n"], val_ap=r["ap"])
        val_rows += [{"kind": kind, "row": label, "s": k[0], "f1": None, "f2": None, "lam1": None, "lam2": None,
                      **_brief(res[label])} for k, res in memo.items()]
    for label, r in baseline("nn", "validation", conf.s_ref).items():
        chosen[label] = dict(kind="nn", variant="", score=None, s=conf.s_ref, s_how="no setting", s_steps=None,
                             s_edge="fixed (the centre frame)", s_extended="none", s_grid=[conf.s_ref],
                             val_r100=r["r100"], val_k100=r["k100"], val_n=r["n"], val_ap=r["ap"])
        val_rows.append({"kind": "nn", "row": label, "s": conf.s_ref, "f1": None, "f2": None, "lam1": None,
                         "lam2": None, **_brief(r)})
    for pc, res in seen["validation"].items():
        for name, r in res.items():
            val_rows.append({"kind": "roms", "row": name, "s": pc.s, "f1": pc.f1, "f2": pc.f2, **_brief(r)})

    # 4. test, once per distinct setting (settings fixed above)
    test_pcs = list(dict.fromkeys(point(c["f1"], c["f2"], c["s"], "test") for c in chosen.values()
                                  if c["kind"] == "roms"))
    test_res = dict(zip(test_pcs, run_points(test_pcs), strict=True))
    test_rows, curves, done = [], {}, {}
    for label, c in chosen.items():
        if c["kind"] == "roms":
            r = test_res[point(c["f1"], c["f2"], c["s"], "test")][c["score"]]
        else:
            if (c["kind"], c["s"]) not in done:
                done[c["kind"], c["s"]] = baseline(c["kind"], "test", c["s"])
            r = done[c["kind"], c["s"]][label]
        test_rows.append({"row": label, "kind": c["kind"], "variant": c["variant"], "score": c["score"], "s": c["s"],
                          "f1": c.get("f1"), "f2": c.get("f2"), "lam1": c.get("lam1"), "lam2": c.get("lam2"),
                          **{k: v for k, v in _brief(r).items() if k not in ("score", "lam1", "lam2")}})
        curves[label] = r["curve"]
    solves = {}
    for p, done_p in seen.items():
        firsts = [next(iter(res.values())) for res in done_p.values()]
        solves[p] = {"certified": sum(int(r["certified"]) for r in firsts), "n": sum(int(r["n_solves"]) for r in firsts),
                     "points": len(firsts)}
    return {"column": conf.column, "first": int(conf.first), "places": N, "n_val": n_val, "windows": list(W),
            "solver": conf.solver, "gap_tol": conf.gap_tol, "inputs": [str(p) for p in inputs(conf)],
            "features": feat_rows,
            "chosen_features": {"modalities": mods, "pca": pca},
            "lambda_max": [{"s": s, "lam1_max": lm[0], "lam2_max": lm[1]}
                           for s in sorted({int(pc.s) for pc in seen["validation"]}) for lm in [_lmax(d, s)]],
            "lambda_grids": grids, "validation": val_rows,
            "choices": [{"row": k, **{f: (", ".join(f"{x:g}" for x in v) if isinstance(v, list) else v)
                                      for f, v in c.items()}} for k, c in chosen.items()],
            "test": test_rows, "curves": curves, "solves": solves,
            "starts": {k: v.tolist() for k, v in starts.items()}}


def main(conf: Conf | str = "full", *, cache_dir=None, progress: bool = False, use_cache: bool = True, client=None,
         **overrides):
    """Run the protocol; returns a dict of tidy tables (``features``, ``validation``, ``choices``, ``test``) and more.

    Parameters
    ----------
    conf : Conf or str
        A conf or a name in ``confs``.
    cache_dir : path, optional
        Result and feature cache (see :func:`dynlcd.experiments.cache_root`).
    progress : bool
    use_cache : bool
    client : distributed.Client, optional
        Run the ROMS points (every λ and s of the searches, and the test
        runs) as Dask tasks, one :func:`roms_point` each, cached per point so
        an interrupted run resumes; the choices are made here, in order.
    **overrides
        Conf fields to replace (``data_root``, ``first``, ``places``, …).

    Returns
    -------
    dict
        ``features``, ``validation``, ``choices`` (per Table II row: the
        chosen settings, how they were chosen, the grid, the distance from
        its edge, the extensions), ``test`` (per row: counts, Wilson
        intervals at both windows, certified solves, numbers on the
        certified solves only), ``solves`` (certified / total per part),
        ``lambda_max``, ``lambda_grids``, ``curves``, ``starts``, ``inputs``.
    """
    conf = resolve_conf(conf, confs, **overrides)
    _check_conf(conf)
    out = cached("roms_table2", conf, lambda: _run(conf, progress, cache_dir, client, use_cache), cache_dir=cache_dir,
                 use_cache=use_cache, inputs=inputs(conf))
    for k in ("features", "validation", "choices", "test"):
        out[k] = Table(out[k])
    return out


# --------------------------------------------------------------- verdicts


def paper_values(column: str, *, path=None) -> dict:
    """Paper numbers (percent) of one Table II column, read from ``book/claims.yml`` (``scorecard.paper_value``)."""
    from dynlcd import scorecard

    out = {}
    for key, item in (("SeqSLAM", "SeqSLAM"), ("ROMS (l2,1 only)", "ROMS l2,1 only"),
                      ("ROMS (G1 only)", "ROMS G1 only"), ("ROMS (full)", "ROMS")):
        v = scorecard.paper_value("002", f"Table II, {column}, {item}", path=path)
        out[key] = float(v.replace("%", "").strip())
    return out


#: Percentage points within which a cell counts as reproduced (besides the paper's value inside our interval).
MARGIN = 5.0
#: The alternatives to the paper's score, and what each one removes.
_ALTERNATIVES = {"diagonal": "order-free score", "paper+calibrated": "uncalibrated confidence",
                 "diagonal+calibrated": "order-free score and uncalibrated confidence"}


def _row(test, label):
    for r in test:
        if r["row"] == label:
            return r
    raise KeyError(f"no test row {label!r}")


def _cell_verdict(test, cell: str, p: float, pre: str = "") -> tuple[str, str, str, float]:
    """``(status, explained_by, backing_row, ours %)`` of one cell from the fields ``pre + "r100"``, ``pre + "ci_lo"`` …

    ``pre`` is ``""`` (the choice window), ``"alt_"`` (the second window) or
    ``"cert_"`` (certified solves only; rows without solves use their own numbers).
    """
    def g(row, key):
        return row.get(pre + key, row[key])

    nn = _row(test, "single image (NN)")
    seq_same, seq_own = _row(test, "SeqSLAM (same features)"), _row(test, "SeqSLAM (own images)")
    ours = seq_own if cell == "SeqSLAM" else _row(test, f"{cell}, paper")

    def above(a, b):  # a clearly above b: the intervals do not overlap
        return g(a, "ci_lo") > g(b, "ci_hi")

    o = 100 * g(ours, "r100")
    if not math.isfinite(o):
        return "not reproducible here", "no certified solve", ours["row"], o
    if abs(o - p) <= MARGIN or 100 * g(ours, "ci_lo") <= p <= 100 * g(ours, "ci_hi"):
        return "reproduced", "reproduced", ours["row"], o
    if cell != "SeqSLAM":
        alts = [_row(test, f"{cell}, {k}") for k in _ALTERNATIVES]
        best = max(alts, key=lambda x: (g(x, "r100"), x["ap"]))
        if above(best, ours):
            return "differs", f"the paper's rule ({_ALTERNATIVES[best['row'].split(', ')[-1]]})", best["row"], o
        if above(seq_same, ours):
            return ("differs", "the method (Eq. 8's weights; SeqSLAM on the same features is clearly above)",
                    seq_same["row"], o)
        if g(nn, "acc") < 0.5:
            return "differs", "the features", nn["row"], o
        return "differs", "the data", seq_own["row"], o
    if above(seq_same, seq_own) or above(seq_own, seq_same):
        return "differs", "the features", seq_same["row"], o
    return "differs", "the data", seq_own["row"], o


def _choice(result, label):
    for c in result.get("choices", []):
        if c["row"] == label:
            return c
    return None


def verdicts(result: dict, paper: dict | None = None) -> Table:
    """One verdict per Table II cell, computed from the result (never typed in a notebook).

    Rules, in order (each has a unit test):

    1. **reproduced** when the paper's value lies inside our Wilson 95 %
       interval or within ``MARGIN`` points of ours;
    2. else **the paper's rule (…)** when the best of the order-aware /
       calibrated scores on the same solves is clearly above the paper's
       score (intervals apart);
    3. else for ROMS **the method (…)** when SeqSLAM on the same features is
       clearly above; **the features** when single-image top-1 accuracy on
       the shared features is below 0.5; else **the data**; for SeqSLAM
       **the features** when its own-image and same-feature rows are clearly
       apart, else **the data**;
    4. the same rules at the second window (``alt_…``): ``stable`` says
       whether the verdict is the same there;
    5. when some solves behind the cell were not certified, the verdict is
       also taken on the certified solves only; if it changes the status is
       **not reproducible here** (the numbers rest on uncertified solves);
    6. notes: a setting chosen by a tie-break (and a row with zero recall
       at every λ on validation), a choice at a grid edge, zero recall on
       the test part.

    Parameters
    ----------
    result : dict
        :func:`main`'s output.
    paper : dict, optional
        Paper values in percent (default :func:`paper_values` of the result's column).

    Returns
    -------
    Table
        Columns ``cell, paper, ours, ours_n, ours_ci, order_aware, calibrated,
        seqslam_same, status, explained_by, backing_row, window, alt_window,
        alt_ours, alt_n, alt_status, alt_explained_by, stable, certified,
        cert_ours, cert_status, notes``.
    """
    if paper is None:
        paper = paper_values(result["column"])
    test = result["test"]
    W = result.get("windows", [None, None])
    rows = []
    for cell, p in paper.items():
        if cell != "SeqSLAM" and cell not in VARIANT_ROWS.values():
            continue
        ours = _row(test, "SeqSLAM (own images)" if cell == "SeqSLAM" else f"{cell}, paper")
        status, why, back, o = _cell_verdict(test, cell, p)
        a_status, a_why, _, a_o = _cell_verdict(test, cell, p, "alt_")
        notes = []
        cert = None
        c_status = c_o = None
        if ours.get("n_solves") is not None:
            cert = f"{ours['certified']}/{ours['n_solves']}"
            if ours["certified"] < ours["n_solves"]:
                c_status, c_why, _, c_o = _cell_verdict(test, cell, p, "cert_")
                notes.append(f"{cert} solves certified; on those only {c_o:.1f} % "
                             f"({ours['cert_k100']}/{ours['cert_n']}): {c_status} ({c_why})")
                if (c_status, c_why) != (status, why):
                    status, why = "not reproducible here", (f"rests on uncertified solves: {why} on all queries, "
                                                            f"{c_why} on the {ours['certified']} certified ones")
        ch = _choice(result, ours["row"])
        if ch is not None:
            if ch.get("lam_how") not in (None, "recall"):
                zero = " (every λ scored 0 on validation)" if ch.get("lam_zero_everywhere") else ""
                notes.append(f"λ chosen by {ch['lam_how']}{zero}")
            if ch.get("s_how") not in (None, "recall", "no setting"):
                notes.append(f"s chosen by {ch['s_how']}")
            for what in ("lam", "s"):
                e = ch.get(f"{what}_edge") or ""
                if "edge" in e:
                    notes.append(f"{'λ' if what == 'lam' else 's'} {e}")
        if ours["k100"] == 0:
            notes.append(f"zero recall: 0/{ours['n']} queries before the first false positive")
        alts = {k: _row(test, f"{cell}, {k}") for k in _ALTERNATIVES} if cell != "SeqSLAM" else {}
        rows.append({
            "cell": cell, "paper": p, "ours": o, "ours_n": f"{ours['k100']}/{ours['n']}",
            "ours_ci": f"[{100 * ours['ci_lo']:.1f}, {100 * ours['ci_hi']:.1f}]",
            "order_aware": 100 * alts["diagonal"]["r100"] if alts else None,
            "calibrated": 100 * alts["paper+calibrated"]["r100"] if alts else None,
            "order_aware_calibrated": 100 * alts["diagonal+calibrated"]["r100"] if alts else None,
            "seqslam_same": 100 * _row(test, "SeqSLAM (same features)")["r100"],
            "status": status, "explained_by": why, "backing_row": back, "window": W[0], "alt_window": W[1],
            "alt_ours": a_o, "alt_n": f"{ours['alt_k100']}/{ours['n']}", "alt_status": a_status,
            "alt_explained_by": a_why, "stable": (a_status, a_why) == _cell_verdict(test, cell, p)[:2],
            "certified": cert, "cert_ours": c_o, "cert_status": c_status, "notes": "; ".join(notes)})
    return Table(rows)


def result_box(result: dict, paper: dict | None = None) -> str:
    """A short Markdown "Result" admonition for the top of a page (from :func:`verdicts`)."""
    v = verdicts(result, paper)
    cf = result["chosen_features"]
    sv = result["solves"]
    k = sv["validation"]["certified"] + sv["test"]["certified"]
    n = sv["validation"]["n"] + sv["test"]["n"]
    nq = _row(result["test"], "SeqSLAM (own images)")["n"]
    W = result["windows"]
    last = result["first"] + result["places"] - 1
    lines = [f"```{{admonition}} Result ({result['column']}, places {result['first']}–{last})", ":class: tip",
             f"Recall at 100 % precision on the test part ({nq} query sequences at random offsets; a match is "
             f"correct within ±{W[0]} places, second window ±{W[1]}; features chosen on validation: "
             f"{cf['modalities']}, PCA {cf['pca']}). ROMS solves certified at gap ≤ {result['gap_tol']:g}: "
             f"**{k}/{n}** ({sv['validation']['certified']}/{sv['validation']['n']} validation, "
             f"{sv['test']['certified']}/{sv['test']['n']} test).", "",
             f"| cell | paper % | ours as written % (count, 95 % CI) | order-aware % | calibrated % | verdict "
             f"(±{W[0]}) | at ±{W[1]} | notes |", "|---|---|---|---|---|---|---|---|"]

    def pct(x):
        return "–" if x is None else f"{x:.1f}"

    for r in v:
        verdict = "reproduced" if r["status"] == "reproduced" else f"{r['status']}: {r['explained_by']}"
        if r["status"] == "differs":
            verdict += f" (row *{r['backing_row']}*)"
        alt = ("same" if r["stable"] else "reproduced" if r["alt_status"] == "reproduced"
               else f"{r['alt_status']}: {r['alt_explained_by']}")
        lines.append(f"| {r['cell']} | {r['paper']:.2f} | {r['ours']:.1f} ({r['ours_n']}, {r['ours_ci']}) | "
                     f"{pct(r['order_aware'])} | {pct(r['calibrated'])} | {verdict} | {alt} ({pct(r['alt_ours'])} %, "
                     f"{r['alt_n']}) | {r['notes'] or '–'} |")
    if v:
        lines.append("")
        lines.append(f"SeqSLAM on the same features as ROMS: {pct(v[0]['seqslam_same'])} %.")
    lines.append("```")
    return "\n".join(lines)


def _places(result) -> str:
    return f"places {result['first']}–{result['first'] + result['places'] - 1}"


def claims(result: dict, *, label: str = "", data: str = "", paper: dict | None = None,
           caption: bool = True) -> list[dict]:
    """Keyword arguments of :func:`dynlcd.scorecard.claim` for every Table II cell and the single-image caption.

    Parameters
    ----------
    result : dict
        :func:`main`'s output.
    label : str
        Added after the column in each item (e.g. ``" (places 894–1787)"`` for a second stretch).
    data : str
        What the data is (prefixed to the split computed from the result).
    paper : dict, optional
        As :func:`verdicts`.
    caption : bool
        Add the caption's claim (single-image matching has about 0 recall).

    Returns
    -------
    list of dict
        ``item, paper_value, ours, data, settings, status, why`` each; the
        texts come from :func:`verdicts` and the result, never from a notebook.
    """
    test = result["test"]
    W = result["windows"]
    n = _row(test, "SeqSLAM (own images)")["n"]
    split = (f"{data + '; ' if data else ''}{_places(result)}: validation {result['first']}–"
             f"{result['first'] + result['n_val'] - 1}, test the rest, {n} test query sequences at random offsets, "
             f"correct within ±{W[0]} places")
    cf = result["chosen_features"]
    out = []
    for v in verdicts(result, paper):
        ours = _row(test, "SeqSLAM (own images)" if v["cell"] == "SeqSLAM" else f"{v['cell']}, paper")
        ch = _choice(result, ours["row"]) or {}
        if ours.get("lam1") is not None:
            lam = (f"lam1/lam1_max={ours['f1']:g}, lam2/lam2_max={ours['f2']:g} (lam1={ours['lam1']:.3g}, "
                   f"lam2={ours['lam2']:.3g}; lambda by {ch.get('lam_how')}, {ch.get('lam_edge')}), ")
        else:
            lam = ""
        settings = (f"s={ours['s']} (by {ch.get('s_how')}, {ch.get('s_edge')}), {lam}chosen on validation; features "
                    f"{cf['modalities']}, PCA {cf['pca']}"
                    + (f"; solver {result['solver']}, certified gap <= {result['gap_tol']:g}" if lam else ""))
        alt = ("same verdict" if v["stable"] else "reproduced" if v["alt_status"] == "reproduced"
               else f"{v['alt_status']} ({v['alt_explained_by']})")
        text = (f"{v['ours']:.1f} % ({v['ours_n']}, 95 % CI {v['ours_ci']}); at ±{v['alt_window']}: "
                f"{v['alt_ours']:.1f} % ({v['alt_n']}), {alt}")
        if v["certified"] is not None:
            text += f"; {v['certified']} solves certified"
        why = ""
        if v["status"] != "reproduced":
            pct = (lambda x: "–" if x is None else f"{x:.1f} %")  # noqa: E731
            why = (f"{v['explained_by']}: row '{v['backing_row']}'; order-aware {pct(v['order_aware'])}, calibrated "
                   f"{pct(v['calibrated'])}, SeqSLAM on the same features {pct(v['seqslam_same'])}")
        if v["notes"]:
            why = f"{why}; {v['notes']}" if why else ""
            settings += f"; notes: {v['notes']}"
        out.append(dict(item=f"Table II, {result['column']}{label}, {v['cell']}", paper_value=f"{v['paper']:.2f} %",
                        ours=text, data=split, settings=settings, status=v["status"], why=why))
    nn = _row(test, "single image (NN)")
    ok = nn["r100"] <= 0.05
    if caption:
        out.append(dict(item=f"Table II caption, single-image matching has ~0 recall{label}", paper_value="about 0 %",
                        ours=f"{100 * nn['r100']:.1f} % ({nn['k100']}/{nn['n']}, 95 % CI {100 * nn['ci_lo']:.1f}–"
                             f"{100 * nn['ci_hi']:.1f})",
                        data=split, settings="cosine nearest neighbour of the centre frame, same features",
                        status="reproduced" if ok else "differs",
                        why="" if ok else "the cosine similarity of the best match already ranks some correct "
                                          "matches above every wrong one here"))
    return out
