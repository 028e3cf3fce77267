"""cbm_pomdp: the maintenance decision layer (stage 3).

The Markov degradation model and costs (:mod:`cbm_pomdp.model`), posterior banks
(:mod:`cbm_pomdp.bank`), the policy and solver protocols (:mod:`cbm_pomdp.protocols`) and shared
result types (:mod:`cbm_pomdp.results`). Policies, exact and Monte Carlo renewal-reward evaluation,
the POMDP solvers and the LP bounds live in their own modules.
"""

from cbm_pomdp.alpha import AlphaVectorPolicy
from cbm_pomdp.bank import PosteriorBank, default_bank, synthetic_bank
from cbm_pomdp.finite import FinitePOMDP
from cbm_pomdp.model import FAULTS, STATE_NAMES, Action, CBMProblem, State
from cbm_pomdp.pomdp_io import PomdpFormatError, read_alpha, read_pomdp, write_alpha, write_pomdp
from cbm_pomdp.protocols import Policy, Solver
from cbm_pomdp.results import CBMWarning, Estimate, SolverError, SolveResult, Status

__all__ = [
    "FAULTS",
    "STATE_NAMES",
    "Action",
    "AlphaVectorPolicy",
    "CBMProblem",
    "CBMWarning",
    "Estimate",
    "FinitePOMDP",
    "Policy",
    "PomdpFormatError",
    "PosteriorBank",
    "SolveResult",
    "Solver",
    "SolverError",
    "State",
    "Status",
    "default_bank",
    "read_alpha",
    "read_pomdp",
    "synthetic_bank",
    "write_alpha",
    "write_pomdp",
]
