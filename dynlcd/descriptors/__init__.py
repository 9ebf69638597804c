"""Global image descriptors, the feature modalities of ROMS (seed 002).

Every descriptor maps a batch of images to one row per image:
``describe(images) -> (N, dim)`` float64. Modalities that learn something
(ORB bag of words: a vocabulary) have ``fit(images, seed=...)`` first.

========================  =================================================
name                      what
========================  =================================================
``"intensity"``           downsampled, patch-normalised intensities (SeqSLAM's image)
``"ldb"``                 LDB-like binary string: intensity and gradient comparisons of grid cells at several levels
``"gist"``                GIST-like Gabor-energy grid (scales × orientations × cells)
``"hog"``                 histograms of oriented gradients (OpenCV's HOGDescriptor)
``"orb-bow"``             ORB descriptors quantised to a k-means vocabulary, tf-idf histogram
``"alike"``               pooled dense ALIKE descriptor map (needs the ALIKE weights)
``"brief-gist"``          BRIEF-GIST: BRIEF bit strings of the downsampled whole image (or a few tiles), Hamming distance
========================  =================================================

:class:`Multimodal` concatenates modalities as the paper does, each centred
and scaled to unit norm first so that no modality dominates, with an
optional PCA to a smaller dimension for the solver.
"""

from __future__ import annotations

from dynlcd.descriptors.base import Descriptor, as_images, l2_rows
from dynlcd.descriptors.briefgist import BriefGist
from dynlcd.descriptors.handcrafted import Gist, Hog, Intensity, Ldb
from dynlcd.descriptors.learned import AlikePooled, OrbBow
from dynlcd.descriptors.multimodal import Multimodal

__all__ = [
    "Descriptor",
    "Intensity",
    "Ldb",
    "Gist",
    "Hog",
    "OrbBow",
    "AlikePooled",
    "BriefGist",
    "Multimodal",
    "DESCRIPTORS",
    "get_descriptor",
    "as_images",
    "l2_rows",
]

#: Names accepted by :func:`get_descriptor`.
DESCRIPTORS = {
    "intensity": Intensity,
    "ldb": Ldb,
    "gist": Gist,
    "hog": Hog,
    "orb-bow": OrbBow,
    "alike": AlikePooled,
    "brief-gist": BriefGist,
}


def get_descriptor(name: str, **kw) -> Descriptor:
    """Build a descriptor by name (see :data:`DESCRIPTORS`); ``kw`` go to its constructor."""
    key = str(name).lower()
    if key not in DESCRIPTORS:
        raise ValueError(f"name: expected one of {sorted(DESCRIPTORS)}, got {name!r}")
    return DESCRIPTORS[key](**kw)
