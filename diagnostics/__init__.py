"""diagnostics: uncertainty-aware fault diagnostics (stage 2).

FFT features (:mod:`~diagnostics.features`), the Table-2 1D CNN (:mod:`~diagnostics.model`), its
training with a defect-grouped validation split (:mod:`~diagnostics.train`), batched Monte Carlo
dropout and entropy/mutual information (:mod:`~diagnostics.uncertainty`), calibration metrics and
temperature scaling (:mod:`~diagnostics.calibration`), deep ensembles (:mod:`~diagnostics.ensemble`),
one API for every method (:func:`predict_posterior`), reading user recordings
(:mod:`~diagnostics.ingest`), the model directory (:mod:`~diagnostics.modeldir`) and the
posterior-bank writer (:mod:`~diagnostics.bank`), the hand-off to :mod:`cbm_pomdp`.

Files: ``features.py``, ``model.py``, ``train.py``, ``uncertainty.py``, ``calibration.py``,
``ensemble.py``, ``predict.py``, ``ingest.py``, ``modeldir.py``, ``bank.py`` (above); ``ood.py`` (the
out-of-distribution score of a window against the training or calibration data); ``envelope.py`` (the
physics-first envelope method: kurtogram band, squared-envelope spectrum in shaft orders, fault-order
indicators, calibrated likelihoods); ``calibrate.py`` (the machine model and the envelope method fitted
to healthy recordings, ``cbm calibrate``); ``plots.py`` (the diagnostics figures).

Names are imported lazily (PEP 562) so that ``import diagnostics.ingest`` does not load torch.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "FeatureSpec": "features",
    "Normalizer": "features",
    "spectra": "features",
    "Table2CNN": "model",
    "TrainConfig": "train",
    "TrainedModel": "train",
    "fit": "train",
    "grouped_split": "train",
    "Posterior": "uncertainty",
    "mc_dropout": "uncertainty",
    "calibration_report": "calibration",
    "fit_temperature": "calibration",
    "ensemble_posterior": "ensemble",
    "METHODS": "predict",
    "diagnose": "predict",
    "predict_posterior": "predict",
    "Recordings": "ingest",
    "read_recordings": "ingest",
    "load_model": "modeldir",
    "save_model": "modeldir",
    "bank_frame": "bank",
    "write_bank": "bank",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"diagnostics.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'diagnostics' has no attribute {name!r}")


def __dir__() -> list[str]:
    return __all__
