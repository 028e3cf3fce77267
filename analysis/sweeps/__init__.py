"""Cost sensitivity over parameter grids (``cbm sweep``), local processes or a Dask cluster.

May import :mod:`analysis.reports` and :mod:`analysis.output`.

Files:

* ``grid.py``: grid specs, the sweep's parameters and how they apply to a problem, the evaluation of a point,
  :func:`~analysis.sweeps.grid.run_sweep`;
* ``runner.py``: the resumable Parquet store and the executors (serial, processes, Dask) that fill it;
* ``decision_calls.py``: the decision-layer calls a point makes (optimised heuristics, bounds, the POMDP);
* ``sensitivity.py``: winner maps, value of information, tornado;
* ``figures.py``: the sweep's figures.
"""
