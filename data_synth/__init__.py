"""data_synth: a synthetic town with moving objects, in KITTI layout.

A separate package from :mod:`dynlcd`'s methods: the library below
:mod:`dynlcd.experiments` never imports it, and the two meet through files on
disk in the KITTI odometry layout. Only the experiments (and the command line)
call :func:`generate`; data_synth itself uses only dynlcd's file, cache,
format and worker helpers (book/conventions.md, "Layers").

>>> import data_synth
>>> root = data_synth.generate(data_synth.presets.get("town-loop", seed=1, frames=4))
>>> len((root / "poses" / "00.txt").read_text().splitlines())   # KITTI layout: one pose line per frame
4
>>> sorted(p.name for p in (root / "sequences" / "00").iterdir() if p.is_dir())[:4]
['dynamic_0', 'dynamic_2', 'image_0', 'image_2']
"""

from data_synth import presets
from data_synth._version import __version__
from data_synth.build import config_hash, default_cache_dir, generate
from data_synth.config import Appearance, CameraConfig, LidarConfig, SynthConfig, WorldConfig

__all__ = ["generate", "config_hash", "default_cache_dir", "presets", "SynthConfig", "CameraConfig", "LidarConfig", "Appearance", "WorldConfig",
           "__version__"]
