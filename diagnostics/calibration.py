"""Calibration metrics and temperature scaling.

Metrics (``p``: ``(N, C)`` posteriors, ``y``: ``(N,)`` true class indices)

* accuracy   ``mean(argmax p == y)`` (ties towards the lower index, as eq. 12);
* confusion  ``(C, C)`` counts, rows = true class, columns = predicted class;
* NLL        ``-mean log p[i, y_i]`` (nats; ``p`` clipped at 1e-12);
* Brier      ``mean_i sum_c (p_ic - 1[y_i = c])^2`` (multi-class form, in [0, 2]);
* ECE        equal-width confidence bins on [0, 1] (15 by default; bin ``b`` holds confidences in
  ``(b/B, (b+1)/B]``, the first bin also 0): ``sum_b (n_b / N) |acc_b - conf_b|`` with the
  confidence ``max_c p_ic``. :func:`reliability` returns the per-bin table behind the diagram.

Temperature scaling (Guo et al. 2017) divides deterministic logits by one scalar ``T > 0``
fitted on the validation split by minimising the NLL; ``T`` is found by bounded 1-D minimisation
of the (convex in ``1/T``) NLL over ``log T`` in ``[log 0.05, log 20]`` with
:func:`scipy.optimize.minimize_scalar`.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy.optimize import minimize_scalar
from scipy.special import log_softmax

from cbm_common import InputError
from cbm_common.labels import DIAGNOSTIC_LABELS

__all__ = [
    "accuracy",
    "brier",
    "calibration_report",
    "confusion_matrix",
    "ece",
    "fit_temperature",
    "nll",
    "recall",
    "reliability",
]

ECE_BINS = 15


def _check(probs: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    p = np.asarray(probs, dtype=np.float64)
    y = np.asarray(y, dtype=np.int64)
    if p.ndim != 2 or y.shape != (p.shape[0],):
        raise InputError("probs", (p.shape, y.shape), "need (N, C) posteriors and (N,) labels")
    if y.size and (y.min() < 0 or y.max() >= p.shape[1]):
        raise InputError("labels", int(y.max()), f"class index must lie in 0..{p.shape[1] - 1}")
    return p, y


def accuracy(probs: np.ndarray, y: np.ndarray) -> float:
    """Share of rows whose argmax (eq. 12) is the true class, in [0, 1]."""
    p, y = _check(probs, y)
    return float(np.mean(np.argmax(p, axis=1) == y))


def confusion_matrix(y: np.ndarray, pred: np.ndarray, n_classes: int = 4) -> np.ndarray:
    """``(C, C)`` integer counts, rows = true class, columns = predicted class."""
    m = np.zeros((n_classes, n_classes), dtype=np.int64)
    np.add.at(m, (np.asarray(y, dtype=np.int64), np.asarray(pred, dtype=np.int64)), 1)
    return m


def recall(probs: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``(C,)`` per-class recall (NaN for a class without samples)."""
    p, y = _check(probs, y)
    m = confusion_matrix(y, np.argmax(p, axis=1), p.shape[1]).astype(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.diag(m) / m.sum(axis=1)


def nll(probs: np.ndarray, y: np.ndarray) -> float:
    """Mean negative log-likelihood of the true class (nats; probabilities clipped at 1e-12)."""
    p, y = _check(probs, y)
    return float(-np.mean(np.log(np.clip(p[np.arange(len(y)), y], 1e-12, None))))


def brier(probs: np.ndarray, y: np.ndarray) -> float:
    """Multi-class Brier score ``mean_i sum_c (p_ic - 1[y_i = c])^2``, in [0, 2]."""
    p, y = _check(probs, y)
    onehot = np.eye(p.shape[1])[y]
    return float(np.mean(np.sum((p - onehot) ** 2, axis=1)))


def reliability(probs: np.ndarray, y: np.ndarray, n_bins: int = ECE_BINS) -> pd.DataFrame:
    """Per-bin reliability table: ``lo``, ``hi``, ``count``, ``confidence``, ``accuracy`` (NaN if empty)."""
    p, y = _check(probs, y)
    conf = p.max(axis=1)
    correct = (np.argmax(p, axis=1) == y).astype(float)
    edges = np.linspace(0.0, 1.0, n_bins + 1)
    idx = np.clip(np.ceil(conf * n_bins).astype(np.int64) - 1, 0, n_bins - 1)
    count = np.bincount(idx, minlength=n_bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_conf = np.bincount(idx, weights=conf, minlength=n_bins) / count
        mean_acc = np.bincount(idx, weights=correct, minlength=n_bins) / count
    return pd.DataFrame({"lo": edges[:-1], "hi": edges[1:], "count": count,
                         "confidence": mean_conf, "accuracy": mean_acc})


def ece(probs: np.ndarray, y: np.ndarray, n_bins: int = ECE_BINS) -> float:
    """Expected calibration error with ``n_bins`` equal-width bins (see module docstring)."""
    t = reliability(probs, y, n_bins)
    t = t[t["count"] > 0]
    n = t["count"].sum()
    return float(np.sum(t["count"] / n * np.abs(t["accuracy"] - t["confidence"]))) if n else float("nan")


def calibration_report(probs: np.ndarray, y: np.ndarray, n_bins: int = ECE_BINS,
                       classes: tuple[str, ...] | None = None) -> dict:
    """All metrics as a JSON-ready dict (``confusion`` as nested lists, ``recall`` per class name).

    ``classes`` names the columns of ``probs`` (default: H, O, I, B, cut to the column count).
    """
    p, y = _check(probs, y)
    names = tuple(classes) if classes is not None else DIAGNOSTIC_LABELS[: p.shape[1]]
    rec = recall(p, y)
    return {
        "n": int(len(y)),
        "accuracy": accuracy(p, y),
        "recall": {c: (None if np.isnan(r) else float(r)) for c, r in zip(names, rec, strict=True)},
        "nll": nll(p, y),
        "brier": brier(p, y),
        "ece": ece(p, y, n_bins),
        "ece_bins": int(n_bins),
        "mean_confidence": float(p.max(axis=1).mean()),
        "confusion": confusion_matrix(y, np.argmax(p, axis=1), p.shape[1]).tolist(),
    }


def fit_temperature(logits: np.ndarray, y: np.ndarray, bounds: tuple[float, float] = (0.05, 20.0)) -> float:
    """Temperature ``T`` minimising the NLL of ``softmax(logits / T)`` on ``(logits, y)``.

    Parameters
    ----------
    logits:
        ``(N, C)`` deterministic (eval-mode) logits of the validation split.
    y:
        ``(N,)`` true classes.
    """
    z = np.asarray(logits, dtype=np.float64)
    _, y = _check(z, y)
    if len(y) == 0:
        raise InputError("validation", 0, "temperature scaling needs at least one validation sample")

    def f(log_t: float) -> float:
        return float(-np.mean(log_softmax(z / np.exp(log_t), axis=1)[np.arange(len(y)), y]))

    res = minimize_scalar(f, bounds=(np.log(bounds[0]), np.log(bounds[1])), method="bounded",
                          options={"xatol": 1e-6})
    return float(np.exp(res.x))
