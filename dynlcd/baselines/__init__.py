"""LiDAR loop-closure baselines run side by side with the seed 001 pipeline.

Every baseline has the same output as :func:`dynlcd.retrieval.search`: a
:class:`dynlcd.retrieval.Candidates` (per query, ranked candidate frames and
their scores, larger = more similar), under the same causal temporal exclusion.

- :class:`~dynlcd.baselines.scancontext.ScanContext` — ours (Kim & Kim, IROS 2018);
- :class:`~dynlcd.baselines.m2dp.M2DPBaseline` — the ``m2dp`` PyPI package (He et al., IROS 2016);
- :class:`~dynlcd.baselines.mapclosures.MapClosuresBaseline` — the ``map-closures``
  PyPI package (Gupta et al., 2024), fed local maps built with given poses.

Import the submodules directly; this package imports nothing heavy.
"""

from __future__ import annotations

import numpy as np

__all__ = ["ScanSequence", "scans_of"]


class ScanSequence:
    """A lazy, indexable sequence of scans ``(N, 3|4)`` from a dataset of frames with ``.scan``."""

    def __init__(self, dataset):
        self.dataset = dataset

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, i) -> np.ndarray:
        item = self.dataset[int(i)]
        scan = getattr(item, "scan", item)
        scan = np.asarray(scan)
        if scan.ndim != 2 or scan.shape[1] not in (3, 4):
            raise ValueError(f"frame {i}: expected a scan of shape (N, 3|4), got {scan.shape}")
        return scan


def scans_of(source) -> ScanSequence:
    """Wrap a dataset (``ds[i].scan``) or a list of arrays as a :class:`ScanSequence`."""
    return source if isinstance(source, ScanSequence) else ScanSequence(source)
