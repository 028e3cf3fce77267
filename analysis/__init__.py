"""analysis: end-to-end studies, sweeps, figures, reports and the ``cbm`` command line (stage 4).

Rooms by role, each importing only the rooms below it (``docs/architecture.md``):

* ``cli/``: the ``cbm`` command line (app, options, inputs, one module per command);
* ``studies/``: ``cbm reproduce`` (the paper's case study) and the named studies;
* ``psa/``: probabilistic sensitivity analysis (draws, summary, figures);
* ``sweeps/``: parameter grids, their runner (local or Dask), cost sensitivity and figures;
* ``reports/``: reports of one problem (policy comparison, explanation, fit, diagnosis);
* ``output/``: rendering (Markdown/HTML), figures, staged output directories, progress, descriptions.

The public API is imported lazily (on first attribute access), so that ``cbm --help`` stays fast.
"""

from __future__ import annotations

import importlib
from typing import Any

_LAZY = {
    "reproduce": "analysis.studies.reproduce",
    "ReproduceConfig": "analysis.studies.reproduce",
    "ReproduceResult": "analysis.studies.reproduce",
    "StudyContext": "analysis.studies.reproduce",
    "Report": "analysis.output.render",
    "ReportSection": "analysis.output.render",
    "write_report": "analysis.output.render",
    "run_sweep": "analysis.sweeps.grid",
    "SweepSettings": "analysis.sweeps.grid",
    "read_store": "analysis.sweeps.grid",
    "tornado": "analysis.sweeps.sensitivity",
    "winner_map": "analysis.sweeps.sensitivity",
    "value_of_information": "analysis.sweeps.sensitivity",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'analysis' has no attribute {name!r}")
