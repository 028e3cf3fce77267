"""Maintenance policies: each follows the one :class:`~cbm_pomdp.protocols.Policy` protocol.

=================== ==========================================================================
module              what it holds
=================== ==========================================================================
``heuristics``      TBR, TBI, CBR0, CBR1, CBR2, run to failure, the oracle; their kernel tables
``belief_policy``   :class:`POMDPPolicy`: plans over the belief, run by the belief filter; JSON file
``grid_policy``     :class:`GridPolicy`: the grid LP's controller (an achievable cost)
``full_info``       the fully observed problem: values at a trial rate and its optimum
``explain``         the belief policy explained: decision table, finite-state controller, rule
``plain_rule``      :class:`BeliefRule`, a plain rule over the belief, with a certified cost bound
``fleet``           the belief policy run on a fleet's histories: today's decision per asset
``_belief_kernels`` numba belief-filter and decision kernels of the Monte Carlo hook
=================== ==========================================================================

Policy specs (``tbr:tau=4``) are read by :mod:`cbm_pomdp.specs`, above this package.
"""
