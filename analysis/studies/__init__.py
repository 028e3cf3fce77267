"""Studies: ``cbm reproduce`` (the paper's case study end to end) and the studies beyond the paper.

May import :mod:`analysis.psa`'s floor and below: :mod:`analysis.sweeps`, :mod:`analysis.reports`,
:mod:`analysis.output`.

Files:

* ``reproduce.py``: :func:`~analysis.studies.reproduce.reproduce`, its sizes, result and extension point;
* ``reproduce_stages.py``: the stages of a reproduce run (simulate, train, diagnose, optimise, evaluate, solve);
* ``reproduce_report.py``: the report of a reproduce run (Table 3 beside the paper, sections, files);
* ``paper.py``: the paper's published numbers (Table 3);
* ``common.py``: what the studies share (policy costs, diagnostic banks);
* ``sensor.py``, ``correlation.py``, ``uq.py``, ``unknown_p.py``: the named studies (``cbm study``).
"""
