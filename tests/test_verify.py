import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dynlcd.verify import (
    RansacConfig,
    RigidTransform2D,
    TemporalConfig,
    kabsch_2d,
    rank_candidates,
    ransac_rigid_2d,
    temporal_consistency,
    two_point_rigid,
)


def _rot(a):
    return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])


def _scene(seed, n=200, outlier_frac=0.5, noise=0.5, angle=0.7, t=(30.0, -12.0)):
    rng = np.random.default_rng(seed)
    src = rng.uniform(0, 400, size=(n, 2))
    R = _rot(angle)
    dst = src @ R.T + np.asarray(t) + noise * rng.normal(size=(n, 2))
    bad = rng.random(n) < outlier_frac
    dst[bad] = rng.uniform(0, 400, size=(bad.sum(), 2))
    return src, dst, R, np.asarray(t), ~bad


def _ransac_reference(src, dst, config, *, seed=0, weights=None):
    """The chunked-einsum RANSAC of dynlcd 0.x before issue 30 (kept verbatim, input checks aside): the reference."""
    p = np.asarray(src, float)
    q = np.asarray(dst, float)
    n = len(p)
    wt = None
    if weights is not None:
        wt = np.asarray(weights, float)
    if n < 2:
        out = RigidTransform2D.failed(n)
        return out if wt is None else RigidTransform2D(out.R, out.t, out.inliers, False, weights=wt)
    rng = np.random.default_rng(seed)
    thr2 = config.threshold**2
    # all samples drawn up front (same seed, same draws whatever the early stop)
    a = rng.integers(0, n, config.iterations)
    b = (a + rng.integers(1, n, config.iterations)) % n
    best_cost, best_R, best_t = np.inf, None, None
    done = 0
    needed = config.iterations
    for s0 in range(0, config.iterations, config.chunk):
        if done >= needed:
            break
        sl = slice(s0, s0 + config.chunk)
        done += len(a[sl])
        P = np.stack([p[a[sl]], p[b[sl]]], 1)
        Q = np.stack([q[a[sl]], q[b[sl]]], 1)
        lp = np.linalg.norm(P[:, 1] - P[:, 0], axis=1)
        lq = np.linalg.norm(Q[:, 1] - Q[:, 0], axis=1)
        # a rigid motion keeps distances: drop degenerate or inconsistent samples early
        ok = (lp > config.threshold) & (np.abs(lp - lq) <= 2 * config.threshold)
        if not ok.any():
            continue
        R, t = two_point_rigid(P[ok], Q[ok])
        pred = np.einsum("hij,nj->hni", R, p) + t[:, None, :]
        r2 = ((pred - q[None]) ** 2).sum(-1)
        # MSAC cost: truncated squared residuals (each times its match's weight); the lowest wins
        cost = np.minimum(r2, thr2).sum(1) if wt is None else (np.minimum(r2, thr2) * wt).sum(1)
        h = int(np.argmin(cost))
        if cost[h] < best_cost:
            best_cost, best_R, best_t = float(cost[h]), R[h], t[h]
            # inlier share (weighted: of the total weight)
            if wt is None:
                w = int((r2[h] <= thr2).sum()) / n
            else:
                w = float(wt[r2[h] <= thr2].sum() / max(wt.sum(), 1e-12))
            # adaptive stop: enough samples to draw one all-inlier pair with the given confidence
            if w >= 1.0:
                needed = 0
            elif w > 0:
                needed = min(config.iterations,
                             int(np.ceil(np.log(1 - config.confidence) / np.log(1 - w * w))))
    if best_R is None or best_t is None:
        out = RigidTransform2D.failed(n)
        return out if wt is None else RigidTransform2D(out.R, out.t, out.inliers, False, weights=wt)
    inl = (((p @ best_R.T + best_t) - q) ** 2).sum(1) <= thr2
    Rb, tb = best_R, best_t
    for _ in range(config.refine_steps):
        if inl.sum() < 2 or (wt is not None and wt[inl].sum() <= 0):
            break
        Rb, tb = kabsch_2d(p[inl], q[inl]) if wt is None else kabsch_2d(p[inl], q[inl], wt[inl])
        res2 = (((p @ Rb.T + tb) - q) ** 2).sum(1)
        new = res2 <= thr2
        if np.array_equal(new, inl):
            break
        inl = new
    res2 = (((p @ Rb.T + tb) - q) ** 2).sum(1)
    k = int(inl.sum())
    rmse = float(np.sqrt(res2[inl].mean())) if k else float("nan")
    support = k if wt is None else float(wt[inl].sum())
    verified = config.accepts(support, n)
    return RigidTransform2D(Rb, tb, inl, bool(verified), rmse, weights=wt)


def test_two_point_solver_exact():
    R = _rot(-1.1)
    t = np.array([3.0, 4.0])
    p = np.array([[0.0, 0.0], [5.0, 2.0]])
    q = p @ R.T + t
    Rh, th = two_point_rigid(p, q)
    np.testing.assert_allclose(Rh, R, atol=1e-12)
    np.testing.assert_allclose(th, t, atol=1e-12)
    # stacked hypotheses
    Rs, ts = two_point_rigid(np.stack([p, p]), np.stack([q, q]))
    assert Rs.shape == (2, 2, 2) and ts.shape == (2, 2)


@settings(max_examples=30, deadline=None)
@given(angle=st.floats(-np.pi, np.pi), tx=st.floats(-100, 100), ty=st.floats(-100, 100), seed=st.integers(0, 1000))
def test_kabsch_recovers_exact_transforms(angle, tx, ty, seed):
    p = np.random.default_rng(seed).normal(size=(10, 2)) * 10
    R = _rot(angle)
    q = p @ R.T + [tx, ty]
    Rh, th = kabsch_2d(p, q)
    np.testing.assert_allclose(Rh, R, atol=1e-8)
    np.testing.assert_allclose(th, [tx, ty], atol=1e-6)
    assert np.isclose(np.linalg.det(Rh), 1.0)


def test_kabsch_never_returns_a_reflection():
    p = np.array([[0.0, 0], [1, 0], [0, 1], [1, 1]])
    q = p * [1, -1]  # a mirror image
    R, _ = kabsch_2d(p, q)
    assert np.isclose(np.linalg.det(R), 1.0)


def test_ransac_recovers_pose_with_half_outliers():
    src, dst, R, t, good = _scene(0)
    res = ransac_rigid_2d(src, dst, RansacConfig(threshold=2.0), seed=1)
    assert res.verified
    assert abs(res.angle - 0.7) < np.deg2rad(0.5)
    np.testing.assert_allclose(res.t, t, atol=1.0)
    np.testing.assert_allclose(res.translation_norm, np.linalg.norm(t), atol=1.0)
    # inliers are (almost exactly) the true matches
    assert (res.inliers == good).mean() > 0.97
    assert res.rmse < 1.5


def test_ransac_is_seeded():
    src, dst, *_ = _scene(2)
    a = ransac_rigid_2d(src, dst, seed=5)
    b = ransac_rigid_2d(src, dst, seed=5)
    assert a.R.tobytes() == b.R.tobytes() and np.array_equal(a.inliers, b.inliers)


def test_ransac_rejects_random_matches():
    rng = np.random.default_rng(3)
    src, dst = rng.uniform(0, 400, (150, 2)), rng.uniform(0, 400, (150, 2))
    res = ransac_rigid_2d(src, dst, RansacConfig(threshold=2.0, min_inliers=12), seed=0)
    assert not res.verified
    assert ransac_rigid_2d(src[:1], dst[:1]).verified is False


def test_ransac_agrees_with_opencv():
    cv2 = pytest.importorskip("cv2")
    src, dst, R, t, _ = _scene(4, outlier_frac=0.4, noise=0.3)
    ours = ransac_rigid_2d(src, dst, RansacConfig(threshold=2.0), seed=0)
    M, inl = cv2.estimateAffinePartial2D(src.astype(np.float32), dst.astype(np.float32),
                                         method=cv2.RANSAC, ransacReprojThreshold=2.0, maxIters=2000,
                                         confidence=0.999, refineIters=10)
    assert M is not None
    scale = np.hypot(M[0, 0], M[1, 0])
    angle_cv = np.arctan2(M[1, 0], M[0, 0])
    assert abs(scale - 1.0) < 0.01  # OpenCV fits a similarity; the data are rigid
    assert abs(ours.angle - angle_cv) < np.deg2rad(0.3)
    np.testing.assert_allclose(ours.t, M[:, 2], atol=1.5)
    agree = (ours.inliers == inl.ravel().astype(bool)).mean()
    assert agree > 0.97


def test_ransac_with_unit_weights_is_the_unweighted_computation():
    src, dst, _, _, _ = _scene(3)
    a = ransac_rigid_2d(src, dst, RansacConfig(threshold=2.0), seed=5)
    b = ransac_rigid_2d(src, dst, RansacConfig(threshold=2.0), seed=5, weights=np.ones(len(src)))
    assert np.array_equal(a.inliers, b.inliers) and b.support == a.n_inliers
    np.testing.assert_allclose(b.R, a.R, atol=1e-12)
    np.testing.assert_allclose(b.t, a.t, atol=1e-9)


def test_ransac_weights_decide_the_model_and_the_acceptance():
    # two consistent groups: 60 matches of a wrong motion (weight 0.1, a moving car) and 40 of the true one
    rng = np.random.default_rng(0)
    src = rng.uniform(0, 100, (100, 2))
    R, t = _rot(0.3), np.array([5.0, -2.0])
    dst = src @ R.T + t
    dst[:60] = src[:60] + np.array([20.0, 0.0])
    w = np.r_[np.full(60, 0.1), np.ones(40)]
    cfg = RansacConfig(threshold=1.0, min_inliers=30)
    plain = ransac_rigid_2d(src, dst, cfg, seed=0)
    weighted = ransac_rigid_2d(src, dst, cfg, seed=0, weights=w)
    assert plain.inliers[:60].all() and plain.verified                   # the larger, wrong group wins unweighted
    assert weighted.inliers[60:].all() and not weighted.inliers[:60].any()
    np.testing.assert_allclose(weighted.R, R, atol=1e-9)
    assert weighted.support == pytest.approx(40.0) and weighted.verified
    low = ransac_rigid_2d(src, dst, cfg, seed=0, weights=np.r_[np.full(60, 0.1), np.full(40, 0.5)])
    assert low.support == pytest.approx(20.0) and not low.verified       # 40 inliers weigh 20 < 30
    with pytest.raises(ValueError, match="weights: expected shape"):
        ransac_rigid_2d(src, dst, cfg, weights=np.ones(3))
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        ransac_rigid_2d(src, dst, cfg, weights=np.full(100, 2.0))


def _same(a, b):
    """Bit for bit: R, t, inliers, the verdict, rmse and weights."""
    return (a.R.tobytes() == b.R.tobytes() and a.t.tobytes() == b.t.tobytes() and np.array_equal(a.inliers, b.inliers)
            and a.verified == b.verified and np.array_equal(np.float64(a.rmse), np.float64(b.rmse), equal_nan=True)
            and (a.weights is None) == (b.weights is None))


@pytest.mark.parametrize("outliers", [0.0, 0.2, 0.4, 0.6, 0.8, 0.95])
@pytest.mark.parametrize("n", [2, 3, 40, 496])
def test_ransac_equals_the_einsum_reference_bit_for_bit(outliers, n):
    # the same hypotheses, the same costs, the same early stop: the same bytes (issue 30's vectorised scoring)
    for seed in range(4):
        src, dst, *_ = _scene(seed, n=n, outlier_frac=outliers, noise=0.3)
        rng = np.random.default_rng(seed)
        for cfg in (RansacConfig(threshold=2.0), RansacConfig(threshold=0.8, iterations=500, min_inliers=10),
                    RansacConfig(threshold=1.0, iterations=130, chunk=16, refine_steps=1, confidence=0.99)):
            assert _same(ransac_rigid_2d(src, dst, cfg, seed=seed), _ransac_reference(src, dst, cfg, seed=seed))
            w = rng.random(n)
            w[rng.random(n) < 0.2] = 0.0
            assert _same(ransac_rigid_2d(src, dst, cfg, seed=seed, weights=w),
                         _ransac_reference(src, dst, cfg, seed=seed, weights=w))


def _kabsch_reference(src, dst, weights=None):
    """kabsch_2d as first written (dynlcd 0.x, kept verbatim, input checks aside): the reference of the fast one."""
    p = np.asarray(src, float)
    q = np.asarray(dst, float)
    w = np.ones(len(p)) if weights is None else np.asarray(weights, float)
    w = w / w.sum()
    mp = w @ p
    mq = w @ q
    h = (p - mp).T @ ((q - mq) * w[:, None])
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    R = vt.T @ np.diag([1.0, d]) @ u.T
    t = mq - R @ mp
    return R, t


def test_kabsch_equals_the_reference_bit_for_bit():
    # _ransac_reference refines with the library's kabsch_2d: this pins kabsch_2d itself to its first version
    rng = np.random.default_rng(3)
    for i in range(300):
        k = int(rng.integers(2, 400))
        p = rng.normal(size=(k, 2)) * [1.0, 100.0, 1e-3][i % 3]
        if i % 4 == 0:
            p = np.rint(p)  # integer pixels: zero entries and ties
        q = p @ _rot(rng.uniform(-3, 3)).T + rng.normal(size=(k, 2)) * [0.0, 0.1, 10.0][i % 3]
        if i % 7 == 0:
            q = p * [1.0, -1.0]  # a reflection: the det(+1) correction
        if i % 5 == 0:
            p = np.asfortranarray(p)
        w = None if i % 2 else rng.random(k)
        a, b = kabsch_2d(p, q, w), _kabsch_reference(p, q, w)
        assert a[0].tobytes() == b[0].tobytes() and a[1].tobytes() == b[1].tobytes(), i


def test_ransac_equals_the_reference_without_refinement():
    # refine_steps=0: the model is the winning hypothesis itself, its inliers and rmse from its own residuals
    for seed in range(4):
        for outliers in (0.0, 0.4, 0.9):
            src, dst, *_ = _scene(seed, n=300, outlier_frac=outliers, noise=0.3)
            for cfg in (RansacConfig(threshold=0.5, iterations=37, chunk=7, refine_steps=0),
                        RansacConfig(threshold=2.0, refine_steps=0)):
                assert _same(ransac_rigid_2d(src, dst, cfg, seed=seed), _ransac_reference(src, dst, cfg, seed=seed))
                w = np.random.default_rng(seed).random(300)
                assert _same(ransac_rigid_2d(src, dst, cfg, seed=seed, weights=w),
                             _ransac_reference(src, dst, cfg, seed=seed, weights=w))


def test_ransac_equals_the_reference_on_integer_pixels_and_ties():
    # BEV keypoints are integer pixels: many equal distances and equal costs (argmin's first-minimum rule)
    rng = np.random.default_rng(7)
    src = rng.integers(0, 200, (300, 2)).astype(float)
    dst = np.rint(src @ _rot(np.pi / 2).T + [17, -3])
    dst[:120] = rng.integers(0, 200, (120, 2))
    for seed in range(6):
        for thr in (0.5, 1.0, 3.0):
            cfg = RansacConfig(threshold=thr)
            assert _same(ransac_rigid_2d(src, dst, cfg, seed=seed), _ransac_reference(src, dst, cfg, seed=seed))


def test_ransac_batched_chunks_equal_the_sequential_loop():
    # after the first chunk the hypotheses of several chunks are scored at once and the stop rule replayed
    # chunk by chunk: the reference's one-chunk-at-a-time loop must give the same bytes, whatever the chunk
    # size, an iteration count that is no multiple of it, and the early stop falling inside a batch
    rng = np.random.default_rng(11)
    for seed in range(3):
        for outliers in (0.5, 0.7, 0.85, 0.95, 1.0):
            src, dst, *_ = _scene(seed, n=150, outlier_frac=outliers, noise=0.3)
            if seed == 2:
                src, dst = np.rint(src), np.rint(dst)  # integer pixels: equal costs across chunks
            for chunk, iters in ((1, 40), (3, 100), (7, 131), (16, 500), (64, 500), (500, 500), (600, 500)):
                cfg = RansacConfig(threshold=1.5, iterations=iters, chunk=chunk, confidence=0.99)
                assert _same(ransac_rigid_2d(src, dst, cfg, seed=seed), _ransac_reference(src, dst, cfg, seed=seed))
                w = rng.random(150)
                assert _same(ransac_rigid_2d(src, dst, cfg, seed=seed, weights=w),
                             _ransac_reference(src, dst, cfg, seed=seed, weights=w))


def test_ransac_samples_are_the_generators_draws(monkeypatch):
    # an int seed's samples come from its kept raw stream by numpy's Lemire steps: the Generator's values
    from dynlcd import verify

    for seed in (0, 3, 2**40 + 1):
        for n in (2, 3, 4, 97, 496, 70001):
            for iters in (1, 2, 9, 500):
                rng = np.random.default_rng(seed)
                a = rng.integers(0, n, iters)
                b = (a + rng.integers(1, n, iters)) % n
                got = verify._samples(seed, n, iters)
                assert np.array_equal(got[0], a) and np.array_equal(got[1], b)
    # and the same RANSAC bytes with the Generator's own draws
    src, dst, *_ = _scene(4, n=200, outlier_frac=0.6, noise=0.3)
    fast = [ransac_rigid_2d(src, dst, RansacConfig(threshold=1.0), seed=s) for s in range(3)]
    monkeypatch.setattr(verify, "_FRESH_OK", False)
    assert all(_same(f, ransac_rigid_2d(src, dst, RansacConfig(threshold=1.0), seed=s)) for s, f in enumerate(fast))


def test_temporal_consistency_keeps_the_mode_and_rejects_outliers():
    # query 500; a true revisit near j=100 (offset -400), one stray verified match at j=300
    cand = np.array([101, 99, 300, 103, 250])
    ver = np.array([True, True, True, True, False])
    res = temporal_consistency(500, cand, ver, TemporalConfig(mode_bin=5, mad_scale=3.0, min_tolerance=5.0))
    assert res.delta_star == pytest.approx(-399.0)
    assert res.consistent.tolist() == [True, True, False, True, False]
    # tolerance = clip(3 * 1.4826 * MAD, 5, 50); offsets -399,-401,-200,-397 -> median -398, MAD 2
    assert res.tolerance == pytest.approx(3 * 1.4826 * 2.0)


def test_temporal_consistency_without_verified_candidates():
    res = temporal_consistency(10, np.array([1, 2]), np.array([False, False]))
    assert not res.consistent.any() and np.isnan(res.delta_star)


def test_temporal_history_pools_offsets():
    # this query alone: one verified candidate at offset -50; history says -400 is the loop
    res = temporal_consistency(500, np.array([450, 100]), np.array([True, True]), history=np.array([-400.0, -401, -399]))
    assert res.consistent.tolist() == [False, True]


def test_rank_time_first_then_geometry():
    sim = np.array([0.9, 0.8, 0.7, 0.95])
    ver = np.array([True, True, True, False])
    con = np.array([False, True, True, False])
    tn = np.array([1.0, 20.0, 5.0, 0.0])
    order = rank_candidates(sim, ver, con, tn)
    # consistent (2: t=5, 1: t=20), then verified-inconsistent (0), then unverified (3)
    assert order.tolist() == [2, 1, 0, 3]


def test_ransac_equals_the_reference_with_generator_and_numpy_integer_seeds():
    # a Generator is used as given (its stream advances as before); a numpy integer is the int seed
    src, dst, *_ = _scene(5, n=120, outlier_frac=0.5, noise=0.3)
    cfg = RansacConfig(threshold=1.0)
    g1, g2 = np.random.default_rng(11), np.random.default_rng(11)
    for _ in range(3):  # consecutive calls on one generator: the same draws as the reference's
        assert _same(ransac_rigid_2d(src, dst, cfg, seed=g1), _ransac_reference(src, dst, cfg, seed=g2))
    assert g1.random() == g2.random()
    assert _same(ransac_rigid_2d(src, dst, cfg, seed=np.int64(3)), _ransac_reference(src, dst, cfg, seed=3))
    # a seed reused after other seeds (the per-thread kept generator is reset to the seed's start)
    for s in (3, 4, 3, 0, 3):
        assert _same(ransac_rigid_2d(src, dst, cfg, seed=s), _ransac_reference(src, dst, cfg, seed=s))
    with pytest.raises(ValueError):
        ransac_rigid_2d(src, dst, cfg, seed=-1)  # default_rng's own error


def test_ransac_gives_the_same_bytes_on_concurrent_threads():
    # per-thread scratch buffers and generators: two threads calling at once get the serial results
    from concurrent.futures import ThreadPoolExecutor

    jobs = [(_scene(s, n=n, outlier_frac=0.4, noise=0.3)[:2], s) for s in range(6) for n in (40, 300)]
    cfg = RansacConfig(threshold=1.0)
    serial = [ransac_rigid_2d(src, dst, cfg, seed=s) for (src, dst), s in jobs]
    with ThreadPoolExecutor(2) as pool:
        for _ in range(3):
            par = list(pool.map(lambda j: ransac_rigid_2d(j[0][0], j[0][1], cfg, seed=j[1]), jobs))
            assert all(_same(a, b) for a, b in zip(serial, par, strict=True))


def test_kabsch_refuses_non_finite_input_as_numpy_svd_does():
    p = np.array([[0.0, 0], [1, 0], [0, 1]])
    with pytest.raises(np.linalg.LinAlgError):
        kabsch_2d(p, p * [1, np.nan])
