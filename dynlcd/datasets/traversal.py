"""Aligned multi-traversal image sets (Nordland-style): same file name = same place.

Layout::

    root/summer/images-00010.png ...
    root/winter/images-00010.png ...

Each sub-folder is one traversal; frames are matched by file name. An
optional positions file (``[name] x y [z]`` per line, or lat/lon) gives the
place of each frame, shared by all traversals.
"""

from __future__ import annotations

import logging
from pathlib import Path

from dynlcd.datasets.base import DatasetFormatError, Frame, natural_key
from dynlcd.datasets.imagefolder import (
    IMAGE_SUFFIXES,
    ImageSequence,
    positions_to_poses,
    read_positions,
)

__all__ = ["MultiTraversal"]

log = logging.getLogger(__name__)


class MultiTraversal:
    """Several traversals of one route, aligned frame by frame through file names.

    Parameters
    ----------
    root : path-like
    traversals : sequence of str, optional
        Sub-folder names (default: every sub-folder holding images, sorted).
    gray : bool or None
        Passed to each :class:`ImageSequence`.
    positions : path-like, optional
        Positions file (see :func:`dynlcd.datasets.imagefolder.read_positions`);
        with names, rows are matched to frames by file stem or name.
    latlon : bool
        The positions file holds latitude/longitude in degrees.
    strict : bool
        True: every traversal must hold the same file names (else an error
        naming the traversal and the first differences). False: keep the names
        common to all.

    Attributes
    ----------
    traversals : list of str
    names : list of str
        Aligned file names (natural order).
    poses : ndarray (N, 4, 4) or None
        From the positions file (identity rotation).
    """

    def __init__(self, root, traversals=None, *, gray: bool | None = None, positions=None,
                 latlon: bool = False, strict: bool = True):
        self.root = Path(root).expanduser()
        if not self.root.is_dir():
            raise FileNotFoundError(f"{self.root}: multi-traversal root not found")
        if traversals is None:
            traversals = sorted(
                d.name for d in self.root.iterdir()
                if d.is_dir() and any(p.suffix.lower() in IMAGE_SUFFIXES for p in d.iterdir()))
        self.traversals = list(traversals)
        if len(self.traversals) < 1:
            raise DatasetFormatError(f"{self.root}: no traversal folders with images")
        sets = {}
        for t in self.traversals:
            d = self.root / t
            if not d.is_dir():
                raise FileNotFoundError(f"{d}: traversal folder not found")
            sets[t] = {p.name for p in d.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES}
        common = set.intersection(*sets.values())
        for t, s in sets.items():
            if s != common:
                extra = sorted(s - common, key=natural_key)[:3]
                msg = (f"{self.root / t}: {len(s)} images, {len(s - common)} without a counterpart in the other "
                       f"traversals (e.g. {extra}); frames are aligned by file name")
                if strict:
                    raise DatasetFormatError(msg + " (pass strict=False to keep the common names)")
                log.warning(msg)
        self.names = sorted(common, key=natural_key)
        if not self.names:
            raise DatasetFormatError(f"{self.root}: no file name common to {self.traversals}")
        self.poses = None
        if positions is not None:
            pnames, xyz = read_positions(positions, latlon=latlon)
            if pnames is None:
                if len(xyz) != len(self.names):
                    raise DatasetFormatError(f"{positions}: {len(xyz)} positions for {len(self.names)} places")
            else:
                lookup = {}
                for k, n in enumerate(pnames):
                    lookup[n] = k
                    lookup[Path(n).stem] = k
                missing = [n for n in self.names if n not in lookup and Path(n).stem not in lookup]
                if missing:
                    raise DatasetFormatError(f"{positions}: no position for {len(missing)} frames (e.g. {missing[:3]})")
                xyz = xyz[[lookup.get(n, lookup.get(Path(n).stem)) for n in self.names]]
            self.poses = positions_to_poses(xyz)
        self._seqs = {t: ImageSequence(self.root / t, names=self.names, gray=gray, poses=self.poses)
                      for t in self.traversals}

    def __len__(self) -> int:
        return len(self.names)

    def __repr__(self) -> str:
        return f"MultiTraversal({str(self.root)!r}, traversals={self.traversals}, places={len(self)})"

    def traversal(self, name: str) -> ImageSequence:
        """The :class:`ImageSequence` of one traversal (aligned names)."""
        if name not in self._seqs:
            raise KeyError(f"traversal {name!r} not in {self.traversals}")
        return self._seqs[name]

    def __getitem__(self, key):
        """``ds["winter"]``: a traversal; ``ds[i]``: place ``i`` with ``extra["images"]`` per traversal."""
        if isinstance(key, str):
            return self.traversal(key)
        i = self._seqs[self.traversals[0]]._index(key)
        f = Frame(index=i, name=Path(self.names[i]).stem)
        f.extra["images"] = {t: s.image(i) for t, s in self._seqs.items()}
        if self.poses is not None:
            f.pose = self.poses[i].copy()
        return f

    def truth(self, tolerance: int = 0, *, radius: float | None = None):
        """Ground truth between two traversals: ``(N, N)`` :class:`~dynlcd.groundtruth.LoopTruth`.

        By default, query ``i`` matches references ``i - tolerance … i + tolerance``
        (same name = same place). With ``radius`` and a positions file, it
        matches every place within ``radius`` metres instead.
        """
        from dynlcd.groundtruth import aligned_truth, cross_pairs

        if radius is None:
            return aligned_truth(len(self), len(self), tolerance)
        if self.poses is None:
            raise ValueError("radius needs a positions file")
        return cross_pairs(self.poses, self.poses, radius)
