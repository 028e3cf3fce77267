"""Diagnostics figures (matplotlib, Agg backend; every PNG written atomically).

* :func:`plot_confusion` -- confusion matrix of eq. (12) against the true state (paper Fig. 6);
* :func:`plot_posteriors` -- per-sample posteriors as stacked bars, samples ordered by true state
  (paper Fig. 7); at most ``max_per_class`` evenly spaced samples per state are shown;
* :func:`plot_reliability` -- reliability diagram with the ECE (15 bins);
* :func:`plot_envelope_orders` -- a squared-envelope spectrum in shaft orders with the fault lines.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from cbm_common import atomic_output
from cbm_common.labels import DIAGNOSTIC_LABELS
from diagnostics.calibration import ECE_BINS, confusion_matrix, ece, reliability

__all__ = ["plot_confusion", "plot_envelope_orders", "plot_posteriors", "plot_reliability"]

COLORS = {"H": "#4c9f50", "O": "#e0a526", "I": "#3a6fb0", "B": "#c2403a"}


def _save(fig, path: str | Path) -> Path:
    p = Path(path)
    with atomic_output(p, "out") as tmp:
        fig.savefig(tmp, dpi=120, bbox_inches="tight", format="png")
    plt.close(fig)
    return p


def plot_confusion(y: np.ndarray, probs: np.ndarray, path: str | Path, title: str = "",
                   classes: tuple[str, ...] = DIAGNOSTIC_LABELS) -> Path:
    """Confusion-matrix PNG: counts and row-normalised shares (rows = true, columns = predicted)."""
    c = len(classes)
    m = confusion_matrix(y, np.argmax(probs, axis=1), c)
    share = m / np.maximum(m.sum(axis=1, keepdims=True), 1)
    fig, ax = plt.subplots(figsize=(4.2, 3.8))
    ax.imshow(share, cmap="Blues", vmin=0, vmax=1)
    for i in range(c):
        for j in range(c):
            ax.text(j, i, f"{m[i, j]}\n{share[i, j]:.0%}", ha="center", va="center", fontsize=9,
                    color="white" if share[i, j] > 0.6 else "black")
    ax.set_xticks(range(c), classes)
    ax.set_yticks(range(c), classes)
    ax.set_xlabel("predicted state (eq. 12)")
    ax.set_ylabel("true state")
    acc = float(np.trace(m) / max(m.sum(), 1))
    ax.set_title(title or f"confusion matrix (accuracy {acc:.3f}, n = {m.sum()})", fontsize=10)
    return _save(fig, path)


def plot_posteriors(probs: np.ndarray, y: np.ndarray | None, path: str | Path, max_per_class: int = 60,
                    title: str = "", classes: tuple[str, ...] = DIAGNOSTIC_LABELS) -> Path:
    """Stacked-bar PNG of per-sample posteriors (paper Fig. 7); ``y`` indexes ``classes``."""
    p = np.asarray(probs, dtype=float)
    if y is None:
        order = np.arange(len(p))[: len(classes) * max_per_class]
        bounds = []
    else:
        y = np.asarray(y)
        order, bounds = [], []
        for c in range(len(classes)):
            idx = np.flatnonzero(y == c)
            if len(idx) > max_per_class:
                idx = idx[np.linspace(0, len(idx) - 1, max_per_class).round().astype(int)]
            order.extend(idx.tolist())
            bounds.append((len(order) - len(idx), len(order), classes[c]))
        order = np.asarray(order, dtype=int)
    q = p[order]
    x = np.arange(1, len(order) + 1)
    fig, ax = plt.subplots(figsize=(min(14, 3 + 0.09 * len(order)), 3.4))
    bottom = np.zeros(len(order))
    for j, c in enumerate(classes):
        ax.bar(x, q[:, j], bottom=bottom, width=0.9, color=COLORS.get(c, f"C{j}"), label=c, linewidth=0)
        bottom += q[:, j]
    for lo, hi, name in bounds:
        if hi > lo:
            ax.axvline(hi + 0.5, color="k", lw=0.6)
            ax.text((lo + hi + 1) / 2, 1.02, f"true {name}", ha="center", va="bottom", fontsize=8)
    ax.set_xlim(0.5, len(order) + 0.5)
    ax.set_ylim(0, 1.1 if bounds else 1.0)
    ax.set_xlabel("sample index (ordered by true state)" if bounds else "sample index")
    ax.set_ylabel("posterior P(s | X)")
    ax.legend(ncol=4, fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.22), frameon=False)
    if title:
        ax.set_title(title, fontsize=10)
    return _save(fig, path)


def plot_reliability(y: np.ndarray, probs: np.ndarray, path: str | Path, n_bins: int = ECE_BINS) -> Path:
    """Reliability-diagram PNG: accuracy vs confidence per bin, with the bin counts and the ECE."""
    t = reliability(probs, y, n_bins)
    fig, ax = plt.subplots(figsize=(4.2, 4.0))
    centers = (t["lo"] + t["hi"]) / 2
    ok = t["count"] > 0
    ax.bar(centers[ok], t["accuracy"][ok], width=1 / n_bins * 0.95, color="#3a6fb0", alpha=0.8, label="accuracy")
    ax.plot([0, 1], [0, 1], "k--", lw=0.8, label="perfect calibration")
    ax.plot(t["confidence"][ok], t["accuracy"][ok], "o", ms=3, color="#c2403a", label="(confidence, accuracy)")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.set_xlabel("confidence max_s P(s | X)")
    ax.set_ylabel("accuracy")
    ax.set_title(f"reliability ({n_bins} bins), ECE = {ece(probs, y, n_bins):.3f}", fontsize=10)
    ax.legend(fontsize=7, loc="upper left")
    return _save(fig, path)


def plot_envelope_orders(orders: np.ndarray, ses: np.ndarray, fault_orders: dict[str, float], path: str | Path,
                         title: str = "", n_harmonics: int = 3, max_order: float | None = None) -> Path:
    """Squared-envelope spectrum against shaft orders, with the fault lines an analyst looks for.

    Markers (dashed: carriers, dotted: sidebands): ``k BPFO`` (O), ``k BPFI`` with its ``+-1`` shaft
    sidebands (I), ``k 2 BSF`` with its ``+-FTF`` cage sidebands (B), and ``FTF``; ``fault_orders``
    are the orders of FTF, BPFO, BPFI, BSF (:func:`diagnostics.envelope.fault_orders`), already
    multiplied by the speed factor the indicators found. The modulation depth is on a log axis.
    """
    top = max_order or (n_harmonics * fault_orders["BPFI"] + 1.5)
    sel = (orders > 0) & (orders <= top)
    fig, ax = plt.subplots(figsize=(9, 3.2))
    ax.semilogy(orders[sel], np.maximum(ses[sel], 1e-6), color="0.25", lw=0.8)
    k = np.arange(1, n_harmonics + 1)
    marks = [("O", k * fault_orders["BPFO"], ()), ("I", k * fault_orders["BPFI"], (-1.0, 1.0)),
             ("B", k * 2 * fault_orders["BSF"], (-fault_orders["FTF"], fault_orders["FTF"]))]
    for lab, carriers, sides in marks:
        for j, o in enumerate(carriers):
            ax.axvline(o, color=COLORS[lab], ls="--", lw=1.0, alpha=0.9,
                       label={"O": "k BPFO", "I": "k BPFI +- 1", "B": "k 2BSF +- FTF"}[lab] if j == 0 else None)
            for s in sides:
                ax.axvline(o + s, color=COLORS[lab], ls=":", lw=0.9, alpha=0.8)
    ax.axvline(fault_orders["FTF"], color="0.5", ls="-.", lw=0.9, label="FTF")
    ax.set_xlim(0, top)
    ax.set_xlabel("shaft order")
    ax.set_ylabel("modulation depth")
    ax.legend(loc="upper right", fontsize=7, ncol=4)
    if title:
        ax.set_title(title, fontsize=9)
    return _save(fig, path)
