"""The diagnostic labels of a rolling bearing, defined once for every stage.

A window of vibration is labelled by the state of its bearing: ``H`` healthy, ``O`` outer-race defect,
``I`` inner-race defect, ``B`` ball defect (the paper's four classes, in this order). The simulator
writes them, the diagnostics train and predict over them, and a posterior bank that does not name its
labels (format version 1) has exactly these columns ``p_H, p_O, p_I, p_B``. A user's own bank or
confusion matrix may use any labels instead (``docs/formats.md``); these are the defaults.
"""

from __future__ import annotations

__all__ = ["DEFECT_LABELS", "DIAGNOSTIC_LABELS", "FAULT_LABELS", "HEALTHY_LABEL"]

#: The four diagnostic labels, in the canonical order (class index = position).
DIAGNOSTIC_LABELS: tuple[str, ...] = ("H", "O", "I", "B")
#: The label of a healthy bearing (the first).
HEALTHY_LABEL: str = DIAGNOSTIC_LABELS[0]
#: The fault labels: outer race, inner race, ball.
FAULT_LABELS: tuple[str, ...] = DIAGNOSTIC_LABELS[1:]
#: A simulated defect's kind -> its label.
DEFECT_LABELS: dict[str, str] = dict(zip(("none", "outer", "inner", "ball"), DIAGNOSTIC_LABELS, strict=True))
