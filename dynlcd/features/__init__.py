"""Local-feature extractors behind one protocol (see :mod:`dynlcd.features.base`)."""

from dynlcd.features.base import Extractor, Features, check_image, check_points, to_gray

__all__ = ["Extractor", "Features", "check_image", "check_points", "to_gray"]
