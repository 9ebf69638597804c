"""Fixed partitioning: one (or several) SURF descriptors per cell of an N x M grid.

Seed 004 replaces SURF keypoints by a fixed grid of partitions of the image,
each described by a 64-D SURF descriptor. The descriptor of a cell is taken at
its centre with a scale tied to the cell: the 20s-wide SURF window covers
``coverage`` times the cell's shorter side, i.e. ``s = coverage * min(cell_h,
cell_w) / 20``. The variant the paper's text suggests (several descriptors per
cell) splits each cell into ``per_cell x per_cell`` sub-cells, each described
the same way at its own centre and scale.

The paper's "20 x 20" is ambiguous (20 x 20 partitions, or partitions of
20 x 20 pixels); :class:`GridConfig` takes either counts (``rows``, ``cols``)
or a cell size in pixels (``cell``), and :func:`partition_search` evaluates a
list of either.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from dynlcd.features.base import Features, check_image, check_points
from dynlcd.features.surf import (
    Surf,
    describe,
    gray255,
    integral_image,
    orientations,
    window_contrast,
)

__all__ = ["GridConfig", "GridSurf", "grid_points", "partition_search", "PartitionResult", "PARTITION_KEYS",
           "setting_label"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class GridConfig:
    """Settings of :class:`GridSurf`.

    Attributes
    ----------
    rows, cols : int
        Number of partitions vertically and horizontally (ignored when
        ``cell`` is given).
    cell : tuple of int, optional
        Partition size ``(height, width)`` in pixels instead of counts; the
        counts become ``H // height`` and ``W // width``.
    per_cell : int
        Descriptors per cell along each axis (1: one at the centre).
    coverage : float
        Width of the SURF window (20s) relative to the cell's shorter side.
    upright : bool
        No orientation (the grid is fixed to the image, so upright is the
        natural choice); False estimates one per cell.
    extended : bool
        128-D descriptors.
    """

    rows: int = 20
    cols: int = 20
    cell: tuple[int, int] | None = None
    per_cell: int = 1
    coverage: float = 1.0
    upright: bool = True
    extended: bool = False

    def __post_init__(self):
        if self.cell is None and (int(self.rows) < 1 or int(self.cols) < 1):
            raise ValueError(f"rows, cols: expected >= 1, got {self.rows} x {self.cols}")
        if self.cell is not None and (len(self.cell) != 2 or min(self.cell) < 1):
            raise ValueError(f"cell: expected (height, width) >= 1 pixel, got {self.cell}")
        if self.per_cell < 1:
            raise ValueError(f"per_cell: expected >= 1, got {self.per_cell}")
        if self.coverage <= 0:
            raise ValueError(f"coverage: expected > 0, got {self.coverage}")

    def counts(self, shape: tuple[int, int]) -> tuple[int, int]:
        """Grid counts ``(rows, cols)`` for an image of ``shape`` ``(H, W)``; checks they fit."""
        h, w = shape[:2]
        if self.cell is not None:
            ch, cw = self.cell
            if ch > h or cw > w:
                raise ValueError(f"cell: partition {ch}x{cw} px larger than the image {h}x{w}")
            rows, cols = h // ch, w // cw
        else:
            rows, cols = int(self.rows), int(self.cols)
        n_r, n_c = rows * self.per_cell, cols * self.per_cell
        if n_r > h or n_c > w:
            raise ValueError(
                f"grid: {rows}x{cols} partitions x {self.per_cell}^2 descriptors need at least "
                f"{n_r}x{n_c} pixels, image is {h}x{w}")
        return rows, cols

    def label(self) -> str:
        base = f"{self.cell[0]}x{self.cell[1]}px" if self.cell is not None else f"{self.rows}x{self.cols}"
        return base if self.per_cell == 1 else f"{base} ({self.per_cell}x{self.per_cell}/cell)"


def grid_points(shape: tuple[int, int], config: GridConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centres, scales and cell indices of the grid descriptors.

    Parameters
    ----------
    shape : (H, W)
    config : GridConfig

    Returns
    -------
    xy : ndarray, shape (P, 2), float64
        Descriptor centres ``(x, y)``, row-major over cells then sub-cells.
    scale : ndarray, shape (P,), float64
        SURF scale ``s`` of each descriptor.
    cell : ndarray, shape (P,), int
        Index ``row * cols + col`` of the partition each descriptor belongs to.
    """
    h, w = shape[:2]
    rows, cols = config.counts((h, w))
    k = config.per_cell
    # edges of the sub-cells span the whole image (the last cell absorbs no remainder:
    # edges are real-valued, so cells are equal to within a pixel)
    ye = np.linspace(0, h, rows * k + 1)
    xe = np.linspace(0, w, cols * k + 1)
    yc = (ye[:-1] + ye[1:]) / 2 - 0.5  # pixel-centre convention
    xc = (xe[:-1] + xe[1:]) / 2 - 0.5
    Y, X = np.meshgrid(yc, xc, indexing="ij")
    sub_h, sub_w = h / (rows * k), w / (cols * k)
    scale = np.full(X.size, config.coverage * min(sub_h, sub_w) / 20.0)
    ri, ci = np.meshgrid(np.arange(rows * k) // k, np.arange(cols * k) // k, indexing="ij")
    # order: cells row-major, then the sub-cells of each cell
    cell = (ri * cols + ci).ravel()
    order = np.argsort(cell, kind="stable")
    xy = np.c_[X.ravel(), Y.ravel()][order]
    return xy, scale[order], cell[order]


class GridSurf:
    """Fixed-partition SURF descriptors behind the Extractor protocol.

    Parameters
    ----------
    config : GridConfig, optional
    **overrides
        Fields of :class:`GridConfig`.

    Examples
    --------
    >>> import numpy as np
    >>> g = GridSurf(rows=4, cols=4)
    >>> g.extract(np.random.default_rng(0).random((120, 160))).descriptors.shape
    (16, 64)
    """

    def __init__(self, config: GridConfig | None = None, **overrides):
        config = config or GridConfig()
        self.config = replace(config, **overrides) if overrides else config
        self.name = "grid"
        self.dim = 128 if self.config.extended else 64

    def __repr__(self) -> str:
        return f"GridSurf({self.config})"

    def extract(self, image: np.ndarray) -> Features:
        """Describe every partition of the image.

        Parameters
        ----------
        image : ndarray, shape (H, W) or (H, W, 3), uint8 or float in [0, 1]

        Returns
        -------
        Features
            ``keypoints`` (P, 2) descriptor centres, ``descriptors`` (P, dim),
            ``scores`` = the sum of ``|Haar|`` responses of the descriptor (its
            contrast before normalisation; 0 for a flat cell), ``scales``,
            ``dense["cell"]`` (P,) partition index.
        """
        gray = gray255(image)
        xy, scale, cell = grid_points(gray.shape, self.config)
        ii = integral_image(gray)
        ang = np.zeros(len(xy)) if self.config.upright else orientations(ii, xy, scale)
        if self.config.upright:
            desc, contrast = describe(ii, xy, scale, ang, self.config.extended, return_contrast=True)
        else:
            desc, contrast = describe(ii, xy, scale, ang, self.config.extended), window_contrast(ii, xy, scale)
        return Features(keypoints=xy.astype(np.float32), descriptors=desc, scores=contrast.astype(np.float32),
                        scales=scale.astype(np.float32), dense={"cell": cell})

    def describe_at(self, image: np.ndarray, points: np.ndarray) -> np.ndarray:
        """SURF descriptors at given points with the grid's scale (that of one cell)."""
        gray = check_image(image, "image", channels=1)
        pts = check_points(points)
        _, scale, _ = grid_points(gray.shape, self.config)
        surf = Surf(upright=self.config.upright, extended=self.config.extended)
        return surf.describe_at(gray, pts, scales=float(scale[0]))


@dataclass
class PartitionResult:
    """One point of the heuristic's search (one grid and window setting on validation).

    Attributes
    ----------
    config : GridConfig
    label : str
        ``config.label()`` plus the window (coverage) when it is not 1.
    n_descriptors : int
        Descriptors per image.
    tp, n_accepted : int
        True loops among the accepted ones, and accepted loops.
    eligible : bool
        ``tp >= min_true_loops``: enough signal to rank on.
    extra : dict
        Everything ``evaluate`` returned.
    """

    config: GridConfig
    label: str
    n_descriptors: int
    tp: int
    n_accepted: int
    eligible: bool
    extra: dict

    @property
    def precision(self) -> float:
        return float(self.extra.get("precision", np.nan))

    @property
    def recall_at_full_precision(self) -> float:
        return float(self.extra.get("recall_at_full_precision", np.nan))


#: What :func:`partition_search` can rank on.
PARTITION_KEYS = ("average_precision", "recall_at_full_precision", "precision")


def setting_label(config: GridConfig) -> str:
    """The grid's label with its window when it is not the cell (e.g. ``"8x8, window 2x"``)."""
    lab = config.label()
    return lab if config.coverage == 1.0 else f"{lab}, window {config.coverage:g}x"


def partition_search(
    candidates: Iterable[GridConfig],
    evaluate: Callable[[GridConfig], dict],
    *,
    key: str = "average_precision",
    tie_break: Sequence[str] = ("recall_at_full_precision",),
    min_true_loops: int = 3,
    image_shape: tuple[int, int] | None = None,
) -> tuple[GridConfig | None, list[PartitionResult]]:
    """The paper's heuristic made to choose on signal: try partition settings on validation, keep the best.

    A setting is *eligible* when it accepted at least ``min_true_loops`` true
    loops on the validation part; only eligible settings are ranked, by
    ``key`` (validation AP or recall at 100 % precision; the paper's
    precision is allowed but not advised: it rewards accepting few loops),
    then ``tie_break``, then fewer descriptors. When no setting is eligible
    the search returns ``None`` instead of ranking noise.

    Parameters
    ----------
    candidates : iterable of GridConfig
        Settings to try: grid sizes and descriptor windows (``coverage``).
    evaluate : callable
        ``evaluate(config) -> dict`` on the *validation* part, with ``"tp"``,
        ``"n_accepted"`` and ``key``.
    key : {"average_precision", "recall_at_full_precision", "precision"}
    tie_break : sequence of str
        Keys compared, in order, when ``key`` ties (NaN counts as -inf).
    min_true_loops : int
        Accepted true loops a setting needs on validation to be ranked.
    image_shape : (H, W), optional
        Skip (with a log message) settings that do not fit this image.

    Returns
    -------
    best : GridConfig or None
        None when no candidate is eligible.
    curve : list of PartitionResult
        In the order tried.
    """
    if key not in PARTITION_KEYS:
        raise ValueError(f"key: expected one of {PARTITION_KEYS}, got {key!r}")
    if int(min_true_loops) < 1:
        raise ValueError(f"min_true_loops: expected >= 1, got {min_true_loops}")
    candidates = list(candidates)
    if image_shape is None and any(c.cell is not None for c in candidates):
        raise ValueError("image_shape: needed when a candidate has pixel-sized cells (cell=), to count its partitions")
    curve = []
    for cfg in candidates:
        if image_shape is not None:
            try:
                cfg.counts(image_shape)
            except ValueError as err:
                log.info("partition_search: skipping %s: %s", cfg.label(), err)
                continue
        res = evaluate(cfg)
        missing = {key, "tp", "n_accepted"} - set(res)
        if missing:
            raise KeyError(f"evaluate: result lacks {sorted(missing)}; got keys {sorted(res)}")
        rows, cols = cfg.counts(image_shape) if image_shape is not None else (cfg.rows, cfg.cols)
        tp = int(res["tp"])
        curve.append(PartitionResult(
            config=cfg, label=setting_label(cfg), n_descriptors=rows * cols * cfg.per_cell ** 2,
            tp=tp, n_accepted=int(res["n_accepted"]), eligible=tp >= int(min_true_loops), extra=dict(res)))
    if not curve:
        raise ValueError("candidates: no partition setting could be evaluated")

    def rank(r: PartitionResult):
        vals = [r.extra.get(k, np.nan) for k in (key, *tie_break)]
        return (*(-np.inf if v is None or not np.isfinite(v) else float(v) for v in vals), -r.n_descriptors)

    eligible = [r for r in curve if r.eligible]
    if not eligible:
        log.warning("partition_search: no setting accepted %d true loops on validation; no choice", min_true_loops)
        return None, curve
    best = max(eligible, key=rank)
    return best.config, curve
