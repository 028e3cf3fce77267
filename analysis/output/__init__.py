"""What every report is written with (the bottom room of :mod:`analysis`; it imports no other room).

Files:

* ``render.py``: :class:`~analysis.output.render.Report` and its sections, rendered to HTML and Markdown;
* ``figures.py``: the shared figure helpers and the policy-cost figures;
* ``staging.py``: output directories that are never half-written (one writer, staged, published by one rename);
* ``progress.py``: stage messages and timings of multi-stage runs;
* ``describe.py``: one-line descriptions of a problem and its observations.
"""
