"""data_synth: a synthetic town with moving objects, in KITTI layout.

A separate package from :mod:`dynlcd`, which never imports it: the two meet
only through files on disk in the KITTI odometry layout.

>>> import data_synth
>>> root = data_synth.generate(data_synth.presets.get("town-loop", seed=1, frames=300))
"""

__version__ = "0.4.0"

from data_synth import presets
from data_synth.build import config_hash, default_cache_dir, generate
from data_synth.config import Appearance, CameraConfig, LidarConfig, SynthConfig, WorldConfig

__all__ = ["generate", "config_hash", "default_cache_dir", "presets", "SynthConfig", "CameraConfig", "LidarConfig", "Appearance", "WorldConfig",
           "__version__"]
