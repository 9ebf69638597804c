"""Seed 004, Sec. 3.1 / 3.3: the RTAB-Map-style detector unrolled, Eq. 3 checked, memory management.

On the corridor (reference then query traversal as one sequence, mapping
mode, fixed-partition descriptors) or, without the real data, a toy route
of random descriptors visited twice:

- one step of the filter at frame ``t_show``: similarities to WM, RTAB-Map's
  likelihood, the posterior;
- Eq. 3: the vectorised prediction against the transition matrix written
  from its definition (:meth:`dynlcd.bayes_filter.TransitionModel.matrix`),
  over a graph with a loop link, and the posterior summing to one;
- three memory settings: no limit, a WM size limit, RTAB-Map's default time
  budget and a tight one.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dynlcd.experiments._base import Table, resolve_conf

__all__ = ["Conf", "confs", "main", "Result", "load_sequence"]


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
    """

    data_root: str | None = None
    corridor_truth: str = "corridor/ground_truth_new.npy"
    grid: int = 6
    memory_threshold: int = 60
    tight_budget_ms: float = 5.0
    seed: int = 0


confs = {"smoke": Conf(grid=6), "full": Conf(grid=8)}


@dataclass
class Result:
    """What the page shows (see the module docstring)."""

    data: str
    step: dict
    eq3: dict
    runs: dict
    memory: Table
    truth: object


def load_sequence(conf: Conf):
    """(descriptor arrays per frame, truth, description)."""
    from dynlcd import paths
    from dynlcd.bayes_filter import traversals_truth
    from dynlcd.features.grid import GridSurf
    from dynlcd.groundtruth import LoopTruth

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
    from dynlcd.bayes_filter import BayesFilter, TransitionModel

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
    bf = BayesFilter()
    sums = []
    for t in range(60):
        k = 20 + t
        p_new, p = bf.update(np.arange(k), rng.random(k) ** 4)
        sums.append(p_new + p.sum())
    return dict(err_pred=err_pred, err_sum=float(np.max(np.abs(np.array(sums) - 1))),
                columns_sum=float(np.max(np.abs(T.sum(0) - 1))))


def main(conf: Conf | str = "smoke", *, progress: bool = False, **overrides) -> Result:
    """Run the page's experiments (not cached: the memory runs measure this machine's time)."""
    from dynlcd.bayes_filter import RtabmapDetector, likelihood

    conf = resolve_conf(conf, confs, **overrides)
    descs, truth, data = load_sequence(conf)
    det = RtabmapDetector(64)
    t_show = int(0.75 * len(descs))
    step = {}
    for t, d in enumerate(descs):
        row = det.process(d)
        if t == t_show:
            ids = np.asarray(det.wm)
            s = det.index.scores(det.signatures[t], ids)
            l_new, lik = likelihood(s)
            post = det.filter.posterior
            step = dict(t=t, ids=ids, scores=s, l_new=l_new, likelihood=lik, p_new=det.filter.p_new,
                        posterior=np.array([post.get(int(j), 0.0) for j in ids]), row=row,
                        matches=truth.matches(t))
    runs, memory = {}, []
    for name, kw in (("no limit", dict(time_budget_ms=None)),
                     (f"WM <= {conf.memory_threshold}", dict(memory_threshold=conf.memory_threshold, time_budget_ms=None)),
                     ("budget 700 ms (default)", {}),
                     (f"budget {conf.tight_budget_ms:g} ms", dict(time_budget_ms=conf.tight_budget_ms))):
        t0 = time.perf_counter()
        r = RtabmapDetector(64, **kw).run(descs, progress=progress)
        e = r.evaluate(truth)
        runs[name] = r
        memory.append(dict(run=name, max_wm=int(r.wm_size.max()), ltm_at_end=int(r.ltm_size[-1]),
                           median_update_ms=float(1e3 * np.median(r.seconds)), precision=e["precision"],
                           tp=e["tp"], accepted=e["n_accepted"], recall_at_full_precision=e["recall_at_full_precision"],
                           seconds=time.perf_counter() - t0))
    return Result(data, step, _eq3(conf.seed), runs, Table(memory), truth)
