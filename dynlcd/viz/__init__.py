"""Plotting helpers for the notebooks.

Every figure of the book is drawn here so notebooks stay short and figures
look alike. One submodule per area; everything is re-exported here, so a
notebook writes ``from dynlcd import viz; viz.plot_trajectory(...)``.
matplotlib is imported inside each function, never at import time.
"""

from dynlcd.viz.core import *  # noqa: F403
from dynlcd.viz.diagnosis import *  # noqa: F403
from dynlcd.viz.dynamics import *  # noqa: F403
from dynlcd.viz.evaluation import *  # noqa: F403
from dynlcd.viz.features import *  # noqa: F403
from dynlcd.viz.gallery import *  # noqa: F403
from dynlcd.viz.paired import *  # noqa: F403
from dynlcd.viz.retrieval import *  # noqa: F403
from dynlcd.viz.roms import *  # noqa: F403
from dynlcd.viz.surf import *  # noqa: F403
from dynlcd.viz.world import *  # noqa: F403
