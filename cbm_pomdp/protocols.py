"""The two protocols of the decision layer: one for every policy, one for every solver.

Policy
------
A maintenance policy maps an *information state* ``info`` and the step's diagnostic posterior to
an :class:`~cbm_pomdp.model.Action`. ``info`` is whatever the policy remembers since the last
renewal: the age for TBR/TBI, nothing for CBR0-2, the belief for the POMDP policy. The simulator
loop that every evaluator obeys (``docs/decision-model.md``; the timing of :mod:`cbm_pomdp.model`)::

    info = policy.initial_info()                 # new component: age 0, belief e_new
    for t in 1, 2, ...:
        state = step(state)                      # Markov move over the non-failed states and failure
        if state failed: corrective replacement, cycle ends
        posterior = draw_from_bank(state)        # over the bank's labels
        a = policy.action(info, posterior)
        if a in (PM, IN_PM) -> replace, cycle ends
        if a == IN: defect reported (prob detect[state]) -> replace (same step), cycle ends
                    else revealed = the new state (a clean report; the state itself is unchanged)
        info = policy.update(info, a, posterior, revealed)   # revealed: State.H after a clean IN, else None

Under perfect inspection a clean report means the component is new; under imperfect inspection it
only lowers the weight of the degraded states (a belief policy updates ``b(s) ∝ b(s)(1 - detect[s])``).
Memoryless and age-based policies additionally describe themselves as arrays (``tables(bank, problem)``)
so that the exact evaluator and the compiled kernels can run them; the Python ``action`` is the
reference the kernels are tested against.

Solver
------
A solver is configuration only; ``solve(problem)`` returns a
:class:`~cbm_pomdp.results.SolveResult` whose ``policy`` satisfies :class:`Policy`.
"""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol, runtime_checkable

import numpy as np

from cbm_pomdp.model import Action, State
from cbm_pomdp.results import SolveResult

__all__ = ["MCKernel", "Policy", "Solver"]


@runtime_checkable
class Policy(Protocol):
    """Every maintenance policy."""

    #: Stable, parseable display name, e.g. ``"CBR1(eta1=0.4)"``.
    name: str

    def initial_info(self) -> Any:
        """Information state right after a renewal (age 0, belief e_new)."""
        ...

    def action(self, info: Any, posterior: np.ndarray) -> Action:
        """Action for this step given the memory ``info`` and the posterior over the bank's labels."""
        ...

    def update(self, info: Any, action: Action, posterior: np.ndarray, revealed: State | None) -> Any:
        """Information state for the next step (called only if the cycle goes on)."""
        ...


class MCKernel(NamedTuple):
    """A policy's own compiled decision functions, run by the Monte Carlo evaluator.

    ``policy.mc_kernel(probs) -> MCKernel`` (optional): numba functions ``init(mem, params)``,
    ``act(mem, row, params) -> action`` and ``update(mem, row, action, revealed, params)`` over a
    float64 memory of ``mem_size`` entries; ``probs`` are the evaluator's bank rows (in its own
    order), so that a policy can precompute per-row quantities into ``params``
    (:mod:`cbm_pomdp.evaluation.montecarlo`).
    """

    init: Any
    act: Any
    update: Any
    params: tuple
    mem_size: int


@runtime_checkable
class Solver(Protocol):
    """Every solver: configuration in the constructor, work in ``solve``."""

    def solve(self, problem: Any) -> SolveResult:
        ...
