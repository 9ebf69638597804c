"""NetVLAD aggregation of (soft-weighted) local descriptors into one global descriptor.

NetVLAD (Arandjelović et al., CVPR 2016) soft-assigns each local descriptor
:math:`x_n` to :math:`K` cluster centres :math:`c_k` with
:math:`a_k(x) = \\mathrm{softmax}_k(w_k^\\top x + b_k)` and sums the residuals

.. math:: V_k = \\sum_n a_k(x_n)\\,(x_n - c_k),

then L2-normalises each :math:`V_k` (intra-normalisation) and the whole
:math:`K D` vector. At initialisation :math:`w_k = 2\\alpha c_k`,
:math:`b_k = -\\alpha \\lVert c_k\\rVert^2`, so :math:`a_k` is a softmax of
:math:`-\\alpha \\lVert x - c_k\\rVert^2`; the centres come from k-means on
sampled local descriptors.

Seed 001 (Sec. 2.2, end) multiplies every local descriptor by a soft weight
:math:`w = 1 - q` before aggregation. Two readings are implemented
(``weighting=``):

``"scale"``
    the paper's literal :math:`\\tilde f = w f`: the scaled descriptor enters
    the soft assignment *and* the residual,
    :math:`V_k = \\sum_n a_k(w_n x_n)(w_n x_n - c_k)`;
``"contribution"``
    the weight multiplies the descriptor's term in the sum,
    :math:`V_k = \\sum_n w_n\\, a_k(x_n)(x_n - c_k)`: a weight of 0 removes the
    descriptor exactly, a weight of 1 leaves it unchanged.

With all weights equal to 1 both readings equal plain NetVLAD.

torch is imported by this module; do not import it from ``dynlcd/__init__``.
"""

from __future__ import annotations

import copy
import logging
import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import torch
from torch import nn

from dynlcd.clustering import kmeans_centroids

__all__ = [
    "NetVLADConfig",
    "NetVLADLayer",
    "kmeans_centroids",
    "TripletConfig",
    "train_triplet",
    "save_layer",
    "load_layer",
    "check_layer_for",
    "WEIGHTINGS",
]

log = logging.getLogger(__name__)

WEIGHTINGS = ("scale", "contribution")


@dataclass(frozen=True)
class NetVLADConfig:
    """Shape and behaviour of a :class:`NetVLADLayer`.

    Attributes
    ----------
    dim : int
        Local descriptor size D.
    n_clusters : int
        Number of clusters K (output size K * D).
    alpha : float
        Softmax sharpness; ``<= 0`` means "set from the data" in
        :meth:`NetVLADLayer.init_from_descriptors` (NetVLAD's rule: the soft
        assignment to the nearest centre is about 100 times the second).
    weighting : str
        ``"scale"`` or ``"contribution"`` (module docstring).
    normalize_input : bool
        L2-normalise each local descriptor before weighting.
    """

    dim: int = 64
    n_clusters: int = 16
    alpha: float = 0.0
    weighting: str = "scale"
    normalize_input: bool = True

    def __post_init__(self):
        if self.weighting not in WEIGHTINGS:
            raise ValueError(f"weighting: expected one of {WEIGHTINGS}, got {self.weighting!r}")
        if self.dim < 1 or self.n_clusters < 1:
            raise ValueError(f"dim and n_clusters must be >= 1, got {self.dim}, {self.n_clusters}")


class NetVLADLayer(nn.Module):
    """NetVLAD pooling with optional per-descriptor soft weights.

    Parameters
    ----------
    config : NetVLADConfig, optional
        Shape and weighting reading; keyword overrides (``dim=``, ``n_clusters=``,
        ``weighting=`` ...) build one.

    Notes
    -----
    Input to :meth:`forward` is either one frame ``(N, D)`` or a padded batch
    ``(B, N, D)`` with a ``mask`` ``(B, N)`` of valid rows. A frame with no
    (valid) descriptor gives the zero vector.
    """

    def __init__(self, config: NetVLADConfig | None = None, **overrides):
        super().__init__()
        if config is None:
            config = NetVLADConfig(**overrides)
        elif overrides:
            config = NetVLADConfig(**{**asdict(config), **overrides})
        self.config = config
        k, d = config.n_clusters, config.dim
        alpha = config.alpha if config.alpha > 0 else 1.0
        g = torch.Generator().manual_seed(0)
        centroids = torch.randn(k, d, generator=g)
        centroids = centroids / centroids.norm(dim=1, keepdim=True)
        self.centroids = nn.Parameter(centroids)
        self.assign_weight = nn.Parameter(2.0 * alpha * centroids.clone())
        self.assign_bias = nn.Parameter(-alpha * (centroids**2).sum(1))
        self.alpha: torch.Tensor
        self.register_buffer("alpha", torch.tensor(float(alpha)))

    @property
    def output_dim(self) -> int:
        """K * D."""
        return self.config.n_clusters * self.config.dim

    def with_weighting(self, weighting: str) -> NetVLADLayer:
        """This layer read with another soft-weight reading, without changing this one.

        Returns ``self`` when the reading is already ``weighting``; otherwise a
        shallow copy that shares the parameters (training one trains both)
        and differs only in ``config.weighting``.
        """
        if weighting == self.config.weighting:
            return self
        view = copy.copy(self)
        view.config = NetVLADConfig(**{**asdict(self.config), "weighting": weighting})
        return view

    def init_from_descriptors(self, descriptors: np.ndarray, *, seed: int | np.random.Generator = 0,
                              max_samples: int = 20000) -> NetVLADLayer:
        """Set the centres by k-means and the assignment from them (NetVLAD's initialisation).

        Parameters
        ----------
        descriptors : ndarray, shape (M, D)
            Sampled local descriptors (normalised here if ``normalize_input``).
        seed : int or numpy.random.Generator
        max_samples : int

        Returns
        -------
        self
        """
        x = np.asarray(descriptors, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != self.config.dim:
            raise ValueError(f"descriptors: expected shape (M, {self.config.dim}), got {x.shape}")
        if self.config.normalize_input:
            x = x / (np.linalg.norm(x, axis=1, keepdims=True) + 1e-12)
        c = kmeans_centroids(x, self.config.n_clusters, seed=seed, max_samples=max_samples).astype(np.float64)
        if self.config.alpha > 0:
            alpha = self.config.alpha
        else:
            # NetVLAD's rule: exp(-alpha (d2 - d1)) = 0.01 on average
            rng = np.random.default_rng(seed)
            s = x if len(x) <= 5000 else x[rng.choice(len(x), 5000, replace=False)]
            dist = np.sort(((s[:, None, :] - c[None]) ** 2).sum(-1), axis=1)
            gap = float(np.mean(dist[:, 1] - dist[:, 0])) if c.shape[0] > 1 else 1.0
            alpha = -math.log(0.01) / max(gap, 1e-6)
        dtype = self.centroids.dtype
        with torch.no_grad():
            ct = torch.as_tensor(c, dtype=dtype)
            self.centroids.copy_(ct)
            self.assign_weight.copy_(2.0 * alpha * ct)
            self.assign_bias.copy_(-alpha * (ct**2).sum(1))
            self.alpha.fill_(alpha)
        log.debug("NetVLAD initialised: K=%d D=%d alpha=%.3g", c.shape[0], c.shape[1], alpha)
        return self

    def forward(self, descriptors: torch.Tensor, weights: torch.Tensor | None = None,
                mask: torch.Tensor | None = None) -> torch.Tensor:
        """Aggregate local descriptors.

        Parameters
        ----------
        descriptors : Tensor, shape (N, D) or (B, N, D)
        weights : Tensor, shape (N,) or (B, N), optional
            Soft weights in [0, 1] (seed 001: ``w = 1 - q``); ``None`` = all ones.
        mask : Tensor, shape (N,) or (B, N), bool, optional
            Valid rows of a padded batch.

        Returns
        -------
        Tensor, shape (K*D,) or (B, K*D)
            Intra-normalised, then L2-normalised VLAD vector.
        """
        single = descriptors.dim() == 2
        x = descriptors[None] if single else descriptors
        if x.dim() != 3 or x.shape[-1] != self.config.dim:
            raise ValueError(f"descriptors: expected shape (N, {self.config.dim}) or (B, N, {self.config.dim}), "
                             f"got {tuple(descriptors.shape)}")
        b, n, _ = x.shape
        x = x.to(self.centroids.dtype)
        w = torch.ones(b, n, dtype=x.dtype, device=x.device)
        if weights is not None:
            wt = weights[None] if single else weights
            if wt.shape != (b, n):
                raise ValueError(f"weights: expected shape {(n,) if single else (b, n)}, got {tuple(weights.shape)}")
            w = wt.to(x.dtype)
        if mask is not None:
            mt = mask[None] if single else mask
            if mt.shape != (b, n):
                raise ValueError(f"mask: expected shape {(n,) if single else (b, n)}, got {tuple(mask.shape)}")
            valid = mt.to(x.dtype)
        else:
            valid = torch.ones(b, n, dtype=x.dtype, device=x.device)
        if self.config.normalize_input:
            x = x / (x.norm(dim=-1, keepdim=True) + 1e-12)
        if self.config.weighting == "scale":
            x = x * w[..., None]
            coef = valid
        else:
            coef = valid * w
        # soft assignment (B, N, K)
        logits = x @ self.assign_weight.T + self.assign_bias
        a = torch.softmax(logits, dim=-1) * coef[..., None]
        # V_k = sum_n a_nk x_n - (sum_n a_nk) c_k  -> (B, K, D)
        vlad = a.transpose(1, 2) @ x - a.sum(1)[..., None] * self.centroids[None]
        vlad = vlad / (vlad.norm(dim=-1, keepdim=True) + 1e-12)
        vlad = vlad.reshape(b, -1)
        vlad = vlad / (vlad.norm(dim=-1, keepdim=True) + 1e-12)
        return vlad[0] if single else vlad

    @torch.no_grad()
    def describe(self, descriptors: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
        """numpy convenience: one frame's global descriptor.

        Parameters
        ----------
        descriptors : ndarray, shape (N, D), float
        weights : ndarray, shape (N,), optional

        Returns
        -------
        ndarray, shape (K*D,), float32
        """
        d = np.asarray(descriptors, dtype=np.float32)
        if d.ndim != 2 or d.shape[1] != self.config.dim:
            raise ValueError(f"descriptors: expected shape (N, {self.config.dim}), got {d.shape}")
        wt = None
        if weights is not None:
            weights = np.asarray(weights, dtype=np.float32)
            if weights.shape != (len(d),):
                raise ValueError(f"weights: expected shape ({len(d)},), got {weights.shape}")
            wt = torch.from_numpy(weights)
        out = self.forward(torch.from_numpy(d), wt)
        return out.float().cpu().numpy()


# --------------------------------------------------------------------------- training


@dataclass(frozen=True)
class TripletConfig:
    """Triplet-loss fine-tuning on frames with ground-truth positions.

    Attributes
    ----------
    pos_radius : float
        A positive is within this distance (m) of the anchor.
    neg_radius : float
        A negative is farther than this (m).
    min_gap : int
        Positives must be more than this many frames apart (a revisit, not
        the next frame).
    margin : float
        Triplet margin on squared L2 distance of unit descriptors.
    epochs, batch, lr : int, int, float
        Adam schedule.
    n_negatives : int
        Negatives drawn per anchor (the hardest one is used).
    """

    pos_radius: float = 4.0
    neg_radius: float = 20.0
    min_gap: int = 50
    margin: float = 0.1
    epochs: int = 5
    batch: int = 16
    lr: float = 1e-3
    n_negatives: int = 10


def _pad(frames, dim):
    n = max(1, max((len(f[0]) for f in frames), default=1))
    b = len(frames)
    x = torch.zeros(b, n, dim)
    w = torch.zeros(b, n)
    m = torch.zeros(b, n, dtype=torch.bool)
    for i, (d, wt) in enumerate(frames):
        k = len(d)
        if k:
            x[i, :k] = torch.from_numpy(np.asarray(d, dtype=np.float32))
            w[i, :k] = torch.from_numpy(np.ones(k, np.float32) if wt is None else np.asarray(wt, np.float32))
            m[i, :k] = True
    return x, w, m


def _revisit_pairs(pos: np.ndarray, radius: float, min_gap: int) -> tuple[np.ndarray, np.ndarray]:
    """Frames with a revisit (within ``radius``, more than ``min_gap`` frames apart) and their nearest one.

    Ties in distance go to the lower frame index. A KD-tree keeps memory
    linear in the number of frames.
    """
    from scipy.spatial import cKDTree

    ij = cKDTree(pos).query_pairs(float(radius), output_type="ndarray").astype(np.int64).reshape(-1, 2)
    ij = ij[np.abs(ij[:, 0] - ij[:, 1]) > min_gap]
    a = np.r_[ij[:, 0], ij[:, 1]]
    b = np.r_[ij[:, 1], ij[:, 0]]
    d = np.linalg.norm(pos[a] - pos[b], axis=1)
    order = np.lexsort((b, d, a))  # by anchor, then distance, then candidate index
    a, b = a[order], b[order]
    first = np.r_[True, a[1:] != a[:-1]] if len(a) else np.zeros(0, bool)
    return a[first], b[first]


def train_triplet(layer: NetVLADLayer, descriptors: list[np.ndarray], positions: np.ndarray, *,
                  weights: list[np.ndarray] | None = None, config: TripletConfig = TripletConfig(),
                  seed: int = 0, progress: bool = False) -> list[float]:
    """Fine-tune a NetVLAD layer with a triplet loss on frames with known positions.

    Anchors are the frames that have a revisit (a frame within ``pos_radius``
    and more than ``min_gap`` frames apart); for each, the closest such
    positive and the hardest of ``n_negatives`` random far frames form the
    triplet. Training sequences must be disjoint from test sequences.

    Parameters
    ----------
    layer : NetVLADLayer
        Initialised (e.g. :meth:`NetVLADLayer.init_from_descriptors`).
    descriptors : list of ndarray (N_i, D)
        Local descriptors per frame.
    positions : ndarray, shape (F, 2) or (F, 3)
        Ground-truth positions (m) of the F frames.
    weights : list of ndarray (N_i,), optional
        Soft weights per frame (applied with the layer's reading).
    config : TripletConfig
    seed : int
        Controls the negative draws and the batch order.
    progress : bool
        Show a tqdm bar over the epochs.

    Returns
    -------
    list of float
        Mean loss per epoch.
    """
    pos = np.asarray(positions, dtype=np.float64)
    f = len(descriptors)
    if pos.ndim != 2 or len(pos) != f:
        raise ValueError(f"positions: expected shape ({f}, 2|3), got {pos.shape}")
    if weights is not None and len(weights) != f:
        raise ValueError(f"weights: expected {f} arrays, got {len(weights)}")
    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    anchors, positives = _revisit_pairs(pos, config.pos_radius, config.min_gap)
    if len(anchors) == 0:
        raise ValueError("no anchor has a revisit within pos_radius; cannot train")
    frames = [(descriptors[i], None if weights is None else weights[i]) for i in range(f)]
    opt = torch.optim.Adam(layer.parameters(), lr=config.lr)
    history = []
    layer.train()
    epochs = range(config.epochs)
    if progress:
        from tqdm.auto import tqdm

        epochs = tqdm(epochs, desc="triplet epochs", unit="epoch", leave=False)
    for epoch in epochs:
        order = rng.permutation(len(anchors))
        losses = []
        for s in range(0, len(order), config.batch):
            sel = order[s:s + config.batch]
            a_idx, p_idx = anchors[sel], positives[sel]
            n_idx: list[np.ndarray] = []
            for a in a_idx:
                far = np.flatnonzero(np.linalg.norm(pos - pos[a], axis=1) > config.neg_radius)
                n_idx.append(rng.choice(far, min(config.n_negatives, len(far)), replace=False) if len(far) else far)
            if any(len(n) == 0 for n in n_idx):
                continue
            flat_neg = np.concatenate(n_idx)
            idx = np.concatenate([a_idx, p_idx, flat_neg])
            x, w, m = _pad([frames[i] for i in idx], layer.config.dim)
            g = layer(x, w, m)
            na = len(a_idx)
            ga, gp, gn = g[:na], g[na:2 * na], g[2 * na:]
            d_ap = ((ga - gp) ** 2).sum(1)
            counts = [len(n) for n in n_idx]
            gn_split = torch.split(gn, counts)
            d_an = torch.stack([((ga[i:i + 1] - gn_split[i]) ** 2).sum(1).min() for i in range(na)])
            loss = torch.relu(d_ap - d_an + config.margin).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
        history.append(float(np.mean(losses)) if losses else float("nan"))
        log.info("triplet epoch %d/%d: loss %.4f", epoch + 1, config.epochs, history[-1])
    layer.eval()
    return history


# --------------------------------------------------------------------------- persistence


def save_layer(layer: NetVLADLayer, path: str | Path) -> Path:
    """Save config and weights (a plain dict; reload with ``weights_only=True``).

    Written atomically (``dynlcd._io.atomic_write``), so a crash never
    leaves half a file and a planted symlink is never followed.
    """
    from dynlcd._io import atomic_write

    path = Path(path)
    payload = {"config": asdict(layer.config), "state_dict": {k: v.detach().cpu() for k, v in layer.state_dict().items()}}
    atomic_write(path, writer=lambda fh: torch.save(payload, fh))
    return path


#: Bytes per stored weight; a layer of K clusters and D dims stores 2 K D + K + 1 floats.
_FLOAT_BYTES = 4


def _check_layer_payload(payload, path: Path) -> NetVLADConfig:
    """Validate a loaded NetVLAD payload (keys, sane dims vs the file size, shapes, finite weights)."""
    from dynlcd._checks import check_int
    if not isinstance(payload, dict) or set(payload) != {"config", "state_dict"}:
        raise ValueError(f"{path}: not a NetVLAD file written by save_layer (expected keys config, state_dict)")
    conf, state = payload["config"], payload["state_dict"]
    known = {f.name for f in fields(NetVLADConfig)}
    if not isinstance(conf, dict) or not set(conf) <= known:
        raise ValueError(f"{path}: config must be a dict with keys among {sorted(known)}")
    for k in ("dim", "n_clusters"):
        try:
            check_int(conf.get(k, getattr(NetVLADConfig, k)), f"config {k}", minimum=1)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{path}: {exc}") from None
    d, k_ = conf.get("dim", NetVLADConfig.dim), conf.get("n_clusters", NetVLADConfig.n_clusters)
    need = (2 * k_ * d + k_) * _FLOAT_BYTES
    size = path.stat().st_size
    if need > size:
        raise ValueError(f"{path}: declares dim={d}, n_clusters={k_} ({need} bytes of weights) but the file has "
                         f"{size} bytes; the header does not match the weights")
    alpha = conf.get("alpha", NetVLADConfig.alpha)
    if isinstance(alpha, bool) or not isinstance(alpha, (int, float)) or not math.isfinite(alpha):
        raise ValueError(f"{path}: config alpha={alpha!r}; expected a finite number")
    for key in ("weighting",):
        if key in conf and not isinstance(conf[key], str):
            raise ValueError(f"{path}: config {key}={conf[key]!r}; expected a string")
    if "normalize_input" in conf and not isinstance(conf["normalize_input"], bool):
        raise ValueError(f"{path}: config normalize_input={conf['normalize_input']!r}; expected true or false")
    want = {"centroids": (k_, d), "assign_weight": (k_, d), "assign_bias": (k_,), "alpha": ()}
    if not isinstance(state, dict) or set(state) != set(want):
        got = sorted(state) if isinstance(state, dict) else type(state).__name__
        raise ValueError(f"{path}: state_dict must hold {sorted(want)}, got {got}")
    for name, shape in want.items():
        t = state[name]
        if not isinstance(t, torch.Tensor) or not t.is_floating_point():
            raise ValueError(f"{path}: {name} is not a float tensor")
        if tuple(t.shape) != shape:
            raise ValueError(f"{path}: {name} has shape {tuple(t.shape)}; expected {shape} for dim={d}, n_clusters={k_}")
        if not torch.isfinite(t).all():
            raise ValueError(f"{path}: {name} contains NaN or inf")
    try:
        return NetVLADConfig(**conf)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{path}: bad config ({exc})") from None


def check_layer_for(layer: NetVLADLayer, extractor, what: str = "netvlad") -> None:
    """Refuse a layer whose descriptor size is not the extractor's (``layer.config.dim != extractor.dim``).

    Checked when a pipeline gets a layer, so a wrong vocabulary fails before
    the first frame is extracted, not after all of them.
    """
    want = getattr(extractor, "dim", None)
    if isinstance(want, int) and want > 0 and layer.config.dim != want:
        name = getattr(extractor, "name", type(extractor).__name__)
        raise ValueError(f"{what}: a NetVLAD layer for {layer.config.dim}-D descriptors; the {name} extractor makes "
                         f"{want}-D ones (fit or train the layer on this extractor's features)")


def load_layer(path: str | Path) -> NetVLADLayer:
    """Load a layer written by :func:`save_layer` (``torch.load(weights_only=True)``).

    The payload is checked before the layer is built: known config keys,
    ``dim``/``n_clusters`` consistent with the file size (a small file cannot
    declare a 16 GB layer), tensor shapes matching the config, finite weights.

    Raises
    ------
    FileNotFoundError, ValueError
        Naming the file and what is wrong.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"NetVLAD weights not found: {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types on a damaged or foreign file
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ValueError(f"{path}: not a NetVLAD file written by save_layer ({first[:200]})") from None
    config = _check_layer_payload(payload, path)
    layer = NetVLADLayer(config)
    layer.load_state_dict(payload["state_dict"])
    layer.eval()
    return layer
