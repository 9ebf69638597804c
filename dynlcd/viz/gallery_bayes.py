"""Drawing the failure cases of the Bayes-filter detector: query | accepted hypothesis | true match, and the numbers.

One PNG per case (:func:`bayes_case_figure`): the three images side by side
(a placeholder where the sequence has no images, e.g. the toy route of
random descriptors), each titled with its posterior, likelihood and the
visual words it shares with the query. :func:`write_bayes_gallery` writes
the page through :func:`dynlcd.viz.gallery_page.write_page` (owned folder,
atomic writes).
"""

from __future__ import annotations

import html
import io

import numpy as np

__all__ = ["bayes_case_figure", "bayes_case_facts", "write_bayes_gallery"]


def _num(v, fmt="{:.3f}"):
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "–"
    return fmt.format(v)


def _image(images, case, which):
    i = case["frame"] if which == "query" else case["hypothesis" if which == "hypothesis" else "true_match"]
    if images is None or i is None or i < 0:
        return None
    if isinstance(images, dict):
        seq = images["query"] if which == "query" and case.get("query_traversal") else images["map"]
    else:
        seq = images
    return np.asarray(seq[i]) if 0 <= i < len(seq) else None


def bayes_case_figure(case: dict, images=None, *, dpi: int = 60) -> bytes:
    """PNG of one case; ``images`` is a list indexed by frame id, or ``{"query": [...], "map": [...]}``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9.0, 3.0), dpi=dpi, constrained_layout=True)
    FigureCanvasAgg(fig)
    axs = fig.subplots(1, 3)
    ref = "reference frame " if case.get("query_traversal") else ""
    titles = {"query": f"query: {'query-traversal ' if ref else ''}frame {case['frame']}\n{case['n_words']} words, p(new) {_num(case['p_new'])}",
              "hypothesis": f"accepted hypothesis: {ref}{case['hypothesis']}\nposterior {_num(case['posterior'])}, "
                            f"likelihood {_num(case['likelihood'], '{:.2f}')}, {case['shared']} shared words",
              "true match": (f"true match: {ref}{case['true_match']}\nposterior {_num(case['true_posterior'])}, "
                             f"likelihood {_num(case['true_likelihood'], '{:.2f}')}, {case['true_shared']} shared words"
                             if case["true_match"] >= 0 else "true match: none searched")}
    if case["kind"] == "miss":
        titles["hypothesis"] = titles["hypothesis"].replace("accepted hypothesis", "hypothesis" + (
            " (accepted)" if case["accepted"] else " (rejected)"))
    for ax, which in zip(axs, ("query", "hypothesis", "true match"), strict=True):
        img = _image(images, case, which)
        ax.set_xticks([])
        ax.set_yticks([])
        if img is not None:
            ax.imshow(img, cmap="gray" if img.ndim == 2 else None)
        else:
            ax.text(0.5, 0.5, "no image" if images is None else "none", ha="center", va="center",
                    transform=ax.transAxes)
        ax.set_title(titles[which], fontsize=8)
    fig.suptitle(f"{case['kind']}: frame {case['frame']}, score 1 - p(new) = {_num(case['score'])} "
                 f"(rank {case['score_rank']} of {case['n_frames']})", fontsize=9)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def bayes_case_facts(case: dict, summary: dict) -> list[tuple[str, str]]:
    """The numbers shown beside a case."""
    rank = case["true_rank"]
    return [("accepted", "yes" if case["accepted"] else f"no (score below {summary['threshold']:g})"),
            ("hypothesis is a true match", "yes" if case["correct"] else "no"),
            ("score 1 - p(new) (rank among evaluated frames)", f"{_num(case['score'], '{:.4f}')} "
                                                              f"({case['score_rank']} of {case['n_frames']})"),
            ("posterior: hypothesis / true match / new place",
             f"{_num(case['posterior'])} / {_num(case['true_posterior'])} / {_num(case['p_new'])}"),
            ("likelihood: hypothesis / true match / new place",
             f"{_num(case['likelihood'], '{:.2f}')} / {_num(case['true_likelihood'], '{:.2f}')} / "
             f"{_num(case['l_new'], '{:.2f}')}"),
            ("shared visual words: hypothesis / true match (query has)",
             f"{case['shared']} / {case['true_shared'] if case['true_match'] >= 0 else '–'} ({case['n_words']})"),
            ("rank of the true match by posterior",
             f"{rank} of {case['n_searched']} searched" if rank and rank > 0 else
             "not searched (in STM, LTM or not mapped)" if rank == 0 else "no true match")]


def write_bayes_gallery(out_dir, cases: list, summary: dict, images=None, *, dpi: int = 60):
    """Write the Bayes-filter gallery into ``out_dir`` (an owned folder); return ``index.html``'s path.

    Parameters
    ----------
    out_dir : path
    cases : list of dict
        From :mod:`dynlcd.experiments.gallery_bayes` (``kind``, ``frame``, the :class:`dynlcd.experiments.gallery_bayes.Replay` fields).
    summary : dict
        ``data``, ``mode``, ``frames``, ``n_loops``, ``accepted``, ``tp``, ``threshold``, ``r100``,
        ``n_false_total``, ``n_miss_total`` (``agrees_with_table`` optional).
    images : list or dict, optional
    dpi : int
    """
    from dynlcd.viz.gallery_page import failure_cases, write_page

    page_cases = failure_cases(cases, lambda c: f"f{c['frame']}", lambda c: bayes_case_figure(c, images, dpi=dpi),
                               lambda c: bayes_case_facts(c, summary))
    sm = summary
    agree = ""
    if "agrees_with_table" in sm:
        agree = (" The replay gives the table's counts." if sm["agrees_with_table"] else
                 f" NOTE: the table has {sm['table_tp']}/{sm['table_accepted']}.")
    head = (f"{html.escape(sm['data'])}; {html.escape(sm['mode'])}. {sm['frames']} frames evaluated, "
            f"{sm['n_loops']} with a true loop; accepted {sm['accepted']} (threshold {sm['threshold']:g}), "
            f"{sm['tp']} right; recall at 100 % precision {_num(sm['r100'])}; {sm['n_false_total']} false positives, "
            f"{sm['n_miss_total']} misses in all.{html.escape(agree)}")
    return write_page(out_dir, "Failure gallery: Bayes filter", head, page_cases,
                      empty={"Top false positives": "none: every accepted loop is right",
                             "Worst misses": "none: every true loop was accepted"})
