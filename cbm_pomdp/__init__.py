"""cbm_pomdp: the maintenance decision layer (stage 3).

The way in
----------
One problem object and three functions (:mod:`cbm_pomdp.api`)::

    import cbm_pomdp as cp

    case = cp.load_case("my_config.toml")          # or cp.example("pump"), cp.load_case() (the paper's)
    table = cp.evaluate(case, ["tbr:tau=4", "cbr1:eta=0.4", "oracle"])          # DataFrame, one row each
    best = cp.optimize(case, "cbr1")                                              # OptimizeResult
    result = cp.solve(case, "pbvi", rel_gap=1e-3, time_limit=60)                  # SolveResult
    tiger = cp.solve(cp.read_pomdp("tiger.95.POMDP"), "auto", abs_gap=1e-3)       # any finite POMDP

* :class:`MaintenanceCase` binds the problem (:class:`CBMProblem`), its observations (the posterior
  bank, bound to the problem's states) and its belief model (:class:`MaintenancePOMDP`, built once on
  first use: ``case.pomdp``). :func:`load_case` reads one from a config, :func:`example` gives a
  shipped one, :meth:`MaintenanceCase.from_problem` wraps a problem and a bank.
* :func:`solve` takes a case, a :class:`MaintenancePOMDP` or a :class:`FinitePOMDP`; ``method`` picks
  the solver from the registry (:data:`METHODS`: ``auto``, ``pbvi``, ``hsvi``, ``sarsop``, ``lp-mdp``,
  ``grid-lp``, ``all``) and the keyword settings are its fields (:func:`solver_settings`), checked when
  the solver is built; an unknown setting is refused with one line naming it. Every method returns
  the same :class:`SolveResult`.
* :func:`evaluate` (``method="exact"`` or ``"mc"``) returns one row per policy; policies are objects
  (:class:`TBR`, :class:`CBR1`, :class:`POMDPPolicy`, ...) or specs (:func:`parse_policy_spec`).
* :func:`optimize` finds the exact optimum of a one-parameter family (``tbr``, ``tbi``, ``cbr1``,
  ``cbr2``).

The solver classes (:class:`RenewalPBVI`, :class:`HSVI`, ...) are the registry's configurations: frozen
dataclasses of settings with ``solve(model)``; ``solve(case, "pbvi", **settings)`` builds and runs one.

Subpackages by role (``docs/architecture.md`` has the diagram); each module imports only those above
it in this table, so there is no import cycle:

================ ==================================================================================
module           what it holds
================ ==================================================================================
``model``        :class:`CBMProblem` (named states in roles new/degraded/failed, any chain that
                 reaches failure, costs, inspection quality, objective), ``State``/``Action`` enums
``results``      :class:`Status`, :class:`SolveResult`, :class:`Estimate`, warnings and errors
``protocols``    the one :class:`Policy` protocol, the one :class:`Solver` protocol, the MC hook
``finite/``      the generic finite (PO)MDP toolkit: model, ``.pomdp``/``.alpha`` I/O, PBVI, HSVI,
                 alpha-vector policy, Freudenthal grid, grid bounds, sparse MDP + LPs
``observe/``     posterior banks over any labels, observation sources (bank, confusion matrix,
                 none), the observation model, :class:`MaintenancePOMDP` (belief filter),
                 estimation of the transition matrix from histories (EM), maintenance logs, fits
``policies/``    TBR, TBI, CBR0-2, RTF, oracle (``heuristics``); the POMDP belief policy; the grid
                 controller; explanations; fleet decisions; their compiled belief kernels
``evaluation/``  exact renewal-reward evaluation, Monte Carlo (+ numba kernels), tau/eta optimisers
``solvers/``     the method registry (``registry``), Dinkelbach / renewal PBVI, HSVI, SARSOP, the
                 grid LP bound, the information bounds, the combined certificate, discounted and
                 finite-POMDP methods
``specs``        the policy-spec table (``tbr:tau=4``, ``cbr1:eta=0.4``, ``pomdp:file=...``)
``maintenance_chain`` the maintenance chain as a flat finite POMDP (``.pomdp`` export)
``case``         :class:`MaintenanceCase`: a problem, its observations and belief model, bound once;
                 read from one config; the shipped examples
``api``          the way in: :func:`solve`, :func:`evaluate`, :func:`optimize`
================ ==================================================================================

The names below import from :mod:`cbm_pomdp` directly; each is imported on first use
(:func:`__getattr__`), so that ``import cbm_pomdp`` and ``cbm --help`` stay fast.
"""

from __future__ import annotations

import importlib

#: Every public name -> its module, imported on first use (numpy, pandas, numba and cvxpy load with
#: them; ``cbm --help`` and the command line's start-up import none of them).
_LAZY = {
    "MaintenanceCase": "case", "load_case": "case", "example": "case", "EXAMPLES": "case", "solve": "api",
    "evaluate": "api", "optimize": "api", "solver_settings": "api", "METHODS": "solvers.registry",
    "CBMProblem": "model", "State": "model", "Action": "model", "STATE_NAMES": "model", "FAULTS": "model",
    "SolveResult": "results", "Status": "results", "Estimate": "results", "CBMWarning": "results",
    "SolverError": "results", "SOLUTION_PRESENT": "results", "FAILED": "results", "Evaluation": "evaluation.exact",
    "MCEvaluation": "evaluation.montecarlo", "OptimizeResult": "evaluation.optimize",
    "simulate_cycles": "evaluation.montecarlo", "Policy": "protocols", "Solver": "protocols",
    "PosteriorBank": "observe.bank", "default_bank": "observe.bank", "synthetic_bank": "observe.bank",
    "ObservationModel": "observe.observation", "ObservationSource": "observe.source",
    "MaintenancePOMDP": "observe.belief", "Histories": "observe.estimation", "EMResult": "observe.estimation",
    "estimate_transition": "observe.estimation", "simulate_histories": "observe.estimation",
    "TBR": "policies.heuristics", "TBI": "policies.heuristics", "CBR0": "policies.heuristics",
    "CBR1": "policies.heuristics", "CBR2": "policies.heuristics", "RunToFailure": "policies.heuristics",
    "Oracle": "policies.heuristics", "POMDPPolicy": "policies.belief_policy", "GridPolicy": "policies.grid_policy",
    "default_policies": "specs", "parse_policy_spec": "specs", "register_policy_kind": "specs",
    "RenewalPBVI": "solvers.pbvi", "RenewalHSVI": "solvers.hsvi_renewal", "RenewalSARSOP": "solvers.hsvi_renewal",
    "GridLP": "solvers.grid_lp", "InformationBounds": "solvers.info_bounds", "CombinedBounds": "solvers.combined",
    "PBVI": "finite.pbvi", "HSVI": "finite.hsvi", "SARSOP": "finite.hsvi", "FinitePOMDP": "finite.model",
    "AlphaVectorPolicy": "finite.alpha", "FreudenthalGrid": "finite.grid", "PomdpFormatError": "finite.pomdp_io",
    "read_pomdp": "finite.pomdp_io", "write_pomdp": "finite.pomdp_io", "read_alpha": "finite.pomdp_io",
    "write_alpha": "finite.pomdp_io",
}
__all__ = sorted(_LAZY)


def __dir__() -> list[str]:
    return sorted(__all__)


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(f"cbm_pomdp.{_LAZY[name]}"), name)
    raise AttributeError(f"module 'cbm_pomdp' has no attribute {name!r}")
