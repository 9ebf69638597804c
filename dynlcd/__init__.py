"""dynlcd: loop-closure detection, reproduced.

A library companion to three loop-closure-detection papers: dynamic-object
suppression for camera + LiDAR retrieval, ROMS structured-sparsity sequence
matching, and fixed-partition SURF inside an RTAB-Map-style detector.
Heavy dependencies (torch, cvxpy, papermill) are imported by the modules that
need them, never at ``import dynlcd``.
"""

from dynlcd._version import __version__
from dynlcd.paths import data_root

__all__ = ["__version__", "data_root"]
