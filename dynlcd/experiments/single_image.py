"""Single-image matchers BRIEF-GIST and FAB-MAP on Nordland and the corridor (seed 002's Table II caption).

The ROMS paper says single-image matching "gets about 0 % recall at 100 %
precision". This experiment measures it with the two single-image methods of
its PR figures:

* **BRIEF-GIST** (:class:`dynlcd.descriptors.BriefGist`): nearest map image by
  Hamming distance, score ``1 - d / bits``;
* **FAB-MAP 1.0** (:mod:`dynlcd.fabmap`): ORB words of a k-means vocabulary
  (:class:`dynlcd.descriptors.OrbBow`), Chow–Liu tree and new-place sample
  learnt on the validation part only; the most probable map place, scored
  by its posterior log-odds;
* a **sanity row** (not part of the claim): the same ORB words as tf-idf
  histograms, cosine nearest neighbour — whether FAB-MAP's probabilistic
  model, rather than the words themselves, is what fails.

Data and protocol (the same as the Nordland chapter's Table II):

* **Nordland**: the map is the summer traversal, the queries are winter
  frames. Places ``[0, val_fraction)`` validate (settings and FAB-MAP's
  training), the rest is the test part, run once. Queries are the centre
  frames of non-overlapping ``seq_len``-frame sequences; a query is correct
  when its match is within ``seq_len`` places of the truth.
* **Corridor** (VPR-Bench, Milford 2013): the map is the 111 reference
  frames, queries ``0 … corridor_val - 1`` validate, the rest test (as in the
  fixed-partition chapter); correct = a VPR-Bench true match (query ``i``
  ↔ references ``i ± 2``). FAB-MAP trains on the validation queries and
  their reference frames.

Every query has a true match, so recall at 100 % precision is
``TP / n_queries`` at the lowest threshold without a false positive: its
Wilson interval is reported with the counts. The top-1 accuracy (the share
of queries whose match is correct) is the upper bound a perfect score
ordering would reach.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from dynlcd._presets import Presets
from dynlcd.experiments._base import Table, cached, data_inputs, resolve_conf

__all__ = ["SingleImageConf", "confs", "main", "on_table2_split", "stored_curves", "pr_curves", "wilson_interval",
           "near_zero", "verdicts", "summary", "METHODS", "SANITY", "NEAR_ZERO_PCT"]

log = logging.getLogger(__name__)

#: The single-image matchers the Table II caption claim is measured with.
METHODS = ("BRIEF-GIST", "FAB-MAP")
#: A sanity row, not part of the claim: FAB-MAP's words compared by tf-idf cosine.
SANITY = "BoW cosine (same words)"
#: "About 0 %" recall at 100 % precision: at most this many percentage points (the point estimate or the
#: lower Wilson bound), as for the Table II cells of the Nordland chapter.
NEAR_ZERO_PCT = 5.0


@dataclass(frozen=True)
class SingleImageConf:
    """Settings of the single-image experiment.

    Attributes
    ----------
    name : str
    data_root : str or None
        Folder holding ``nordland/`` and ``corridor/`` (default
        :func:`dynlcd.paths.data_root`).
    datasets : tuple of str
        ``"nordland"``, ``"corridor"``.
    places : int
        Nordland: the first N aligned places.
    val_fraction : float
        Nordland: the validation share of the places.
    seq_len : int
        Nordland: queries are the centre frames of sequences this long; the tolerance.
    corridor_truth : str
        VPR-Bench ground truth relative to ``data_root`` (or absolute). It is
        unpickled: only a file you trust.
    corridor_val : int
        Corridor queries ``0 … corridor_val - 1`` validate.
    brief_tiles : tuple of (int, int)
        BRIEF-GIST tilings tried on validation.
    brief_bits : int
    brief_blur : float
    words : tuple of int
        FAB-MAP vocabulary sizes tried on validation.
    p_detect : tuple of float
        FAB-MAP ``p(z | e)`` values tried on validation (the paper's 0.39 first).
    p_false : tuple of float
        FAB-MAP false-positive rates ``p(z | not e)`` tried on validation (the paper's 0.005).
    p_new : float or None
        FAB-MAP's new-place prior; ``None`` is openFABMAP's ``1 / (N + 1)``
        (:class:`dynlcd.fabmap.FabMapConfig`).
    new_place_samples : int
    fit_images : int
        Validation images (evenly spaced) the k-means vocabulary is fitted on.
    kmeans_descriptors : int
        ORB descriptors (a random subset of theirs) k-means clusters.
    orb_features : int
    level : float
        Confidence level of the Wilson intervals.
    seed : int
    """

    name: str = "full"
    data_root: str | None = None
    datasets: tuple[str, ...] = ("nordland", "corridor")
    places: int = 1788
    val_fraction: float = 0.3
    seq_len: int = 10
    corridor_truth: str = "corridor/ground_truth_new.npy"
    corridor_val: int = 55
    brief_tiles: tuple[tuple[int, int], ...] = ((1, 1), (2, 2), (4, 2))
    brief_bits: int = 256
    brief_blur: float = 1.0
    words: tuple[int, ...] = (256, 512, 1024)
    p_detect: tuple[float, ...] = (0.39, 0.8)
    p_false: tuple[float, ...] = (0.005,)
    p_new: float | None = None
    new_place_samples: int = 100
    fit_images: int = 200
    kmeans_descriptors: int = 10000
    orb_features: int = 300
    level: float = 0.95
    seed: int = 0


confs: Presets[SingleImageConf] = Presets("single-image experiment", {
    "full": SingleImageConf(),
    "smoke": SingleImageConf(name="smoke", places=300, words=(256,), p_detect=(0.39,), brief_tiles=((1, 1), (2, 2)),
                             fit_images=60, kmeans_descriptors=3000, new_place_samples=50),
})


def wilson_interval(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a proportion ``k / n``: :func:`dynlcd.metrics.wilson_interval` (``(0, 1)`` at n = 0)."""
    from dynlcd import metrics

    return metrics.wilson_interval(k, n, level)


# --------------------------------------------------------------------------- data


@dataclass
class _Split:
    """One part (validation or test) of a dataset: map images, query images, truth, training images.

    A match ``m`` of query row ``r`` is correct when ``|m - query_ids[r]| <= tolerance`` (aligned
    traversals), or, with ``truth``, when ``truth.is_match(query_ids[r], m)``.
    """

    map_images: list
    query_images: list
    query_ids: np.ndarray
    tolerance: int = 0
    truth: Any = None
    train_images: list = field(default_factory=list)
    describe: str = ""

    def correct(self, r: int, m: int) -> bool:
        if self.truth is not None:
            return bool(self.truth.is_match(int(self.query_ids[r]), int(m)))
        return bool(abs(int(m) - int(self.query_ids[r])) <= self.tolerance)


def _nordland(conf, root: Path) -> dict[str, _Split]:
    from dynlcd.datasets import get_dataset

    ds = get_dataset("nordland", root / "nordland")
    N = min(int(conf.places), len(ds))
    n_val = int(round(conf.val_fraction * N))
    s = int(conf.seq_len)
    out = {}
    for part, (lo, hi) in (("validation", (0, n_val)), ("test", (n_val, N))):
        starts = np.arange(0, (hi - lo) - s + 1, s)
        q = starts + s // 2
        mp = [ds["summer"].image(lo + i) for i in range(hi - lo)]
        qi = [ds["winter"].image(lo + int(i)) for i in q]
        out[part] = _Split(mp, qi, q, tolerance=s)
        out[part].describe = (f"Nordland summer (map, places {lo}-{hi - 1}) vs winter (queries: centre frames of "
                              f"{len(q)} sequences of {s}), 64x32; correct = within {s} places")
    val = out["validation"]
    val.train_images = val.map_images + [ds["winter"].image(i) for i in range(n_val)]
    out["test"].train_images = val.train_images
    return out


def _corridor(conf, root: Path) -> dict[str, _Split]:
    from dynlcd.datasets.vprbench import VprBench

    tp = Path(conf.corridor_truth)
    tp = tp if tp.is_absolute() else root / tp
    c = VprBench(root / "corridor", ground_truth=tp, gray=True)
    ref = [c.ref.image(i) for i in range(len(c.ref))]
    qry = [c.query.image(i) for i in range(len(c.query))]
    nv = int(conf.corridor_val)
    out = {}
    for part, idx in (("validation", np.arange(nv)), ("test", np.arange(nv, len(qry)))):
        out[part] = _Split(ref, [qry[i] for i in idx], idx, truth=c.truth,
                           describe=f"VPR-Bench corridor, map = 111 reference frames 160x120, queries {idx[0]}-{idx[-1]}")
    # FAB-MAP's training: the validation queries and the reference frames of the validation stretch
    train = [qry[i] for i in range(nv)] + ref[:nv]
    out["validation"].train_images = out["test"].train_images = train
    return out


# --------------------------------------------------------------------------- methods


def _evaluate(split: _Split, match, score, level) -> dict:
    from dynlcd import metrics

    match = np.asarray(match, np.int64)
    correct = np.array([split.correct(r, match[r]) for r in range(len(match))], bool)
    has = np.ones_like(correct)
    score = np.asarray(score, float)
    r100, thr = metrics.recall_at_full_precision(score, correct, has, return_threshold=True)
    n = int(len(correct))
    k = int(round(r100 * n))
    lo, hi = wilson_interval(k, n, level)
    n_ok = int(correct.sum())
    alo, ahi = wilson_interval(n_ok, n, level)
    pr = metrics.pr_curve(score, correct, has)
    return dict(r100=float(r100), r100_k=k, n=n, r100_low=lo, r100_high=hi,
                ap=float(metrics.average_precision(score, correct, has)),
                acc=n_ok / n if n else float("nan"), acc_k=n_ok, acc_low=alo, acc_high=ahi,
                pr_precision=pr.precision.tolist(), pr_recall=pr.recall.tolist(),
                match=match.tolist(), score=score.tolist(), correct=correct.tolist())


def _brief(conf, split, tiles, size):
    from dynlcd.descriptors import BriefGist
    from dynlcd.descriptors.briefgist import nearest

    g = BriefGist(size=size, tiles=tuple(tiles), bits=conf.brief_bits, blur=conf.brief_blur, seed=conf.seed)
    match, _, score = nearest(g.codes(split.map_images), g.codes(split.query_images))
    return match, score


class _Fabmap:
    """FAB-MAP on one dataset: ORB keypoints extracted once, each vocabulary size fitted on the training images."""

    def __init__(self, conf, splits, orb_size):
        from dynlcd.descriptors import OrbBow

        self.conf, self.orb_size = conf, orb_size
        self.base = OrbBow(size=orb_size, n_features=conf.orb_features)
        train = splits["validation"].train_images
        pick = np.unique(np.linspace(0, len(train) - 1, min(conf.fit_images, len(train))).astype(int))
        self.fit_images = [train[i] for i in pick]
        self._desc = {}
        self._vocab = {}

    def descriptors(self, key, images):
        if key not in self._desc:
            self._desc[key] = self.base.keypoint_descriptors(images)
        return self._desc[key]

    def vocab(self, words):
        from dynlcd.descriptors import OrbBow

        if words not in self._vocab:
            self._vocab[words] = OrbBow(words=words, size=self.orb_size, n_features=self.conf.orb_features).fit(
                self.fit_images, seed=self.conf.seed, max_descriptors=self.conf.kmeans_descriptors)
        return self._vocab[words]

    def run(self, splits, part, words, p_detect, p_false):
        from dynlcd.fabmap import FabMap, FabMapConfig, observations_from_words

        v = self.vocab(words)
        obs = {}
        for key, ims in (("train", splits[part].train_images), (f"{part}/map", splits[part].map_images),
                         (f"{part}/query", splits[part].query_images)):
            obs[key] = observations_from_words(v.word_ids(descriptors=self.descriptors(key, ims)), words)
        c = self.conf
        fm = FabMap(FabMapConfig(p_detect=p_detect, p_false=p_false, p_new=c.p_new,
                                 new_place_samples=c.new_place_samples, seed=c.seed)).fit(obs["train"])
        loc = fm.localize(obs[f"{part}/map"], obs[f"{part}/query"])
        return loc.match, loc.score

    def bow_cosine(self, splits, part, words):
        """The sanity row: tf-idf word histograms of the same keypoints and vocabulary, cosine nearest neighbour."""
        from dynlcd.seqslam import single_image_match

        v = self.vocab(words)

        def hist(key, ims):
            ids = v.word_ids(descriptors=self.descriptors(key, ims))
            return np.array([np.bincount(i, minlength=words) for i in ids], float)

        train = hist("train", splits[part].train_images)
        idf = np.log((1.0 + len(train)) / (1.0 + (train > 0).sum(0)))
        M = hist(f"{part}/map", splits[part].map_images) * idf
        Q = hist(f"{part}/query", splits[part].query_images) * idf
        match, score = single_image_match(M, Q, "cosine")
        return match, score


def _select(rows):
    """The validation row with the highest recall at 100 % precision, then AP."""
    return max(rows, key=lambda r: (r["r100"], r["ap"]))


def _run_dataset(conf, name, splits, progress) -> list[dict]:
    size = (64, 32) if name == "nordland" else (64, 48)
    orb_size = (256, 128) if name == "nordland" else (320, 240)
    rows = []
    # BRIEF-GIST: the tiling chosen on validation
    val = []
    for tiles in conf.brief_tiles:
        m, sc = _brief(conf, splits["validation"], tiles, size)
        r = _evaluate(splits["validation"], m, sc, conf.level)
        r.update(settings=f"tiles {tiles[0]}x{tiles[1]}, {size[0]}x{size[1]} px, {conf.brief_bits} bits, "
                          f"blur {conf.brief_blur}, seed {conf.seed}", choice=dict(tiles=list(tiles)))
        val.append(r)
    best = _select(val)
    m, sc = _brief(conf, splits["test"], best["choice"]["tiles"], size)
    test = _evaluate(splits["test"], m, sc, conf.level)
    rows += [dict(dataset=name, method="BRIEF-GIST", part="validation", chosen=r is best, **r) for r in val]
    rows.append(dict(dataset=name, method="BRIEF-GIST", part="test", chosen=True, settings=best["settings"],
                     choice=best["choice"], **test))
    # FAB-MAP: vocabulary size and detector model chosen on validation
    fab = _Fabmap(conf, splits, orb_size)
    val = []
    for words in conf.words:
        for pd in conf.p_detect:
            for pf in conf.p_false:
                m, sc = fab.run(splits, "validation", words, pd, pf)
                r = _evaluate(splits["validation"], m, sc, conf.level)
                r.update(settings=f"ORB {orb_size[0]}x{orb_size[1]} px ({conf.orb_features} keypoints), {words} k-means "
                                  f"words, p(z|e) {pd}, p(z|not e) {pf}, "
                                  f"p_new {'1/(N+1)' if conf.p_new is None else conf.p_new}, "
                                  f"{conf.new_place_samples} new-place samples",
                         choice=dict(words=words, p_detect=pd, p_false=pf))
                val.append(r)
                log.info("%s FAB-MAP validation words=%d p_detect=%g p_false=%g: R@100P %.3f AP %.3f", name, words,
                         pd, pf, r["r100"], r["ap"])
    best = _select(val)
    ch = best["choice"]
    m, sc = fab.run(splits, "test", ch["words"], ch["p_detect"], ch["p_false"])
    test = _evaluate(splits["test"], m, sc, conf.level)
    rows += [dict(dataset=name, method="FAB-MAP", part="validation", chosen=r is best, **r) for r in val]
    rows.append(dict(dataset=name, method="FAB-MAP", part="test", chosen=True, settings=best["settings"],
                     choice=best["choice"], **test))
    # sanity row: the same words without FAB-MAP's model (vocabulary size of FAB-MAP's choice, nothing tuned)
    m, sc = fab.bow_cosine(splits, "test", ch["words"])
    test = _evaluate(splits["test"], m, sc, conf.level)
    rows.append(dict(dataset=name, method=SANITY, part="test", chosen=True,
                     settings=f"tf-idf cosine nearest neighbour of FAB-MAP's {ch['words']} words (not tuned)",
                     choice=dict(words=ch["words"]), **test))
    for r in rows:
        r["data"] = splits[r["part"]].describe
    return rows


def main(conf: SingleImageConf | str = "full", *, cache_dir=None, progress: bool = False,
         use_cache: bool = True, **overrides) -> Table:
    """Run BRIEF-GIST and FAB-MAP on each dataset; validation rows and one test row per method.

    Parameters
    ----------
    conf : SingleImageConf or str
        A conf or a name in ``confs``; ``overrides`` replace fields.
    cache_dir : path, optional
        Result cache (see :func:`dynlcd.experiments.cached`).
    progress : bool
        Unused (the steps are short); kept for the protocol.
    use_cache : bool

    Returns
    -------
    Table
        One row per (dataset, method, part, setting): ``r100`` with
        ``r100_k`` / ``n`` and the Wilson ``r100_low`` / ``r100_high``,
        ``ap``, ``acc`` (top-1, the upper bound of ``r100``) with its counts
        and interval, ``settings``, ``chosen``, ``data``, the PR curve
        (``pr_precision``, ``pr_recall``) and per-query ``match``, ``score``,
        ``correct``. A dataset whose folder is missing has no rows.
    """
    from dynlcd.paths import data_root

    conf = resolve_conf(conf, confs, **overrides)
    bad = sorted(set(conf.datasets) - {"nordland", "corridor"})
    if bad:
        raise ValueError(f"datasets: expected some of ['corridor', 'nordland'], got {bad}")
    root = data_root(conf.data_root)

    def compute():
        rows = []
        for name in conf.datasets:
            if root is None or not (root / name).is_dir():
                log.warning("%s: not found under %s; skipped", name, root)
                continue
            t0 = time.perf_counter()
            splits = _nordland(conf, root) if name == "nordland" else _corridor(conf, root)
            rows += _run_dataset(conf, name, splits, progress)
            log.info("%s: %.1f s", name, time.perf_counter() - t0)
        return rows

    conf_for_key = replace(conf, data_root=str(root) if root is not None else None)
    return Table(cached("single_image", conf_for_key, compute, inputs=data_inputs(root, *conf.datasets),
                        cache_dir=cache_dir, use_cache=use_cache))


def _table2_splits(t2: dict, t2conf, s: int) -> dict[str, _Split]:
    from dynlcd.experiments import roms_table2

    maps, queries = roms_table2.load_images(t2conf)
    n_val = int(t2["n_val"])
    w = int(t2["windows"][0]) if "windows" in t2 else int(s)  # Table II's one correctness window (places)
    first = int(t2.get("first", 0))
    vq = np.arange(0, n_val - s + 1, s) + s // 2
    tq = np.asarray(t2["starts"]["test"], np.int64) + s // 2
    val = _Split(maps[:n_val], [queries[int(i)] for i in vq], vq, tolerance=w)
    test = _Split(maps[n_val:], [queries[n_val + int(i)] for i in tq], tq, tolerance=w)
    val.train_images = test.train_images = list(maps[:n_val]) + list(queries[:n_val])
    val.describe = (f"{t2['column']} validation part (places {first}-{first + n_val - 1}): centre frames of {len(vq)} "
                    f"non-overlapping sequences of {s}; correct = within {w} places")
    test.describe = (f"{t2['column']} test part of Table II (places {first + n_val}-{first + len(maps) - 1}): the "
                     f"centre frames of its {len(tq)} query sequences (s = {s}, random offsets); correct = within "
                     f"{w} places")
    return {"validation": val, "test": test}


def on_table2_split(table2="full", conf: SingleImageConf | str = "full", *, cache_dir=None, use_cache: bool = True,
                    **table2_overrides) -> Table:
    """BRIEF-GIST and FAB-MAP on Table II's split: the very test queries the sequence matchers get.

    The test queries are the centre frames of :mod:`dynlcd.experiments.roms_table2`'s test
    sequences (its single-image row's ``s``, random offsets), scored as that row is (correct
    within Table II's window); each method's settings are chosen on the validation part of the same
    split (centre frames of non-overlapping sequences, as :func:`main` does), and FAB-MAP
    learns on the validation part only.

    Parameters
    ----------
    table2 : roms_table2.Conf or str
        The Table II conf (with ``table2_overrides``, e.g. ``data_root``); its result is read
        (run first if not cached).
    conf : SingleImageConf or str
        The candidate settings (``datasets``, ``places``, ``seq_len`` are taken from Table II).
    cache_dir, use_cache
        As :func:`main`.

    Returns
    -------
    Table
        Rows as :func:`main`'s, ``dataset`` = Table II's column.
    """
    from dynlcd.experiments import roms_table2

    t2conf = resolve_conf(table2, roms_table2.confs, **table2_overrides)
    t2 = roms_table2.main(t2conf, cache_dir=cache_dir)
    nn = next((r for r in t2["test"] if r["row"] == "single image (NN)"), None)
    if nn is None:
        raise ValueError("t2: expected a Table II result with a 'single image (NN)' test row")
    s = int(nn["s"])
    conf = resolve_conf(conf, confs)
    conf = replace(conf, datasets=("nordland",), places=int(t2["places"]), val_fraction=float(t2conf.val_fraction),
                   seq_len=s)

    def compute():
        rows = _run_dataset(conf, "nordland", _table2_splits(t2, t2conf, s), False)
        for r in rows:
            r["dataset"] = t2["column"]
        return rows

    return Table(cached("single_image_table2_split", conf, compute, cache_dir=cache_dir, use_cache=use_cache,
                        inputs=roms_table2.inputs(t2conf), extra=[t2conf, t2["starts"]["test"], s, t2.get("windows")]))


def stored_curves(rows, part: str = "test") -> dict:
    """``{method: {"precision": [...], "recall": [...]}}`` of the chosen rows of METHODS (as Table II's ``curves``)."""
    return {r["method"]: {"precision": list(r["pr_precision"]), "recall": list(r["pr_recall"])}
            for r in rows if r["part"] == part and r["chosen"] and r["method"] in METHODS}


def pr_curves(rows, dataset: str, part: str = "test") -> dict:
    """``{method: PRCurve}`` of the chosen rows of one dataset and part (for :func:`dynlcd.viz.plot_pr_curves`)."""
    from dynlcd import metrics

    out = {}
    for r in rows:
        if r["dataset"] == dataset and r["part"] == part and r["chosen"]:
            c = np.asarray(r["correct"], bool)
            out[r["method"]] = metrics.pr_curve(np.asarray(r["score"], float), c, np.ones_like(c))
    return out


def near_zero(row) -> bool:
    """Whether a row's recall at 100 % precision cannot be told from "about 0 %".

    True when the point estimate or the lower end of its Wilson interval is
    at most :data:`NEAR_ZERO_PCT` percentage points.
    """
    return 100 * row["r100"] <= NEAR_ZERO_PCT or 100 * row["r100_low"] <= NEAR_ZERO_PCT


def _claim_rows(rows) -> list:
    return [r for r in rows if r["part"] == "test" and r["method"] in METHODS]


def verdicts(result) -> list[dict]:
    """The page's claims as keyword arguments of :func:`dynlcd.scorecard.claim`, one rule.

    Per test row of :data:`METHODS` (a method on a dataset), "single-image
    matching gets about 0 % recall at 100 % precision" is *reproduced* when
    :func:`near_zero` holds (the data cannot tell it from about 0), else it
    *differs* (the whole interval lies above :data:`NEAR_ZERO_PCT`). With no
    test row (no real data folder) one claim says *not reproducible here*.
    """
    test = _claim_rows(result)
    if not test:
        return [dict(paper="002", item="Table II caption, single-image matching ~0 recall", paper_value="about 0 %",
                     ours="not run", data="Nordland and the corridor not found in the data folder", settings="-",
                     status="not reproducible here", why="the real data folder was not found")]
    out = []
    for r in test:
        ok = near_zero(r)
        out.append(dict(
            paper="002", item=f"Table II caption, single-image matching ~0 recall, {r['method']}, {r['dataset']}",
            paper_value="about 0 %",
            ours=(f"{100 * r['r100']:.2f} % ({r['r100_k']}/{r['n']}, 95 % Wilson {100 * r['r100_low']:.1f}-"
                  f"{100 * r['r100_high']:.1f} %), AP {r['ap']:.3f}"),
            data=r["data"], settings=r["settings"] + f" (chosen on validation); reproduced unless the whole interval "
                                                     f"is above {NEAR_ZERO_PCT:g} %",
            status="reproduced" if ok else "differs",
            why="" if ok else f"this single-image matcher keeps more than {NEAR_ZERO_PCT:g} % recall at 100 % precision"))
    return out


def summary(result) -> str:
    """The page's one-sentence result: every test cell with its count and interval, and the overall verdict."""
    test = _claim_rows(result)
    cells = "; ".join(f"{r['method']} on {r['dataset']}: {100 * r['r100']:.1f} % ({r['r100_k']}/{r['n']}, 95 % CI "
                      f"{100 * r['r100_low']:.1f}–{100 * r['r100_high']:.1f} %)" for r in test)
    if not test:
        verdict = "not measured: the real data folder was not found"
    elif all(near_zero(r) for r in test):
        verdict = (f"reproduced: no single-image matcher is shown to keep more than {NEAR_ZERO_PCT:g} % (point "
                   f"estimate or the Wilson interval at or below {NEAR_ZERO_PCT:g} %)")
    else:
        verdict = (f"differs: a single-image matcher keeps more than {NEAR_ZERO_PCT:g} % recall at 100 % precision "
                   "(the whole interval)")
    return ("> **Result.** Paper (Table II caption): single-image matching gets about 0 % recall at 100 % precision. "
            f"Ours, test parts: {cells or 'none'}. Verdict: {verdict}.")
