"""The paper's published numbers, and the identity of the summary that ``cbm reproduce`` writes.

Kept apart so that the reproduce stages and report read them without importing :mod:`analysis.studies.reproduce`
(which drives those stages).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

__all__ = ["PAPER_TABLE3", "SCHEMA_VERSION", "SUMMARY_KIND"]

SUMMARY_KIND = "cbm-pomdp reproduce"
SCHEMA_VERSION = 1

#: The paper's Table 3 (100 simulated cycles): policy kind -> (parameter, inspections, PM, CM, ECC, ECL, g).
#: Its percentage column is not reproduced (it does not match its own TBR row; decision-model.md).
PAPER_TABLE3: Mapping[str, dict[str, float]] = {
    "TBR": {"param": 4, "inspections": math.nan, "preventive": 0.71, "corrective": 0.28, "ecc": 21.47,
            "ecl": 3.76, "cost_rate": 5.71},
    "TBI": {"param": 1, "inspections": 3.99, "preventive": 1.00, "corrective": 0.00, "ecc": 17.98,
            "ecl": 3.99, "cost_rate": 4.51},
    "CBR0": {"param": math.nan, "inspections": math.nan, "preventive": 0.97, "corrective": 0.03, "ecc": 11.20,
             "ecl": 1.99, "cost_rate": 5.63},
    "CBR1": {"param": 0.4, "inspections": math.nan, "preventive": 0.59, "corrective": 0.41, "ecc": 26.40,
             "ecl": 6.01, "cost_rate": 4.39},
    "CBR2": {"param": 0.4, "inspections": 3.44, "preventive": 1.00, "corrective": 0.00, "ecc": 16.88,
             "ecl": 4.22, "cost_rate": 4.00},
}
