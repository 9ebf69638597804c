"""Write frames in the KITTI odometry layout (plus SemanticKITTI labels and dynamic masks).

::

    <root>/poses/NN.txt                      12 floats a line: camera-0 pose of frame i in frame 0
    <root>/sequences/NN/calib.txt            P0..P3 (3x4) and Tr (velodyne -> camera 0)
    <root>/sequences/NN/times.txt            frame times, seconds
    <root>/sequences/NN/image_0/NNNNNN.png   grey camera 0
    <root>/sequences/NN/image_2/NNNNNN.png   colour camera 2 (same optical centre as camera 0 here)
    <root>/sequences/NN/velodyne/NNNNNN.bin  float32 x y z reflectance
    <root>/sequences/NN/labels/NNNNNN.label  uint32: class (low 16 bits) | instance << 16
    <root>/sequences/NN/velodyne_time/NNNNNN.bin  float32 firing time of each point minus the frame time
    <root>/sequences/NN/dynamic_0/NNNNNN.png, dynamic_2/...  uint8, 255 = pixel on a moving object
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dynlcd._io import write_image_file

SUBDIRS = ("image_0", "image_2", "dynamic_0", "dynamic_2", "velodyne", "labels", "velodyne_time")


def _fmt(m: np.ndarray) -> str:
    return " ".join(f"{v:.12e}" for v in np.asarray(m, np.float64).ravel())


class KittiWriter:
    """Writes one sequence ``NN`` under ``root``."""

    def __init__(self, root: Path, sequence: int, images: bool = True, lidar: bool = True):
        self.root = Path(root)
        self.seq = f"{sequence:02d}"
        self.dir = self.root / "sequences" / self.seq
        self.images, self.lidar = images, lidar
        subs = [d for d in SUBDIRS if (images and ("image" in d or "dynamic" in d)) or
                (lidar and d in ("velodyne", "labels", "velodyne_time"))]
        for d in subs:
            (self.dir / d).mkdir(parents=True, exist_ok=True)
        (self.root / "poses").mkdir(parents=True, exist_ok=True)

    def write_calib(self, P0: np.ndarray, P1: np.ndarray, P2: np.ndarray, P3: np.ndarray, Tr: np.ndarray) -> None:
        lines = [f"P{i}: {_fmt(P)}" for i, P in enumerate((P0, P1, P2, P3))]
        lines.append(f"Tr: {_fmt(np.asarray(Tr)[:3, :4])}")
        (self.dir / "calib.txt").write_text("\n".join(lines) + "\n")

    def write_times(self, t: np.ndarray) -> None:
        (self.dir / "times.txt").write_text("".join(f"{v:.6e}\n" for v in t))

    def write_poses(self, poses: np.ndarray) -> None:
        from data_synth.trajectory import write_kitti_poses

        write_kitti_poses(self.root / "poses" / f"{self.seq}.txt", poses)

    def write_frame(self, i: int, *, rgb=None, grey=None, mask=None, points=None, labels=None, times=None) -> None:
        # PNGs are encoded by OpenCV and written by Python (the same bytes as cv2.imwrite, and
        # safe on any file name); the files go into generate()'s fresh private folder
        name = f"{i:06d}"
        if self.images:
            write_image_file(self.dir / "image_0" / f"{name}.png", grey, atomic=False)
            write_image_file(self.dir / "image_2" / f"{name}.png", np.ascontiguousarray(rgb[..., ::-1]), atomic=False)
            m = np.where(mask, 255, 0).astype(np.uint8)
            write_image_file(self.dir / "dynamic_0" / f"{name}.png", m, atomic=False)
            write_image_file(self.dir / "dynamic_2" / f"{name}.png", m, atomic=False)
        if self.lidar:
            np.ascontiguousarray(points, np.float32).tofile(self.dir / "velodyne" / f"{name}.bin")
            np.ascontiguousarray(labels, np.uint32).tofile(self.dir / "labels" / f"{name}.label")
            np.ascontiguousarray(times, np.float32).tofile(self.dir / "velodyne_time" / f"{name}.bin")


def read_calib(path) -> dict[str, np.ndarray]:
    """Read a KITTI calib.txt into {'P0'..'P3': (3, 4), 'Tr': (4, 4)}."""
    out = {}
    for line in Path(path).read_text().splitlines():
        if ":" not in line:
            continue
        k, v = line.split(":", 1)
        a = np.array(v.split(), np.float64)
        if k == "Tr":
            T = np.eye(4)
            T[:3, :4] = a.reshape(3, 4)
            out[k] = T
        else:
            out[k] = a.reshape(3, 4)
    return out
