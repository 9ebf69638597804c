"""Tests of dynlcd.groundtruth: loop pairs from poses, with their convention."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dynlcd.groundtruth import (
    LoopTruth,
    aligned_truth,
    cross_pairs,
    headings_of,
    loop_pairs,
    positions_of,
)


def naive_pairs(x, radius, min_gap, causal=True, times=None):
    """Reference double loop."""
    out = set()
    n = len(x)
    for i in range(n):
        for j in range(n):
            if i == j:
                continue
            d = (i - j) if times is None else (times[i] - times[j])
            ok = d > min_gap if causal else abs(d) > min_gap
            if ok and np.linalg.norm(x[i] - x[j]) <= radius:
                out.add((i, j))
    return out


def circle(n=200, r=30.0, laps=1.0):
    a = np.linspace(0, 2 * np.pi * laps, n)
    return np.c_[r * np.cos(a), r * np.sin(a)]


def test_hand_worked_line_with_return():
    # 0..9 along x at 1 m steps, then back 9..0: frame 19 is at x=0 like frame 0.
    x = np.r_[np.arange(10.0), np.arange(9.0, -1, -1)]
    xy = np.c_[x, np.zeros_like(x)]
    gt = loop_pairs(xy, radius=0.5, min_gap=5)
    # query i >= 10 sits at x = 19 - i; earlier same-x frame is 19 - i, gap = 2i - 19 > 5 -> i >= 13
    assert gt.has_loop.tolist() == [False] * 13 + [True] * 7
    assert gt.matches(19).tolist() == [0]
    assert gt.matches(13).tolist() == [6]
    assert gt.is_match(19, 0) and not gt.is_match(0, 19)
    assert gt.convention["radius"] == 0.5 and gt.convention["causal"] is True


def test_gap_is_strict():
    xy = np.zeros((60, 2))  # every frame at the same place
    gt = loop_pairs(xy, radius=1.0, min_gap=50)
    assert gt.matches(51).tolist() == [0]  # 51 - 0 = 51 > 50
    assert not gt.has_loop[50]  # 50 - 0 = 50 is not > 50
    assert gt.matches(59).tolist() == list(range(9))


@pytest.mark.parametrize("causal", [True, False])
def test_matches_naive_reference(causal):
    rng = np.random.default_rng(0)
    x = np.cumsum(rng.normal(size=(300, 3)), axis=0) * 0.7
    gt = loop_pairs(x, radius=3.0, min_gap=20, causal=causal)
    assert set(map(tuple, gt.pairs.tolist())) == naive_pairs(x, 3.0, 20, causal)
    assert np.allclose(gt.distance, np.linalg.norm(x[gt.pairs[:, 0]] - x[gt.pairs[:, 1]], axis=1))


def test_symmetric_is_causal_plus_transpose():
    xy = circle(300, laps=2)
    c = loop_pairs(xy, 4.0, 30, causal=True)
    s = loop_pairs(xy, 4.0, 30, causal=False)
    assert set(map(tuple, s.pairs.tolist())) == set(map(tuple, c.pairs.tolist())) | {
        (j, i) for i, j in c.pairs.tolist()}


def test_gap_in_seconds():
    rng = np.random.default_rng(1)
    x = np.cumsum(rng.normal(size=(150, 2)), axis=0)
    t = np.cumsum(rng.uniform(0.05, 0.2, size=150))
    gt = loop_pairs(x, 2.5, 3.0, gap_unit="seconds", times=t)
    assert set(map(tuple, gt.pairs.tolist())) == naive_pairs(x, 2.5, 3.0, times=t)
    assert gt.convention["gap_unit"] == "seconds"
    with pytest.raises(ValueError, match="times"):
        loop_pairs(x, gap_unit="seconds")
    with pytest.raises(ValueError, match="times: expected shape"):
        loop_pairs(x, gap_unit="seconds", times=t[:-1])


def test_2d_vs_3d_axes():
    # same ground position, 10 m apart in height (camera y): match only in 2-D (x, z)
    poses = np.tile(np.eye(4), (100, 1, 1))
    poses[60:, 1, 3] = 10.0
    g3 = loop_pairs(poses, 4.0, 50)
    g2 = loop_pairs(poses, 4.0, 50, axes=(0, 2))
    assert not g3.has_loop[60:].any() and g3.has_loop[51:60].all()
    assert g2.has_loop[51:].all() and g2.convention["dims"] == 2


def test_reverse_tag_from_heading():
    n = 120
    poses = np.tile(np.eye(4), (n, 1, 1))
    x = np.r_[np.arange(60.0), np.arange(59.0, -1, -1)]
    poses[:, 0, 3] = x
    # camera z (forward) along +x on the way out, -x on the way back
    rot_out = np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]], float)
    rot_back = np.array([[0, 0, -1], [0, 1, 0], [1, 0, 0]], float)
    poses[:60, :3, :3] = rot_out
    poses[60:, :3, :3] = rot_back
    gt = loop_pairs(poses, 0.5, 10, reverse_angle=90)
    assert gt.reverse is not None and len(gt.reverse) and gt.reverse.all()
    # positions: heading from motion gives the same tags
    gp = loop_pairs(poses[:, :3, 3], 0.5, 10, reverse_angle=90)
    np.testing.assert_array_equal(gp.pairs, gt.pairs)
    assert gp.reverse[gp.pairs[:, 0] > 62].all()
    st = gt.stats()
    assert st["n_loop_queries"] == gt.n_loop_queries and st["n_reverse_queries"] == st["n_loop_queries"]
    assert "n_reverse_queries" not in loop_pairs(poses, 0.5, 10).stats()
    assert gt.reverse_only.tolist() == gt.has_loop.tolist() and loop_pairs(poses, 0.5, 10).reverse_only is None
    assert loop_pairs(poses, 0.5, 10).reverse is None


def test_headings_unit_or_zero():
    h = headings_of(np.zeros((5, 2)))
    assert np.all(h == 0)
    h = headings_of(circle(50))
    assert np.allclose(np.linalg.norm(h, axis=1), 1)


def test_bad_input_names_argument():
    with pytest.raises(ValueError, match=r"poses: expected shape"):
        loop_pairs(np.zeros((5, 4)))
    with pytest.raises(ValueError, match="NaN"):
        loop_pairs(np.full((5, 3), np.nan))
    with pytest.raises(ValueError, match="radius"):
        loop_pairs(np.zeros((5, 3)), radius=-1)
    with pytest.raises(ValueError, match="gap_unit"):
        loop_pairs(np.zeros((5, 3)), gap_unit="hours")
    with pytest.raises(ValueError, match="axes"):
        positions_of(np.zeros((5, 2)), axes=(0, 2))


def test_empty_and_single():
    for n in (0, 1):
        gt = loop_pairs(np.zeros((n, 3)))
        assert gt.shape == (n, n) and gt.has_loop.shape == (n,) and len(gt.pairs) == 0


def test_is_match_vectorised_and_padding():
    gt = LoopTruth.from_pairs(4, [[3, 0], [3, 1], [2, 0]])
    assert gt.is_match([3, 3, 3, 2], [0, 1, 2, -1]).tolist() == [True, True, False, False]
    assert gt.is_match(3, np.array([[0, 5], [1, 2]])).tolist() == [[True, False], [True, False]]
    with pytest.raises(IndexError):
        gt.matches(4)
    assert gt.to_matrix().sum() == 3


def test_from_matrix_and_save_load_roundtrip(tmp_path):
    m = np.zeros((3, 5), bool)
    m[0, 4] = m[2, 1] = m[2, 3] = True
    gt = LoopTruth.from_matrix(m, {"source": "test"})
    assert gt.has_loop.tolist() == [True, False, True]
    p = tmp_path / "gt.npz"
    gt.save(p)
    back = LoopTruth.load(p)
    np.testing.assert_array_equal(back.to_matrix(), m)
    assert back.convention == {"source": "test"}
    g = loop_pairs(circle(200), reverse_angle=90)
    g.save(p)
    b = LoopTruth.load(p)
    np.testing.assert_array_equal(b.reverse, g.reverse)
    assert b.convention == g.convention


def test_cross_pairs_and_aligned():
    ref = np.c_[np.arange(10.0), np.zeros(10)]
    qry = ref + [0.3, 0.0]
    gt = cross_pairs(qry, ref, radius=0.5)
    assert gt.shape == (10, 10)
    assert [gt.matches(i).tolist() for i in range(3)] == [[0], [1], [2]]
    a = aligned_truth(5, tolerance=1)
    assert a.matches(0).tolist() == [0, 1] and a.matches(4).tolist() == [3, 4] and a.matches(2).tolist() == [1, 2, 3]


@settings(max_examples=30, deadline=None)
@given(st.integers(2, 60), st.floats(0.1, 5.0), st.integers(0, 10), st.booleans(), st.integers(0, 2**31 - 1))
def test_property_matches_naive(n, radius, gap, causal, seed):
    x = np.random.default_rng(seed).uniform(0, 10, size=(n, 2))
    gt = loop_pairs(x, radius, gap, causal)
    assert set(map(tuple, gt.pairs.tolist())) == naive_pairs(x, radius, gap, causal)


def test_kitti_sequence_00_loop_queries(shared_data):
    p = shared_data / "kitti" / "odometry" / "dataset" / "poses" / "00.txt"
    poses = np.loadtxt(p).reshape(-1, 3, 4)
    gt = loop_pairs(poses, 4.0, 50)
    assert gt.shape == (4541, 4541)
    # spot-check 50 queries against a direct distance computation
    x = poses[:, :, 3]
    for i in np.random.default_rng(0).choice(len(x), 50, replace=False):
        d = np.linalg.norm(x[: max(i - 50, 0)] - x[i], axis=1)
        np.testing.assert_array_equal(gt.matches(i), np.flatnonzero(d <= 4.0))
    assert 700 < gt.n_loop_queries < 900
    assert loop_pairs(poses, 5.0, 50).n_loop_queries >= gt.n_loop_queries


def test_kitti_08_pair_is_reverse(shared_data):
    poses = np.loadtxt(shared_data / "kitti" / "odometry" / "dataset" / "poses" / "08.txt").reshape(-1, 3, 4)
    gt = loop_pairs(poses, 4.0, 50, reverse_angle=90)
    assert gt.is_match(1500, 720)
    k = np.flatnonzero((gt.pairs[:, 0] == 1500) & (gt.pairs[:, 1] == 720))[0]
    assert gt.reverse[k]


def test_plot_revisits_colours_reverse_queries():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dynlcd import viz

    x = np.r_[np.arange(60.0), np.arange(59.0, -1, -1)]
    xy = np.c_[x, np.zeros_like(x)]
    gt = loop_pairs(xy, 0.5, 10, reverse_angle=90)
    ax = viz.plot_revisits(xy, gt)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any(lab.startswith("reverse revisit") for lab in labels)
    with pytest.raises(ValueError, match="truth"):
        viz.plot_revisits(xy[:10], gt)
    plt.close("all")
