"""Probabilistic sensitivity analysis (``cbm psa``): parameter laws, draws, P(optimal), EVPI, CEAC.

May import :mod:`analysis.sweeps` (its runner distributes the draws), :mod:`analysis.reports` and
:mod:`analysis.output`.

Files:

* ``draws.py``: the ``[psa]`` laws, drawing a case, evaluating a draw, the run over a sweep store;
* ``summary.py``: P(each policy optimal), EVPI, the acceptability and expected-loss curves;
* ``figures.py``: the PSA's figures and report sections.
"""
