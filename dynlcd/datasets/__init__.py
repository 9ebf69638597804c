"""Dataset loaders: KITTI odometry (and the synthetic world), KITTI-360, image folders,
multi-traversal sets and VPR-Bench folders.

Every loader follows one small, duck-typed protocol:

* ``len(ds)`` frames; ``ds[i]`` a :class:`Frame` with what the dataset has;
* ``ds.poses``: ``(N, 4, 4)`` float64 or None;
* calibration where the dataset has it (``ds.calib``).

:func:`get_dataset` builds one by name. Nothing here downloads; paths are
the user's. Every file goes through one checking reader per format
(:mod:`dynlcd.datasets.formats`), which refuses a bad file with one line
naming it; nothing is ever unpickled (:mod:`dynlcd.datasets.safe_npy`).
"""

from __future__ import annotations

from dynlcd.datasets.base import DatasetFormatError, Frame
from dynlcd.datasets.imagefolder import ImageSequence, load_truth
from dynlcd.datasets.kitti import KittiOdometry
from dynlcd.datasets.kitti360 import Kitti360
from dynlcd.datasets.traversal import MultiTraversal
from dynlcd.datasets.vprbench import VprBench, convert_vpr_bench_truth, read_vpr_bench_truth

__all__ = [
    "Frame",
    "DatasetFormatError",
    "KittiOdometry",
    "Kitti360",
    "ImageSequence",
    "MultiTraversal",
    "VprBench",
    "load_truth",
    "read_vpr_bench_truth",
    "convert_vpr_bench_truth",
    "get_dataset",
    "DATASETS",
]

#: Names accepted by :func:`get_dataset` and the loader each builds.
DATASETS = {
    "kitti": KittiOdometry,
    "kitti-odometry": KittiOdometry,
    "synthetic": KittiOdometry,
    "kitti360": Kitti360,
    "kitti-360": Kitti360,
    "images": ImageSequence,
    "image-sequence": ImageSequence,
    "multi-traversal": MultiTraversal,
    "nordland": MultiTraversal,
    "vpr-bench": VprBench,
    "corridor": VprBench,
}


def get_dataset(name: str, root, **kw):
    """Build a dataset loader by name.

    Parameters
    ----------
    name : str
        One of :data:`DATASETS`: ``"kitti"`` / ``"synthetic"`` (needs
        ``sequence=``), ``"kitti360"`` (needs ``drive=``), ``"images"``,
        ``"nordland"`` / ``"multi-traversal"``, ``"corridor"`` / ``"vpr-bench"``.
    root : path-like
        The dataset folder.
    **kw
        Passed to the loader.

    Examples
    --------
    >>> ds = get_dataset("kitti", root, sequence=8, strict=False)  # doctest: +SKIP
    """
    key = name.lower().replace("_", "-")
    if key not in DATASETS:
        raise ValueError(f"name: unknown dataset {name!r}; expected one of {sorted(DATASETS)}")
    cls = DATASETS[key]
    if cls is KittiOdometry:
        if "sequence" not in kw:
            raise TypeError(f"get_dataset({name!r}): pass sequence=, e.g. sequence=0")
        return cls(root, kw.pop("sequence"), **kw)
    if cls is Kitti360:
        if "drive" not in kw:
            raise TypeError(f"get_dataset({name!r}): pass drive=, e.g. drive=0")
        return cls(root, kw.pop("drive"), **kw)
    return cls(root, **kw)
