import numpy as np
import pytest
import torch

from dynlcd.netvlad import (
    NetVLADConfig,
    NetVLADLayer,
    TripletConfig,
    kmeans_centroids,
    load_layer,
    save_layer,
    train_triplet,
)


def _unit(rng, n, d):
    x = rng.normal(size=(n, d)).astype(np.float32)
    return x / np.linalg.norm(x, axis=1, keepdims=True)


@pytest.fixture
def layer():
    rng = np.random.default_rng(0)
    return NetVLADLayer(dim=8, n_clusters=4).init_from_descriptors(_unit(rng, 500, 8), seed=0)


def test_shapes_and_unit_norm(layer):
    rng = np.random.default_rng(1)
    x = torch.from_numpy(_unit(rng, 30, 8))
    g = layer(x)
    assert g.shape == (32,)
    assert torch.isclose(g.norm(), torch.tensor(1.0), atol=1e-5)
    batch = torch.from_numpy(np.stack([_unit(rng, 30, 8) for _ in range(3)]))
    gb = layer(batch)
    assert gb.shape == (3, 32)
    assert torch.allclose(gb.norm(dim=1), torch.ones(3), atol=1e-5)
    # each intra-normalised block has unit norm before the global L2, so 1/sqrt(K) after
    blocks = gb.reshape(3, 4, 8).norm(dim=-1)
    assert torch.allclose(blocks, torch.full((3, 4), 0.5), atol=1e-5)


def test_bad_shapes_are_named(layer):
    with pytest.raises(ValueError, match="descriptors"):
        layer(torch.zeros(5, 7))
    with pytest.raises(ValueError, match="weights"):
        layer(torch.zeros(5, 8), torch.ones(4))
    with pytest.raises(ValueError, match="weighting"):
        NetVLADConfig(weighting="both")


def test_hand_computed_case():
    # two clusters on the axes, very sharp assignment: each descriptor goes to its nearest centre
    layer = NetVLADLayer(dim=2, n_clusters=2, alpha=1000.0, normalize_input=False)
    c = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    with torch.no_grad():
        layer.centroids.copy_(c)
        layer.assign_weight.copy_(2 * 1000.0 * c)
        layer.assign_bias.copy_(-1000.0 * (c**2).sum(1))
    x = torch.tensor([[0.8, 0.6], [0.6, 0.8], [1.0, 0.2]])
    # cluster 0 gets rows 0 and 2: (0.8-1, 0.6) + (1-1, 0.2) = (-0.2, 0.8); cluster 1 gets row 1: (0.6, -0.2)
    v0 = np.array([-0.2, 0.8]) / np.hypot(-0.2, 0.8)
    v1 = np.array([0.6, -0.2]) / np.hypot(0.6, -0.2)
    expect = np.concatenate([v0, v1]) / np.sqrt(2)
    np.testing.assert_allclose(layer(x).detach().numpy(), expect, atol=1e-5)


def test_gradcheck_double():
    torch.manual_seed(0)
    for weighting in ("scale", "contribution"):
        layer = NetVLADLayer(dim=4, n_clusters=3, alpha=2.0, weighting=weighting).double()
        x = torch.randn(2, 5, 4, dtype=torch.double, requires_grad=True)
        w = torch.rand(2, 5, dtype=torch.double, requires_grad=True)
        assert torch.autograd.gradcheck(layer, (x, w), eps=1e-6, atol=1e-5)
        # and with respect to the parameters
        layer.zero_grad()
        layer(x.detach(), w.detach()).sum().backward()
        assert layer.centroids.grad is not None and torch.isfinite(layer.centroids.grad).all()


def test_unit_weights_equal_unweighted(layer):
    rng = np.random.default_rng(2)
    x = torch.from_numpy(_unit(rng, 20, 8))
    for weighting in ("scale", "contribution"):
        layer.config = NetVLADConfig(dim=8, n_clusters=4, weighting=weighting)
        assert torch.allclose(layer(x, torch.ones(20)), layer(x), atol=1e-6)


def test_the_two_readings_differ_as_expected(layer):
    rng = np.random.default_rng(3)
    x = torch.from_numpy(_unit(rng, 20, 8))
    w = torch.ones(20)
    w[:5] = 0.0
    layer.config = NetVLADConfig(dim=8, n_clusters=4, weighting="contribution")
    contrib = layer(x, w)
    # contribution: weight 0 removes the descriptor exactly
    assert torch.allclose(contrib, layer(x[5:]), atol=1e-6)
    layer.config = NetVLADConfig(dim=8, n_clusters=4, weighting="scale")
    scale = layer(x, w)
    # scale: a zero descriptor still adds -a_k(0) c_k to every cluster, so it does not vanish
    assert not torch.allclose(scale, layer(x[5:]), atol=1e-3)
    assert not torch.allclose(scale, contrib, atol=1e-3)
    # scale reading by hand: feed w*x with no weights and no input normalisation
    manual = NetVLADLayer(NetVLADConfig(dim=8, n_clusters=4, normalize_input=False))
    manual.load_state_dict(layer.state_dict())
    assert torch.allclose(scale, manual(x * w[:, None]), atol=1e-6)


def test_mask_equals_dropping_rows(layer):
    rng = np.random.default_rng(4)
    a, b = _unit(rng, 10, 8), _unit(rng, 6, 8)
    x = torch.zeros(2, 10, 8)
    x[0] = torch.from_numpy(a)
    x[1, :6] = torch.from_numpy(b)
    m = torch.zeros(2, 10, dtype=torch.bool)
    m[0] = True
    m[1, :6] = True
    g = layer(x, mask=m)
    assert torch.allclose(g[1], layer(torch.from_numpy(b)), atol=1e-6)


def test_kmeans_is_seeded_and_finds_blobs():
    rng = np.random.default_rng(5)
    centres = np.array([[5, 0], [0, 5], [-5, -5]], float)
    x = np.concatenate([c + 0.1 * rng.normal(size=(100, 2)) for c in centres])
    c1 = kmeans_centroids(x, 3, seed=7)
    c2 = kmeans_centroids(x, 3, seed=7)
    assert c1.tobytes() == c2.tobytes()
    d = np.linalg.norm(c1[:, None] - centres[None], axis=-1)
    assert np.all(d.min(0) < 0.05)


def test_save_reload_roundtrip(layer, tmp_path):
    p = save_layer(layer, tmp_path / "vlad.pt")
    back = load_layer(p)
    assert back.config == layer.config
    x = torch.from_numpy(_unit(np.random.default_rng(6), 12, 8))
    assert torch.equal(back(x), layer(x))
    with pytest.raises(FileNotFoundError, match="missing"):
        load_layer(tmp_path / "missing.pt")


def test_triplet_training_reduces_loss():
    # frames of a loop: frame i and i+60 share a place-specific descriptor cloud
    rng = np.random.default_rng(8)
    n_places, dim = 30, 8
    protos = [_unit(rng, 12, dim) for _ in range(n_places)]
    descs, pos = [], []
    for _lap in range(2):
        for p in range(n_places):
            noise = 0.5 * rng.normal(size=protos[p].shape).astype(np.float32)
            descs.append(protos[p] + noise)
            pos.append([10.0 * p, 0.0])
    layer = NetVLADLayer(dim=dim, n_clusters=4).init_from_descriptors(np.concatenate(descs), seed=0)
    cfg = TripletConfig(pos_radius=1.0, neg_radius=20.0, min_gap=10, epochs=8, batch=8, lr=1e-2)
    hist = train_triplet(layer, descs, np.array(pos), config=cfg, seed=0)
    assert len(hist) == 8
    assert hist[-1] < hist[0]


def test_revisit_pairs_match_the_dense_rule():
    """Triplet positives by KD-tree equal the dense all-pairs rule, ties included."""
    from dynlcd.netvlad import _revisit_pairs

    rng = np.random.default_rng(0)
    for _ in range(20):
        f = int(rng.integers(2, 200))
        pos = np.round(rng.uniform(0, 40, (f, 2)) * 2) / 2  # half-metre grid: many equal distances
        radius, gap = 4.0, int(rng.integers(0, 20))
        dist = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
        apart = np.abs(np.arange(f)[:, None] - np.arange(f)[None]) > gap
        cand = np.where((dist <= radius) & apart, dist, np.inf)
        want_a = np.flatnonzero(np.isfinite(cand).any(1))
        a, b = _revisit_pairs(pos, radius, gap)
        np.testing.assert_array_equal(a, want_a)
        np.testing.assert_array_equal(b, cand[want_a].argmin(1))
