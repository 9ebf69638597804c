"""Seed 004, Sec. 3.1 / 3.3: the RTAB-Map-style detector unrolled, Eq. 3 checked, memory management.

On the corridor (reference then query traversal as one sequence, mapping
mode, fixed-partition descriptors) or, without the real data, a toy route
of random descriptors visited twice, with the detector preset ``detector``
(default ``"paper"``: RTAB-Map's rules with the bad-signature test against
the mean words per location, since RTAB-Map's ``Kp/MaxFeatures`` = 500 makes
every image of fewer than 250 descriptors a bad signature):

- one step of the filter at frame ``t_show``: similarities to WM, RTAB-Map's
  likelihood, the posterior;
- Eq. 3: the vectorised prediction against the transition matrix written
  from its definition (:meth:`dynlcd.bayes_filter.TransitionModel.matrix`),
  over a graph with a loop link, the incremental prediction against the
  full one, and the posterior summing to one;
- the likelihood by hand on two examples: one where RTAB-Map's rule and the
  former "standout" reading agree, one where they differ;
- memory settings: no limit, a WM size limit, a time budget of 700 ms (the
  2013 releases' default) and a tight one.

:func:`verdicts` turns the result into the page's claims.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dynlcd._presets import Presets
from dynlcd.experiments._base import Table, resolve_conf

__all__ = ["Conf", "confs", "main", "Result", "load_sequence", "verdicts", "result_box", "HAND_EXAMPLES"]


@dataclass(frozen=True)
class Conf:
    """Settings of the detector page.

    Attributes
    ----------
    data_root : str, optional
        Real-data folder; without the corridor the toy route stands in.
    corridor_truth : str
        VPR-Bench ground truth relative to ``data_root`` (parsed, never unpickled).
    grid : int
        Partitions per side of the descriptors.
    memory_threshold : int
        WM size limit of the bounded run (``Rtabmap/MemoryThr``).
    tight_budget_ms : float
        A time budget small enough to bite on this machine.
    seed : int
        Seed of the toy route and of the random Eq. 3 check.
    detector : str
        Preset of :data:`dynlcd.rtabmap.PRESETS`.
    """

    data_root: str | None = None
    corridor_truth: str = "corridor/ground_truth_new.npy"
    grid: int = 6
    memory_threshold: int = 60
    tight_budget_ms: float = 5.0
    seed: int = 0
    detector: str = "paper"


confs = Presets("bayes_memory experiment", {"smoke": Conf(grid=6), "full": Conf(grid=8)})


@dataclass
class Result:
    """What the page shows (see the module docstring)."""

    data: str
    step: dict
    eq3: dict
    runs: dict
    memory: Table
    truth: object
    hand: Table
    conf: Conf | None = None


def load_sequence(conf: Conf):
    """(descriptor arrays per frame, truth, description)."""
    from dynlcd import paths
    from dynlcd.features.grid import GridSurf
    from dynlcd.groundtruth import LoopTruth
    from dynlcd.rtabmap_eval import traversals_truth

    root = paths.data_root(conf.data_root)
    grid = GridSurf(rows=conf.grid, cols=conf.grid)
    if root is not None and (root / "corridor").is_dir():
        from dynlcd.datasets.vprbench import VprBench

        tp = Path(conf.corridor_truth)
        c = VprBench(root / "corridor", ground_truth=tp if tp.is_absolute() else root / tp, gray=True)
        frames = [c.ref.image(i) for i in range(len(c.ref))] + [c.query.image(i) for i in range(len(c.query))]
        return ([grid.extract(f).descriptors for f in frames], traversals_truth(c.truth),
                f"VPR-Bench corridor, reference + query as one sequence ({len(frames)} frames), grid {conf.grid}x{conf.grid}")
    rng = np.random.default_rng(conf.seed)
    places = [rng.normal(size=(conf.grid * conf.grid, 64)).astype(np.float32) for _ in range(80)]
    descs = places + [p + 0.05 * rng.normal(size=p.shape).astype(np.float32) for p in places]
    pairs = [(i, j) for i in range(80) for j in range(max(0, i - 1), min(80, i + 2))]
    return descs, traversals_truth(LoopTruth.from_pairs((80, 80), pairs)), "toy route: 80 random places, visited twice"


def _eq3(seed: int) -> dict:
    from dynlcd.bayes_filter import BayesFilter, IncrementalPrediction, TransitionModel

    rng = np.random.default_rng(seed + 1)
    ids = np.sort(rng.choice(400, size=150, replace=False))
    post = rng.random(150)
    post *= 0.7 / post.sum()
    links = {int(ids[10]): {int(ids[120])}, int(ids[120]): {int(ids[10])}}
    tm = TransitionModel()
    T = tm.matrix(ids, links=links)
    ref = T @ np.r_[0.3, post]
    pn, prior = tm.predict(0.3, ids, post, links=links)
    err_pred = float(np.max(np.abs(np.r_[pn, prior] - ref)))
    # the incremental prediction over a growing WM with a revisit's loop links, against the full one
    inc, err_inc = IncrementalPrediction(tm), 0.0
    lk: dict[int, set[int]] = {}
    for t in range(30, 200):
        w = np.arange(t)
        if t > 120:
            lk.setdefault(t - 1, set()).add(t - 101)
            lk.setdefault(t - 101, set()).add(t - 1)
        p = rng.random(t)
        p *= 0.6 / p.sum()
        a, b = tm.predict(0.4, w, p, links=lk), inc.predict(0.4, w, p, links=lk)
        err_inc = max(err_inc, abs(a[0] - b[0]), float(np.abs(a[1] - b[1]).max()))
    bf = BayesFilter()
    sums = []
    for t in range(60):
        k = 20 + t
        p_new, p = bf.update(np.arange(k), rng.random(k) ** 4)
        sums.append(p_new + p.sum())
    return dict(err_pred=err_pred, err_sum=float(np.max(np.abs(np.array(sums) - 1))),
                columns_sum=float(np.max(np.abs(T.sum(0) - 1))), err_incremental=err_inc)


#: The likelihood examples by hand: scores, and what RTAB-Map's adjustLikelihood gives by the formula.
HAND_EXAMPLES = {
    "a location stands out": ((0.0, 0.0, 1.0, 2.0, 6.0), 3 / np.sqrt(7) + 1),  # mu 3, sigma sqrt 7: 6 > 5.65
    "nothing stands out": ((0.0, 1.0, 3.0), 2 / np.sqrt(2) + 1),  # mu 2, sigma sqrt 2: 3 < 3.41, max 3 > 0
}


def _hand() -> Table:
    from dynlcd.bayes_filter import likelihood

    rows = []
    for name, (s, by_hand) in HAND_EXAMPLES.items():
        l_rt, lik = likelihood(np.asarray(s))
        l_so, _ = likelihood(np.asarray(s), "standout")
        rows.append(dict(example=name, scores=list(s), by_hand=float(by_hand), rtabmap=l_rt, standout=l_so,
                         likelihoods=np.round(lik, 4).tolist()))
    return Table(rows)


def main(conf: Conf | str = "smoke", *, progress: bool = False, **overrides) -> Result:
    """Run the page's experiments (not cached: the memory runs measure this machine's time)."""
    from dynlcd.rtabmap import RtabmapDetector

    conf = resolve_conf(conf, confs, **overrides)
    descs, truth, data = load_sequence(conf)
    det = RtabmapDetector(64, conf.detector)
    t_show = int(0.75 * len(descs))
    step = {}
    for t, d in enumerate(descs):
        row = det.process(d)
        if t == t_show and det.last:
            last = det.last
            step = dict(t=t, ids=last["ids"], scores=last["scores"], l_new=last["l_new"],
                        likelihood=last["likelihood"], p_new=row["p_new"], posterior=last["posterior"], row=row,
                        matches=truth.matches(t))
    runs, memory = {}, []
    for name, kw in (("no limit", {}),
                     (f"WM <= {conf.memory_threshold}", dict(memory_threshold=conf.memory_threshold)),
                     ("budget 700 ms (2013 default)", dict(time_budget_ms=700.0)),
                     (f"budget {conf.tight_budget_ms:g} ms", dict(time_budget_ms=conf.tight_budget_ms))):
        t0 = time.perf_counter()
        r = RtabmapDetector(64, conf.detector, **kw).run(descs, progress=progress)
        e = r.evaluate(truth)
        runs[name] = r
        memory.append(dict(run=name, max_wm=int(r.wm_size.max()), ltm_at_end=int(r.ltm_size[-1]),
                           median_update_ms=float(1e3 * np.median(r.seconds)), precision=e["precision"],
                           tp=e["tp"], accepted=e["n_accepted"], recall_at_full_precision=e["recall_at_full_precision"],
                           merged=int(np.sum(r.merged if r.merged is not None else 0)), bad=int(np.sum(r.bad if r.bad is not None else 0)), seconds=time.perf_counter() - t0))
    return Result(data, step, _eq3(conf.seed), runs, Table(memory), truth, _hand(), conf)


def verdicts(result: Result) -> list[dict]:
    """The page's claims (keyword arguments of :func:`dynlcd.scorecard.claim`), each with its rule.

    - Eq. 3: reproduced when the vectorised and the incremental predictions
      equal the transition matrix's product to 1e-12 and the posterior sums
      to one within 1e-12.
    - The likelihood: reproduced when RTAB-Map's rule gives the by-hand value
      of every example to 1e-12 (the page shows where the former reading differs).
    - Memory: reproduced when no hypothesis lies inside STM and the bounded
      run keeps WM within its limit plus the locations RTAB-Map immunises
      around the hypothesis (``len(Bayes/PredictionLC) - 1`` on each side).
    """
    from dynlcd import scorecard

    conf = result.conf or Conf()
    e = result.eq3
    ok_eq3 = e["err_pred"] < 1e-12 and e["err_incremental"] < 1e-12 and e["err_sum"] < 1e-12
    out = [dict(paper="004", item="Eq. 3, discrete Bayes filter over {new} U WM",
                paper_value=scorecard.paper_value("004", "Eq. 3, discrete Bayes filter"),
                ours=(f"vectorised prediction = transition matrix to {e['err_pred']:.0e}, incremental = full to "
                      f"{e['err_incremental']:.0e}; posterior sums to 1 within {e['err_sum']:.0e}"),
                data="random beliefs over 150 of 400 location ids with a loop link; a 200-location route with a revisit",
                settings="RTAB-Map Bayes/PredictionLC, VirtualPlacePriorThr 0.9, graph transition model, loop links at margin 0",
                status="reproduced" if ok_eq3 else "differs", why="" if ok_eq3 else "numerical mismatch")]
    h = result.hand
    ok_l = all(abs(r["rtabmap"] - r["by_hand"]) < 1e-12 for r in h)
    differ = [r["example"] for r in h if abs(r["rtabmap"] - r["standout"]) > 1e-12]
    out.append(dict(paper="004", item="Sec. 3.3 / RTAB-Map likelihood: (s - sigma)/mu above mu + sigma over non-zero "
                                       "scores, new place mu/sigma + 1",
                    paper_value=scorecard.paper_value("004", "Sec. 3.3, RTAB-Map's likelihood"),
                    ours="; ".join(f"s = {tuple(r['scores'])}: new {r['rtabmap']:.4f} (by hand {r['by_hand']:.4f}, "
                                   f"former reading {r['standout']:.4f})" for r in h),
                    data="hand examples", settings="zeros ignored, (n - 1) std, eps 1e-4; the new place gets "
                    "mu/sigma + 1 whenever sigma > eps and the largest score is not 0",
                    status="reproduced" if ok_l else "differs",
                    why="formula mismatch" if not ok_l else (
                        f"the former reading gives another value on: {', '.join(differ)}" if differ else "")))
    mem = {r["run"]: r for r in result.memory}
    bounded = mem[f"WM <= {conf.memory_threshold}"]
    r = result.runs["no limit"]
    t = np.arange(len(r.hypothesis))
    hyp = r.hypothesis
    stm_ok = bool(np.all(t[hyp >= 0] - hyp[hyp >= 0] >= 10))
    slack = 2 * (len(r.config.prediction) - 1)
    ok_mem = bounded["max_wm"] <= conf.memory_threshold + slack and stm_ok
    out.append(dict(paper="004", item="Sec. 3.1, STM excluded from the search; WM bounded by transfer to LTM",
                    paper_value=scorecard.paper_value("004", "Sec. 3.1, STM / WM / LTM memory management"),
                    ours=(f"no hypothesis inside STM (10); WM max {bounded['max_wm']} with the limit "
                          f"{conf.memory_threshold} vs {mem['no limit']['max_wm']} without; {bounded['tp']}/"
                          f"{bounded['accepted']} vs {mem['no limit']['tp']}/{mem['no limit']['accepted']} accepted loops right"),
                    data=result.data, settings=f"preset {conf.detector!r}, Mem/STMSize 10, Rtabmap/MemoryThr "
                                               f"{conf.memory_threshold}, Rtabmap/MaxRetrieved 2",
                    status="reproduced" if ok_mem else "differs",
                    why="" if ok_mem else "WM exceeded the limit beyond RTAB-Map's immunised neighbourhood, or STM was searched"))
    return out


def result_box(result: Result) -> str:
    """The page's opening: what was checked and how it came out (from :func:`verdicts`)."""
    conf = result.conf or Conf()
    mem = {r["run"]: r for r in result.memory}
    e = result.eq3
    h = {r["example"]: r for r in result.hand}
    differ = h.get("nothing stands out")
    lines = [f"**Eq. 3**: the vectorised prediction equals the transition matrix written from its definition to "
             f"{e['err_pred']:.0e} (a graph with a loop link), the incremental prediction (`Bayes/FullPredictionUpdate` "
             f"false, RTAB-Map's default) equals the full one to {e['err_incremental']:.0e}, and the posterior sums to one "
             f"within {e['err_sum']:.0e}.",
             "", "**Likelihood**: RTAB-Map's `adjustLikelihood` gives the new place mu/sigma + 1 whenever sigma > eps and "
                 "the largest score is not zero"
             + (f"; on s = {tuple(differ['scores'])} nothing stands out and it gives {differ['rtabmap']:.4f}, where the "
                f"former reading gave {differ['standout']:.1f}." if differ else "."),
             "", f"**Memory**: STM is never searched; a WM limit of {conf.memory_threshold} gives at most "
                 f"{mem[f'WM <= {conf.memory_threshold}']['max_wm']} locations in WM (unbounded "
                 f"{mem['no limit']['max_wm']}); a budget of 700 ms never bites at "
                 f"{mem['budget 700 ms (2013 default)']['median_update_ms']:.1f} ms per update here. Data: {result.data}; "
                 f"detector preset {conf.detector!r}."]
    from dynlcd.experiments._pages import result_admonition

    return result_admonition(lines, verdicts(result))
