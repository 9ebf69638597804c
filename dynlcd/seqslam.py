"""SeqSLAM (Milford & Wyeth 2012), the sequence-matching baseline of seed 002.

Four steps, each a function:

1. :func:`preprocess`: grey, downsample, patch-normalise (each patch to zero
   mean and unit variance; OpenSeqSLAM stores ``127 + round(z)`` as 8 bits).
2. :func:`difference_matrix`: mean absolute difference between every map and
   every query image.
3. :func:`enhance_contrast`: local contrast enhancement — each entry is
   normalised by the mean and (sample) standard deviation of the differences
   of the neighbouring map images (a window along the map axis) for the same
   query.
4. :func:`trajectory_search`: for each query frame, straight-line trajectories
   over a range of velocities (map frames per query frame). OpenSeqSLAM's
   trajectories are **centred** on the query (``ds + 1`` query frames, from
   ``ds / 2`` before it to ``ds / 2`` after); the ``"end"`` variant uses the
   ``ds`` frames ending at the query (all an online detector has). Each
   trajectory scores the mean enhanced difference along it, and the match is
   the lowest. The confidence is the ratio of the best score to the best
   score outside a window around the match (smaller is more distinctive).

The defaults of :class:`SeqSlamConfig` (preset ``"openseqslam"``) are
OpenSeqSLAM's (Sünderhauf et al. 2013, ``defaultParameters.m``):
64 x 32 images, 8-pixel patches, ``R = 10`` (±5 map images) for the
contrast enhancement, ``ds = 10``, velocities 0.8 to 1.2 in steps of
``1 / ds`` (5), ``Rwindow = 10`` (±5) for the uniqueness test, the trajectory
centred on the query, the ratio taken on the enhanced matrix shifted to a
minimum of 0.

:func:`single_image_match` is the second baseline: nearest neighbour on the
same features, one query frame at a time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dynlcd._checks import as_2d, as_array, check_choice, check_int
from dynlcd._presets import Presets

__all__ = [
    "SeqSlamConfig",
    "PRESETS",
    "TRAJECTORIES",
    "velocities",
    "preprocess",
    "patch_normalize",
    "quantize_patches",
    "difference_matrix",
    "enhance_contrast",
    "trajectory_search",
    "SeqSlamResult",
    "seqslam",
    "single_image_match",
]


#: Trajectory placements: OpenSeqSLAM's ``"centred"`` on the query, or ``"end"`` (ending at the query).
TRAJECTORIES = ("centred", "end")


@dataclass(frozen=True)
class SeqSlamConfig:
    """SeqSLAM settings; the defaults are OpenSeqSLAM's (its ``params`` names in brackets).

    Attributes
    ----------
    size : (int, int)
        Downsampled image (width, height) [downsample.size = [32 64], height
        and width]. OpenSeqSLAM does not resize by default (``DO_RESIZE = 0``)
        and is run on 64 x 32 Nordland frames.
    patch : int
        Side of the square normalisation patches, in downsampled pixels
        [normalization.sideLength = 8].
    quantize : bool
        Store each normalised pixel as ``127 + round(z)`` in 8 bits, as
        OpenSeqSLAM's ``patchNormalize`` (normalization.mode = 1) does;
        ``False`` keeps ``z`` as a float.
    contrast_window : int
        Map images on each side used by the local contrast enhancement
        [contrastEnhancement.R = 10, i.e. ±5].
    ds : int
        Trajectory length [matching.ds = 10]: ``ds + 1`` query frames centred
        on the query for ``"centred"`` (an odd ``ds`` is rounded up to even,
        as OpenSeqSLAM does), ``ds`` frames ending at the query for ``"end"``.
    vmin, vmax : float
        Range of trajectory velocities, map frames per query frame
        [matching.vmin = 0.8, matching.vmax = 1.2].
    n_velocities : int or None
        Velocities tried, evenly spaced in [vmin, vmax]. ``None``:
        OpenSeqSLAM's rule, every whole number of map frames moved over the
        trajectory, ``(vmin ds + i) / ds`` up to ``vmax`` (5 at ``ds = 10``;
        :func:`velocities`).
    uniqueness_window : int
        Half-width of the window around the best match excluded when looking
        for the second-best score [matching.Rwindow = 10, i.e. ±5].
    trajectory : {"centred", "end"}
        Where the trajectory sits: OpenSeqSLAM's, centred on the query, or
        the causal variant ending at it (see :data:`TRAJECTORIES`).
    """

    size: tuple[int, int] = (64, 32)
    patch: int = 8
    quantize: bool = True
    contrast_window: int = 5
    ds: int = 10
    vmin: float = 0.8
    vmax: float = 1.2
    n_velocities: int | None = None
    uniqueness_window: int = 5
    trajectory: str = "centred"

    def __post_init__(self):
        check_choice(self.trajectory, "trajectory", TRAJECTORIES)
        check_int(self.ds, "ds", minimum=1)
        check_int(self.contrast_window, "contrast_window", minimum=1)
        check_int(self.uniqueness_window, "uniqueness_window", minimum=0)
        if self.n_velocities is not None:
            check_int(self.n_velocities, "n_velocities", minimum=1)
        if not 0 < self.vmin <= self.vmax:
            raise ValueError(f"vmin, vmax: expected 0 < vmin <= vmax, got {self.vmin}, {self.vmax}")


#: Named configurations. ``"openseqslam"``: OpenSeqSLAM's defaults (the
#: dataclass defaults). ``"causal"``: the same with the trajectory ending at
#: the query (an online detector, or a comparison where every matcher sees the
#: same query frames). ``"nordland"``: the project's earlier variant (32 x 16
#: float patches, velocities 0.8-1.25 in 10 steps, ±10 uniqueness window,
#: trajectory ending at the query).
PRESETS = Presets("SeqSLAM", {
    "openseqslam": SeqSlamConfig(),
    "causal": SeqSlamConfig(trajectory="end"),
    "nordland": SeqSlamConfig(size=(32, 16), quantize=False, vmax=1.25, n_velocities=10, uniqueness_window=10,
                              trajectory="end"),
})


def velocities(ds: int, vmin: float, vmax: float, n_velocities: int | None = None) -> np.ndarray:
    """Trajectory velocities (map frames per query frame), ``(V,)`` float64.

    ``n_velocities`` evenly spaced in ``[vmin, vmax]``; with ``None``,
    OpenSeqSLAM's rule: the velocities ``move / ds`` for the whole numbers of
    frames ``move = vmin ds, vmin ds + 1, ... <= vmax ds``.

    Examples
    --------
    >>> velocities(10, 0.8, 1.2).tolist()
    [0.8, 0.9, 1.0, 1.1, 1.2]
    """
    if n_velocities is not None:
        return np.linspace(vmin, vmax, max(1, int(n_velocities)))
    lo, hi = vmin * ds, vmax * ds
    moves = lo + np.arange(int(np.floor(hi - lo + 1e-9)) + 1)
    return moves / ds


def _feature_pair(map_feats, query_feats):
    """(N, d) map and (Q, d) query rows, finite float64, same d."""
    M = as_2d(map_feats, "map_feats", dtype=np.float64)
    Qf = as_2d(query_feats, "query_feats", cols=M.shape[1], dtype=np.float64)
    return M, Qf


def patch_normalize(img: np.ndarray, patch: int) -> np.ndarray:
    """Normalise each ``patch``×``patch`` block to zero mean and unit variance.

    Parameters
    ----------
    img : ndarray, shape (H, W), float
        H and W must be multiples of ``patch``. Constant blocks become 0.

    Returns
    -------
    ndarray, shape (H, W), float64
    """
    blocks, mu, sd = _patches(img, patch, ddof=0)
    out = np.where(sd > 1e-12, (blocks - mu) / np.where(sd > 1e-12, sd, 1.0), 0.0)
    return out.reshape(np.shape(img))


def _patches(img, patch: int, ddof: int):
    """``img`` as ``patch`` x ``patch`` blocks, with each block's mean and standard deviation (``ddof``)."""
    img = as_array(img, "img", ndim=2, dtype=np.float64)
    h, w = img.shape
    if patch < 1 + ddof or h % patch or w % patch:
        raise ValueError(f"patch: image size {w}x{h} must be a multiple of patch={patch} (>= {1 + ddof})")
    blocks = img.reshape(h // patch, patch, w // patch, patch)
    return blocks, blocks.mean(axis=(1, 3), keepdims=True), blocks.std(axis=(1, 3), keepdims=True, ddof=ddof)


def _matlab_round(x: np.ndarray) -> np.ndarray:
    """Round half away from zero (MATLAB's ``round``; numpy's rounds half to even)."""
    return np.sign(x) * np.floor(np.abs(x) + 0.5)


def quantize_patches(img: np.ndarray, patch: int) -> np.ndarray:
    """OpenSeqSLAM's stored patch normalisation: ``127 + round(z)`` per pixel, saturated to 0..255.

    ``z`` uses the patch's sample standard deviation (MATLAB's ``std``); a
    constant patch (``z`` undefined) is stored as 0, as OpenSeqSLAM's NaN
    becomes 0 in its 8-bit image.

    Parameters
    ----------
    img : ndarray, shape (H, W), float
        H and W multiples of ``patch``.

    Returns
    -------
    ndarray, shape (H, W), float64 holding integers in 0..255

    Examples
    --------
    >>> quantize_patches(np.array([[0.0, 2.0], [4.0, 6.0]]), 2).tolist()
    [[126.0, 127.0], [127.0, 128.0]]
    """
    blocks, mu, sd = _patches(img, patch, ddof=1)
    z = (blocks - mu) / np.where(sd > 0, sd, 1.0)
    out = np.where(sd > 0, np.clip(127.0 + _matlab_round(z), 0.0, 255.0), 0.0)
    return out.reshape(np.shape(img))


def preprocess(images, size=None, patch: int | None = None, *, quantize: bool | None = None,
               config: SeqSlamConfig | None = None) -> np.ndarray:
    """Grey, downsample (area interpolation) and patch-normalise a batch of images.

    Parameters
    ----------
    images : sequence of ndarray, each (H, W) or (H, W, 3), uint8 or float
        Colour is made grey as OpenCV does (:func:`dynlcd.features.base.to_gray`).
    size : (int, int), optional
        Output (width, height); an image of that size is not resized.
    patch : int, optional
    quantize : bool, optional
        OpenSeqSLAM's 8-bit patches (:func:`quantize_patches`) instead of
        float ``z`` values (:func:`patch_normalize`).
    config : SeqSlamConfig, optional
        Where ``size``, ``patch`` and ``quantize`` come from when not given
        (default :class:`SeqSlamConfig`: OpenSeqSLAM's 64 x 32, 8, quantised).

    Returns
    -------
    ndarray, shape (N, height * width), float64
        One flattened, patch-normalised image per row.
    """
    import cv2

    from dynlcd.features.base import to_gray

    cfg = SeqSlamConfig() if config is None else config
    size = cfg.size if size is None else size
    patch = cfg.patch if patch is None else patch
    quantize = cfg.quantize if quantize is None else quantize
    w, h = int(size[0]), int(size[1])
    out = np.empty((len(images), w * h))
    for k, im in enumerate(images):
        g: np.ndarray = np.asarray(to_gray(np.asarray(im)), dtype=np.float32)
        if g.shape != (h, w):
            g = cv2.resize(g, (w, h), interpolation=cv2.INTER_AREA)
        out[k] = (quantize_patches(g, patch) if quantize else patch_normalize(g, patch)).ravel()
    return out


def difference_matrix(map_feats, query_feats) -> np.ndarray:
    """Mean absolute difference between every map and query image.

    Parameters
    ----------
    map_feats : array_like, shape (N, d)
    query_feats : array_like, shape (Q, d)

    Returns
    -------
    ndarray, shape (N, Q), float64
    """
    M, Qf = _feature_pair(map_feats, query_feats)
    out = np.empty((len(M), len(Qf)))
    step = max(1, int(2e7 // max(1, M.shape[0] * M.shape[1])))
    for a in range(0, len(Qf), step):
        out[:, a:a + step] = np.abs(M[:, None, :] - Qf[None, a:a + step, :]).mean(axis=2)
    return out


def enhance_contrast(diff, window: int) -> np.ndarray:
    """Local contrast enhancement along the map axis.

    Entry (i, q) becomes ``(diff[i, q] - mu) / sigma`` with mu, sigma the mean
    and the sample standard deviation (MATLAB's ``std``, as OpenSeqSLAM) of
    ``diff[i - window : i + window + 1, q]`` (clipped at the ends).

    Parameters
    ----------
    diff : array_like, shape (N, Q)
    window : int, >= 1

    Returns
    -------
    ndarray, shape (N, Q), float64
    """
    d = as_2d(diff, "diff", dtype=np.float64)
    check_int(window, "window", minimum=1)
    n = d.shape[0]
    # window sums from cumulative sums, centred on the window mean for accuracy
    ref = d.mean(axis=0, keepdims=True)
    x = d - ref
    c1 = np.vstack([np.zeros((1, d.shape[1])), np.cumsum(x, axis=0)])
    c2 = np.vstack([np.zeros((1, d.shape[1])), np.cumsum(x * x, axis=0)])
    lo = np.clip(np.arange(n) - window, 0, n)
    hi = np.clip(np.arange(n) + window + 1, 0, n)
    cnt = (hi - lo)[:, None]
    mu = (c1[hi] - c1[lo]) / cnt
    var = np.maximum((c2[hi] - c2[lo]) / cnt - mu * mu, 0.0) * cnt / np.maximum(cnt - 1, 1)
    sd = np.sqrt(var)
    return (x - mu) / np.maximum(sd, 1e-12)


def trajectory_search(enhanced, ds: int, vmin: float, vmax: float, n_velocities: int | None = None,
                      queries=None, *, trajectory: str = "centred") -> np.ndarray:
    """Best straight-line trajectory score at every map frame, for each query frame.

    ``"centred"`` (OpenSeqSLAM's ``findSingleMatch``): with ``ds`` rounded up
    to even, a trajectory starting at map frame ``s`` with velocity ``v``
    visits map frame ``s + floor(v t)`` at query frame ``q - ds/2 + t`` for
    t = 0 … ds (``ds + 1`` frames centred on ``q``), and is reported at map
    frame ``s + ds/2``. ``"end"``: a trajectory ending at map frame ``j``
    visits ``round(j - v (ds - 1 - t))`` at query frame ``q - (ds - 1) + t``
    for t = 0 … ds-1, and is reported at ``j``. Its score is the mean
    enhanced difference along it; trajectories that leave the map are not
    considered, and none is reported beyond the last map frame.

    Parameters
    ----------
    enhanced : array_like, shape (N, Q)
    ds : int
    vmin, vmax : float
    n_velocities : int, optional
        Evenly spaced velocities; default OpenSeqSLAM's whole-frame moves
        (:func:`velocities`).
    queries : array_like of int, optional
        Query frames to score. Default: every query with a full trajectory
        (``ds/2 <= q < Q - ds/2`` centred, ``q >= ds - 1`` ending).
    trajectory : {"centred", "end"}

    Returns
    -------
    ndarray, shape (len(queries), N), float64
        Column ``m``: the best trajectory reported at map frame ``m``;
        ``inf`` where none fits.
    """
    check_choice(trajectory, "trajectory", TRAJECTORIES)
    E = as_2d(enhanced, "enhanced", dtype=np.float64)
    n, nq = E.shape
    ds = check_int(ds, "ds", minimum=1)
    centred = trajectory == "centred"
    if centred:
        ds += ds % 2  # OpenSeqSLAM: "make sure ds is dividable by two"
        length, first, last = ds + 1, ds // 2, nq - 1 - ds // 2
    else:
        length, first, last = ds, ds - 1, nq - 1
    if length > nq:
        raise ValueError(f"ds: a trajectory of {length} query frames does not fit in {nq} query frames")
    qs = np.arange(first, last + 1) if queries is None else np.asarray(queries, dtype=np.intp)
    if qs.ndim != 1 or np.any(qs < first) or np.any(qs > last):
        raise ValueError(f"queries: each must lie in [{first}, {last}] (a full trajectory), got {qs}")
    vs = velocities(ds, vmin, vmax, n_velocities)
    t = np.arange(length)
    m = np.arange(n)  # the map frame a trajectory is reported at
    if centred:
        rows = m[None, :, None] - ds // 2 + np.floor(t[None, :] * vs[:, None])[:, None, :].astype(np.intp)
    else:
        rows = np.rint(m[None, :, None] - (ds - 1 - t)[None, None, :] * vs[:, None, None]).astype(np.intp)
    valid = ((rows >= 0) & (rows < n)).all(axis=2)  # (V, N)
    rows = np.clip(rows, 0, n - 1)
    offset = first  # query frame of t = 0 is q - offset
    out = np.empty((len(qs), n))
    for k, q in enumerate(qs):
        cols = q - offset + t  # (length,)
        sc = E[rows, cols[None, None, :]].mean(axis=2)  # (V, N)
        sc[~valid] = np.inf
        out[k] = sc.min(axis=0)
    return out


@dataclass(frozen=True)
class SeqSlamResult:
    """Per-query SeqSLAM output.

    Attributes
    ----------
    queries : ndarray, shape (Q,), int
        Query frame indices that were matched (each with a full trajectory).
    match : ndarray, shape (Q,), int
        Best map frame: where the best trajectory is reported (its start
        plus ``ds/2`` for ``"centred"``, as OpenSeqSLAM; its end for ``"end"``).
    score : ndarray, shape (Q,), float
        Mean enhanced difference of the best trajectory (lower is better).
    ratio : ndarray, shape (Q,), float
        Best score divided by the best score outside ± uniqueness_window of
        the match (OpenSeqSLAM's criterion; lower is more distinctive), both
        on the enhanced matrix shifted to a minimum of 0 (OpenSeqSLAM's
        ``DD - min(min(DD))``). 1 where no trajectory lies outside the window.
    confidence : ndarray, shape (Q,), float
        ``1 - ratio`` for precision–recall (higher is more confident).
    """

    queries: np.ndarray
    match: np.ndarray
    score: np.ndarray
    ratio: np.ndarray
    confidence: np.ndarray


def seqslam(map_feats, query_feats, config: SeqSlamConfig = SeqSlamConfig(), queries=None) -> SeqSlamResult:
    """Run SeqSLAM on preprocessed features (rows of :func:`preprocess`).

    Parameters
    ----------
    map_feats : array_like, shape (N, d)
    query_feats : array_like, shape (Q, d), in traversal order
    config : SeqSlamConfig
        Default: OpenSeqSLAM's settings (preset ``"openseqslam"``).
    queries : array_like of int, optional
        Which query frames to match (default: all with a full trajectory).
    """
    diff = difference_matrix(map_feats, query_feats)
    E = enhance_contrast(diff, config.contrast_window)
    S = trajectory_search(E, config.ds, config.vmin, config.vmax, config.n_velocities, queries,
                          trajectory=config.trajectory)
    if queries is None:
        ds = config.ds + config.ds % 2 if config.trajectory == "centred" else config.ds
        first = ds // 2 if config.trajectory == "centred" else ds - 1
        last = E.shape[1] - 1 - ds // 2 if config.trajectory == "centred" else E.shape[1] - 1
        qs = np.arange(first, last + 1)
    else:
        qs = np.asarray(queries, dtype=np.intp)
    match = np.argmin(S, axis=1)
    best = S[np.arange(len(qs)), match]
    # OpenSeqSLAM's ratio: scores of the enhanced matrix shifted to a minimum of 0
    shift = float(E.min())
    n, w = S.shape[1], config.uniqueness_window
    ratio = np.ones(len(qs))
    for k in range(len(qs)):
        lo, hi = max(0, match[k] - w), min(n, match[k] + w + 1)
        rest = np.concatenate([S[k, :lo], S[k, hi:]])
        second = rest.min() if rest.size else np.inf
        # nothing to compare with (the window covers the map): no confidence, not full confidence
        if np.isfinite(second) and second - shift > 0:
            ratio[k] = (best[k] - shift) / (second - shift)
    return SeqSlamResult(qs, match.astype(np.intp), best, ratio, 1.0 - ratio)


def single_image_match(map_feats, query_feats, metric: str = "cosine") -> tuple[np.ndarray, np.ndarray]:
    """Nearest map frame for each query frame, the single-image baseline.

    Parameters
    ----------
    map_feats : array_like, shape (N, d)
    query_feats : array_like, shape (Q, d)
    metric : {"cosine", "l1"}
        Cosine similarity of the rows, or negative mean absolute difference.

    Returns
    -------
    match : ndarray, shape (Q,), int
    score : ndarray, shape (Q,), float
        Similarity of the best match (higher is better).
    """
    M, Qf = _feature_pair(map_feats, query_feats)
    if metric == "cosine":
        Mn = M / np.maximum(np.linalg.norm(M, axis=1, keepdims=True), 1e-12)
        Qn = Qf / np.maximum(np.linalg.norm(Qf, axis=1, keepdims=True), 1e-12)
        S = Qn @ Mn.T
    elif metric == "l1":
        S = -difference_matrix(M, Qf).T
    else:
        raise ValueError(f"metric: expected 'cosine' or 'l1', got {metric!r}")
    match = np.argmax(S, axis=1)
    return match.astype(np.intp), S[np.arange(len(Qf)), match]
