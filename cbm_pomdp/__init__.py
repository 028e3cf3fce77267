"""cbm_pomdp: the maintenance decision layer (stage 3).

The Markov degradation model and costs (:mod:`cbm_pomdp.model`), posterior banks
(:mod:`cbm_pomdp.bank`), the policy and solver protocols (:mod:`cbm_pomdp.protocols`) and shared
result types (:mod:`cbm_pomdp.results`). Policies, exact and Monte Carlo renewal-reward evaluation,
the POMDP solvers and the LP bounds live in their own modules.
"""

from cbm_pomdp.bank import PosteriorBank, default_bank, synthetic_bank
from cbm_pomdp.model import FAULTS, STATE_NAMES, Action, CBMProblem, State
from cbm_pomdp.protocols import Policy, Solver
from cbm_pomdp.results import CBMWarning, Estimate, SolverError, SolveResult, Status

__all__ = [
    "FAULTS",
    "STATE_NAMES",
    "Action",
    "CBMProblem",
    "CBMWarning",
    "Estimate",
    "Policy",
    "PosteriorBank",
    "SolveResult",
    "Solver",
    "SolverError",
    "State",
    "Status",
    "default_bank",
    "synthetic_bank",
]
