"""data_synth: a synthetic town with moving objects, in KITTI layout.

A separate package from :mod:`dynlcd`, which never imports it: the two meet
only through files on disk in the KITTI odometry layout.
"""

__version__ = "0.1.0"
