"""SURF's detector against an independent, straightforward port of OpenCV's fast-Hessian detector.

The port below is written for this test from the published algorithm
(opencv_contrib ``modules/xfeatures2d/src/surf.cpp``: ``resizeHaarPattern``,
``calcLayerDetAndTrace``, ``findMaximaInLayer``, ``interpolateKeypoint``,
``KeypointGreater``) as directly as Python allows: generic weighted box
patterns rounded with ``cvRound`` of float32 products, one sample row at a
time, the 26-neighbour comparison and the Newton step per candidate, in
loops. It shares no code with :mod:`dynlcd.features.surf`.
"""

from __future__ import annotations

import numpy as np
import pytest

from dynlcd.features import surf as S

# OpenCV's 9 x 9 patterns: (x0, y0, x1, y1, weight)
DX = [(0, 2, 3, 7, 1), (3, 2, 6, 7, -2), (6, 2, 9, 7, 1)]
DY = [(2, 0, 7, 3, 1), (2, 3, 7, 6, -2), (2, 6, 7, 9, 1)]
DXY = [(1, 1, 4, 4, 1), (5, 1, 8, 4, -1), (1, 5, 4, 8, -1), (5, 5, 8, 8, 1)]


def cv_round(v) -> int:
    return int(np.rint(np.float32(v)))  # round half to even, as the SSE conversion


def resize_pattern(src, new_size):
    ratio = np.float32(new_size) / np.float32(9)
    out = []
    for x0, y0, x1, y1, w in src:
        dx1, dy1 = cv_round(ratio * np.float32(x0)), cv_round(ratio * np.float32(y0))
        dx2, dy2 = cv_round(ratio * np.float32(x1)), cv_round(ratio * np.float32(y1))
        out.append((dx1, dy1, dx2, dy2, np.float32(w / np.float32((dx2 - dx1) * (dy2 - dy1)))))
    return out


def haar(sum_img, pattern, i0, j0):
    """calcHaarPattern for one sample row: origins (i0, j0 + k), k over the columns (float64 sums, float32 out)."""
    d = np.zeros(len(j0))
    for x1, y1, x2, y2, w in pattern:
        d += (sum_img[i0 + y1, j0 + x1] + sum_img[i0 + y2, j0 + x2]
              - sum_img[i0 + y2, j0 + x1] - sum_img[i0 + y1, j0 + x2]) * float(w)
    return d.astype(np.float32)


def layer_det_trace(sum_img, size, step, det, trace):
    rows, cols = sum_img.shape
    if size > rows - 1 or size > cols - 1:
        return
    dx, dy, dxy = resize_pattern(DX, size), resize_pattern(DY, size), resize_pattern(DXY, size)
    samples_i = 1 + (rows - 1 - size) // step
    samples_j = 1 + (cols - 1 - size) // step
    margin = (size // 2) // step
    j0 = np.arange(samples_j) * step
    for i in range(samples_i):
        a, b, c = haar(sum_img, dx, i * step, j0), haar(sum_img, dy, i * step, j0), haar(sum_img, dxy, i * step, j0)
        det[i + margin, margin:margin + samples_j] = a * b - np.float32(0.81) * c * c
        trace[i + margin, margin:margin + samples_j] = a + b


def interpolate(n9, dx, dy, ds):
    b = -np.array([(n9[1][5] - n9[1][3]) / 2, (n9[1][7] - n9[1][1]) / 2, (n9[2][4] - n9[0][4]) / 2], np.float64)
    A = np.array([
        [n9[1][3] - 2 * n9[1][4] + n9[1][5], (n9[1][8] - n9[1][6] - n9[1][2] + n9[1][0]) / 4,
         (n9[2][5] - n9[2][3] - n9[0][5] + n9[0][3]) / 4],
        [(n9[1][8] - n9[1][6] - n9[1][2] + n9[1][0]) / 4, n9[1][1] - 2 * n9[1][4] + n9[1][7],
         (n9[2][7] - n9[2][1] - n9[0][7] + n9[0][1]) / 4],
        [(n9[2][5] - n9[2][3] - n9[0][5] + n9[0][3]) / 4, (n9[2][7] - n9[2][1] - n9[0][7] + n9[0][1]) / 4,
         n9[0][4] - 2 * n9[1][4] + n9[2][4]]], np.float64)
    try:
        x = np.linalg.solve(A, b)
    except np.linalg.LinAlgError:
        return None
    if not (np.any(x != 0) and np.all(np.abs(x) <= 1)):
        return None
    return x[0] * dx, x[1] * dy, x[2] * ds


def fast_hessian(img, threshold, n_octaves=4, n_layers=3):
    """OpenCV's fastHessianDetector: keypoints (x, y, size, response, octave) sorted as KeypointGreater, and the layers."""
    sum_img = np.zeros((img.shape[0] + 1, img.shape[1] + 1), np.int64)
    sum_img[1:, 1:] = np.cumsum(np.cumsum(img.astype(np.int64), 0), 1)
    rows, cols = sum_img.shape
    layers = []
    for octave in range(n_octaves):
        step = 1 << octave
        for layer in range(n_layers + 2):
            size = (9 + 6 * layer) << octave
            det = np.zeros(((rows - 1) // step, (cols - 1) // step), np.float32)
            trace = np.zeros_like(det)
            layer_det_trace(sum_img, size, step, det, trace)
            layers.append(dict(octave=octave, layer=layer, size=size, step=step, det=det, trace=trace))
    kps = []
    per = n_layers + 2
    for octave in range(n_octaves):
        for layer in range(1, n_layers + 1):
            lo, mid, hi = layers[octave * per + layer - 1], layers[octave * per + layer], layers[octave * per + layer + 1]
            size, step = mid["size"], mid["step"]
            layer_rows, layer_cols = (rows - 1) // step, (cols - 1) // step
            margin = (hi["size"] // 2) // step + 1
            for i in range(margin, layer_rows - margin):
                for j in range(margin, layer_cols - margin):
                    val0 = mid["det"][i, j]
                    if not val0 > np.float32(threshold):
                        continue
                    n9 = [L["det"][i - 1:i + 2, j - 1:j + 2].ravel().astype(np.float64) for L in (lo, mid, hi)]
                    others = np.concatenate([n9[0], np.delete(n9[1], 4), n9[2]])
                    if not np.all(val0 > others):
                        continue
                    sum_i = step * (i - (size // 2) // step)
                    sum_j = step * (j - (size // 2) // step)
                    cy, cx = sum_i + (size - 1) * 0.5, sum_j + (size - 1) * 0.5
                    moved = interpolate(n9, step, step, size - lo["size"])
                    if moved is None:
                        continue
                    kps.append((cx + moved[0], cy + moved[1], float(np.rint(size + moved[2])), float(val0), octave))
    kps.sort(key=lambda k: (-k[3], -k[2], -k[4], -k[1], k[0]))
    return kps, layers


def _images():
    import cv2

    rng = np.random.default_rng(3)
    tex = cv2.GaussianBlur(rng.random((120, 160)).astype(np.float32), (0, 0), 1.5)
    yield "texture", np.uint8(np.rint(255 * (tex - tex.min()) / (tex.max() - tex.min())))
    from dynlcd.paths import data_root

    root = data_root()
    p = root / "kitti/odometry/dataset/sequences/00/image_0/000000.png" if root is not None else None
    if p is not None and p.is_file():
        img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        yield "KITTI 00/000000, 240 x 160 crop", img[100:260, 300:540]


@pytest.mark.parametrize("layers", [3, 2])
def test_detector_agrees_with_a_straight_port_of_opencv(layers):
    for name, img in _images():
        port, port_layers = fast_hessian(img, 100.0, n_layers=layers)
        cfg = S.SurfConfig(hessian_threshold=100.0, n_octave_layers=layers)
        # Hessian responses of every computed layer, to 1e-5 of the layer's largest
        ours = S.hessian_responses(S.gray255(img), cfg)
        for L in port_layers:
            if L["octave"] >= len(ours):
                assert not L["det"].any(), name
                continue
            got = ours[L["octave"]]["det"][L["layer"]]
            scale = max(float(np.abs(L["det"]).max()), 1.0)
            assert np.abs(got - L["det"]).max() <= 1e-5 * scale, (name, L["size"])
            assert np.array_equal(np.sign(ours[L["octave"]]["trace"][L["layer"]]), np.sign(L["trace"])), name
        # keypoints: within 1 px (and the same filter side) for at least 90 % of the port's, responses to 1e-5
        xy, scale, resp, _ = S.detect(S.gray255(img), cfg)
        size = np.rint(scale * 9 / 1.2)
        assert len(port) > 20, name
        hits, close = 0, 0
        for x, y, sz, r, _ in port:
            d = np.hypot(xy[:, 0] - x, xy[:, 1] - y)
            k = int(np.argmin(d))
            if d[k] <= 1.0 and size[k] == sz:
                hits += 1
                close += abs(resp[k] - r) <= 1e-5 * abs(r)
        assert hits >= 0.9 * len(port), (name, hits, len(port))
        assert close >= 0.9 * len(port), (name, close, len(port))
        assert abs(len(xy) - len(port)) <= 0.1 * len(port), (name, len(xy), len(port))
