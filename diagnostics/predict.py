"""One entry point for every uncertainty method: :func:`predict_posterior`, and :func:`diagnose`.

Methods (all return a :class:`~diagnostics.uncertainty.Posterior`)

================  ======================================================================
``mc_dropout``    the paper: ``K`` batched dropout passes, eq. (11) (default ``K = 100``)
``temperature``   deterministic softmax of ``logits / T``, ``T`` fitted on validation
``ensemble``      average of the deep-ensemble members (model trained with ``n_members``)
``deterministic`` plain eval-mode softmax (no dropout, ``T = 1``)
================  ======================================================================

For the deterministic methods ``mutual_info = 0``; for the ensemble it is the disagreement of the
members.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from cbm_common import InputError
from diagnostics.ensemble import ensemble_posterior, softmax_eval
from diagnostics.ingest import Recordings, read_recordings, to_model_windows
from diagnostics.train import TrainedModel
from diagnostics.uncertainty import Posterior, mc_dropout, posterior_from_samples

__all__ = ["METHODS", "diagnose", "predict_posterior"]

METHODS = ("mc_dropout", "temperature", "ensemble", "deterministic")


def _as_model(model: TrainedModel | str | Path, device: str = "auto") -> TrainedModel:
    if isinstance(model, TrainedModel):
        return model
    from diagnostics.modeldir import load_model

    return load_model(model, device=device)


def _features(tm: TrainedModel, data, fs_hz: float | None, rpm: float | None, standardized: bool,
              var: str | None = None):
    """Standardised features and the recording index of each window."""
    if standardized:
        x = np.asarray(data, dtype=np.float32)
        if x.ndim != 3 or x.shape[1:] != (2, tm.spec.n_bins):
            raise InputError("X", x.shape, f"standardised features must be (N, 2, {tm.spec.n_bins})")
        return x, np.arange(x.shape[0]), None
    if isinstance(data, (str, Path)):
        rec = read_recordings(data, fs_hz=fs_hz, var=var)
    elif isinstance(data, Recordings):
        rec = data
    else:
        rec = Recordings(np.asarray(data), tm.spec.fs_hz if fs_hz is None else fs_hz)
    windows, src = to_model_windows(rec, tm.spec, rpm=rpm, rpm_nominal=tm.rpm_nominal)
    return tm.features(windows), src, rec


def predict_posterior(
    model: TrainedModel | str | Path,
    X,
    method: str = "mc_dropout",
    k: int = 100,
    seed: int = 0,
    fs_hz: float | None = None,
    rpm: float | None = None,
    standardized: bool = False,
    device: str = "auto",
    var: str | None = None,
) -> Posterior:
    """Posterior over H, O, I, B by ``method`` (see the module docstring).

    Parameters
    ----------
    model:
        A :class:`TrainedModel` or a model directory.
    X:
        A data file (``.npz``/``.csv``/``.npy``/``.mat``), :class:`Recordings`, an ``(N, 2, T)`` signal
        array at ``fs_hz`` (default: the model rate), or with ``standardized=True`` ready features
        ``(N, 2, n_bins)``. Recordings longer than the model window give one row per window.
    method:
        One of :data:`METHODS`.
    k, seed:
        MC-dropout passes and the seed of their masks (``mc_dropout`` only).
    rpm:
        Shaft speed of user recordings, normalised to the model's nominal speed.
    var:
        Variable of a ``.mat`` file that holds several arrays.
    """
    if method not in METHODS:
        raise InputError("--method", method, f"must be one of {', '.join(METHODS)}")
    tm = _as_model(model, device)
    x, _, _ = _features(tm, X, fs_hz, rpm, standardized, var)
    return _posterior(tm, x, method, k, seed)


def _posterior(tm: TrainedModel, x: np.ndarray, method: str, k: int, seed: int) -> Posterior:
    if method == "mc_dropout":
        return mc_dropout(tm.model, x, k=k, seed=seed)
    if method == "ensemble":
        return ensemble_posterior(tm.members, x)
    t = tm.temperature if method == "temperature" else 1.0
    return posterior_from_samples(softmax_eval(tm.model, x, temperature=t)[None], method)


def diagnose(
    model: TrainedModel | str | Path,
    data,
    method: str = "mc_dropout",
    k: int = 100,
    seed: int = 0,
    fs_hz: float | None = None,
    rpm: float | None = None,
    label: str | None = None,
    device: str = "auto",
    var: str | None = None,
) -> pd.DataFrame:
    """Diagnose recordings and return the posterior-bank frame (:func:`diagnostics.bank.bank_frame`).

    ``label`` (H/O/I/B) attaches a known true state to user recordings without labels; ``var`` names
    the array of a ``.mat`` file that holds several.
    """
    from diagnostics.bank import bank_frame
    from diagnostics.ingest import encode_labels

    if method not in METHODS:
        raise InputError("--method", method, f"must be one of {', '.join(METHODS)}")
    tm = _as_model(model, device)
    x, src, rec = _features(tm, data, fs_hz, rpm, False, var)
    post = _posterior(tm, x, method, k, seed)
    labels = rec.labels
    if label is not None:
        if labels is not None:
            raise InputError("--label", label, "the data already carry labels")
        labels = np.full(rec.n, encode_labels([label])[0])
    meta = rec.meta.iloc[src].reset_index(drop=True) if rec.meta is not None else None
    frame = bank_frame(
        post,
        labels=None if labels is None else labels[src],
        defect_ids=None if rec.defect_ids is None else rec.defect_ids[src],
        recording=src,
        meta=meta,
    )
    frame.attrs["source"] = rec.source
    return frame
