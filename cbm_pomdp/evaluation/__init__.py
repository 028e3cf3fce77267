"""What a policy costs: exact renewal-reward evaluation, Monte Carlo, and the one-parameter optimisers.

=================== ==========================================================================
module              what it holds
=================== ==========================================================================
``exact``           :func:`evaluate_exact` (absorbing Markov chain; i.i.d. or defect-persistent)
``montecarlo``      :func:`evaluate_mc` (common random numbers, delta-method CI, any policy)
``_mc_kernels``     numba cycle loops of the Monte Carlo evaluator
``optimize``        exact optimum of tau (TBR, TBI) and eta (CBR1, CBR2; every piece of the bank)
=================== ==========================================================================

Several policies side by side on a case: :func:`cbm_pomdp.evaluate` (:mod:`cbm_pomdp.api`), one
row per policy; the optimisers on a case: :func:`cbm_pomdp.optimize`.

This file holds only :data:`DEFAULT_CYCLES` (no imports), so that :func:`cbm_pomdp.solve` and the
command line can name the evaluation's defaults without loading the evaluators.
"""

#: Default number of Monte Carlo cycles: CI half-width <= 0.5 % of the cost rate for the default policies.
DEFAULT_CYCLES = 1_000_000
