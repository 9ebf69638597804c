"""Seed 004, Sec. 3.2: our SURF checked piece by piece, then beside OpenCV's SIFT and ORB.

- Eq. 2 on a quadratic image, where every box filter returns a hand count;
- the Gaussian scale each box filter stands for (second moment) and where
  det(H) peaks on Gaussian blobs;
- keypoint counts on real KITTI frames in OpenCV's threshold units, beside
  SIFT's;
- repeatability and matching score under known homographies and
  photometric changes (:mod:`dynlcd.features.evaluation`);
- the time of one extraction beside OpenCV SIFT, in the same process (the
  640x480 benchmark is ``benchmarks/surf_speed.py``).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

import numpy as np

from dynlcd._presets import Presets
from dynlcd.experiments._base import KITTI, Table, cached, data_inputs, resolve_conf

__all__ = ["Conf", "confs", "main", "Result", "METHODS", "change_image", "load_frames", "verdicts", "result_box"]

#: Methods compared: ours (SURF, U-SURF) and OpenCV's SIFT and ORB (1000 features).
METHODS = ("ours SURF", "ours U-SURF", "OpenCV SIFT", "OpenCV ORB")


@dataclass(frozen=True)
class Conf:
    """Settings of the SURF checks.

    Attributes
    ----------
    data_root : str, optional
        Real-data folder (KITTI 00 ``image_0`` frames); without it a smooth
        synthetic texture stands in.
    kitti_frames : tuple of int
        Frames used (the data holds 0-4).
    crop_width : int
        Central crop of the 1241-pixel-wide frames.
    rotations, scales, viewpoints, blurs, gains : tuple of float
        The changes (degrees, zoom factors, perspective strength, Gaussian
        sigma in pixels, intensity gain).
    tol : float
        Pixels within which a keypoint is repeated / a match is right.
    threshold : float
        Our Hessian threshold (OpenCV's units; OpenCV's default 100).
    """

    data_root: str | None = None
    kitti_frames: tuple = (0, 2, 4)
    crop_width: int = 640
    rotations: tuple = (0, 15, 30, 45, 60, 90, 135, 180)
    scales: tuple = (0.5, 0.7, 0.85, 1.25, 1.5, 2.0)
    viewpoints: tuple = (0.1, 0.2, 0.3, 0.4, 0.5)
    blurs: tuple = (1.0, 2.0, 3.0, 4.0)
    gains: tuple = (0.4, 0.6, 0.8, 1.3, 1.6)
    tol: float = 2.5
    threshold: float = 100.0


confs = Presets("surf_checks experiment", {
    "smoke": Conf(kitti_frames=(0,), rotations=(0, 45), scales=(1.5,), viewpoints=(0.3,), blurs=(2.0,), gains=(0.5,)),
    "full": Conf(),
})


@dataclass
class Result:
    """What the page shows.

    Attributes
    ----------
    eq2 : dict
        ``det`` on the quadratic (interior mean), ``by_hand`` and the spread.
    sigmas : Table
        Per filter side ``L``: nominal ``s = 1.2 L / 9`` and second-moment sigma.
    blobs : Table
        Per blob sigma ``b``: the scale where det(H) peaks, over ``b``.
    counts : Table
        Keypoints per frame: ours at 100 and 500 (OpenCV units), ours at
        2,900 (what the former whole-filter normalisation's 100 amounted
        to), OpenCV SIFT.
    curves : Table
        One row per (change, value, method): repeatability and matching score.
    timing : dict
        CPU seconds of one extraction (one thread, best of 3, in turns): ours SURF, OpenCV SIFT; the image
        size, the clock and the load average.
    source : str
        What the frames are.
    conf : Conf
    """

    eq2: dict
    sigmas: Table
    blobs: Table
    counts: Table
    curves: Table
    timing: dict
    source: str
    conf: Conf | None = None


def load_frames(conf: Conf):
    """(list of uint8 frames, description): KITTI 00 crops, or a synthetic texture without the data."""
    import cv2

    from dynlcd import paths

    root = paths.data_root(conf.data_root)
    kdir = root / "kitti/odometry/dataset/sequences/00/image_0" if root is not None else None
    if kdir is not None and kdir.is_dir():
        out = []
        for i in conf.kitti_frames:
            im = cv2.imread(str(kdir / f"{i:06d}.png"), cv2.IMREAD_GRAYSCALE)
            if im is None:
                raise ValueError(f"kitti_frames: frame {i} not found in {kdir}")
            x0 = max(0, (im.shape[1] - conf.crop_width) // 2)
            out.append(np.ascontiguousarray(im[:, x0:x0 + conf.crop_width]))
        return out, f"KITTI 00 image_0 frames {list(conf.kitti_frames)}, central {conf.crop_width} px crop"
    rng = np.random.default_rng(0)
    tex = cv2.GaussianBlur(rng.random((376, conf.crop_width)).astype(np.float32), (0, 0), 3.0)
    return [np.uint8(255 * (tex - tex.min()) / (tex.max() - tex.min()))], "synthetic blurred-noise texture"


def change_image(im: np.ndarray, kind: str, value: float):
    """(changed image, homography from ``im`` to it) for one named change."""
    import cv2

    from dynlcd.features.evaluation import warp_homography

    h, w = im.shape
    if kind in ("rotation", "scale", "viewpoint"):
        H = warp_homography(kind, value, im.shape)
        return cv2.warpPerspective(im, H, (w, h), flags=cv2.INTER_LINEAR), H
    if kind == "blur":
        return cv2.GaussianBlur(im, (0, 0), value), np.eye(3)
    if kind == "gain":
        return np.uint8(np.clip(im.astype(np.float32) * value, 0, 255)), np.eye(3)
    raise ValueError(f"kind: expected rotation, scale, viewpoint, blur or gain, got {kind!r}")


def _extractor(name: str, threshold: float):
    import cv2

    from dynlcd.features.base import Features
    from dynlcd.features.surf import Surf

    if name == "ours SURF":
        return Surf(hessian_threshold=threshold).extract
    if name == "ours U-SURF":
        return Surf("usurf", hessian_threshold=threshold).extract
    det = cv2.SIFT_create() if name == "OpenCV SIFT" else cv2.ORB_create(1000)  # type: ignore[attr-defined]  # not in the stubs

    def run(im):
        kp, d = det.detectAndCompute(im, None)
        if d is None:
            return Features(np.zeros((0, 2), np.float32), np.zeros((0, 32), np.float32), np.zeros(0, np.float32))
        return Features(np.asarray([k.pt for k in kp], np.float32).reshape(-1, 2), d.astype(np.float32),
                        np.ones(len(kp), np.float32))

    return run


def _eq2():
    from dynlcd.features.surf import SurfConfig, filter_boxes, hessian_responses

    y, x = np.mgrid[0:96, 0:96].astype(float)
    out = hessian_responses((x - 48.0) ** 2 + (y - 48.0) ** 2, SurfConfig(n_octaves=2, n_octave_layers=2))
    det9 = out[0]["det"][0][40:56, 40:56]
    sig = []
    for o in out:
        c = 48 // o["step"]
        for L, det in zip(o["sizes"], o["det"], strict=True):
            b = filter_boxes(int(L))
            area = b["third"] * (b["band"][1] - b["band"][0])  # one lobe of Dyy
            # back to the whole-filter normalisation (box sum / L^2), where D_yy on y^2 = 2 sigma^2
            moment = float(det[c, c]) ** 0.5 * area / (L * L)
            sig.append(dict(L=int(L), nominal=1.2 * L / 9, second_moment_sigma=float(np.sqrt(moment / 2))))
    uniq = {r["L"]: r for r in sig}
    return dict(det=float(det9.mean()), by_hand=(270 / 15) ** 2, spread=float(det9.std())), Table(
        uniq[k] for k in sorted(uniq))


def _blobs():
    from dynlcd.features.surf import SurfConfig, hessian_responses

    rows = []
    for b in (4.0, 6.0, 8.0):
        yy, xx = np.mgrid[0:200, 0:200]
        img = 255 * (0.2 + 0.6 * np.exp(-((xx - 100) ** 2 + (yy - 100) ** 2) / (2 * b * b)))
        o = hessian_responses(img, SurfConfig(n_octaves=1, n_octave_layers=14))[0]
        s = 1.2 * o["sizes"] / 9
        d = o["det"][:, 100, 100]
        rows.append(dict(blob_sigma=b, peak_scale=float(s[np.argmax(d)]), ratio=float(s[np.argmax(d)] / b),
                         scales=s.tolist(), det=d.tolist()))
    return Table(rows)


def _counts(frames):
    import cv2

    from dynlcd.features.surf import Surf

    rows = []
    for i, im in enumerate(frames):
        rows.append(dict(frame=i, ours_100=len(Surf(hessian_threshold=100).extract(im)),
                         ours_500=len(Surf(hessian_threshold=500).extract(im)),
                         ours_2900=len(Surf(hessian_threshold=2900).extract(im)),
                         sift=len(cv2.SIFT_create().detect(im, None))))  # type: ignore[attr-defined]
    return Table(rows)


def _curves(conf: Conf, frames):
    from dynlcd.features.evaluation import matching_score, repeatability

    methods = {m: _extractor(m, conf.threshold) for m in METHODS}
    base = {m: [f(im) for im in frames] for m, f in methods.items()}
    rows = []
    for kind, values in (("rotation", conf.rotations), ("scale", conf.scales), ("viewpoint", conf.viewpoints),
                         ("blur", conf.blurs), ("gain", conf.gains)):
        for v in values:
            changed = [change_image(im, kind, v) for im in frames]
            for m, f in methods.items():
                r, s = [], []
                for im, fa, (w_im, H) in zip(frames, base[m], changed, strict=True):
                    fb = f(w_im)
                    r.append(repeatability(fa.keypoints, fb.keypoints, H, im.shape, w_im.shape, conf.tol))
                    s.append(matching_score(fa, fb, H, im.shape, w_im.shape, conf.tol))
                rows.append(dict(change=kind, value=float(v), method=m, repeatability=float(np.nanmean(r)),
                                 matching_score=float(np.nanmean(s))))
    return Table(rows)


def _timing(conf: Conf, im):
    import cv2

    from dynlcd.features.surf import Surf

    surf = Surf(hessian_threshold=conf.threshold)
    sift = cv2.SIFT_create()  # type: ignore[attr-defined]
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)  # CPU time of one thread each, interleaved so that a load change hits both
    try:
        best = {"ours": np.inf, "sift": np.inf}
        for _ in range(3):
            for name, fn in (("ours", lambda: surf.extract(im)), ("sift", lambda: sift.detectAndCompute(im, None))):
                t0 = time.process_time()
                fn()
                best[name] = min(best[name], time.process_time() - t0)
    finally:
        cv2.setNumThreads(threads)
    return dict(best, shape=list(im.shape), clock="CPU (process_time), one thread", load=os.getloadavg()[0])


def main(conf: Conf | str = "smoke", *, cache_dir: str | os.PathLike | None = None, progress: bool = False,
         use_cache: bool = True, **overrides) -> Result:
    """Run every check (the timing is measured afresh each call; the rest is cached)."""
    conf = resolve_conf(conf, confs, **overrides)
    frames, source = load_frames(conf)

    def compute():
        eq2, sigmas = _eq2()
        return dict(eq2=eq2, sigmas=sigmas, blobs=_blobs(), counts=_counts(frames), curves=_curves(conf, frames))

    read = data_inputs(conf.data_root, *(f"{KITTI}/sequences/00/image_0/{i:06d}.png" for i in conf.kitti_frames))
    out = cached("seed004_surf_checks", conf, compute, inputs=read, cache_dir=cache_dir, use_cache=use_cache,
                 extra=[source])
    return Result(out["eq2"], Table(out["sigmas"]), Table(out["blobs"]), Table(out["counts"]), Table(out["curves"]),
                  _timing(conf, frames[0]), source, conf)


def _rotation(result: Result) -> float:
    """The rotation the orientation claim is read at: 45 degrees when tried, else the middle one."""
    rots = sorted({r["value"] for r in result.curves if r["change"] == "rotation"})
    return 45.0 if 45.0 in rots else float(rots[len(rots) // 2])


def verdicts(result: Result) -> list[dict]:
    """The page's claims (keyword arguments of :func:`dynlcd.scorecard.claim`), one rule each.

    - Eq. 2: reproduced when det(H) on the quadratic equals the hand count to 1e-6.
    - The L x L box filter stands for sigma = 1.2 L / 9 (L = 9, 27): reproduced
      within 10 % of the second-moment sigma.
    - Orientation: reproduced when the matching score at the claim's rotation
      beats U-SURF's by more than 0.2.
    - "Fast": reproduced when one extraction takes less CPU time than OpenCV
      SIFT's on the same image; otherwise not reproducible here (numpy
      against C++: the claim is about implementations in one language).
    """
    from dynlcd import scorecard

    e = result.eq2
    ok2 = abs(e["det"] - e["by_hand"]) < 1e-6
    out = [dict(paper="004", item="Eq. 2, det(H_approx) = Dxx Dyy - (0.9 Dxy)^2 on box filters",
                paper_value=scorecard.paper_value("004", "Eq. 2, det(H) with box filters"),
                ours=f"{e['det']:.4f} = (270/15)^2 by hand", data="synthetic quadratic image x^2 + y^2",
                settings="9x9 filter, interior pixels, each box over its own area (OpenCV units)",
                status="reproduced" if ok2 else "differs", why="" if ok2 else "box-filter value differs from the hand count")]
    eff = {r["L"]: r["second_moment_sigma"] for r in result.sigmas}
    for L, nominal in ((9, 1.2), (27, 3.6)):
        if L not in eff:
            continue
        rel = abs(eff[L] - nominal) / nominal
        out.append(dict(paper="004", item=f"Sec. 3.2, {L}x{L} box filter approximates sigma = {nominal}",
                        paper_value=f"sigma = {nominal}", ours=f"second-moment sigma = {eff[L]:.2f} ({100 * rel:.0f} % off)",
                        data="synthetic quadratic image", settings=f"L = {L}, OpenCV's boxes, moment of Dyy on y^2",
                        status="reproduced" if rel <= 0.10 else "differs",
                        why="" if rel <= 0.10 else "the lobes' extent across the derivative makes the box filter wider "
                                                   "than 1.2 L / 9 in the second-moment sense"))
    rot = _rotation(result)
    msc = {(r["change"], r["value"], r["method"]): r["matching_score"] for r in result.curves}
    ours, up = msc[("rotation", rot, "ours SURF")], msc[("rotation", rot, "ours U-SURF")]
    ok = ours > up + 0.2
    out.append(dict(paper="004", item="Sec. 3.2, orientation assignment makes the descriptor rotation invariant",
                    paper_value=scorecard.paper_value("004", "Sec. 3.2, rotation-invariant SURF orientation"),
                    ours=f"matching score at {rot:g} deg: {ours:.2f} (U-SURF {up:.2f})", data=result.source,
                    settings="threshold 100 (OpenCV units), OpenCV's SURF_create layout (4 octaves, 3 layers)",
                    status="reproduced" if ok else "differs", why="" if ok else "oriented SURF not clearly better than U-SURF"))
    t = result.timing
    ratio = t["ours"] / t["sift"]
    fast = ratio < 1
    out.append(dict(paper="004", item="Sec. 3.2, SURF finds correspondences 'in a fast way'",
                    paper_value=scorecard.paper_value("004", "Sec. 3.2, SURF is fast"),
                    ours=f"{ratio:.2f}x the CPU time of OpenCV SIFT", data=result.source,
                    settings=f"one {t['shape'][1]}x{t['shape'][0]} image, {t.get('clock', 'wall clock')}, best of 3, "
                             f"load {t.get('load', float('nan')):.1f}",
                    status="reproduced" if fast else "not reproducible here",
                    why="" if fast else "our SURF is vectorised numpy, OpenCV's SIFT optimised C++: the speed claim is "
                                        "about implementations in the same language"))
    return out


def result_box(result: Result) -> str:
    """The page's opening (numbers from the result, statuses from :func:`verdicts`)."""
    c0 = result.counts[0]
    t = result.timing
    lines = [f"**Eq. 2** on a quadratic image equals the hand count ({result.eq2['det']:.3f} vs "
             f"{result.eq2['by_hand']:.3f}, OpenCV's units: each box divided by its own area). **Keypoints** on the "
             f"first frame ({result.source}): ours {c0['ours_100']} at OpenCV's default threshold 100 (OpenCV's "
             f"`SURF_create` layout: 4 octaves, 3 layers), OpenCV SIFT {c0['sift']}. **Speed:** "
             f"{t['ours'] / t['sift']:.2f}x OpenCV SIFT's CPU time on this {t['shape'][1]}x{t['shape'][0]} image."]
    from dynlcd.experiments._pages import result_admonition

    return result_admonition(lines, verdicts(result))
