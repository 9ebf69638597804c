"""Drawing the failure cases of sequence matching: query | matched | true reference strips and the difference matrix.

One PNG per case (:func:`sequence_case_figure`): on the left three image
strips, the query sequence, the map sequence the matcher chose and the true
map sequence (``strip`` frames evenly spaced over the s frames); on the right
the difference matrix ``1 - cos`` between the query frames (columns) and the
map places (rows) around the match, and around the truth when the two are
apart, with ``|A|`` (the weights ROMS solved for) beside it; the true
diagonal is drawn in green, the predicted centre in red.
:func:`write_sequence_gallery` writes the page through
:func:`dynlcd.viz.gallery_page.write_page` (owned folder, atomic writes).
"""

from __future__ import annotations

import html
import io

import numpy as np

__all__ = ["sequence_case_figure", "sequence_case_facts", "write_sequence_gallery"]


def _gray(img) -> np.ndarray:
    a = np.asarray(img)
    if a.ndim == 3:
        a = a[..., :3].mean(axis=2)
    a = a.astype(float)
    return a / 255.0 if a.max() > 1.0 else a


def _strip(images, frames, k: int) -> np.ndarray:
    pick = np.unique(np.linspace(0, len(frames) - 1, max(1, min(int(k), len(frames)))).round().astype(int))
    tiles = []
    for i in pick:
        f = int(frames[i])
        tiles.append(_gray(images[f]) if 0 <= f < len(images) else np.zeros_like(_gray(images[0])))
    h = min(t.shape[0] for t in tiles)
    gap = np.ones((h, 2))
    out = []
    for t in tiles:
        out += [t[:h], gap]
    return np.hstack(out[:-1])


def sequence_case_figure(case: dict, maps, queries, *, strip: int = 5, dpi: int = 60) -> bytes:
    """PNG of one case (see the module docstring); ``maps`` / ``queries`` are the two traversals' images."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    wins = case["windows"]
    fig = Figure(figsize=(5.0 + 2.2 * len(wins) * 2, 3.6), dpi=dpi, constrained_layout=True)
    FigureCanvasAgg(fig)
    gs = fig.add_gridspec(3, 1 + 2 * len(wins), width_ratios=[3.0] + [1.0] * (2 * len(wins)))
    rows = [("query", queries, case["query_frames"]), ("matched", maps, case["matched_frames"]),
            ("true match", maps, case["true_frames"])]
    for r, (label, imgs, frames) in enumerate(rows):
        ax = fig.add_subplot(gs[r, 0])
        ax.imshow(_strip(imgs, frames, strip), cmap="gray", vmin=0, vmax=1, aspect="auto")
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(f"{label}: frames {frames[0]}-{frames[-1]}", fontsize=8)
    s = case["s"]
    for w, win in enumerate(wins):
        lo = win["lo"]
        for j, (key, title, cmap) in enumerate((("diff", "1 - cos", "viridis"), ("absA", "|A|", "magma"))):
            ax = fig.add_subplot(gs[:, 1 + 2 * w + j])
            m = np.asarray(win[key], float)
            ax.imshow(m, aspect="auto", cmap=cmap, interpolation="nearest",
                      extent=(-0.5, s - 0.5, lo + len(m) - 0.5, lo - 0.5))
            i = np.arange(s)
            ax.plot(i, case["start"] + i, color="lime", lw=1.0, label="truth")
            ax.axhline(case["pred_centre"], color="red", lw=0.8, ls="--", label="predicted centre")
            ax.set_ylim(lo + len(m) - 0.5, lo - 0.5)
            ax.set_xlabel("query frame", fontsize=7)
            if j == 0:
                ax.set_ylabel(f"map place ({case.get('part', 'test')} part)", fontsize=7)
            ax.tick_params(labelsize=6)
            where = "match and truth" if len(wins) == 1 else ("around the match" if w == 0 else "around the truth")
            ax.set_title(f"{title}, {where}", fontsize=7)
    fig.suptitle(f"{case['kind']}: query at {case.get('part', 'test')} place {case['start']}, offset {case['offset']:+.1f} places, "
                 f"confidence {case['confidence']:.3f} (rank {case['conf_rank']})", fontsize=9)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def _f(v, fmt="{:.3f}"):
    return "–" if v is None else fmt.format(v)


def sequence_case_facts(case: dict, summary: dict) -> list[tuple[str, str]]:
    """The numbers shown beside a case."""
    return [("decision", "right place (confidence below the threshold)" if case["correct"] else "wrong place"),
            ("query sequence (dataset places)", f"{case['query_frames'][0]}-{case['query_frames'][-1]} (s = {case['s']})"),
            (f"predicted centre / true centre ({case.get('part', 'test')}-part places)", f"{case['pred_centre']:.1f} / {case['true_centre']:.1f}"),
            ("ground-truth frame offset (predicted - true)", f"{case['offset']:+.1f} places (tolerance ±{summary.get('window', case['s']):g})"),
            ("confidence (rank among test queries)", f"{case['confidence']:.4f} ({case['conf_rank']} of {summary['n']})"),
            ("best rival outside the neighbourhood", _f(case["second"], "{:.4f}")),
            ("threshold of recall at 100 % precision", _f(summary["threshold"], "{:.4f}") if summary["threshold"] is not None
             else "none (the most confident query is wrong)"),
            ("rank of the true place among the candidates", _f(case["true_rank"], "{}")),
            ("duality gap of the solve", f"{case['gap']:.1e}" + (
                "" if "certified" not in case else " (certified)" if case["certified"] else " (NOT certified)"))]


def write_sequence_gallery(out_dir, cases: list, summary: dict, maps, queries, *, strip: int = 5, dpi: int = 60):
    """Write the sequence-matching gallery into ``out_dir`` (an owned folder); return ``index.html``'s path.

    Parameters
    ----------
    out_dir : path
    cases : list of dict
        From :func:`dynlcd.experiments.gallery_sequences.main` (``kind``, frames, ``windows``, ...).
    summary : dict
        Its ``summary``.
    maps, queries : sequence of ndarray
        The map and query traversals' images, indexed by dataset place.
    strip : int
    dpi : int
    """
    from dynlcd.viz.gallery_page import failure_cases, write_page

    page_cases = failure_cases(cases, lambda c: f"q{c['start']}", lambda c: sequence_case_figure(c, maps, queries, strip=strip, dpi=dpi),
                               lambda c: sequence_case_facts(c, summary))
    sm = summary
    agree = ("the re-solved decisions give the table's recall and accuracy" if sm["agrees_with_table"] else
             f"NOTE: the re-solved decisions give R@100P {sm['r100']:.3f}, accuracy {sm['acc']:.3f} where the "
             f"table has {sm['table_r100']} and {sm['table_acc']}")
    head = (f"row <b>{html.escape(sm['row'])}</b> of Table II ({html.escape(sm['column'])}) on the "
            f"{html.escape(sm.get('part', 'test'))} part: "
            f"s = {sm['s']}, lam1 = {sm['lam1']:.4g}, lam2 = {sm['lam2']:.4g} (chosen on validation), features "
            f"{html.escape(str(sm['features']))}; {sm['n']} query sequences at random offsets; recall at 100 % "
            f"precision {sm['k100']}/{sm['n']}, right place {sm['n_correct']}/{sm['n']}; "
            f"{sm['n_false_total']} wrong, {sm['n_miss_total']} not recovered in all ({html.escape(agree)})"
            + (f"; correct within ±{sm['window']:g} places; {sm['certified']}/{sm['n_solves']} solves certified at "
               f"gap ≤ {sm['gap_tol']:g}" if "certified" in sm else "") + ".")
    return write_page(out_dir, "Failure gallery: sequence matching", head, page_cases,
                      empty={"Top false positives": "none: every query's place is right",
                             "Worst misses": "none: every query is recovered at 100 % precision"})
