"""Per-feature dynamic probability: seed 001, Eq. 1-10 (Sections 2.2-2.3).

Two cues say whether a local feature lies on a moving object:

- **cross-path consistency** (Eq. 1-2): the descriptor of a BEV cell and the
  descriptor of the image location it projects to should point the same way
  on static structure; ``S1 = (1 - U) / 2`` with ``U`` their cosine;
- **BEV persistence** (Eq. 3-5): a world-fixed grid cell that is hit every
  time it is in view is static; ``S2 = 1 - H / (M + c)`` with decayed hit and
  exposure counts ``H``, ``M`` read *before* this frame's update.

Each cue is mapped to a per-frame rank probability (Eq. 6), smoothed over time
per world cell (Eq. 7), and the two are fused as pseudo-counts in a
Beta-Bernoulli posterior (Eq. 8-10) whose mean ``q`` is the dynamic
probability; ``w = 1 - q`` is the soft weight on the descriptor.

:class:`DynamicSuppressor` is the stateful per-sequence pipeline; the
functions and small classes above it are the equations, usable on their own.

Interpretation choices (see the book's page "Conventions and choices",
``book/conventions.md``):

- the persistence grid is world-fixed (features are placed with the frame's
  pose), and a cell's exposure count only grows in frames where the cell is
  inside the sensor's field of view;
- the information strengths ``R_x`` and ``R_o`` are proportions; the paper
  uses them as pseudo sample sizes directly (``strength_scale = 1``, preset
  ``"literal"``), which moves a Beta(1, 1) prior very little, so the scale is a
  parameter;
- initialising both ``H`` and ``M`` to 0.5 (as written) makes the first
  reading ``p_enduring = 1``, i.e. *static*, not neutral; ``init_exposure``
  lets ``M`` start elsewhere (1.0 gives a neutral 0.5).

The package is split by layer: :mod:`dynlcd.dynamics.equations` (Eq. 1-10),
:mod:`dynlcd.dynamics.suppressor` (:class:`DynamicSuppressor`) and
:mod:`dynlcd.dynamics.evaluation` (the cues on a sequence), and
:mod:`dynlcd.dynamics.tracks` (persistence smoothed per feature track, the
practitioner's alternative to the per-cell Eq. 7); every name is re-exported
here.
"""

from __future__ import annotations

from dynlcd.dynamics.equations import (
    VARIANTS,
    CrossModalProjection,
    Ema,
    PersistenceGrid,
    beta_fusion,
    check_rigid,
    cross_path_score,
    l2_normalize,
    rank_ecdf,
    s2_from_counts,
    soft_weight,
)
from dynlcd.dynamics.evaluation import (
    EXPOSURES,
    GROUND_Z,
    HITS,
    STRUCTURE_HEIGHT,
    CrossPathSample,
    FrameResult,
    _frame_maps,  # noqa: F401  (used by dynlcd.experiments.cues)
    auc_table,
    moving_features,
    replay,
    replay_tracks,
    run_sequence,
    sample_cross_path,
)
from dynlcd.dynamics.suppressor import (
    SUPPRESSOR_PRESETS,
    DynamicSuppressor,
    SuppressorConfig,
    SuppressorOutput,
)
from dynlcd.dynamics.tracks import TRACK_PRESETS, TrackConfig, TrackPersistence, associate

__all__ = [
    "l2_normalize",
    "cross_path_score",
    "PersistenceGrid",
    "s2_from_counts",
    "rank_ecdf",
    "Ema",
    "beta_fusion",
    "soft_weight",
    "CrossModalProjection",
    "VARIANTS",
    "SuppressorConfig",
    "SuppressorOutput",
    "DynamicSuppressor",
    "check_rigid",
    "CrossPathSample",
    "sample_cross_path",
    "moving_features",
    "FrameResult",
    "run_sequence",
    "replay",
    "replay_tracks",
    "associate",
    "TrackConfig",
    "TrackPersistence",
    "TRACK_PRESETS",
    "auc_table",
    "SUPPRESSOR_PRESETS",
    "HITS",
    "EXPOSURES",
    "GROUND_Z",
    "STRUCTURE_HEIGHT",
]
