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

from collections.abc import Callable
from typing import Any

from dynlcd.datasets.base import DatasetFormatError, Frame
from dynlcd.datasets.imagefolder import ImageSequence, load_truth
from dynlcd.datasets.kitti import KittiOdometry
from dynlcd.datasets.kitti360 import Kitti360
from dynlcd.datasets.traversal import MultiTraversal

# dynlcd.datasets.vprbench is imported on first use (``__getattr__`` below), not here: it is also the converter
# program ``python -m dynlcd.datasets.vprbench``, and a module the package has already imported runs as
# ``__main__`` with a RuntimeWarning on stderr (a second line under its one-line refusals)
_VPR_NAMES = ("VprBench", "convert_vpr_bench_truth", "read_vpr_bench_truth")


def __getattr__(name: str):
    if name in _VPR_NAMES:
        from dynlcd.datasets import vprbench

        return getattr(vprbench, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _vpr_bench(root, **kw):
    """:class:`dynlcd.datasets.vprbench.VprBench` (imported here, see above)."""
    from dynlcd.datasets.vprbench import VprBench

    return VprBench(root, **kw)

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
DATASETS: dict[str, Callable[..., Any]] = {
    "kitti": KittiOdometry,
    "kitti-odometry": KittiOdometry,
    "synthetic": KittiOdometry,
    "kitti360": Kitti360,
    "kitti-360": Kitti360,
    "images": ImageSequence,
    "image-sequence": ImageSequence,
    "multi-traversal": MultiTraversal,
    "nordland": MultiTraversal,
    "vpr-bench": _vpr_bench,
    "corridor": _vpr_bench,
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
