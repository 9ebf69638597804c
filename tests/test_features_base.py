"""dynlcd.features.base: the grey conversion against OpenCV's."""

from __future__ import annotations

import cv2
import numpy as np

from dynlcd.features.base import check_image, to_gray


def test_to_gray_equals_opencv_on_every_8_bit_colour():
    # all 2**24 RGB colours, as one 4096 x 4096 image
    v = np.arange(2**24, dtype=np.uint32)
    img = np.stack([(v >> 16) & 255, (v >> 8) & 255, v & 255], axis=-1).astype(np.uint8).reshape(4096, 4096, 3)
    ours = to_gray(img)
    assert ours.dtype == np.uint8
    np.testing.assert_array_equal(ours, cv2.cvtColor(img, cv2.COLOR_RGB2GRAY))


def test_to_gray_keeps_every_grey_level():
    g = np.repeat(np.arange(256, dtype=np.uint8)[:, None, None], 3, axis=2)  # (256, 1, 3): v, v, v
    assert to_gray(g)[:, 0].tolist() == list(range(256))
    # the float path keeps its dtype and is the ITU-R 601 sum
    f = check_image(g)
    np.testing.assert_allclose(to_gray(f)[:, 0], np.arange(256) / 255.0, atol=1e-6)
    assert to_gray(f).dtype == np.float32
    # other integer images are rounded, never truncated
    assert to_gray(g.astype(np.uint16) * 257)[:, 0].tolist() == [257 * k for k in range(256)]
