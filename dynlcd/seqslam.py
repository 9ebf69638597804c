"""SeqSLAM (Milford & Wyeth 2012), the sequence-matching baseline of seed 002.

Four steps, each a function:

1. :func:`preprocess`: grey, downsample, patch-normalise (each patch to zero
   mean and unit variance).
2. :func:`difference_matrix`: mean absolute difference between every map and
   every query image.
3. :func:`enhance_contrast`: local contrast enhancement — each entry is
   normalised by the mean and standard deviation of the differences of the
   neighbouring map images (a window along the map axis) for the same query.
4. :func:`trajectory_search`: for each query frame, straight-line trajectories
   through the last ``ds`` query frames, over a range of velocities (map frames
   per query frame); the best trajectory ending at each map frame scores the
   mean enhanced difference along it, and the match is the map frame with the
   lowest score. The confidence is the ratio of the best score to the best
   score outside a window around the match (smaller is more distinctive).

:func:`single_image_match` is the second baseline: nearest neighbour on the
same features, one query frame at a time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dynlcd._checks import as_2d
from dynlcd._presets import Presets

__all__ = [
    "SeqSlamConfig",
    "PRESETS",
    "preprocess",
    "patch_normalize",
    "difference_matrix",
    "enhance_contrast",
    "trajectory_search",
    "SeqSlamResult",
    "seqslam",
    "single_image_match",
]


@dataclass(frozen=True)
class SeqSlamConfig:
    """SeqSLAM settings (OpenSeqSLAM's names in brackets).

    Attributes
    ----------
    size : (int, int)
        Downsampled image (width, height) [downsample].
    patch : int
        Side of the square normalisation patches, in downsampled pixels [patchNormalization].
    contrast_window : int
        Map images on each side used by the local contrast enhancement [Rwindow / 2].
    ds : int
        Number of query frames in a trajectory [ds].
    vmin, vmax : float
        Range of trajectory velocities, map frames per query frame [vmin, vmax].
    n_velocities : int
        Velocities tried, evenly spaced in [vmin, vmax].
    uniqueness_window : int
        Half-width of the window around the best match excluded when looking
        for the second-best score [matching.Rwindow].
    """

    size: tuple[int, int] = (32, 16)
    patch: int = 8
    contrast_window: int = 5
    ds: int = 10
    vmin: float = 0.8
    vmax: float = 1.25
    n_velocities: int = 10
    uniqueness_window: int = 10


#: Named configurations: ``"nordland"`` (the defaults) and ``"openseqslam"`` (64 x 32 images).
PRESETS = Presets("SeqSLAM", {
    "nordland": SeqSlamConfig(),
    "openseqslam": SeqSlamConfig(size=(64, 32), patch=8, contrast_window=5, ds=10, vmin=0.8, vmax=1.25),
})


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
    img = np.asarray(img, dtype=np.float64)
    if img.ndim != 2:
        raise ValueError(f"img: expected a 2-D grey image, got shape {img.shape}")
    h, w = img.shape
    if patch < 1 or h % patch or w % patch:
        raise ValueError(f"patch: image size {w}x{h} must be a multiple of patch={patch}")
    blocks = img.reshape(h // patch, patch, w // patch, patch)
    mu = blocks.mean(axis=(1, 3), keepdims=True)
    sd = blocks.std(axis=(1, 3), keepdims=True)
    out = np.where(sd > 1e-12, (blocks - mu) / np.where(sd > 1e-12, sd, 1.0), 0.0)
    return out.reshape(h, w)


def preprocess(images, size=(32, 16), patch: int = 8) -> np.ndarray:
    """Grey, downsample (area interpolation) and patch-normalise a batch of images.

    Parameters
    ----------
    images : sequence of ndarray, each (H, W) or (H, W, 3), uint8 or float
    size : (int, int)
        Output (width, height).
    patch : int

    Returns
    -------
    ndarray, shape (N, height * width), float64
        One flattened, patch-normalised image per row.
    """
    import cv2

    from dynlcd.features.base import to_gray

    w, h = int(size[0]), int(size[1])
    out = np.empty((len(images), w * h))
    for k, im in enumerate(images):
        g: np.ndarray = np.asarray(to_gray(np.asarray(im)), dtype=np.float32)
        if g.shape != (h, w):
            g = cv2.resize(g, (w, h), interpolation=cv2.INTER_AREA)
        out[k] = patch_normalize(g, patch).ravel()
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
    and standard deviation of ``diff[i - window : i + window + 1, q]``
    (clipped at the ends).

    Parameters
    ----------
    diff : array_like, shape (N, Q)
    window : int, >= 1

    Returns
    -------
    ndarray, shape (N, Q), float64
    """
    d = np.asarray(diff, dtype=np.float64)
    if d.ndim != 2:
        raise ValueError(f"diff: expected shape (N, Q), got {d.shape}")
    if window < 1:
        raise ValueError(f"window: expected >= 1, got {window}")
    n = d.shape[0]
    c1 = np.vstack([np.zeros((1, d.shape[1])), np.cumsum(d, axis=0)])
    c2 = np.vstack([np.zeros((1, d.shape[1])), np.cumsum(d * d, axis=0)])
    lo = np.clip(np.arange(n) - window, 0, n)
    hi = np.clip(np.arange(n) + window + 1, 0, n)
    cnt = (hi - lo)[:, None]
    mu = (c1[hi] - c1[lo]) / cnt
    var = np.maximum((c2[hi] - c2[lo]) / cnt - mu * mu, 0.0)
    sd = np.sqrt(var)
    return (d - mu) / np.maximum(sd, 1e-12)


def trajectory_search(enhanced, ds: int, vmin: float, vmax: float, n_velocities: int,
                      queries=None) -> np.ndarray:
    """Best straight-line trajectory score ending at every map frame, for each query frame.

    A trajectory ending at map frame j for query frame q with velocity v visits
    map frame ``round(j - v (ds - 1 - t))`` at query frame ``q - (ds - 1) + t``
    for t = 0 … ds-1; its score is the mean enhanced difference along it.
    Trajectories that leave the map are not considered.

    Parameters
    ----------
    enhanced : array_like, shape (N, Q)
    ds : int
    vmin, vmax : float
    n_velocities : int
    queries : array_like of int, optional
        Query frames to score (each must be >= ds - 1). Default: every q >= ds - 1.

    Returns
    -------
    ndarray, shape (len(queries), N), float64
        ``inf`` where no trajectory fits.
    """
    E = np.asarray(enhanced, dtype=np.float64)
    if E.ndim != 2:
        raise ValueError(f"enhanced: expected shape (N, Q), got {E.shape}")
    n, nq = E.shape
    if ds < 1 or ds > nq:
        raise ValueError(f"ds: expected 1 <= ds <= {nq} (query frames), got {ds}")
    qs = np.arange(ds - 1, nq) if queries is None else np.asarray(queries, dtype=np.intp)
    if np.any(qs < ds - 1) or np.any(qs >= nq):
        raise ValueError(f"queries: each must lie in [{ds - 1}, {nq - 1}]")
    vs = np.linspace(vmin, vmax, max(1, int(n_velocities)))
    t = np.arange(ds)
    back = (ds - 1 - t)[None, :] * vs[:, None]  # (V, ds) map frames behind the end
    j = np.arange(n)
    rows = np.rint(j[None, :, None] - back[:, None, :]).astype(np.intp)  # (V, N, ds)
    valid = (rows >= 0).all(axis=2)  # (V, N)
    rows = np.clip(rows, 0, n - 1)
    out = np.empty((len(qs), n))
    for k, q in enumerate(qs):
        cols = q - (ds - 1) + t  # (ds,)
        s = E[rows, cols[None, None, :]].mean(axis=2)  # (V, N)
        s[~valid] = np.inf
        out[k] = s.min(axis=0)
    return out


@dataclass(frozen=True)
class SeqSlamResult:
    """Per-query SeqSLAM output.

    Attributes
    ----------
    queries : ndarray, shape (Q,), int
        Query frame indices that were matched (each has ds - 1 frames before it).
    match : ndarray, shape (Q,), int
        Best map frame (end of the best trajectory).
    score : ndarray, shape (Q,), float
        Mean enhanced difference of the best trajectory (lower is better).
    ratio : ndarray, shape (Q,), float
        Best score divided by the best score outside ± uniqueness_window of
        the match (OpenSeqSLAM's criterion; lower is more distinctive).
    confidence : ndarray, shape (Q,), float
        ``1 - ratio`` for precision–recall (higher is more confident). The
        enhanced scores are negative for good matches, so ``ratio`` is
        computed on scores shifted to be positive (``score - min_all + 1``).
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
    queries : array_like of int, optional
        Which query frames to match (default: all with a full trajectory).
    """
    diff = difference_matrix(map_feats, query_feats)
    E = enhance_contrast(diff, config.contrast_window)
    S = trajectory_search(E, config.ds, config.vmin, config.vmax, config.n_velocities, queries)
    qs = np.arange(config.ds - 1, E.shape[1]) if queries is None else np.asarray(queries, dtype=np.intp)
    match = np.argmin(S, axis=1)
    best = S[np.arange(len(qs)), match]
    # positive shift so the ratio is meaningful for negative (good) scores
    finite = S[np.isfinite(S)]
    shift = (finite.min() if finite.size else 0.0) - 1.0
    n = S.shape[1]
    ratio = np.empty(len(qs))
    for k in range(len(qs)):
        lo, hi = max(0, match[k] - config.uniqueness_window), min(n, match[k] + config.uniqueness_window + 1)
        rest = np.concatenate([S[k, :lo], S[k, hi:]])
        second = rest.min() if rest.size else np.inf
        # nothing to compare with (the window covers the map): no confidence, not full confidence
        ratio[k] = (best[k] - shift) / (second - shift) if np.isfinite(second) else 1.0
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
