"""Geometric and temporal verification of loop candidates (seed 001, Sec. 2.4).

Geometry: a 2-D rigid transform (rotation + translation, no scale) between
matched BEV keypoints of a candidate pair, estimated by RANSAC with a
two-point minimal solver and refined by Kabsch (least squares) on the inliers.
The paper's geometric score is the Euclidean norm of the recovered
translation: smaller means the two frames were taken closer together.

Time: among the verified candidates the offsets :math:`\\Delta j = j - i`
are collected, their mode :math:`\\Delta^*` is the reference, and candidates
with :math:`|\\Delta j - \\Delta^*| > \\delta_\\Delta` are rejected, the
tolerance coming from the median absolute deviation of the offsets.
Candidates are then ranked "time-consistency first, geometry dominated".
"""

from __future__ import annotations

import functools
import logging
import math
import sys
import threading
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "RansacConfig",
    "RigidTransform2D",
    "two_point_rigid",
    "kabsch_2d",
    "ransac_rigid_2d",
    "TemporalConfig",
    "TemporalResult",
    "temporal_consistency",
    "rank_candidates",
    "TIER_CONSISTENT",
    "TIER_VERIFIED",
    "TIER_UNVERIFIED",
]

log = logging.getLogger(__name__)

#: Candidate tiers of :func:`rank_candidates`: geometry and temporal consistency agree,
TIER_CONSISTENT = 2
#: geometry only,
TIER_VERIFIED = 1
#: neither.
TIER_UNVERIFIED = 0


@dataclass(frozen=True)
class RansacConfig:
    """RANSAC settings.

    Attributes
    ----------
    threshold : float
        Inlier residual (same unit as the points, e.g. BEV pixels).
    iterations : int
        At most this many hypotheses.
    min_inliers : int
        A pair is verified when the refined model has at least this many inliers...
    min_inlier_ratio : float
        ...and at least this fraction of the matches.
    refine_steps : int
        Kabsch re-fits on the growing inlier set.
    confidence : float
        Adaptive stop: sampling ends once an all-inlier pair has been drawn
        with this probability, given the best inlier ratio so far.
    chunk : int
        Samples per step of the adaptive stop: the stop is tested before
        each chunk and a chunk's best hypothesis replaces the best so far
        when strictly lower. At most this many hypotheses are scored at once
        (one vectorised array; after the first chunk, several chunks' at a
        time when their checks leave fewer).
    """

    threshold: float = 3.0
    iterations: int = 500
    min_inliers: int = 12
    min_inlier_ratio: float = 0.0
    refine_steps: int = 3
    confidence: float = 0.999
    chunk: int = 64

    def accepts(self, n_inliers: float, n_matches: int) -> bool:
        """The verification rule: enough inliers, absolutely and as a share of the matches."""
        return n_inliers >= max(self.min_inliers, 2) and n_inliers >= self.min_inlier_ratio * n_matches


@dataclass
class RigidTransform2D:
    """A 2-D rigid transform ``dst ≈ R @ src + t`` and its support.

    Attributes
    ----------
    R : ndarray, shape (2, 2), float64
    t : ndarray, shape (2,), float64
    inliers : ndarray, shape (N,), bool
    verified : bool
        Enough inliers by the :class:`RansacConfig` rules.
    rmse : float
        Root-mean-square residual of the inliers.
    weights : ndarray, shape (N,), float64, or None
        The matches' weights when the estimate was weighted
        (:func:`ransac_rigid_2d` ``weights=``), else None.
    """

    R: np.ndarray
    t: np.ndarray
    inliers: np.ndarray
    verified: bool
    rmse: float = float("nan")
    weights: np.ndarray | None = None

    @property
    def n_inliers(self) -> int:
        return int(self.inliers.sum())

    @property
    def support(self) -> float:
        """What the acceptance rule counts: the inliers, or the sum of their weights when weighted."""
        if self.weights is None:
            return float(self.n_inliers)
        return float(self.weights[self.inliers].sum())

    @property
    def angle(self) -> float:
        """Rotation angle in radians, in (-pi, pi]."""
        return float(np.arctan2(self.R[1, 0], self.R[0, 0]))

    @property
    def translation_norm(self) -> float:
        """The paper's geometric score ``||t||`` (smaller = closer)."""
        return float(np.linalg.norm(self.t))

    @property
    def matrix(self) -> np.ndarray:
        """Homogeneous ``(3, 3)`` matrix."""
        m = np.eye(3)
        m[:2, :2] = self.R
        m[:2, 2] = self.t
        return m

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Transform ``(N, 2)`` points."""
        return np.asarray(points, float) @ self.R.T + self.t

    @classmethod
    def failed(cls, n: int) -> RigidTransform2D:
        return cls(np.eye(2), np.zeros(2), np.zeros(n, bool), False)


def _rot(theta):
    c, s = np.cos(theta), np.sin(theta)
    R = np.empty(np.shape(theta) + (2, 2))
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1] = c, -s, s, c
    return R


def two_point_rigid(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Minimal solver: the rigid transform taking two points onto two points.

    The rotation aligns the direction ``src[1] - src[0]`` with
    ``dst[1] - dst[0]``; the translation maps the midpoint onto the midpoint
    (the least-squares choice for that rotation).

    Parameters
    ----------
    src, dst : ndarray, shape (2, 2) or (H, 2, 2)
        Point pairs (one hypothesis, or H stacked).

    Returns
    -------
    R : ndarray, shape (2, 2) or (H, 2, 2)
    t : ndarray, shape (2,) or (H, 2)
    """
    p = np.asarray(src, float)
    q = np.asarray(dst, float)
    if p.shape[-2:] != (2, 2) or q.shape != p.shape:
        raise ValueError(f"src/dst: expected equal shapes (..., 2, 2), got {p.shape}, {q.shape}")
    dp = p[..., 1, :] - p[..., 0, :]
    dq = q[..., 1, :] - q[..., 0, :]
    theta = np.arctan2(dq[..., 1], dq[..., 0]) - np.arctan2(dp[..., 1], dp[..., 0])
    R = _rot(theta)
    mp = (p[..., 0, :] + p[..., 1, :]) / 2  # the midpoints (what p.mean(-2) computes, without its overhead)
    mq = (q[..., 0, :] + q[..., 1, :]) / 2
    t = mq - np.einsum("...ij,...j->...i", R, mp)
    return R, t


def kabsch_2d(src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares rigid transform (Kabsch / Umeyama without scale) in 2-D.

    Parameters
    ----------
    src, dst : ndarray, shape (N, 2), N >= 2
    weights : ndarray, shape (N,), optional

    Returns
    -------
    R : ndarray (2, 2), det +1
    t : ndarray (2,)
    """
    p = np.asarray(src, float)
    q = np.asarray(dst, float)
    if p.ndim != 2 or p.shape[1] != 2 or q.shape != p.shape:
        raise ValueError(f"src/dst: expected equal shapes (N, 2), got {p.shape}, {q.shape}")
    if len(p) < 2:
        raise ValueError(f"src: need at least 2 points, got {len(p)}")
    return _kabsch(p, q, None if weights is None else np.asarray(weights, float))


_DIAG_KEEP, _DIAG_FLIP = np.diag([1.0, 1.0]), np.diag([1.0, -1.0])
# numpy.linalg.svd's own LAPACK kernel (gesdd, full matrices), called without svd's per-call
# wrapping (type checks, an errstate context): the same routine on the same array, the same bits
# (a private name of numpy: when a numpy version lacks it, numpy.linalg.svd is called)
_SVD_F = getattr(getattr(np.linalg, "_umath_linalg", None), "svd_f", None)


# numpy.einsum without its Python wrapper: with optimize=False (its default) numpy.einsum is this call
try:
    from numpy._core.multiarray import c_einsum as _einsum
except ImportError:  # numpy < 2
    _einsum = np.einsum


def _svd(h: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``numpy.linalg.svd(h)`` of a finite float64 ``(2, 2)`` array."""
    if _SVD_F is not None:
        # every entry finite when their sum is (a finite sum's overflow only takes numpy.linalg.svd's path:
        # the same kernel, the same result), checked on Python floats
        h00, h01, h10, h11 = h.ravel().tolist()
        if math.isfinite(h00 + h01 + h10 + h11):
            u, s, vt = _SVD_F(h)  # the "d->ddd" loop: float64 input casts safely to no other real loop
            s0, s1 = s.tolist()
            if math.isfinite(s0 + s1):
                return u, s, vt
    return np.linalg.svd(h)  # its checks and errors (non-finite input: "SVD did not converge")


def _centred(x: np.ndarray, m: np.ndarray) -> np.ndarray:
    """``x - m`` of ``(k, 2)`` points and a ``(2,)`` mean, column by column (the same differences in the same
    C-ordered ``(k, 2)`` array, without a broadcast's k two-element loops)."""
    out = np.empty(x.shape)
    np.subtract(x[:, 0], m[0], out=out[:, 0])
    np.subtract(x[:, 1], m[1], out=out[:, 1])
    return out


def _kabsch(p: np.ndarray, q: np.ndarray, weights: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """The body of :func:`kabsch_2d` on checked float64 inputs."""
    k = len(p)
    # unweighted: every weight 1 / k (what ones(k) / ones(k).sum() computes: the sum of ones is exact),
    # so the weighting of q - mq is a product with that one number
    if weights is None:
        w = np.empty(k)
        w.fill(1.0 / k)
    else:
        w = weights / weights.sum()
    mp = w @ p
    mq = w @ q
    dq = _centred(q, mq)
    if weights is None:
        dq *= 1.0 / k
    else:
        dq *= w[:, None]
    h = _centred(p, mp).T @ dq
    u, _, vt = _svd(h)
    # the sign of det(V U^T) = det(V) det(U), both +-1 (orthogonal): no reflection
    # (the same double products as on numpy scalars, on Python floats)
    u00, u01, u10, u11 = u.ravel().tolist()
    v00, v01, v10, v11 = vt.ravel().tolist()
    keep = (u00 * u11 - u01 * u10) * (v00 * v11 - v01 * v10) >= 0
    R = vt.T @ (_DIAG_KEEP if keep else _DIAG_FLIP) @ u.T
    t = mq - R @ mp
    return R, t


def ransac_rigid_2d(src: np.ndarray, dst: np.ndarray, config: RansacConfig = RansacConfig(), *,
                    seed: int | np.random.Generator = 0, weights: np.ndarray | None = None) -> RigidTransform2D:
    """Robust 2-D rigid transform between matched points.

    Parameters
    ----------
    src, dst : ndarray, shape (N, 2)
        Matched points: ``dst[n]`` is the match of ``src[n]``.
    config : RansacConfig
    seed : int or numpy.random.Generator
        Same seed, same result.
    weights : ndarray, shape (N,), float, optional
        Per-match weights in [0, 1]. Each match then counts with its weight:
        in the MSAC cost (``w * min(r², threshold²)``), in the adaptive stop,
        in the Kabsch refinement and in the acceptance rule, which compares
        the weighted inlier sum (``RigidTransform2D.support``) with
        ``min_inliers``. Hypotheses are still drawn uniformly. Without
        weights every match counts 1 (the same computation as before).

    Returns
    -------
    RigidTransform2D
        ``verified`` is False when fewer than 2 matches or too few inliers.
    """
    p = np.asarray(src, float)
    q = np.asarray(dst, float)
    if p.ndim != 2 or p.shape[1] != 2 or q.shape != p.shape:
        raise ValueError(f"src/dst: expected equal shapes (N, 2), got {p.shape}, {q.shape}")
    n = len(p)
    wt = None
    if weights is not None:
        wt = np.asarray(weights, float)
        if wt.shape != (n,):
            raise ValueError(f"weights: expected shape ({n},) (one per match), got {wt.shape}")
        if not np.all(np.isfinite(wt)) or (wt < 0).any() or (wt > 1).any():
            raise ValueError("weights: expected finite values in [0, 1]")
    if n < 2:
        out = RigidTransform2D.failed(n)
        return out if wt is None else RigidTransform2D(out.R, out.t, out.inliers, False, weights=wt)
    return _ransac(p, q, config, seed, wt)


#: Per-thread scratch of :func:`_ransac` (two ``(2, chunk, N)`` float64 score buffers), kept between calls
#: up to this many elements: a fresh allocation per call costs page faults whenever malloc has
#: returned the previous one to the system, which under load took as long as the scoring itself.
_WORKSPACE_MAX = 1 << 20
_work = threading.local()


def _workspace(size: int) -> np.ndarray:
    """``size`` float64 scratch values: this thread's kept buffer when it is large enough."""
    if size > _WORKSPACE_MAX:
        return np.empty(size)
    buf = getattr(_work, "buf", None)
    if buf is None or len(buf) < size:
        buf = _work.buf = np.empty(max(size, 1 << 17))
    return buf


def _generator(seed: int | np.random.Generator) -> np.random.Generator:
    """``numpy.random.default_rng(seed)``: for an int seed, this thread's kept generator reset to that seed's state.

    Seeding (``SeedSequence``) costs more than RANSAC's draws; setting a kept
    generator back to the state a fresh ``default_rng(seed)`` starts from
    gives the same stream. A ``Generator`` is used as given (its own stream).
    """
    if isinstance(seed, np.random.Generator) or not isinstance(seed, (int, np.integer)) or isinstance(seed, bool):
        return np.random.default_rng(seed)
    key = int(seed)
    kept = getattr(_work, "rngs", None)
    if kept is None or len(kept) >= _RNGS_MAX:
        kept = _work.rngs = {}
    entry = kept.get(key)
    if entry is None:
        rng = np.random.default_rng(key)
        entry = kept[key] = (rng, rng.bit_generator.state)
    rng, state = entry
    rng.bit_generator.state = state
    return rng


#: Seeds whose generators a thread keeps (:func:`_generator`).
_RNGS_MAX = 64


def _samples(seed: int | np.random.Generator, n: int, iters: int) -> np.ndarray:
    """RANSAC's sample pairs, rows ``a = rng.integers(0, n, iters)``, ``b = (a + rng.integers(1, n, iters)) % n``.

    ``rng`` is ``numpy.random.default_rng(seed)`` (:func:`_generator`), or
    ``seed`` itself when it is a Generator (its stream advances as those
    two calls advance it). For an int seed the same values come from
    :func:`_fresh_draws` when it can give them.
    """
    if not isinstance(seed, np.random.Generator):
        ab = _fresh_draws(seed, n, iters)
        if ab is not None:
            return ab
    rng = _generator(seed)
    # as int32 when n allows: numpy draws a bounded int64 below 2**32 with the same 32-bit Lemire steps
    # as an int32 (the same values, the same stream afterwards), int32 only skips the wider fill
    itype = np.int32 if n < 2**30 else np.int64
    a = rng.integers(0, n, iters, dtype=itype)
    b = rng.integers(1, n, iters, dtype=itype)
    np.add(b, a, out=b)
    np.remainder(b, n, out=b)
    return np.stack((a, b))


def _fresh_draws(seed: int | np.random.Generator, n: int, iters: int) -> np.ndarray | None:
    """:func:`_samples` of an int seed without a Generator call, or None when this cannot tell them.

    ``Generator.integers(low, high, size)`` with ``high - low < 2**32`` is
    numpy's Lemire draw on the bit generator's 32-bit outputs: each value is
    ``low + (u * r) >> 32`` of the next 32-bit output ``u`` (the low, then
    the high half of each 64-bit PCG64 output) and the range
    ``r = high - low``, redrawn only when ``(u * r) mod 2**32`` is below
    ``2**32 mod r``. Here the 64-bit outputs of a fresh ``default_rng(seed)``
    are kept per thread and per seed (:func:`_fresh_raw`) and the draws made
    as array products. When one of them might be redrawn, or this numpy's
    integers do not pass :func:`_fresh_draws_agree` (checked once), or the
    machine is big-endian, it returns None and :func:`_samples` calls the
    Generator. (Python's call of ``integers`` costs about ten times its
    draws here.)
    """
    global _FRESH_OK
    if (not _LITTLE_ENDIAN or isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 2 <= n < 2**30
            or not 0 < iters <= _FRESH_MAX):
        return None
    if _FRESH_OK is None:
        _FRESH_OK = _fresh_draws_agree()
    if not _FRESH_OK:
        return None
    return _lemire_draws(int(seed), n, iters)


def _lemire_draws(seed: int, n: int, iters: int) -> np.ndarray | None:
    """The body of :func:`_fresh_draws` (``2 <= n < 2**30``, ``0 < iters <= _FRESH_MAX``)."""
    both = n > 2  # the offsets' range n - 1: one value, 1, without a draw when n == 2
    u = _fresh_raw(seed, iters if both else (iters + 1) // 2).view(np.uint32)
    m = u[:2 * iters if both else iters].astype(np.uint64)
    m[:iters] *= n
    m[iters:] *= n - 1
    # numpy's redraw rule, value < 2**32 mod range, tested against the larger threshold (a false alarm only
    # takes the Generator's path)
    if m.view(np.uint32)[0::2].min() < max((1 << 32) % n, (1 << 32) % (n - 1) if both else 0):  # the low halves
        return None
    m >>= 32
    v = m.view(np.int64)
    if not both:
        return np.stack((v, 1 - v))  # b = (a + 1) % 2
    v = v.reshape(2, iters)
    b = v[1]
    b += 1
    b += v[0]
    np.remainder(b, n, out=b)  # (a + offset) % n
    return v


def _fresh_raw(seed: int, k: int) -> np.ndarray:
    """The first ``k`` 64-bit outputs of ``default_rng(seed)``'s bit generator (this thread's kept copy)."""
    kept = getattr(_work, "raw", None)
    if kept is None or len(kept) >= _RNGS_MAX:
        kept = _work.raw = {}
    raw = kept.get(seed)
    if raw is None or len(raw) < k:
        raw = kept[seed] = np.random.default_rng(seed).bit_generator.random_raw(max(k, 512))
    return raw[:k]


def _fresh_draws_agree() -> bool:
    """Whether :func:`_fresh_draws` gives ``Generator.integers``' values on this numpy (checked once)."""
    for seed in (0, 1, 7, 2**40 + 3):
        for n in (2, 3, 5, 496, 1000, 65537, 2**29 + 11):
            for iters in (1, 2, 7, 64, 500):
                rng = np.random.default_rng(seed)
                a = rng.integers(0, n, iters)
                b = (a + rng.integers(1, n, iters)) % n
                got = _lemire_draws(seed, n, iters)
                if got is not None and not (np.array_equal(got[0], a) and np.array_equal(got[1], b)):
                    log.debug("numpy's bounded integers differ from the Lemire draws: Generator.integers used")
                    return False
    return True


_FRESH_OK: bool | None = None

#: The 32-bit halves of a 64-bit output in numpy's order (low first) only on a little-endian machine.
_LITTLE_ENDIAN = sys.byteorder == "little"
#: Most samples :func:`_fresh_draws` makes (a kept raw stream per seed of at most this many 64-bit values).
_FRESH_MAX = 1 << 12


@functools.lru_cache(maxsize=64)
def _log1m(confidence: float) -> float:
    """``numpy.log(1 - confidence)`` (kept: the adaptive stop's numerator)."""
    return np.log(1 - confidence)


def _ransac(p: np.ndarray, q: np.ndarray, config: RansacConfig, seed: int | np.random.Generator,
            wt: np.ndarray | None) -> RigidTransform2D:
    """The body of :func:`ransac_rigid_2d` on checked float64 ``(N, 2)`` inputs, N >= 2.

    Every array operation is the one of the straightforward version (the
    same products, sums and reductions in the same order, so the same bits;
    ``tests/test_verify.py`` keeps that version as the reference), with
    fewer and larger numpy calls: the four coordinate rows gathered at once
    (``take``, not fancy indexing), the hypotheses' solver inlined, x and y
    residuals as one ``(2, H, N)`` array written into this thread's kept
    buffers (:func:`_workspace`), an int seed's samples from its kept raw
    stream (:func:`_samples`); after the first chunk, the sample checks and
    the solver of all the chunks the adaptive bound asks for at once, and
    the hypotheses of consecutive chunks scored together, the stop rule
    replayed chunk by chunk on their costs (a cost is its own row's sum).
    """
    n = len(p)
    thr = config.threshold
    thr2 = thr**2
    iters = config.iterations
    # all samples drawn up front (same seed, same draws whatever the early stop)
    ab = _samples(seed, n, iters)  # rows a, b
    # coordinates as contiguous rows px, py, qx, qy: a chunk's residuals are (H, N) rows, one numpy call per operation
    pq = np.empty((4, n))
    pq[:2] = p.T
    pq[2:] = q.T
    px, py, qx, qy = pq
    chunk = config.chunk
    hmax = min(chunk, iters)  # hypotheses scored at once: at most one chunk's worth (this thread's buffers)
    work = _workspace(4 * hmax * n)
    q_rows = pq[2:, None, :]  # (2, 1, N): qx, qy
    best_cost, best_R, best_t = np.inf, None, None
    done = 0
    needed = iters
    log_conf = None
    # The sequential rule: chunk after chunk (of `chunk` samples) until `needed` samples are done, the
    # chunk's lowest-cost hypothesis (the first of equal ones) replacing the best when strictly lower,
    # which updates `needed`. Here the first chunk alone (the adaptive stop mostly ends there), then the
    # chunks the bound asks for in parts: a part's sample checks and solver at once, its hypotheses scored
    # for several consecutive chunks at a time (up to `hmax`), and the rule replayed chunk by chunk on the
    # costs: each hypothesis's cost is its own row's sum, whatever the rows around it, so the same costs,
    # the same winner, the same stop (a batch past a stop only costs its scoring).
    if chunk == 0:
        raise ValueError("RansacConfig.chunk: expected a positive number of samples, got 0")
    lo = 0 if chunk > 0 else iters  # a negative chunk: no sample taken (as range(0, iters, chunk) before)
    while lo < iters and done < needed:
        # this part: the first chunk, then the chunks the current bound `needed` asks for (at least one)
        hi = hmax if lo == 0 else min(iters, max(-(-needed // chunk) * chunk, lo + chunk))
        c = hi - lo
        g = pq.take(ab[:, lo:hi], 1)  # take: the same copies as pq[:, ab[:, lo:hi]], without fancy indexing's set-up
        ga, gb = g[:, 0], g[:, 1]
        # rows dpx, dpy, dqx, dqy (the differences), then p[a] + p[b] and q[a] + q[b] (twice the midpoints)
        dm = np.empty((8, c))
        d = np.subtract(gb, ga, out=dm[:4])
        np.add(ga, gb, out=dm[4:])
        # a rigid motion keeps distances: drop degenerate or inconsistent samples before scoring
        d2 = d * d
        lpq = np.sqrt(d2[0::2] + d2[1::2])  # rows |dp|, |dq|
        lp = lpq[0]
        ok = (lp > thr) & (np.abs(lp - lpq[1]) <= 2 * thr)
        # the chunks of this part and where their hypotheses start among the kept samples (a chunk's samples
        # are consecutive)
        c_lo, c_hi = lo // chunk, -(-hi // chunk)
        if c_hi - c_lo == 1:
            dk = dm.compress(ok, 1)
            H = dk.shape[1]
            starts = [0, H]
        else:
            sel = ok.nonzero()[0]
            dk = dm.take(sel, 1)
            H = len(sel)
            starts = [0, *np.bincount((sel + lo) // chunk - c_lo, minlength=c_hi - c_lo).cumsum().tolist()]
        if H:
            # the two-point solver (two_point_rigid without its checks and stacked copies)
            ang = np.arctan2(dk[1:4:2], dk[0:4:2])  # rows: direction of dp, of dq
            theta = ang[1] - ang[0]
            R = np.empty((H, 2, 2))  # cos, -sin; sin, cos
            np.cos(theta, out=R[:, 0, 0])
            np.sin(theta, out=R[:, 1, 0])
            np.negative(R[:, 1, 0], out=R[:, 0, 1])
            R[:, 1, 1] = R[:, 0, 0]
            m = dk[4:]
            m /= 2  # midpoints (p[a] + p[b]) / 2: rows mpx, mpy, mqx, mqy
            t = m[2:].T - _einsum("...ij,...j->...i", R, m[:2].T)
        k0 = 0  # the first chunk (of this part) not replayed yet
        while k0 < c_hi - c_lo and done < needed:
            # a batch: chunks k0 .. k1 - 1, their hypotheses h0 .. h1 - 1 (at most hmax, at least one chunk)
            k1 = k0 + 1
            while k1 < c_hi - c_lo and starts[k1 + 1] - starts[k0] <= hmax:
                k1 += 1
            h0, h1 = starts[k0], starts[k1]
            Hb = h1 - h0
            if Hb:
                # residuals of every match under every hypothesis, x and y stacked as (2, Hb, N):
                # (R @ p + t - q)², each product and sum in the order of R @ p (no fused multiply-add),
                # so the bits equal the (Hb, N, 2) einsum's. The products r00 px, r10 px (then r01 py, r11 py)
                # as one einsum outer product: each element the one rounded product (einsum adds it to the
                # output's zero, which changes at most the sign of a zero, and the squares below remove it)
                e = work[:2 * Hb * n].reshape(2, Hb, n)
                f = work[2 * Hb * n:4 * Hb * n].reshape(2, Hb, n)
                Rh, th = R[h0:h1], t[h0:h1]
                _einsum("ah,n->ahn", Rh[:, :, 0].T, px, out=e)
                _einsum("ah,n->ahn", Rh[:, :, 1].T, py, out=f)
                e += f
                e += th.T[:, :, None]
                e -= q_rows
                np.square(e, out=e)  # e * e, one operand read
                r2 = np.add(e[0], e[1], out=f[0])
                # MSAC cost: truncated squared residuals (each times its match's weight); the lowest wins
                trunc = np.minimum(r2, thr2, out=f[1])
                if wt is not None:
                    trunc *= wt
                cost = np.add.reduce(trunc, 1)
            for k in range(k0, k1):  # the sequential rule, chunk by chunk
                if done >= needed:
                    break
                done += min(chunk, iters - (c_lo + k) * chunk)
                s, s1 = starts[k] - h0, starts[k + 1] - h0
                if s == s1:
                    continue
                h = s + int(cost[s:s1].argmin())
                if cost[h] < best_cost:
                    best_cost, best_R, best_t = float(cost[h]), R[h0 + h], t[h0 + h]
                    # inlier share (weighted: of the total weight)
                    if wt is None:
                        w = int(np.count_nonzero(r2[h] <= thr2)) / n
                    else:
                        w = float(wt[r2[h] <= thr2].sum() / max(wt.sum(), 1e-12))
                    # adaptive stop: enough samples to draw one all-inlier pair with the given confidence
                    if w >= 1.0:
                        needed = 0
                    elif w > 0:
                        if log_conf is None:
                            log_conf = _log1m(config.confidence)
                        needed = min(iters, math.ceil(log_conf / np.log(1 - w * w)))
            k0 = k1
        lo = hi
    if best_R is None or best_t is None:
        out = RigidTransform2D.failed(n)
        return out if wt is None else RigidTransform2D(out.R, out.t, out.inliers, False, weights=wt)

    def residuals(R: np.ndarray, t: np.ndarray) -> np.ndarray:
        # ((p @ R.T + t) - q)² summed over x, y: the same matrix product, then column by column
        # (a sum over an axis of length 2 is its two terms added: the same bits, without N tiny loops)
        e = p @ R.T
        x = e[:, 0] + t[0]
        x -= qx
        x *= x
        y = e[:, 1] + t[1]
        y -= qy
        y *= y
        x += y
        return x

    inl = residuals(best_R, best_t) <= thr2
    Rb, tb = best_R, best_t
    res2 = None  # the residuals of (Rb, tb) once a refinement computed them
    for _ in range(config.refine_steps):
        idx = inl.nonzero()[0]
        if len(idx) < 2:
            break
        if wt is None:
            Rb, tb = _kabsch(p.take(idx, 0), q.take(idx, 0), None)
        else:
            wi = wt.take(idx)
            if wi.sum() <= 0:
                break
            Rb, tb = _kabsch(p.take(idx, 0), q.take(idx, 0), wi)
        res2 = residuals(Rb, tb)
        new = res2 <= thr2
        if not (new ^ inl).any():  # the same inlier set
            break
        inl = new
    if res2 is None:
        res2 = residuals(Rb, tb)
    k = int(np.count_nonzero(inl))
    rmse = math.sqrt(np.add.reduce(res2.compress(inl)) / k) if k else float("nan")
    support = k if wt is None else float(wt[inl].sum())
    verified = config.accepts(support, n)
    return RigidTransform2D(Rb, tb, inl, bool(verified), rmse, weights=wt)


# --------------------------------------------------------------------------- temporal consistency


@dataclass(frozen=True)
class TemporalConfig:
    """Temporal-consistency settings.

    Attributes
    ----------
    mode_bin : int
        Width (frames) of the window used to take the mode of the offsets:
        the modal offset is the one with the most offsets within ``mode_bin``
        of it (ties: the best-ranked candidate), and the reference
        :math:`\\Delta^*` is the median of those offsets.
    mad_scale : float
        :math:`\\delta_\\Delta = ` ``mad_scale`` × 1.4826 × MAD of the offsets...
    min_tolerance, max_tolerance : float
        ...clipped to this range (frames).
    """

    mode_bin: int = 5
    mad_scale: float = 3.0
    min_tolerance: float = 5.0
    max_tolerance: float = 50.0


@dataclass
class TemporalResult:
    """Outcome of :func:`temporal_consistency` for one query.

    Attributes
    ----------
    consistent : ndarray, shape (K,), bool
        Verified and within the tolerance of the reference offset.
    delta_star : float
        Reference offset (nan if no candidate was verified).
    tolerance : float
        :math:`\\delta_\\Delta` used.
    """

    consistent: np.ndarray
    delta_star: float
    tolerance: float
    offsets: np.ndarray = field(default_factory=lambda: np.zeros(0))


def temporal_consistency(query: int, candidates: np.ndarray, verified: np.ndarray,
                         config: TemporalConfig = TemporalConfig(), *,
                         history: np.ndarray | None = None) -> TemporalResult:
    """Keep verified candidates whose offset agrees with the modal offset.

    Parameters
    ----------
    query : int
        Query frame i.
    candidates : ndarray, shape (K,), int
        Candidate frames j, best-ranked first (``-1`` = padding).
    verified : ndarray, shape (K,), bool
        Geometric verification outcome per candidate.
    config : TemporalConfig
    history : ndarray of float, optional
        Offsets of verified pairs of recent queries, pooled with this query's
        to take the mode and the MAD (``None``: this query's alone, the
        paper's literal reading).

    Returns
    -------
    TemporalResult
    """
    cand = np.asarray(candidates, dtype=np.int64)
    ver = np.asarray(verified, dtype=bool)
    if cand.ndim != 1 or ver.shape != cand.shape:
        raise ValueError(f"candidates/verified: expected equal shapes (K,), got {cand.shape}, {ver.shape}")
    ver = ver & (cand >= 0)
    offsets = (cand - int(query)).astype(float)
    own = offsets[ver]
    pool = own if history is None else np.concatenate([own, np.asarray(history, float).ravel()])
    if len(pool) == 0:
        return TemporalResult(np.zeros(len(cand), bool), float("nan"), float("nan"), own)
    # mode of the offsets: the offset with the most others within mode_bin (ties: best-ranked first)
    support = (np.abs(pool[:, None] - pool[None, :]) <= config.mode_bin).sum(1)
    chosen = int(np.argmax(support))
    delta_star = float(np.median(pool[np.abs(pool - pool[chosen]) <= config.mode_bin]))
    mad = float(np.median(np.abs(pool - np.median(pool))))
    tol = float(np.clip(config.mad_scale * 1.4826 * mad, config.min_tolerance, config.max_tolerance))
    consistent = ver & (np.abs(offsets - delta_star) <= tol)
    return TemporalResult(consistent, delta_star, tol, own)


def rank_candidates(similarity: np.ndarray, verified: np.ndarray, consistent: np.ndarray,
                    translation_norm: np.ndarray) -> np.ndarray:
    """The paper's "time-consistency-first, geometry-dominated" order.

    Consistent candidates first, then verified but inconsistent ones, then
    the rest; within a group by translation norm (ascending), then by
    similarity (descending).

    Parameters
    ----------
    similarity, translation_norm : ndarray, shape (K,), float
    verified, consistent : ndarray, shape (K,), bool

    Returns
    -------
    order : ndarray, shape (K,), int
        Indices into the K candidates, best first (tiers: 2 consistent,
        1 verified only, 0 unverified; :data:`TIER_CONSISTENT` ...).
    """
    sim = np.asarray(similarity, float)
    ver = np.asarray(verified, bool)
    con = np.asarray(consistent, bool) & ver
    tn = np.asarray(translation_norm, float)
    if not (sim.shape == ver.shape == con.shape == tn.shape) or sim.ndim != 1:
        raise ValueError(f"inputs: expected equal (K,) shapes, got {sim.shape}, {ver.shape}, {con.shape}, {tn.shape}")
    tier = np.where(con, TIER_CONSISTENT, np.where(ver, TIER_VERIFIED, TIER_UNVERIFIED))
    geo = np.where(ver, tn, np.inf)
    geo = np.where(np.isnan(geo), np.inf, geo)
    return np.lexsort((-np.nan_to_num(sim, nan=-np.inf), geo, -tier))
