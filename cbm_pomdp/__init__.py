"""cbm_pomdp: the maintenance decision layer (stage 3).

The Markov degradation model and costs (:mod:`cbm_pomdp.model`), posterior banks
(:mod:`cbm_pomdp.observe.bank`), the policy and solver protocols (:mod:`cbm_pomdp.protocols`) and shared
result types (:mod:`cbm_pomdp.results`). Policies, exact and Monte Carlo renewal-reward evaluation,
the POMDP solvers and the LP bounds live in their own modules.
"""

from cbm_pomdp.evaluate.exact import Evaluation, evaluate, evaluate_exact
from cbm_pomdp.evaluate.optimize import OptimizeResult, optimize
from cbm_pomdp.finite.alpha import AlphaVectorPolicy
from cbm_pomdp.finite.model import FinitePOMDP
from cbm_pomdp.finite.pomdp_io import PomdpFormatError, read_alpha, read_pomdp, write_alpha, write_pomdp
from cbm_pomdp.model import FAULTS, STATE_NAMES, Action, CBMProblem, State
from cbm_pomdp.observe.bank import PosteriorBank, default_bank, synthetic_bank
from cbm_pomdp.observe.belief import BeliefDynamics
from cbm_pomdp.observe.estimation import EMResult, Histories, estimate_transition, simulate_histories
from cbm_pomdp.observe.observation import ObservationModel
from cbm_pomdp.policies.heuristics import (
    CBR0,
    CBR1,
    CBR2,
    TBI,
    TBR,
    Oracle,
    RunToFailure,
    default_policies,
    parse_policy_spec,
    register_policy_kind,
)
from cbm_pomdp.protocols import Policy, Solver
from cbm_pomdp.results import CBMWarning, Estimate, SolverError, SolveResult, Status

__all__ = [
    "CBR0",
    "CBR1",
    "CBR2",
    "TBI",
    "TBR",
    "Evaluation",
    "MCEvaluation",
    "OptimizeResult",
    "Oracle",
    "RunToFailure",
    "default_policies",
    "evaluate",
    "evaluate_exact",
    "evaluate_mc",
    "optimize",
    "parse_policy_spec",
    "register_policy_kind",
    "FAULTS",
    "STATE_NAMES",
    "Action",
    "AlphaVectorPolicy",
    "BeliefDynamics",
    "ObservationModel",
    "POMDPPolicy",
    "solve_cbm",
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
    "EMResult",
    "Histories",
    "estimate_transition",
    "simulate_histories",
    # LP bounds (lazy, see __getattr__)
    "FreudenthalGrid",
    "GridPolicy",
    "SparseMDP",
    "average_cost_lp",
    "discounted_grid_bound",
    "discounted_lp",
    "full_information",
    "grid_bound_table",
    "inspection_only",
    "solve_grid_lp",
    "solve_mdp_lp",
]

#: Lazily imported names of the LP bounds -> their module (cvxpy/numba load on first use).
_LAZY_LP = {
    "FreudenthalGrid": "finite.grid", "GridPolicy": "policies.grid_policy", "SparseMDP": "finite.lp_mdp",
    "average_cost_lp": "finite.lp_mdp", "discounted_grid_bound": "finite.grid_bound",
    "discounted_lp": "finite.lp_mdp", "full_information": "solve.info_bounds",
    "grid_bound_table": "solve.grid_lp", "inspection_only": "solve.info_bounds", "solve_grid_lp": "solve.grid_lp",
    "solve_mdp_lp": "finite.lp_mdp",
}


def __getattr__(name: str):
    # the Monte Carlo evaluator imports numba: loaded on first use, so `cbm --help` stays fast
    if name in ("evaluate_mc", "MCEvaluation"):
        from cbm_pomdp.evaluate import montecarlo

        return getattr(montecarlo, name)
    if name in ("solve_cbm", "POMDPPolicy"):  # the CBM POMDP solver compiles numba kernels: also lazy
        from cbm_pomdp.policies import belief_policy as pomdp_policy
        from cbm_pomdp.solve import registry as solvers

        return solvers.solve_cbm if name == "solve_cbm" else pomdp_policy.POMDPPolicy
    if name in _LAZY_LP:
        import importlib

        return getattr(importlib.import_module(f"cbm_pomdp.{_LAZY_LP[name]}"), name)
    raise AttributeError(f"module 'cbm_pomdp' has no attribute {name!r}")
