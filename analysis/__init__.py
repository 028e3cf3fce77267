"""analysis: end-to-end studies, sweeps, figures, reports and the ``cbm`` command line (stage 4).

The public API is imported lazily (on first attribute access), so that ``cbm --help`` stays fast.
"""

from __future__ import annotations

import importlib
from typing import Any

_LAZY = {
    "reproduce": "analysis.studies",
    "ReproduceConfig": "analysis.studies",
    "ReproduceResult": "analysis.studies",
    "StudyContext": "analysis.studies",
    "Report": "analysis.reports",
    "ReportSection": "analysis.reports",
    "write_report": "analysis.reports",
    "run_sweep": "analysis.sweeps",
    "SweepSettings": "analysis.sweeps",
    "read_store": "analysis.sweeps",
    "tornado": "analysis.sensitivity",
    "winner_map": "analysis.sensitivity",
    "value_of_information": "analysis.sensitivity",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'analysis' has no attribute {name!r}")
