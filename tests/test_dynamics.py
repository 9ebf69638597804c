"""seed 001 Eq. 1-10 (dynlcd.dynamics): hand-computed values, properties, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from dynlcd.bev import BevConfig
from dynlcd.dynamics import (
    VARIANTS,
    CrossModalProjection,
    DynamicSuppressor,
    Ema,
    PersistenceGrid,
    SuppressorConfig,
    beta_fusion,
    check_rigid,
    cross_path_score,
    l2_normalize,
    rank_ecdf,
    soft_weight,
)

finite = st.floats(-1e3, 1e3, allow_nan=False, width=32)


# ---------------------------------------------------------------- Eq. 1-2

def test_l2_normalize_hand_value():
    out = l2_normalize(np.array([[3.0, 4.0], [0.0, 0.0]]))
    np.testing.assert_allclose(out[0], [3 / (5 + 1e-8), 4 / (5 + 1e-8)], rtol=1e-12)
    np.testing.assert_array_equal(out[1], [0.0, 0.0])


def test_l2_normalize_keeps_float32():
    assert l2_normalize(np.ones((2, 3), np.float32)).dtype == np.float32


def test_cross_path_hand_values():
    fb = np.array([[1.0, 0.0], [1.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 0.0]])
    fi = np.array([[1.0, 0.0], [0.0, 1.0], [-2.0, 0.0], [1.0, 0.0], [1.0, 0.0]])
    s1 = cross_path_score(fb, fi)
    np.testing.assert_allclose(s1, [0.0, 0.5, 1.0, (1 - 2**-0.5) / 2, 0.5], atol=1e-12)


def test_cross_path_matches_sklearn_cosine():
    from sklearn.metrics.pairwise import paired_cosine_distances

    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(50, 16)), rng.normal(size=(50, 16))
    # sklearn's paired cosine distance is 1 - U, so S1 = distance / 2
    np.testing.assert_allclose(cross_path_score(a, b), paired_cosine_distances(a, b) / 2, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(arrays(np.float64, st.tuples(st.integers(1, 6), st.integers(1, 5)), elements=finite),
       st.data())
def test_cross_path_in_unit_interval_no_nan(fb, data):
    fi = data.draw(arrays(np.float64, fb.shape, elements=finite))
    s1 = cross_path_score(fb, fi)
    assert s1.shape == (len(fb),)
    assert np.isfinite(s1).all() and (s1 >= 0).all() and (s1 <= 1).all()


def test_cross_path_bad_input():
    with pytest.raises(ValueError, match="f_img: expected the shape of f_bev"):
        cross_path_score(np.ones((3, 4)), np.ones((2, 4)))
    with pytest.raises(ValueError, match=r"f_bev: expected shape \(N, D\)"):
        cross_path_score(np.ones(4), np.ones(4))
    with pytest.raises(ValueError, match="NaN"):
        cross_path_score(np.full((1, 2), np.nan), np.ones((1, 2)))
    with pytest.raises(ValueError, match="c: expected"):
        l2_normalize(np.ones((1, 2)), c=0)


def test_cross_modal_projection_recovers_a_linear_map():
    rng = np.random.default_rng(1)
    A = np.linalg.qr(rng.normal(size=(8, 8)))[0]
    x = l2_normalize(rng.normal(size=(400, 8)))
    y = x @ A
    proj = CrossModalProjection(ridge=1e-6).fit(x, y)
    raw = cross_path_score(x, y).mean()
    fitted = cross_path_score(proj.transform(x), y).mean()
    assert raw > 0.2 and fitted < 1e-4
    with pytest.raises(RuntimeError, match="fit"):
        CrossModalProjection().transform(x)


# ---------------------------------------------------------------- Eq. 3-5

def test_persistence_hand_values():
    g = PersistenceGrid((3,), forgetting=0.9, init=0.5)
    s = g.update(np.array([True, False, False]), np.array([True, True, False]))
    np.testing.assert_allclose(s, 1 - 0.5 / (0.5 + 1e-8), atol=1e-15)  # prior: p = 1 (see module notes)
    np.testing.assert_allclose(g.H, [1.45, 0.45, 0.5])
    np.testing.assert_allclose(g.M, [1.45, 1.45, 0.5])
    s = g.update(np.zeros(3, bool), np.ones(3, bool))
    np.testing.assert_allclose(s, [0.0, 1 - 0.45 / 1.45, 0.0], atol=1e-7)
    s = g.update(np.zeros(3, bool), np.ones(3, bool))
    np.testing.assert_allclose(s, [1 - 1.305 / 2.305, 1 - 0.405 / 2.305, 1 - 0.45 / 1.45], atol=1e-7)


def test_persistence_sparse_update_equals_dense():
    rng = np.random.default_rng(2)
    a, b = PersistenceGrid((4, 5)), PersistenceGrid((4, 5))
    for _ in range(6):
        exposed = rng.random((4, 5)) < 0.6
        hit = exposed & (rng.random((4, 5)) < 0.5)
        s_dense = a.update(hit, exposed)
        cells = np.flatnonzero(exposed)
        s_sparse = b.update_at(cells, hit.reshape(-1)[cells])
        np.testing.assert_allclose(s_dense.reshape(-1)[cells], s_sparse)
        np.testing.assert_allclose(a.H, b.H)
        np.testing.assert_allclose(a.M, b.M)


def test_persistence_neutral_prior():
    g = PersistenceGrid((2,), init=0.5, init_exposure=1.0)
    np.testing.assert_allclose(g.update(np.zeros(2, bool), np.zeros(2, bool)), 0.5, atol=1e-7)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.booleans(), st.booleans()), min_size=1, max_size=30),
       st.floats(0.05, 1.0))
def test_persistence_s2_in_unit_interval(steps, lam):
    g = PersistenceGrid((1,), forgetting=lam)
    for exposed, hit in steps:
        s = g.update(np.array([hit and exposed]), np.array([exposed]))
        assert 0.0 <= s[0] <= 1.0


def test_persistence_static_vs_passing():
    # a cell hit every frame stays near S2 = 0; a road cell a car passes over reads S2 high
    g = PersistenceGrid((2,))
    s2 = []
    for t in range(30):
        hit = np.array([True, 12 <= t < 15])
        s2.append(g.update(hit, np.ones(2, bool)))
    s2 = np.array(s2)
    assert s2[:, 0].max() < 1e-6
    assert s2[12, 1] > 0.9  # the car arrives on a long-empty cell


def test_persistence_bad_input():
    g = PersistenceGrid((2, 2))
    with pytest.raises(ValueError, match=r"hit: expected shape \(2, 2\)"):
        g.update(np.zeros(4, bool), np.zeros((2, 2), bool))
    with pytest.raises(TypeError, match="bool"):
        g.update(np.zeros((2, 2)), np.zeros((2, 2), bool))
    with pytest.raises(ValueError, match="hit but not exposed"):
        g.update(np.ones((2, 2), bool), np.zeros((2, 2), bool))
    with pytest.raises(ValueError, match="forgetting"):
        PersistenceGrid((2,), forgetting=1.5)


# ---------------------------------------------------------------- Eq. 6-7

def test_rank_ecdf_hand_values_and_scipy():
    from scipy.stats import rankdata

    s = np.array([10.0, 30.0, 20.0, 20.0])
    np.testing.assert_allclose(rank_ecdf(s), [0.25, 1.0, 0.625, 0.625])
    rng = np.random.default_rng(3)
    x = rng.integers(0, 5, size=200).astype(float)
    np.testing.assert_allclose(rank_ecdf(x), rankdata(x, method="average") / len(x))
    np.testing.assert_array_equal(rank_ecdf([3.0]), [1.0])
    assert rank_ecdf(np.zeros(0)).shape == (0,)


@settings(max_examples=60, deadline=None)
@given(arrays(np.int64, st.integers(1, 40), elements=st.integers(-50, 50)))
def test_rank_ecdf_invariant_to_monotone_transforms(k):
    s = k / 10.0  # values a float transform cannot merge (ties stay ties, order stays order)
    r = rank_ecdf(s)
    assert ((r > 0) & (r <= 1)).all()
    for f in (np.exp, lambda v: 3 * v + 7, lambda v: v**3, np.arctan):
        np.testing.assert_allclose(rank_ecdf(f(s)), r)


def test_ema_hand_values_per_key():
    e = Ema(gamma=0.9, init=0.5)
    np.testing.assert_allclose(e.update([1.0], keys=[7]), [0.55])
    np.testing.assert_allclose(e.update([1.0, 0.0], keys=[7, 8]), [0.595, 0.45])
    # two values of one key in a frame are averaged first
    np.testing.assert_allclose(e.update([0.0, 1.0], keys=[7, 7]), [0.5855, 0.5855])
    np.testing.assert_allclose(e.get([7, 8, 9]), [0.5855, 0.45, 0.5])
    assert len(e) == 2


def test_ema_without_keys():
    e = Ema(gamma=0.5, init=0.0)
    np.testing.assert_allclose(e.update([2.0, 4.0]), [1.0, 2.0])
    np.testing.assert_allclose(e.update([2.0, 4.0]), [1.5, 3.0])
    with pytest.raises(ValueError, match="expected shape"):
        e.update([1.0])
    with pytest.raises(ValueError, match="gamma"):
        Ema(gamma=1.2)
    with pytest.raises(ValueError, match=r"keys: expected shape \(2,\), got \(1,\)"):
        Ema().update([1.0, 2.0], keys=[1])


# ---------------------------------------------------------------- Eq. 8-10

def test_beta_fusion_hand_value():
    # alpha = 1 + 0.8*0.5 + 0.6*1 = 2, beta = 1 + 0.2*0.5 + 0.4*1 = 1.5
    np.testing.assert_allclose(beta_fusion(0.8, 0.6, 0.5, 1.0), 2.0 / (3.5 + 1e-8), rtol=1e-12)
    np.testing.assert_allclose(beta_fusion(0.9, 0.9, 0.0, 0.0), 0.5, atol=1e-8)  # no evidence: the prior mean
    np.testing.assert_allclose(soft_weight([0.25]), [0.75])


@settings(max_examples=80, deadline=None)
@given(st.floats(0, 1), st.floats(0, 1), st.floats(0, 50), st.floats(0, 50), st.floats(0, 1), st.floats(0, 1))
def test_beta_fusion_bounded_and_increasing(px, po, rx, ro, dpx, dpo):
    q = beta_fusion(px, po, rx, ro)
    assert 0 <= q <= 1
    px2, po2 = min(1, px + dpx), min(1, po + dpo)
    assert beta_fusion(px2, po, rx, ro) >= q - 1e-12
    assert beta_fusion(px, po2, rx, ro) >= q - 1e-12
    if rx > 1e-3 and px2 > px + 1e-3:
        assert beta_fusion(px2, po, rx, ro) > q


def test_beta_fusion_bad_input():
    with pytest.raises(ValueError, match=r"px: expected values in \[0, 1\]"):
        beta_fusion(1.5, 0.5, 1, 1)
    with pytest.raises(ValueError, match="rx: expected values >= 0"):
        beta_fusion(0.5, 0.5, -1, 1)
    with pytest.raises(ValueError, match="do not broadcast"):
        beta_fusion(np.ones(3) / 2, np.ones(2) / 2, 1, 1)
    with pytest.raises(ValueError, match="alpha0"):
        beta_fusion(0.5, 0.5, 1, 1, alpha0=0)


# ---------------------------------------------------------------- the suppressor

def _scene(n_static=60, seed=0, frames=25, d=16):
    """A car drives along x past static posts; one moving object crosses its view."""
    rng = np.random.default_rng(seed)
    world = np.c_[rng.uniform(-30, 60, n_static), rng.uniform(-20, 20, n_static)]
    proto = l2_normalize(rng.normal(size=(n_static, d)))
    out = []
    for t in range(frames):
        pose = np.eye(4)
        pose[0, 3] = 1.0 * t
        yaw = 0.02 * t
        pose[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
        mover = np.array([[10.0 + 1.0 * t, -15.0 + 1.5 * t]])  # a crossing object, world frame
        pts = np.vstack([world, mover])
        local = (pts - pose[:2, 3]) @ pose[:2, :2]
        f_bev = np.vstack([proto, l2_normalize(rng.normal(size=(1, d)))])
        # static: the image descriptor agrees with the BEV one; moving: it does not
        f_img = np.vstack([proto + 0.3 * rng.normal(size=proto.shape), rng.normal(size=(1, d))])
        moving = np.r_[np.zeros(n_static, bool), True]
        out.append((local, f_bev, f_img, pose, moving))
    return out


def _run(cfg, frames, bev=None):
    bev = bev or BevConfig()
    sup = DynamicSuppressor(cfg, bev=bev)
    res = []
    for local, f_bev, f_img, pose, moving in frames:
        pix = bev.metric_to_pixel(local)
        h, w = bev.shape
        inside = (pix[:, 0] > -0.5) & (pix[:, 0] < w - 0.5) & (pix[:, 1] > -0.5) & (pix[:, 1] < h - 0.5)
        valid = inside & (local[:, 0] > 0)
        out = sup.step(pix[inside], f_bev[inside], f_img[inside], valid[inside], pose)
        res.append((out, moving[inside]))
    return sup, res


@pytest.mark.parametrize("gamma, gap", [(0.0, 0.2), (0.9, 0.03)])
def test_suppressor_separates_the_mover(gamma, gap):
    # the mover enters a fresh world cell each frame, so its per-cell EMA starts
    # from 0.5 every time: with gamma = 0.9 its smoothed scores cannot exceed
    # 0.55, which narrows (but keeps) the gap
    _, res = _run(SuppressorConfig.preset("default", gamma=gamma), _scene())
    late = res[10:]
    q_static = np.concatenate([o.q[~m] for o, m in late])
    q_moving = np.concatenate([o.q[m] for o, m in late])
    s2_moving = np.concatenate([o.s2[m] for o, m in late])
    s2_static = np.concatenate([o.s2[~m] for o, m in late])
    assert len(q_moving) > 5
    assert q_moving.mean() > q_static.mean() + gap
    assert s2_moving.mean() > 0.5 > s2_static.mean()
    for o, _ in res:
        assert ((o.q >= 0) & (o.q <= 1)).all() and np.allclose(o.w, 1 - o.q)


def test_variants_switch_the_cues():
    frames = _scene(frames=8)
    for v in VARIANTS:
        _, res = _run(SuppressorConfig.preset("default", variant=v), frames)
        for o, _ in res:
            if v == "none":
                assert (o.q == 0).all() and (o.w == 1).all()
            if v in ("none", "persistence"):
                assert (o.rx == 0).all()
            if v in ("none", "cross-path"):
                assert (o.ro == 0).all()
    with pytest.raises(ValueError, match="variant"):
        SuppressorConfig(variant="both")
    with pytest.raises(KeyError, match="preset"):
        SuppressorConfig.preset("nope")


def test_information_strengths():
    frames = _scene(frames=4)
    _, res = _run(SuppressorConfig.preset("literal"), frames)
    o0 = res[0][0]
    # R_o: no history before the first frame; R_x: share of valid image samples
    assert (o0.ro == 0).all()
    valid = ~np.isnan(o0.s1)
    np.testing.assert_allclose(o0.rx[valid], valid.mean())
    assert (o0.rx[~valid] == 0).all()
    o3 = res[3][0]
    # cells seen since the first frame have R_o = 1; cells just entering view less
    assert ((o3.ro >= 0) & (o3.ro <= 1)).all() and (o3.ro == 1).mean() > 0.5


def test_suppressor_single_feature_and_zero_vectors():
    sup = DynamicSuppressor()
    for _ in range(3):
        out = sup.step([[100.0, 100.0]], np.zeros((1, 4)), np.zeros((1, 4)), [True], np.eye(4))
        assert np.isfinite(out.q).all() and np.isfinite(out.s2).all()
        assert out.s1[0] == 0.5


def test_suppressor_deterministic_and_reset():
    frames = _scene(frames=5)
    sup, a = _run("default", frames)
    _, b = _run("default", frames)
    for (oa, _), (ob, _) in zip(a, b, strict=True):
        np.testing.assert_array_equal(oa.q, ob.q)
    sup.reset()
    assert sup.frame == 0 and sup.world.grid is None and len(sup.ema_o) == 0


def test_suppressor_hit_and_exposed_maps():
    bev = BevConfig(x_range=(-4, 4), y_range=(-4, 4), resolution=1.0)
    sup = DynamicSuppressor("default", bev=bev)
    hit = np.zeros(bev.shape, bool)
    hit[2, 2] = True
    for _ in range(5):
        out = sup.step([[2.0, 2.0], [5.0, 5.0]], np.ones((2, 3)), np.ones((2, 3)), [True, True], np.eye(4),
                       hit_map=hit)
    # the hit cell stays persistent; the never-hit one (but exposed) does not
    assert out.s2[0] < 0.01 and out.s2[1] > 0.5
    with pytest.raises(ValueError, match="hit_map: expected shape"):
        sup.step([[2.0, 2.0]], np.ones((1, 3)), np.ones((1, 3)), [True], np.eye(4), hit_map=np.zeros((3, 3)))
    with pytest.raises(ValueError, match="exposed_map"):
        sup.step([[2.0, 2.0]], np.ones((1, 3)), np.ones((1, 3)), [True], np.eye(4),
                 exposed_map=np.zeros(bev.shape))


def test_suppressor_bad_input():
    sup = DynamicSuppressor()
    xy, f, v = np.zeros((3, 2)), np.ones((3, 4)), np.ones(3, bool)
    with pytest.raises(ValueError, match="f_bev: expected 3 rows"):
        sup.step(xy, f[:2], f, v, np.eye(4))
    with pytest.raises(ValueError, match=r"f_img: expected shape \(3, D\)"):
        sup.step(xy, f, f[:1], v, np.eye(4))
    with pytest.raises(ValueError, match=r"valid: expected shape \(3,\), got \(2,\)"):
        sup.step(xy, f, f, v[:2], np.eye(4))
    with pytest.raises(TypeError, match="valid: expected a bool"):
        sup.step(xy, f, f, np.ones(3), np.eye(4))
    with pytest.raises(ValueError, match="empty frame"):
        sup.step(np.zeros((0, 2)), np.zeros((0, 4)), np.zeros((0, 4)), np.zeros(0, bool), np.eye(4))
    with pytest.raises(ValueError, match="not a rigid transform"):
        sup.step(xy, f, f, v, np.diag([2.0, 1.0, 1.0, 1.0]))
    reflect = np.diag([1.0, 1.0, -1.0, 1.0])
    with pytest.raises(ValueError, match="det R"):
        check_rigid(reflect)
    bad_row = np.eye(4)
    bad_row[3, 0] = 1
    with pytest.raises(ValueError, match="last row"):
        check_rigid(bad_row)
    with pytest.raises(ValueError, match=r"pose: expected shape \(4, 4\)"):
        sup.step(xy, f, f, v, np.eye(3))
    with pytest.raises(TypeError, match="config"):
        DynamicSuppressor(config=3)


def test_ema_key_ego_smooths_per_bev_pixel():
    # two frames, the same BEV pixel, different world cells (the car moved 5 m)
    for key, expected in (("world", 0.55), ("ego", 0.595)):
        sup = DynamicSuppressor(SuppressorConfig.preset("default", ema_key=key))
        for t in range(2):
            pose = np.eye(4)
            pose[0, 3] = 5.0 * t
            out = sup.step([[10.0, 10.0], [50.0, 50.0]], np.eye(2), np.array([[1.0, 0.0], [-1.0, 0.0]]),
                           [True, True], pose)
        # feature 1 disagrees (S1 = 1, rank 1): smoothed once per cell or twice per pixel
        np.testing.assert_allclose(out.px[1], expected)
    with pytest.raises(ValueError, match="ema_key"):
        SuppressorConfig(ema_key="track")


def test_persistence_at_reads_the_world_grid():
    sup = DynamicSuppressor(SuppressorConfig.preset("default"))
    out = None
    for _ in range(3):
        out = sup.step([[10.0, 10.0]], np.ones((1, 2)), np.ones((1, 2)), [True], np.eye(4))
    s2 = sup.persistence_at(np.vstack([out.cells, [[10**6, 10**6]]]))
    # a cell hit in every frame: H = M; far away: the prior (H0 = M0: p = 1, S2 = 0)
    np.testing.assert_allclose(s2, [0.0, 0.0], atol=1e-7)
    sup2 = DynamicSuppressor(SuppressorConfig.preset("neutral-prior"))
    np.testing.assert_allclose(sup2.persistence_at([[0, 0]]), [0.5], atol=1e-7)


def test_suppressor_smoothing_equals_the_keyed_ema():
    # the suppressor keeps Eq. 7 on dense world-cell arrays; it must match Ema keyed by cell
    frames = _scene(frames=10)
    _, res = _run(SuppressorConfig.preset("default"), frames)
    ex, eo = Ema(0.9, 0.5), Ema(0.9, 0.5)
    for out, _ in res:
        key = out.cells[:, 0] * 100003 + out.cells[:, 1]
        valid = np.isfinite(out.s1)
        np.testing.assert_allclose(out.px[valid], ex.update(rank_ecdf(out.s1[valid]), key[valid]), atol=1e-12)
        np.testing.assert_allclose(out.po, eo.update(rank_ecdf(out.s2), key), atol=1e-12)


def test_world_grid_matches_the_dense_equation():
    # identity pose and world cells of the BEV resolution: world cells are BEV cells shifted,
    # so the suppressor's S2 must equal PersistenceGrid.update on the BEV arrays
    bev = BevConfig(x_range=(-4, 4), y_range=(-4, 4), resolution=1.0)
    sup = DynamicSuppressor(SuppressorConfig.preset("default", cell_size=1.0), bev=bev)
    ref = PersistenceGrid(bev.shape)
    rng = np.random.default_rng(5)
    rows, cols = np.mgrid[0:8, 0:8]
    pix = np.c_[cols.ravel(), rows.ravel()].astype(float)
    for _ in range(6):
        exposed = rng.random(bev.shape) < 0.7
        hit = exposed & (rng.random(bev.shape) < 0.4)
        want = ref.update(hit, exposed).reshape(-1)
        seen = exposed.reshape(-1)  # features only where the sensor sees (their cells count as exposed)
        n = int(seen.sum())
        out = sup.step(pix[seen], np.ones((n, 2)), np.ones((n, 2)), np.ones(n, bool), np.eye(4),
                       hit_map=hit, exposed_map=exposed)
        np.testing.assert_allclose(out.s2, want[seen], atol=1e-12)


@settings(max_examples=25, deadline=None)
@given(st.integers(1, 30), st.integers(0, 10_000), st.sampled_from(VARIANTS), st.booleans())
def test_suppressor_outputs_bounded_for_any_frame(n, seed, variant, zeros):
    rng = np.random.default_rng(seed)
    sup = DynamicSuppressor(SuppressorConfig.preset("default", variant=variant))
    for _ in range(3):
        pose = np.eye(4)
        pose[:2, 3] = rng.uniform(-5, 5, 2)
        f = np.zeros((n, 4)) if zeros else rng.normal(size=(n, 4))
        out = sup.step(rng.uniform(0, 199, (n, 2)), f, rng.normal(size=(n, 4)), rng.random(n) < 0.5, pose)
        for name in ("q", "w", "s2", "px", "po"):
            v = getattr(out, name)
            assert v.shape == (n,) and np.isfinite(v).all() and (v >= 0).all() and (v <= 1).all(), name


def test_s2_from_counts_by_hand():
    from dynlcd.dynamics import s2_from_counts

    np.testing.assert_allclose(s2_from_counts([1.0, 0.0, 5.0], [3.0, 2.0, 4.0], 0.0), [2 / 3, 1.0, 0.0])
    assert s2_from_counts(0.5, 0.5, 1e-8) == pytest.approx(1e-8 / 0.50000001, rel=1e-9)  # = 2e-8


def test_the_package_re_exports_its_layers():
    import dynlcd.dynamics as D
    from dynlcd.dynamics import equations, evaluation, suppressor

    assert set(D.__all__) <= set(dir(D))
    assert D.beta_fusion is equations.beta_fusion and D.DynamicSuppressor is suppressor.DynamicSuppressor
    assert D.run_sequence is evaluation.run_sequence
    for m in (equations, suppressor, evaluation):
        assert set(m.__all__) <= set(D.__all__), m.__name__
