"""ALIKE local features (Zhao et al., IEEE T-MM 2022) on the published weights.

Our own torch implementation of the ALIKE network and its keypoint detector
(DKD), written from the paper and from the shapes in the published state
dicts, so that those dicts load unchanged with ``strict=True``:

- encoder: a conv block (two 3x3 conv + BN + ReLU, 3 -> c1) at full
  resolution, then 2x2 max-pool + ResNet basic block (c1 -> c2), 4x4 max-pool
  + basic block (c2 -> c3), 4x4 max-pool + basic block (c3 -> c4); scales
  1, 1/2, 1/8, 1/32;
- aggregation: per scale a 1x1 conv + ReLU to ``dim / 4`` channels, the
  coarser three upsampled bilinearly (``align_corners=True``) to full size,
  concatenated to ``dim`` channels;
- head: (alike-l only) 1x1 conv + ReLU, then a 1x1 conv to ``dim + 1``
  channels: an L2-normalised dense descriptor map and a sigmoid score map;
- detector: non-maximum suppression in a ``(2r + 1)`` window, top-k or score
  threshold, optional soft-argmax sub-pixel refinement inside the window;
  descriptors sampled bilinearly at the keypoints and re-normalised.

Weights are never downloaded: they come from a ``weights=`` path (a ``.pth``
file or a folder holding ``alike-t.pth`` ...) or ``$DYNLCD_ALIKE_WEIGHTS``.
A weights file is untrusted input and is read with
``torch.load(..., weights_only=True)``.

This module imports torch; :mod:`dynlcd.features` imports it lazily.
"""

from __future__ import annotations

import hashlib
import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from dynlcd._presets import Presets
from dynlcd.features import ALIKE_WEIGHTS_ENV, resolve_weights
from dynlcd.features.base import Features, check_image, check_points

__all__ = [
    "AlikeArch",
    "ARCHS",
    "WEIGHTS_ENV",
    "ALNet",
    "Alike",
    "resolve_weights",
    "load_state_dict",
    "detect_keypoints",
]

log = logging.getLogger(__name__)

#: Environment variable naming a weights file or a folder of ``alike-X.pth``.
WEIGHTS_ENV = ALIKE_WEIGHTS_ENV


@dataclass(frozen=True)
class AlikeArch:
    """Channel widths of one ALIKE variant (from the published state dicts)."""

    c1: int
    c2: int
    c3: int
    c4: int
    dim: int
    single_head: bool


#: The four published variants.
ARCHS: Presets[AlikeArch] = Presets("ALIKE architecture", {
    "alike-t": AlikeArch(8, 16, 32, 64, 64, True),
    "alike-s": AlikeArch(8, 16, 48, 96, 96, True),
    "alike-n": AlikeArch(16, 32, 64, 128, 128, True),
    "alike-l": AlikeArch(32, 64, 128, 128, 128, False),
})


# ----------------------------------------------------------------- network


def _conv3x3(cin: int, cout: int) -> nn.Conv2d:
    return nn.Conv2d(cin, cout, kernel_size=3, padding=1, bias=False)


def _conv1x1(cin: int, cout: int) -> nn.Conv2d:
    return nn.Conv2d(cin, cout, kernel_size=1, bias=False)


class _ConvBlock(nn.Module):
    """Two 3x3 conv + BN + ReLU."""

    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.conv1 = _conv3x3(cin, cout)
        self.bn1 = nn.BatchNorm2d(cout)
        self.conv2 = _conv3x3(cout, cout)
        self.bn2 = nn.BatchNorm2d(cout)

    def forward(self, x):
        x = F.relu(self.bn1(self.conv1(x)))
        return F.relu(self.bn2(self.conv2(x)))


class _BasicBlock(nn.Module):
    """ResNet basic block with a 1x1 conv (with bias) on the shortcut."""

    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.conv1 = _conv3x3(cin, cout)
        self.bn1 = nn.BatchNorm2d(cout)
        self.conv2 = _conv3x3(cout, cout)
        self.bn2 = nn.BatchNorm2d(cout)
        self.downsample = nn.Conv2d(cin, cout, kernel_size=1, bias=True)

    def forward(self, x):
        out = F.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return F.relu(out + self.downsample(x))


class ALNet(nn.Module):
    """The ALIKE network; parameter names match the published state dicts.

    ``forward(image (B, 3, H, W) float32 in [0, 1])`` with H, W multiples of
    32 returns ``(scores (B, 1, H, W) in (0, 1), descriptors (B, dim, H, W))``
    with the descriptors L2-normalised per pixel.
    """

    def __init__(self, arch: AlikeArch):
        super().__init__()
        a = arch
        self.arch = arch
        self.block1 = _ConvBlock(3, a.c1)
        self.block2 = _BasicBlock(a.c1, a.c2)
        self.block3 = _BasicBlock(a.c2, a.c3)
        self.block4 = _BasicBlock(a.c3, a.c4)
        q = a.dim // 4
        self.conv1 = _conv1x1(a.c1, q)
        self.conv2 = _conv1x1(a.c2, q)
        self.conv3 = _conv1x1(a.c3, q)
        self.conv4 = _conv1x1(a.c4, q)
        if not a.single_head:
            self.convhead1 = _conv1x1(a.dim, a.dim)
        self.convhead2 = _conv1x1(a.dim, a.dim + 1)

    def encode(self, image):
        """Per-scale aggregation maps ``[relu(conv_k(x_k))]``, each ``(B, dim/4, H_k, W_k)``.

        The inputs of the head before upsampling: full, 1/2, 1/8, 1/32 scale.
        """
        x1 = self.block1(image)
        x2 = self.block2(F.max_pool2d(x1, 2))
        x3 = self.block3(F.max_pool2d(x2, 4))
        x4 = self.block4(F.max_pool2d(x3, 4))
        return [F.relu(self.conv1(x1)), F.relu(self.conv2(x2)), F.relu(self.conv3(x3)), F.relu(self.conv4(x4))]

    def head(self, feats):
        """The 1x1 head on aggregated features ``(B, dim, ...)``: ``(scores, descriptors)``."""
        if not self.arch.single_head:
            feats = F.relu(self.convhead1(feats))
        x = self.convhead2(feats)
        return torch.sigmoid(x[:, -1:]), F.normalize(x[:, :-1], p=2, dim=1)

    def forward(self, image):
        h, w = image.shape[-2:]
        maps = self.encode(image)
        # aggregation to dim channels at full resolution, then the head at every pixel
        feats = torch.cat([maps[0]] + [F.interpolate(m, size=(h, w), mode="bilinear", align_corners=True)
                                       for m in maps[1:]], dim=1)
        return self.head(feats)

    def head_at(self, maps, xy, size):
        """The head evaluated at pixels only: ``(scores (N,), descriptors (N, dim))``.

        Parameters
        ----------
        maps : list of Tensor
            :meth:`encode` of one image (batch 1) of padded ``size``.
        xy : Tensor, shape (N, 2), float32
            Pixel x, y in the padded image (clamped to it, as the dense path's
            border padding does).
        size : (int, int)
            Padded ``(H, W)`` the maps were computed on.

        Notes
        -----
        Each scale is sampled bilinearly (``align_corners=True``) at the
        point, which at integer pixels is exactly the upsampled map of
        :meth:`forward`; the head is linear per pixel, so at integer pixels
        the result equals the dense map's. Between pixels it interpolates the
        features instead of the normalised descriptors (cosine > 0.999).
        """
        hp, wp = size
        grid = torch.empty((1, 1, len(xy), 2), dtype=torch.float32)
        grid[0, 0, :, 0] = xy[:, 0].clamp(0, wp - 1) / max(wp - 1, 1) * 2 - 1
        grid[0, 0, :, 1] = xy[:, 1].clamp(0, hp - 1) / max(hp - 1, 1) * 2 - 1
        feats = torch.cat([F.grid_sample(m, grid, mode="bilinear", align_corners=True) for m in maps], dim=1)
        scores, desc = self.head(feats)  # (1, C, 1, N)
        return scores[0, 0, 0], desc[0, :, 0, :].T


# ----------------------------------------------------------------- weights



def _signature(sd) -> dict[str, tuple]:
    return {k: tuple(v.shape) for k, v in sd.items()}


def load_state_dict(path: str | os.PathLike, variant: str) -> dict[str, torch.Tensor]:
    """Read and check a published ALIKE state dict.

    Returns the dict, unchanged, after checking that its keys and shapes are
    exactly those of ``variant``.

    Raises
    ------
    ValueError
        Naming the file and the mismatch: unreadable / not a state dict,
        missing or unexpected keys, wrong shapes (with the variant the shapes
        belong to, when they match another one).
    """
    path = Path(path)
    try:
        sd = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # corrupted, truncated, pickled code ...
        first = str(exc).strip().splitlines()[0][:200] if str(exc).strip() else ""
        raise ValueError(f"{path}: cannot be read as an ALIKE state dict ({type(exc).__name__}: {first})") from exc
    if isinstance(sd, dict) and "state_dict" in sd and isinstance(sd["state_dict"], dict):
        sd = sd["state_dict"]
    if not isinstance(sd, dict) or not all(isinstance(v, torch.Tensor) for v in sd.values()):
        raise ValueError(f"{path}: expected a dict of tensors (a state dict), got {type(sd).__name__}")
    want = _signature(ALNet(ARCHS[variant]).state_dict())
    got = _signature(sd)
    problems = []
    missing = sorted(set(want) - set(got))
    extra = sorted(set(got) - set(want))
    if missing:
        problems.append(f"missing keys {missing[:5]}{' ...' if len(missing) > 5 else ''} ({len(missing)} in all)")
    if extra:
        problems.append(f"unexpected keys {extra[:5]}{' ...' if len(extra) > 5 else ''} ({len(extra)} in all)")
    bad = [k for k in sorted(set(want) & set(got)) if want[k] != got[k]]
    if bad:
        k = bad[0]
        problems.append(f"{len(bad)} tensors of the wrong shape, e.g. {k}: expected {want[k]}, got {got[k]}")
    if problems:
        other = [v for v in ARCHS if v != variant and _signature(ALNet(ARCHS[v]).state_dict()) == got]
        hint = f"; these are the weights of {other[0]}" if other else ""
        raise ValueError(f"{path}: not the {variant} weights: " + "; ".join(problems) + hint)
    bad = [k for k, v in sd.items() if v.is_floating_point() and not torch.isfinite(v).all()]
    if bad:
        raise ValueError(f"{path}: {len(bad)} tensors contain NaN or inf, e.g. {bad[0]}")
    # the published weights stay below 20 in magnitude: a file scaled by 1e30 loads but finds no keypoints
    big = [(float(v.abs().max()), k) for k, v in sd.items() if v.is_floating_point() and v.numel()]
    peak, where = max(big) if big else (0.0, "")
    if peak > MAX_ABS_WEIGHT:
        raise ValueError(f"{path}: {where} holds a weight of magnitude {peak:.3g}; ALIKE weights are below "
                         f"{MAX_ABS_WEIGHT:g} (a corrupted or rescaled file)")
    neg = [k for k, v in sd.items() if k.endswith("running_var") and bool((v < 0).any())]
    if neg:
        raise ValueError(f"{path}: {neg[0]} has negative variances (a corrupted file)")
    return sd


#: Largest weight magnitude accepted from an ALIKE state dict (the published ones peak at about 17).
MAX_ABS_WEIGHT = 1e4


# ----------------------------------------------------------------- detector


def _nms_mask(scores: torch.Tensor, radius: int) -> torch.Tensor:
    """Local maxima of ``scores (1, 1, H, W)`` in a ``(2r+1)`` window.

    Two rounds of suppression, so a plateau or a maximum next to a stronger
    one does not hide a genuine peak further away (as SuperPoint/ALIKE do).
    """

    k = 2 * radius + 1

    def pool(x):  # a (2r+1)^2 max filter, as two separable 1-D passes (same result, faster)
        x = F.max_pool2d(x, kernel_size=(1, k), stride=1, padding=(0, radius))
        return F.max_pool2d(x, kernel_size=(k, 1), stride=1, padding=(radius, 0))

    zeros = torch.zeros_like(scores)
    is_max = scores == pool(scores)
    for _ in range(2):
        suppressed = pool(is_max.float()) > 0
        rest = torch.where(suppressed, zeros, scores)
        is_max = is_max | ((rest == pool(rest)) & ~suppressed)
    return is_max


def detect_keypoints(
    scores: torch.Tensor,
    *,
    radius: int = 2,
    top_k: int | None = None,
    score_threshold: float = 0.2,
    n_limit: int = 5000,
    subpixel: bool = True,
    temperature: float = 0.1,
) -> tuple[torch.Tensor, torch.Tensor]:
    """DKD keypoints from a score map.

    Parameters
    ----------
    scores : Tensor, shape (H, W), float32
    radius : int
        NMS radius r (window 2r + 1); also the refinement window and the
        border that is left out.
    top_k : int, optional
        Keep the k strongest maxima. If None, keep maxima above
        ``score_threshold`` (or, when none is, above the mean score), at most
        ``n_limit`` of them, strongest first.
    subpixel : bool
        Soft-argmax refinement: offset = sum of window offsets weighted by
        ``exp((s - max s) / temperature)``.

    Returns
    -------
    keypoints : Tensor (N, 2) float32, pixel x, y
    kp_scores : Tensor (N,) float32, the score map sampled at the keypoints
    """
    h, w = scores.shape
    s = scores[None, None]
    nms = torch.where(_nms_mask(s, radius), s, torch.zeros_like(s))[0, 0]
    # drop the border where the window does not fit
    nms[: radius + 1, :] = 0
    nms[:, : radius + 1] = 0
    nms[h - radius :, :] = 0
    nms[:, w - radius :] = 0
    flat = nms.reshape(-1)
    if top_k is not None and top_k > 0:
        k = min(int(top_k), int((flat > 0).sum()))
        idx = torch.topk(flat, k).indices
    else:
        mask = flat > score_threshold
        if not bool(mask.any()):
            mask = flat > scores.mean()
        idx = mask.nonzero()[:, 0]
        order = torch.argsort(flat[idx], descending=True, stable=True)
        idx = idx[order[:n_limit]]
    xy = torch.stack([idx % w, idx // w], dim=1).to(torch.float32)
    if subpixel and len(idx):
        # soft-argmax inside the (2r+1)^2 window around each maximum
        r = radius
        offs = torch.arange(-r, r + 1, dtype=torch.float32)
        dy, dx = torch.meshgrid(offs, offs, indexing="ij")
        ys = (xy[:, 1, None] + dy.reshape(1, -1)).long()
        xs = (xy[:, 0, None] + dx.reshape(1, -1)).long()
        patch = scores[ys, xs]  # (N, (2r+1)^2)
        wgt = torch.exp((patch - patch.max(dim=1, keepdim=True).values) / temperature)
        wgt = wgt / wgt.sum(dim=1, keepdim=True)
        xy = xy + torch.stack([(wgt * dx.reshape(1, -1)).sum(1), (wgt * dy.reshape(1, -1)).sum(1)], dim=1)
    kp_scores = _sample(scores[None], xy)[0] if len(idx) else torch.zeros(0)
    return xy, kp_scores


def _sample(maps: torch.Tensor, xy: torch.Tensor) -> torch.Tensor:
    """Bilinear samples of ``maps (C, H, W)`` at pixel ``xy (N, 2)``: ``(C, N)``.

    Pixel centres are at integer coordinates (``align_corners=True``);
    outside the image the border value is repeated.
    """
    c, h, w = maps.shape
    grid = torch.empty((1, 1, len(xy), 2), dtype=torch.float32)
    grid[0, 0, :, 0] = xy[:, 0] / max(w - 1, 1) * 2 - 1
    grid[0, 0, :, 1] = xy[:, 1] / max(h - 1, 1) * 2 - 1
    out = F.grid_sample(maps[None], grid, mode="bilinear", padding_mode="border", align_corners=True)
    return out[0, :, 0, :]


# ----------------------------------------------------------------- extractor


def _readonly(t: torch.Tensor) -> np.ndarray:
    """A read-only numpy view of a cached tensor, so callers cannot corrupt the cache."""
    a = t.numpy()
    a.flags.writeable = False
    return a


class Alike:
    """ALIKE extractor implementing :class:`dynlcd.features.base.Extractor`.

    Parameters
    ----------
    variant : {"alike-t", "alike-s", "alike-n", "alike-l"}
    weights : path, optional
        ``.pth`` file or folder with ``<variant>.pth``; default
        ``$DYNLCD_ALIKE_WEIGHTS``. Nothing is downloaded.
    top_k : int, optional
        Keep the k strongest keypoints; None: threshold instead.
    score_threshold : float
        Score threshold when ``top_k`` is None (ALIKE's default 0.2).
    n_limit : int
        At most this many keypoints when thresholding.
    radius : int
        NMS radius (ALIKE: 2).
    subpixel : bool
        Soft-argmax sub-pixel refinement.
    keep_dense : bool
        Put the dense maps into ``Features.dense`` (``"scores"`` (H, W),
        ``"descriptors"`` (D, H, W)); large (D*H*W*4 bytes), off by default.
    head : {"dense", "sparse"}
        How :meth:`describe_at` evaluates the descriptor head: ``"dense"``
        runs it at every pixel and samples the descriptor map (ALIKE's own
        way); ``"sparse"`` runs the encoder only and evaluates the 1x1 head
        at the given points (:meth:`ALNet.head_at`): equal at integer
        pixels, cosine > 0.999 between them, and several times faster on a
        KITTI-size image because the full-resolution head is most of
        ALIKE-T's cost. :meth:`extract` always runs the dense head (it needs
        the score map everywhere).

    Notes
    -----
    Images: grey ``(H, W)`` or RGB ``(H, W, 3)``, uint8 or float in [0, 1]
    (grey and BEV images are fed as three equal channels). They are
    zero-padded bottom/right to multiples of 32 and the maps cropped back.
    The dense maps of the last image are cached, so ``describe_at`` after
    ``extract`` on the same image does not run the network again.
    """

    def __init__(
        self,
        variant: str = "alike-t",
        weights: str | os.PathLike | None = None,
        *,
        top_k: int | None = None,
        score_threshold: float = 0.2,
        n_limit: int = 5000,
        radius: int = 2,
        subpixel: bool = True,
        keep_dense: bool = False,
        head: str = "dense",
    ):
        if variant not in ARCHS:
            raise ValueError(f"variant: expected one of {sorted(ARCHS)}, got {variant!r}")
        if radius < 1:
            raise ValueError(f"radius: expected >= 1, got {radius}")
        if head not in ("dense", "sparse"):
            raise ValueError(f"head: expected 'dense' or 'sparse', got {head!r}")
        self.head = head
        self.name = variant
        self.arch = ARCHS[variant]
        self.dim = self.arch.dim
        self.top_k, self.score_threshold, self.n_limit = top_k, float(score_threshold), int(n_limit)
        self.radius, self.subpixel, self.keep_dense = int(radius), bool(subpixel), bool(keep_dense)
        self.weights_path = resolve_weights(variant, weights)
        self.net = ALNet(self.arch)
        self.net.load_state_dict(load_state_dict(self.weights_path, variant), strict=True)
        # channels-last is faster for these narrow convolutions on CPU; the parameters are unchanged
        self.net.eval().to(memory_format=torch.channels_last)  # type: ignore[call-overload]  # torch's stubs omit Module.to(memory_format=)
        self._cache: tuple[bytes, torch.Tensor, torch.Tensor] | None = None
        self._enc_cache: tuple[bytes, list[torch.Tensor], tuple[int, int]] | None = None
        log.info("loaded %s from %s", variant, self.weights_path)

    def __repr__(self) -> str:
        return f"Alike({self.name!r}, weights={str(self.weights_path)!r}, top_k={self.top_k})"

    def clear_cache(self) -> None:
        """Forget the dense maps of the last image."""
        self._cache = None
        self._enc_cache = None

    # dense maps ---------------------------------------------------------
    @staticmethod
    def _key(img: np.ndarray) -> bytes:
        return hashlib.blake2b(img.tobytes(), digest_size=16).digest() + bytes(str(img.shape), "ascii")

    @staticmethod
    def _padded(img: np.ndarray) -> tuple[torch.Tensor, int, int]:
        h, w = img.shape[:2]
        hp, wp = -(-h // 32) * 32, -(-w // 32) * 32
        x = torch.from_numpy(np.ascontiguousarray(img.transpose(2, 0, 1)))[None]
        x = F.pad(x, (0, wp - w, 0, hp - h))  # zeros bottom/right
        return x.contiguous(memory_format=torch.channels_last), hp, wp

    def _dense(self, image: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """Cropped dense maps; the descriptor map stays in the network's layout (no copy)."""
        img = check_image(image, "image", channels=3)
        key = self._key(img)
        hit = self._cache  # read once: another thread may replace the cache (one assignment, never mutated)
        if hit is not None and hit[0] == key:
            return hit[1], hit[2]
        h, w = img.shape[:2]
        x, _, _ = self._padded(img)
        with torch.inference_mode():
            scores, desc = self.net(x)
            scores = scores[0, 0, :h, :w].contiguous()
            desc = desc[0, :, :h, :w]
        self._cache = (key, scores, desc)
        return scores, desc

    def _encoded(self, img: np.ndarray) -> tuple[list[torch.Tensor], tuple[int, int]]:
        key = self._key(img)
        hit = self._enc_cache  # read once (see _dense)
        if hit is not None and hit[0] == key:
            return hit[1], hit[2]
        x, hp, wp = self._padded(img)
        with torch.inference_mode():
            maps = self.net.encode(x)
        self._enc_cache = (key, maps, (hp, wp))
        return maps, (hp, wp)

    def prefetch(self, image: np.ndarray) -> None:
        """Run the network on ``image`` now and keep what the next call on the same image reads.

        The encoder maps with ``head="sparse"`` (read by :meth:`describe_at`),
        else the dense maps (:meth:`extract`, :meth:`dense`). Thread-safe
        against those calls (each cache is one assignment), so a caller can
        run the network for the next frame on another thread, as
        :class:`dynlcd.pipeline.OnlineDetector` does while the BEV stage runs.

        Parameters
        ----------
        image : ndarray, (H, W) or (H, W, 3), uint8 or float in [0, 1]
        """
        img = check_image(image, "image", channels=3)
        if self.head == "sparse":
            self._encoded(img)
        else:
            self._dense(img)

    def dense(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Dense maps: ``scores (H, W)`` in (0, 1), ``descriptors (D, H, W)`` unit per pixel.

        Read-only views of the cached maps (copy them to modify).
        """
        scores, desc = self._dense(image)
        return _readonly(scores), _readonly(desc.contiguous())

    # protocol ------------------------------------------------------------
    def extract(self, image: np.ndarray) -> Features:
        """Detect keypoints and describe them.

        Parameters
        ----------
        image : ndarray, (H, W) or (H, W, 3), uint8 or float in [0, 1]

        Returns
        -------
        Features
            keypoints (N, 2) float32 x, y; descriptors (N, dim) float32 unit
            rows; scores (N,) float32.
        """
        scores, desc = self._dense(image)
        with torch.inference_mode():
            kp, kp_scores = detect_keypoints(
                scores,
                radius=self.radius,
                top_k=self.top_k,
                score_threshold=self.score_threshold,
                n_limit=self.n_limit,
                subpixel=self.subpixel,
            )
            d = F.normalize(_sample(desc, kp).T, p=2, dim=1) if len(kp) else torch.zeros((0, self.dim))
        dense = {"scores": _readonly(scores), "descriptors": _readonly(desc.contiguous())} if self.keep_dense else {}
        return Features(
            keypoints=kp.numpy().astype(np.float32),
            descriptors=d.numpy().astype(np.float32),
            scores=kp_scores.numpy().astype(np.float32),
            dense=dense,
        )

    def describe_at(self, image: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Descriptors at given pixel locations, bilinear in the dense map.

        Parameters
        ----------
        image : ndarray, (H, W) or (H, W, 3)
        points : ndarray, shape (P, 2), pixel x, y (outside the image: border value)

        Returns
        -------
        ndarray, shape (P, dim), float32, unit rows
        """
        pts = check_points(points)
        if self.head == "sparse":
            img = check_image(image, "image", channels=3)
            if len(pts) == 0:
                return np.zeros((0, self.dim), np.float32)
            maps, size = self._encoded(img)
            h, w = img.shape[:2]
            xy = torch.from_numpy(np.ascontiguousarray(pts))
            xy = torch.stack([xy[:, 0].clamp(0, w - 1), xy[:, 1].clamp(0, h - 1)], dim=1)  # the image, not the padding
            with torch.inference_mode():
                _, d = self.net.head_at(maps, xy, size)
            return d.numpy().astype(np.float32)
        _, desc = self._dense(image)
        if len(pts) == 0:
            return np.zeros((0, self.dim), np.float32)
        with torch.inference_mode():
            d = F.normalize(_sample(desc, torch.from_numpy(np.ascontiguousarray(pts))).T, p=2, dim=1)
        return d.numpy().astype(np.float32)
