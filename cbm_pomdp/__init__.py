"""cbm_pomdp: the maintenance decision layer (stage 3).

Subpackages by role (``docs/architecture.md`` has the diagram); dependencies point down this table
only, so there is no import cycle:

================ ==================================================================================
module           what it holds
================ ==================================================================================
``model``        :class:`CBMProblem` (named states in roles new/degraded/failed, any chain that
                 reaches failure, costs, inspection quality, objective), ``State``/``Action`` enums
``results``      :class:`Status`, :class:`SolveResult`, :class:`Estimate`, warnings and errors
``protocols``    the one :class:`Policy` protocol, the one :class:`Solver` protocol, the MC hook
``observe/``     posterior banks over any labels, observation sources (bank, confusion matrix,
                 none), the observation model, :class:`MaintenancePOMDP` (belief filter),
                 estimation of the transition matrix from histories (EM)
``policies/``    TBR, TBI, CBR0-2, RTF, oracle (``heuristics``); the POMDP belief policy; the grid
                 controller; their compiled belief kernels
``evaluation/``  exact renewal-reward evaluation, Monte Carlo (+ numba kernels), tau/eta optimisers,
                 several policies side by side (``compare``)
``solvers/``     the method registry (``registry``: :func:`solve`), Dinkelbach / renewal PBVI, the
                 grid LP bound, the information bounds, the combined certificate, finite-POMDP methods
``finite/``      the generic finite (PO)MDP toolkit: model, ``.pomdp``/``.alpha`` I/O, PBVI,
                 alpha-vector policy, Freudenthal grid, grid bounds, sparse MDP + LPs
``specs``        the policy-spec table (``tbr:tau=4``, ``cbr1:eta=0.4``, ``pomdp:file=...``)
``case``         a problem and its observations read from one config; the shipped examples
================ ==================================================================================

The names below import from :mod:`cbm_pomdp` directly; each is imported on first use
(:func:`__getattr__`), so that ``import cbm_pomdp`` and ``cbm --help`` stay fast.
"""

from __future__ import annotations

import importlib
import warnings

__all__ = [
    "CBR0",
    "CBR1",
    "EXAMPLES",
    "CBR2",
    "FAILED",
    "FAULTS",
    "SARSOP",
    "SOLUTION_PRESENT",
    "STATE_NAMES",
    "TBI",
    "TBR",
    "Action",
    "AlphaVectorPolicy",
    "CBMProblem",
    "CBMWarning",
    "CombinedBounds",
    "EMResult",
    "Estimate",
    "Evaluation",
    "FinitePOMDP",
    "FreudenthalGrid",
    "GridLP",
    "GridPolicy",
    "HSVI",
    "Histories",
    "InformationBounds",
    "MCEvaluation",
    "MaintenanceCase",
    "MaintenancePOMDP",
    "ObservationSource",
    "OptimizeResult",
    "Oracle",
    "ObservationModel",
    "PBVI",
    "POMDPPolicy",
    "Policy",
    "PomdpFormatError",
    "PosteriorBank",
    "RenewalHSVI",
    "RenewalPBVI",
    "RenewalSARSOP",
    "RunToFailure",
    "SolveResult",
    "Solver",
    "SolverError",
    "SparseMDP",
    "State",
    "Status",
    "average_cost_lp",
    "default_bank",
    "default_policies",
    "discounted_grid_bound",
    "discounted_lp",
    "estimate_transition",
    "evaluate",
    "evaluate_exact",
    "evaluate_mc",
    "example",
    "full_information",
    "grid_bound_table",
    "inspection_only",
    "load_case",
    "make_solver",
    "optimize",
    "parse_policy_spec",
    "read_alpha",
    "read_pomdp",
    "register_policy_kind",
    "simulate_cycles",
    "simulate_histories",
    "solve",
    "solve_cbm",
    "solve_grid_lp",
    "solve_mdp_lp",
    "synthetic_bank",
    "write_alpha",
    "write_pomdp",
]

#: Every public name -> its module, imported on first use (numpy, pandas, numba and cvxpy load with
#: them; ``cbm --help`` and the command line's start-up import none of them).
_LAZY = {
    "Action": "model",
    "AlphaVectorPolicy": "finite.alpha",
    "CBMProblem": "model",
    "CBMWarning": "results",
    "CBR0": "policies.heuristics",
    "CBR1": "policies.heuristics",
    "CBR2": "policies.heuristics",
    "EMResult": "observe.estimation",
    "Estimate": "results",
    "Evaluation": "evaluation.exact",
    "FAILED": "results",
    "FAULTS": "model",
    "FinitePOMDP": "finite.model",
    "Histories": "observe.estimation",
    "MaintenancePOMDP": "observe.belief",
    "ObservationModel": "observe.observation",
    "OptimizeResult": "evaluation.optimize",
    "Oracle": "policies.heuristics",
    "Policy": "protocols",
    "PomdpFormatError": "finite.pomdp_io",
    "PosteriorBank": "observe.bank",
    "RunToFailure": "policies.heuristics",
    "SOLUTION_PRESENT": "results",
    "STATE_NAMES": "model",
    "SolveResult": "results",
    "Solver": "protocols",
    "SolverError": "results",
    "State": "model",
    "Status": "results",
    "TBI": "policies.heuristics",
    "TBR": "policies.heuristics",
    "default_bank": "observe.bank",
    "estimate_transition": "observe.estimation",
    "evaluate_exact": "evaluation.exact",
    "optimize": "evaluation.optimize",
    "read_alpha": "finite.pomdp_io",
    "read_pomdp": "finite.pomdp_io",
    "simulate_histories": "observe.estimation",
    "synthetic_bank": "observe.bank",
    "write_alpha": "finite.pomdp_io",
    "write_pomdp": "finite.pomdp_io",
    "MCEvaluation": "evaluation.montecarlo", "evaluate_mc": "evaluation.montecarlo",
    "simulate_cycles": "evaluation.montecarlo",
    "evaluate": "evaluation.compare",
    "POMDPPolicy": "policies.belief_policy", "GridPolicy": "policies.grid_policy",
    "default_policies": "specs", "parse_policy_spec": "specs", "register_policy_kind": "specs",
    "PBVI": "finite.pbvi", "FreudenthalGrid": "finite.grid", "discounted_grid_bound": "finite.grid_bound",
    "SparseMDP": "finite.lp_mdp", "average_cost_lp": "finite.lp_mdp", "discounted_lp": "finite.lp_mdp",
    "solve_mdp_lp": "finite.lp_mdp",
    "solve": "solvers.registry", "make_solver": "solvers.registry", "solve_cbm": "solvers.registry",
    "RenewalPBVI": "solvers.pbvi", "RenewalHSVI": "solvers.hsvi_renewal", "RenewalSARSOP": "solvers.hsvi_renewal",
    "HSVI": "finite.hsvi", "SARSOP": "finite.hsvi", "GridLP": "solvers.grid_lp", "solve_grid_lp": "solvers.grid_lp",
    "grid_bound_table": "solvers.grid_lp", "CombinedBounds": "solvers.combined",
    "InformationBounds": "solvers.info_bounds", "full_information": "solvers.info_bounds",
    "inspection_only": "solvers.info_bounds",
    "EXAMPLES": "case", "MaintenanceCase": "case", "example": "case", "load_case": "case",
    "ObservationSource": "observe.source",
}
#: Former names -> (module, current name): still importable, with a DeprecationWarning.
_DEPRECATED = {"BeliefDynamics": ("observe.belief", "MaintenancePOMDP")}


def __dir__() -> list[str]:
    return sorted(__all__)


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(f"cbm_pomdp.{_LAZY[name]}"), name)
    if name in _DEPRECATED:
        module, new = _DEPRECATED[name]
        warnings.warn(f"cbm_pomdp.{name} is deprecated; use cbm_pomdp.{new}", DeprecationWarning, stacklevel=2)
        return getattr(importlib.import_module(f"cbm_pomdp.{module}"), new)
    raise AttributeError(f"module 'cbm_pomdp' has no attribute {name!r}")
