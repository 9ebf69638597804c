"""ROMS: sequence matching by structured sparsity (seed 002, Zhang et al. 2016).

A query sequence ``B`` (m, s) of s frames is explained by grouped templates
``D`` (m, n) through a weight matrix ``A`` (n, s) minimising Eq. 8. The
sub-modules, one concept each:

- :mod:`~dynlcd.roms.core`: Eq. 8 (:func:`roms_objective`), Algorithm 1
  (:func:`solve_roms`, IRLS) and the cvxpy reference (:func:`solve_roms_cvxpy`);
- :mod:`~dynlcd.roms.certificate`: the duality gap that certifies how far an
  iterate is from the optimum (what ``converged`` means);
- :mod:`~dynlcd.roms.exact`: an active-set IRLS solver
  (:func:`solve_roms_active`: screening, active set, certified gap);
- :mod:`~dynlcd.roms.fast`: the fast certified solver the experiments call
  (:func:`solve_roms_fast`, ADMM through the map's m×m factor
  :class:`RomsMap`, stopped by the duality gap);
- :mod:`~dynlcd.roms.newton`: its second-order finish for one regulariser
  (projected Newton on the variational form of Eq. 8, every iterate
  certified by the same gap);
- :mod:`~dynlcd.roms.polish`: its second-order finish for both (Newton on
  Eq. 8 restricted to the ADMM's support, certified by the same gap);
- :mod:`~dynlcd.roms.decision`: the paper's decision rule and template update;
- :mod:`~dynlcd.roms.scores`: named score variants (``"paper"``,
  ``"diagonal"``) and the calibrated best − second-best confidence;
- :mod:`~dynlcd.roms.matching`: matching many query sequences against a map.
"""

from dynlcd.roms.certificate import Certificate, duality_gap, group_violation
from dynlcd.roms.core import (
    VARIANTS,
    RomsResult,
    check_groups,
    contiguous_groups,
    lambda_max,
    roms_objective,
    roms_objective_smoothed,
    solve_roms,
    solve_roms_cvxpy,
    variant_lambdas,
)
from dynlcd.roms.decision import detect_loop, group_scores, update_templates
from dynlcd.roms.exact import solve_roms_active
from dynlcd.roms.fast import RomsMap, solve_roms_fast
from dynlcd.roms.matching import (
    PRESETS,
    SOLVERS,
    RomsConfig,
    RomsMatch,
    SequenceMatches,
    evaluate_sequences,
    match_sequences,
    roms_match,
    score_names,
    wilson,
)
from dynlcd.roms.scores import (
    CONFIDENCES,
    SCORES,
    Decision,
    candidate_scores,
    decide,
    velocity_band,
)

__all__ = [
    "RomsResult", "RomsConfig", "PRESETS", "VARIANTS", "variant_lambdas", "check_groups", "contiguous_groups",
    "roms_objective", "lambda_max", "roms_objective_smoothed", "solve_roms", "solve_roms_cvxpy",
    "solve_roms_active", "solve_roms_fast", "RomsMap", "SOLVERS", "Certificate", "duality_gap", "group_violation", "group_scores", "detect_loop",
    "update_templates", "RomsMatch", "roms_match", "SequenceMatches", "match_sequences", "evaluate_sequences",
    "score_names", "wilson", "SCORES", "CONFIDENCES", "Decision", "candidate_scores", "decide", "velocity_band",
]
