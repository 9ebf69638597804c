"""Table II of ROMS (seed 002) under a fair protocol.

Every matcher sees the **same features**: ROMS (three regulariser versions
× the paper's score and an order-aware score × raw and calibrated
confidence), SeqSLAM and single-image nearest neighbour; SeqSLAM on its own
patch-normalised images is the literature row. The protocol:

1. places ``[0, val_fraction)`` are the validation part, the rest the test
   part; in each part the map is the map traversal's frames, grouped in
   fixed runs of ``s`` templates, and the queries are sequences of the query
   traversal starting at **random offsets** (never aligned to the groups);
2. the features (a modality set and a PCA size) are chosen on validation by
   single-image nearest-neighbour accuracy, a criterion that favours no
   sequence matcher;
3. per row, λ (on the row's own grid) and then the sequence length s are
   chosen on validation by recall at 100 % precision (ties: AP);
4. the test part is run once with the chosen settings.

A query is correct when its predicted centre is within s places of the
truth; every query has a true match. Counts and Wilson 95 % intervals go
with every number; each ROMS row also reports the certified duality gap of
its solves.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dynlcd.experiments._base import Table, cache_root, cached, resolve_conf

__all__ = ["Conf", "PointConf", "confs", "main", "load_images", "raw_features", "validation_point", "paper_values",
           "verdicts", "result_box", "VARIANT_ROWS"]

log = logging.getLogger(__name__)

#: ROMS versions: the regulariser kept, and their names in Table II.
VARIANT_ROWS = {"l21": "ROMS (l2,1 only)", "g1": "ROMS (G1 only)", "full": "ROMS (full)"}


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
    places : int
        First N aligned places used.
    val_fraction : float
    modality_sets : tuple of tuple of str
        Candidate feature sets (see :mod:`dynlcd.descriptors`).
    pca_grid : tuple of int
        Candidate PCA sizes (bounded by the solver's cost, m² per system).
    seq_lens : tuple of int
        Candidate sequence lengths s (= templates per group).
    s_ref : int
        Sequence length at which λ is chosen.
    lambda_grid : tuple of float
        λ values; ℓ2,1-only and G1-only search it, the full version its square.
    band : float
        Velocity band of the order-aware score (1 ± band).
    n_val_queries, n_test_queries : int
        Random query offsets per part.
    solver : {"active", "irls"}
        :func:`dynlcd.roms.solve_roms_active` (stops at the certified
        relative gap ``tol``) or Algorithm 1 (stops on the relative decrease ``tol``).
    tol, gap_tol, max_iter : float, float, int
        Stopping rule; each solve's certified gap is reported, and a solve
        counts as converged when it is at most ``gap_tol``.
    seed : int
    """

    source: str = "nordland"
    data_root: str | None = None
    map_dir: str | None = None
    query_dir: str | None = None
    column: str = "Nordland"
    places: int = 1788
    val_fraction: float = 0.3
    modality_sets: tuple = (("intensity", "ldb", "gist", "hog"), ("hog",), ("intensity", "hog"))
    pca_grid: tuple = (16, 32)
    seq_lens: tuple = (5, 10, 20)
    s_ref: int = 10
    lambda_grid: tuple = (0.1, 0.3)
    band: float = 0.2
    n_val_queries: int = 24
    n_test_queries: int = 80
    solver: str = "active"
    tol: float = 1e-2
    gap_tol: float = 1e-2
    max_iter: int = 100
    seed: int = 0


confs = {
    "full": Conf(),
    "smoke": Conf(places=150, modality_sets=(("hog",), ("intensity", "hog")), pca_grid=(16,), seq_lens=(5, 10),
                  lambda_grid=(0.1, 0.3), n_val_queries=8, n_test_queries=16),
}


# ------------------------------------------------------------------ data


def load_images(conf: Conf) -> tuple[list, list]:
    """The map and query images of the first ``conf.places`` aligned places."""
    from dynlcd.datasets import get_dataset

    if conf.source == "nordland":
        from dynlcd.paths import data_root

        root = data_root(conf.data_root)
        folder = Path(root) / "nordland" if root is not None else None
        if folder is None or not (folder / "summer").is_dir():
            raise FileNotFoundError(f"data_root: no nordland/summer under {root!r}")
        ds = get_dataset("nordland", folder)
        n = min(int(conf.places), len(ds))
        return [ds["summer"].image(i) for i in range(n)], [ds["winter"].image(i) for i in range(n)]
    if conf.source == "images":
        if not conf.map_dir or not conf.query_dir:
            raise ValueError("map_dir, query_dir: both required when source = 'images'")
        a, b = get_dataset("images", conf.map_dir), get_dataset("images", conf.query_dir)
        n = min(int(conf.places), len(a), len(b))
        return [a.image(i) for i in range(n)], [b.image(i) for i in range(n)]
    raise ValueError(f"source: expected 'nordland' or 'images', got {conf.source!r}")


def _data_key(conf: Conf, what: str) -> str:
    blob = json.dumps([conf.source, conf.data_root, conf.map_dir, conf.query_dir, int(conf.places), what])
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


def raw_features(conf: Conf, name: str, images_map, images_query, *, cache_dir=None) -> tuple[np.ndarray, np.ndarray]:
    """One modality's raw rows for the map and query images, cached as .npy (atomic writes).

    Learned modalities (ORB-BoW) are fitted on the validation map frames only.
    """
    from dynlcd import descriptors as dd

    folder = cache_root(cache_dir) / "roms_features"
    path = folder / f"{_data_key(conf, name + repr(conf.val_fraction))}.npz"
    if path.is_file():
        with np.load(path, allow_pickle=False) as z:
            return z["map"], z["query"]
    d = dd.get_descriptor(name)
    if hasattr(d, "fit"):
        n_val = int(round(conf.val_fraction * len(images_map)))
        d.fit(images_map[:n_val], seed=conf.seed)
    Xm, Xq = d.describe(images_map), d.describe(images_query)
    folder.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".feat.", suffix=".npz")
    os.close(fd)
    try:
        np.savez(tmp, map=Xm, query=Xq)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return Xm, Xq


def _features(raw, mods, pca, n_val):
    from dynlcd import descriptors as dd

    mm = dd.Multimodal([dd.get_descriptor(k) for k in mods], pca=min(int(pca), n_val,
                                                                     sum(raw[k][0].shape[1] for k in mods)))
    mm.fit(raw=[raw[k][0][:n_val] for k in mods])
    return mm.transform([raw[k][0] for k in mods]), mm.transform([raw[k][1] for k in mods])


# -------------------------------------------------------------- matchers


def _curve(ev):
    pr = ev["pr"]
    return {"precision": np.asarray(pr.precision).round(4).tolist(), "recall": np.asarray(pr.recall).round(4).tolist()}


def _summary(ev):
    return {k: ev[k] for k in ("r100", "k100", "n", "r100_ci", "ap", "acc", "n_correct", "acc_ci")}


def _roms(Xm, Xq, starts, s, lam1, lam2, conf):
    from dynlcd import roms

    vel = roms.velocity_band(conf.band)
    m = roms.match_sequences(Xm, Xq, starts, s, s, lam1, lam2, solver=conf.solver, tol=conf.tol, gap_tol=conf.gap_tol,
                             max_iter=conf.max_iter, velocities=vel)
    out = {}
    for name in roms.score_names():
        ev = roms.evaluate_sequences(m.centre[name], m.confidence[name], starts, s)
        out[name] = dict(_summary(ev), gap_median=float(np.median(m.gap)), gap_max=float(np.max(m.gap)),
                         converged=int(m.converged.sum()), curve=_curve(ev))
    return out


def _seqslam(Pm, Pq, starts, s):
    from dynlcd import roms, seqslam

    r = seqslam.seqslam(Pm, Pq, seqslam.SeqSlamConfig(ds=s, trajectory="end"), queries=starts + s - 1)
    ev = roms.evaluate_sequences(r.match - (s - 1) / 2, r.confidence, starts, s)
    return dict(_summary(ev), curve=_curve(ev))


def _nn(Xm, Xq, starts, s, calibrated):
    from dynlcd import roms

    Mn = Xm / np.maximum(np.linalg.norm(Xm, axis=1, keepdims=True), 1e-12)
    c = starts + s // 2
    Qn = Xq[c] / np.maximum(np.linalg.norm(Xq[c], axis=1, keepdims=True), 1e-12)
    S = Qn @ Mn.T
    match = np.argmax(S, axis=1)
    best = S[np.arange(len(c)), match]
    conf = best.copy()
    if calibrated:
        far = np.abs(np.arange(len(Xm))[None, :] - match[:, None]) > s
        conf = best - np.where(far, S, -np.inf).max(axis=1)
    ev = roms.evaluate_sequences(match + (s - 1) / 2 - s // 2, conf, starts, s)
    return dict(_summary(ev), curve=_curve(ev))


def _starts(n_part, s_max, k, rng):
    return np.sort(rng.choice(n_part - s_max + 1, size=min(k, n_part - s_max + 1), replace=False))


def _better(a, b):
    return (a["r100"], a["ap"]) > (b["r100"], b["ap"])


def _part_starts(conf: Conf, N: int) -> tuple[int, dict, dict]:
    """``n_val``, the parts' ``(lo, hi)`` and their random query offsets (the first draws of ``conf.seed``)."""
    rng = np.random.default_rng(conf.seed)
    n_val = int(round(conf.val_fraction * N))
    parts = {"validation": (0, n_val), "test": (n_val, N)}
    s_max = max(conf.seq_lens)
    starts = {p: _starts(hi - lo, s_max, k, rng) for (p, (lo, hi)), k in
              zip(parts.items(), (conf.n_val_queries, conf.n_test_queries), strict=True)}
    return n_val, parts, starts


# ------------------------------------------------------ validation points


@dataclass(frozen=True)
class PointConf:
    """One ROMS run on the validation part: a point of the λ and sequence-length studies.

    Attributes
    ----------
    table2 : Conf
        The Table II conf (data, validation part, query offsets, solver).
    modalities : str
        Feature set, ``"+"``-joined (the one chosen on validation).
    pca : int
        PCA size (at most the validation part's size).
    lam1, lam2 : float
        Regularisers (ℓ2,1 and G1; zero turns one off).
    s : int
        Sequence length.
    """

    table2: Conf
    modalities: str
    pca: int
    lam1: float
    lam2: float
    s: int


#: Validation features per (conf, modalities, pca), made once per process.
_VALIDATION: dict[tuple, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}


def _validation_data(conf: Conf, modalities: str, pca: int, cache_dir) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Map and query features ``(n_val, d)`` of the validation part and its query offsets ``(n,)``."""
    key = (conf, modalities, int(pca))
    if key not in _VALIDATION:
        maps, queries = load_images(conf)
        n_val, _, starts = _part_starts(conf, len(maps))
        mods = modalities.split("+")
        raw = {k: raw_features(conf, k, maps, queries, cache_dir=cache_dir) for k in mods}
        Xm, Xq = _features(raw, mods, pca, n_val)
        _VALIDATION[key] = (Xm[:n_val], Xq[:n_val], starts["validation"])
    return _VALIDATION[key]


def validation_point(conf: PointConf, *, cache_dir=None, use_cache: bool = True) -> list[dict]:
    """ROMS on the validation part at one (λ1, λ2, s): one row per score, cached by ``conf``.

    A module-level ``main`` of one point, so :func:`dynlcd.experiments.sweep`
    can run a grid of them as Dask tasks, and an interrupted grid resumes.
    Rows: ``score`` and the fields of the Table II runs (``r100``, ``k100``,
    ``n``, ``r100_ci``, ``ap``, ``acc``, ..., ``curve``). A worker computes
    the validation features itself (from the feature cache); they equal this
    process's when both use the same number of BLAS threads.
    """
    def compute():
        Xm, Xq, starts = _validation_data(conf.table2, conf.modalities, conf.pca, cache_dir)
        res = _roms(Xm, Xq, starts, conf.s, conf.lam1, conf.lam2, conf.table2)
        return [{"score": name, **r} for name, r in res.items()]

    return cached("roms_validation_point", conf, compute, cache_dir=cache_dir, use_cache=use_cache)


def validation_points(conf: Conf, modalities: str, pca: int, settings, *, client=None, cache_dir=None,
                      use_cache: bool = True, progress: bool = False) -> dict[tuple, dict]:
    """:func:`validation_point` at each ``(λ1, λ2, s)`` of ``settings``, as Dask tasks with a client.

    Returns ``{(lam1, lam2, s): {score: row}}``.
    """
    import functools

    from dynlcd.parallel import map_ordered

    settings = list(dict.fromkeys((float(a), float(b), int(s)) for a, b, s in settings))
    points = [PointConf(conf, modalities, int(pca), a, b, s) for a, b, s in settings]
    done = map_ordered(functools.partial(validation_point, cache_dir=cache_dir, use_cache=use_cache), points,
                       client=client, progress=progress, desc="ROMS validation")
    return {setting: {r["score"]: r for r in rows} for setting, rows in zip(settings, done, strict=True)}


def paper_values(column: str, *, path=None) -> dict:
    """Paper numbers (percent) of one Table II column, read from ``book/claims.yml`` (``scorecard.paper_value``)."""
    from dynlcd import scorecard

    out = {}
    for key, item in (("SeqSLAM", "SeqSLAM"), ("ROMS (l2,1 only)", "ROMS l2,1 only"),
                      ("ROMS (G1 only)", "ROMS G1 only"), ("ROMS (full)", "ROMS")):
        v = scorecard.paper_value("002", f"Table II, {column}, {item}", path=path)
        out[key] = float(v.replace("%", "").strip())
    return out


# ------------------------------------------------------------------ main


def _run(conf: Conf, progress: bool, cache_dir, client=None, use_cache: bool = True) -> dict:
    from dynlcd import seqslam

    maps, queries = load_images(conf)
    N = len(maps)
    n_val, parts, starts = _part_starts(conf, N)
    mods = sorted({k for ms in conf.modality_sets for k in ms})
    raw = {k: raw_features(conf, k, maps, queries, cache_dir=cache_dir) for k in mods}

    # 1. features on validation, by single-image NN accuracy over every validation frame
    feat_rows, best = [], None
    allv = np.arange(n_val - 1)
    for ms in conf.modality_sets:
        for pca in conf.pca_grid:
            Xm, Xq = _features(raw, ms, pca, n_val)
            ev = _nn(Xm[:n_val], Xq[:n_val], allv, 1, False)
            row = {"modalities": "+".join(ms), "pca": int(min(pca, n_val)), "nn_acc": ev["acc"],
                   "n": ev["n"], "n_correct": ev["n_correct"], "acc_ci": ev["acc_ci"]}
            feat_rows.append(row)
            if best is None or row["nn_acc"] > best[0]["nn_acc"]:
                best = (row, ms, pca)
    assert best is not None  # modality_sets and pca_grid are non-empty
    _, mods_c, pca_c = best
    Xm, Xq = _features(raw, mods_c, pca_c, n_val)
    chosen_feats = ("+".join(mods_c), int(min(pca_c, n_val)))
    # the validation points (validation_point) read these instead of loading the data again
    _VALIDATION.setdefault((conf, *chosen_feats), (Xm[:n_val], Xq[:n_val], starts["validation"]))
    P = (seqslam.preprocess(maps), seqslam.preprocess(queries))

    def part(p, X):
        lo, hi = parts[p]
        return X[lo:hi]

    def run_row(p, kind, s, lam=None):
        st = starts[p]
        if kind == "roms":
            return _roms(part(p, Xm), part(p, Xq), st, s, lam[0], lam[1], conf)
        if kind == "seqslam-same":
            return {"SeqSLAM (same features)": _seqslam(part(p, Xm), part(p, Xq), st, s)}
        if kind == "seqslam-own":
            return {"SeqSLAM (own images)": _seqslam(part(p, P[0]), part(p, P[1]), st, s)}
        return {"single image (NN)": _nn(part(p, Xm), part(p, Xq), st, s, False),
                "single image (NN)+calibrated": _nn(part(p, Xm), part(p, Xq), st, s, True)}

    # 2. validation: lambda at s_ref per row, then s at the row's lambda
    grid = [float(x) for x in conf.lambda_grid]
    cand = {"l21": [(a, 0.0) for a in grid], "g1": [(0.0, b) for b in grid],
            "full": [(a, b) for a in grid for b in grid]}
    val_rows, chosen = [], {}
    memo: dict = {}
    points: dict = {}  # ROMS validation runs per (lam1, lam2, s), from validation_points

    def sweep_roms(settings):
        todo = [x for x in dict.fromkeys(settings) if x not in points]
        points.update(validation_points(conf, *chosen_feats, todo, client=client, cache_dir=cache_dir,
                                        use_cache=use_cache))

    def val(kind, s, lam=None):
        key = (kind, s, lam)
        if key not in memo:
            if kind == "roms":
                sweep_roms([(*lam, s)])
                memo[key] = points[(*lam, s)]
            else:
                memo[key] = run_row("validation", kind, s, lam)
            for name, r in memo[key].items():
                val_rows.append({"kind": kind, "row": name, "s": s, "lam1": lam[0] if lam else None,
                                 "lam2": lam[1] if lam else None, **{k: r[k] for k in ("r100", "ap", "acc")}})
        return memo[key]

    todo: list[tuple[str, str]] = [("roms", v) for v in cand] + [("seqslam-same", ""), ("seqslam-own", ""),
                                                                  ("nn", "")]
    loop = todo
    if progress:
        from tqdm.auto import tqdm

        loop = tqdm(todo, desc="validation")
    # (a) λ at s_ref per row; every ROMS run of the grids is one validation point (Dask tasks with a client)
    sweep_roms([(*lam, conf.s_ref) for v in cand for lam in cand[v]])
    per_rows: dict = {}
    for kind, v in loop:
        lams: list = cand[v] if kind == "roms" else [None]
        per_row: dict = {}
        for lam in lams:
            for name, r in val(kind, conf.s_ref, lam).items():
                if name not in per_row or _better(r, per_row[name][1]):
                    per_row[name] = (lam, r)
        per_rows[kind, v] = per_row
    # (b) then s at the row's λ
    sweep_roms([(*lam, s) for (kind, _), per_row in per_rows.items() if kind == "roms"
                for lam, _ in per_row.values() for s in conf.seq_lens])
    for (kind, v), per_row in per_rows.items():
        for name, (lam, r0) in per_row.items():
            best_s, best_r = conf.s_ref, r0
            for s in conf.seq_lens:
                if s != conf.s_ref:
                    r = val(kind, s, lam)[name]
                    if _better(r, best_r):
                        best_s, best_r = s, r
            label = f"{VARIANT_ROWS[v]}, {name}" if kind == "roms" else name
            chosen[label] = {"kind": kind, "variant": v, "score": name, "lam": lam, "s": best_s}

    # 3. test, once per distinct setting
    test_rows, curves, done = [], {}, {}
    for label, c in chosen.items():
        key = (c["kind"], c["s"], c["lam"])
        if key not in done:
            done[key] = run_row("test", c["kind"], c["s"], c["lam"])
        r = done[key][c["score"]]
        lam = c["lam"]
        test_rows.append({
            "row": label, "variant": c["variant"], "score": c["score"] if c["kind"] == "roms" else None,
            "s": c["s"], "lam1": lam[0] if lam else None, "lam2": lam[1] if lam else None,
            "r100": r["r100"], "k100": r["k100"], "n": r["n"], "ci_lo": r["r100_ci"][0], "ci_hi": r["r100_ci"][1],
            "ap": r["ap"], "acc": r["acc"], "n_correct": r["n_correct"],
            "gap_median": r.get("gap_median"), "gap_max": r.get("gap_max"), "converged": r.get("converged")})
        curves[label] = r["curve"]
    return {"column": conf.column, "places": N, "n_val": n_val, "features": feat_rows,
            "chosen_features": {"modalities": "+".join(mods_c), "pca": int(min(pca_c, n_val))},
            "validation": val_rows, "test": test_rows, "curves": curves,
            "starts": {k: v.tolist() for k, v in starts.items()}}


def main(conf: Conf | str = "full", *, cache_dir=None, progress: bool = False, use_cache: bool = True, client=None,
         **overrides):
    """Run the protocol; returns a dict of tidy tables (``features``, ``validation``, ``test``) and PR ``curves``.

    Parameters
    ----------
    conf : Conf or str
        A conf or a name in ``confs``.
    cache_dir : path, optional
        Result and feature cache (see :func:`dynlcd.experiments.cache_root`).
    progress : bool
    use_cache : bool
    client : distributed.Client, optional
        Run the ROMS validation grids (λ at ``s_ref``, then s at the chosen
        λ) as Dask tasks, one :func:`validation_point` each, cached per point
        so an interrupted run resumes; the choices are made here, in order.
    **overrides
        Conf fields to replace.
    """
    conf = resolve_conf(conf, confs, **overrides)
    if not (0 < conf.val_fraction < 1):
        raise ValueError(f"val_fraction: expected a value in (0, 1), got {conf.val_fraction}")
    if conf.s_ref not in conf.seq_lens:
        raise ValueError(f"s_ref: expected one of seq_lens {conf.seq_lens}, got {conf.s_ref}")
    out = cached("roms_table2", conf, lambda: _run(conf, progress, cache_dir, client, use_cache), cache_dir=cache_dir,
                 use_cache=use_cache)
    for k in ("features", "validation", "test"):
        out[k] = Table(out[k])
    return out


# --------------------------------------------------------------- verdicts

_MARGIN = 5.0  # percentage points within which a cell counts as reproduced


def _row(test, label):
    for r in test:
        if r["row"] == label:
            return r
    raise KeyError(f"no test row {label!r}")


def _clearly_above(a, b) -> bool:
    """Row a's recall is above row b's beyond both Wilson intervals."""
    return a["ci_lo"] > b["ci_hi"]


def verdicts(result: dict, paper: dict) -> Table:
    """One verdict per Table II cell: paper, ours as written, the alternatives, and what explains the difference.

    Parameters
    ----------
    result : dict
        :func:`main`'s output.
    paper : dict
        Paper values in percent, keyed ``"SeqSLAM"``, ``"ROMS (l2,1 only)"``, … (:func:`paper_values`).

    Returns
    -------
    Table
        Columns ``cell, paper, ours, order_aware, calibrated, status, explained_by, backing_row``.
        ``explained_by`` is "reproduced"; "the paper's rule (…)" when the best
        of the order-aware / calibrated scores on the same solves is clearly
        above the paper's score; for SeqSLAM "the features" when its own-image
        and same-feature rows are clearly apart, else "the data"; for ROMS
        "the method (…)" when SeqSLAM on the same features is clearly above
        it, "the features" when single-image matching is weak, else "the data".
    """
    test = result["test"]
    nn = _row(test, "single image (NN)")
    seq_same = _row(test, "SeqSLAM (same features)")
    seq_own = _row(test, "SeqSLAM (own images)")
    what = {"diagonal": "order-free score", "paper+calibrated": "uncalibrated confidence",
            "diagonal+calibrated": "order-free score and uncalibrated confidence"}
    rows = []
    for cell, p in paper.items():
        alt = cal = best_alt = None
        if cell == "SeqSLAM":
            ours = seq_own
        else:
            if cell not in VARIANT_ROWS.values():
                continue
            ours = _row(test, f"{cell}, paper")
            alt = _row(test, f"{cell}, diagonal")
            cal = _row(test, f"{cell}, paper+calibrated")
            best_alt = max((_row(test, f"{cell}, {k}") for k in what), key=lambda r: (r["r100"], r["ap"]))
        o = 100 * ours["r100"]
        if abs(o - p) <= _MARGIN:
            why, back = "reproduced", ours["row"]
        elif best_alt is not None and _clearly_above(best_alt, ours):
            why, back = f"the paper's rule ({what[best_alt['row'].split(', ')[-1]]})", best_alt["row"]
        elif cell == "SeqSLAM":
            apart = _clearly_above(seq_same, seq_own) or _clearly_above(seq_own, seq_same)
            why, back = ("the features", seq_same["row"]) if apart else ("the data", seq_own["row"])
        elif _clearly_above(seq_same, ours):
            why, back = "the method (Eq. 8's weights; SeqSLAM on the same features is clearly above)", seq_same["row"]
        elif nn["acc"] < 0.5:
            why, back = "the features", nn["row"]
        else:
            why, back = "the data", seq_own["row"]
        rows.append({"cell": cell, "paper": p, "ours": o, "ours_n": f"{ours['k100']}/{ours['n']}",
                     "ours_ci": f"[{100 * ours['ci_lo']:.1f}, {100 * ours['ci_hi']:.1f}]",
                     "order_aware": 100 * alt["r100"] if alt else None,
                     "calibrated": 100 * cal["r100"] if cal else None, "seqslam_same": 100 * seq_same["r100"],
                     "status": "reproduced" if why == "reproduced" else "differs", "explained_by": why,
                     "backing_row": back})
    return Table(rows)


def result_box(result: dict, paper: dict) -> str:
    """A short Markdown "Result" admonition for the top of a page."""
    v = verdicts(result, paper)
    cf = result["chosen_features"]
    lines = [f"```{{admonition}} Result ({result['column']})", ":class: tip",
             f"Recall at 100 % precision on the test part ({_row(result['test'], 'SeqSLAM (own images)')['n']} "
             f"query sequences at random offsets; features chosen on validation: {cf['modalities']}, PCA {cf['pca']}).",
             "", "| cell | paper % | ours as written % (count, 95 % CI) | order-aware % | calibrated % | verdict |",
             "|---|---|---|---|---|---|"]

    def pct(x):
        return "–" if x is None else f"{x:.1f}"

    for r in v:
        lines.append(f"| {r['cell']} | {r['paper']:.2f} | {r['ours']:.1f} ({r['ours_n']}, {r['ours_ci']}) | "
                     f"{pct(r['order_aware'])} | {pct(r['calibrated'])} | "
                     + ("reproduced |" if r["status"] == "reproduced"
                        else f"differs: {r['explained_by']} (row *{r['backing_row']}*) |"))
    lines.append(f"SeqSLAM on the same features as ROMS: {pct(v[0]['seqslam_same']) if v else '–'} %.")
    lines.append("```")
    return "\n".join(lines)
