"""One entry point for every uncertainty method: :func:`predict_posterior`, :func:`diagnose` and
:func:`write_diagnosis` (the one function that writes a posterior bank; ``cbm diagnose`` and the
reproduce pipeline both call it).

Methods (all return a :class:`~diagnostics.uncertainty.Posterior`)

================  ======================================================================
``mc_dropout``    the paper: ``K`` batched dropout passes, eq. (11) (default ``K = 100``)
``temperature``   deterministic softmax of ``logits / T``, ``T`` fitted on validation
``ensemble``      average of the deep-ensemble members (model trained with ``n_members``)
``deterministic`` plain eval-mode softmax (no dropout, ``T = 1``)
================  ======================================================================

``envelope`` is no network: :func:`diagnose_envelope` reads the squared-envelope spectrum at the
bearing's fault orders with a calibrated :class:`~diagnostics.envelope.EnvelopeModel`
(:mod:`diagnostics.envelope`) and writes the same bank (``method = envelope``, ``n_passes = 1``),
with each window's standardised indicators ``t_O, t_I, t_B``, carrier peak ratios ``peak_O ...``
and envelope band.

For the deterministic methods ``mutual_info = 0``; for the ensemble it is the disagreement of the
members. Every bank row also gets the model's out-of-distribution score (:mod:`diagnostics.ood`)
when the model has one; ``reject`` turns rows above it into ``pred = "unknown"``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from cbm_common import InputError
from cbm_common.labels import DIAGNOSTIC_LABELS
from diagnostics.ensemble import ensemble_posterior, softmax_eval
from diagnostics.ingest import ManifestEntry, Recordings, model_windows, read_recordings
from diagnostics.train import TrainedModel
from diagnostics.uncertainty import Posterior, mc_dropout, posterior_from_samples

__all__ = ["CHUNK_SAMPLES", "METHODS", "diagnose", "diagnose_envelope", "predict_posterior", "write_diagnosis"]

METHODS = ("mc_dropout", "temperature", "ensemble", "deterministic")
#: Every method of a bank: the network's and the physics-first envelope method.
ALL_METHODS = (*METHODS, "envelope")


def _as_model(model: TrainedModel | str | Path, device: str = "auto") -> TrainedModel:
    if isinstance(model, TrainedModel):
        return model
    from diagnostics.modeldir import load_model

    return load_model(model, device=device)


def _as_recordings(tm: TrainedModel, data, fs_hz, var, fs_var, unit) -> Recordings:
    if isinstance(data, (str, Path)):
        return read_recordings(data, fs_hz=fs_hz, var=var, fs_var=fs_var, unit=unit)
    if isinstance(data, Recordings):
        return data
    rate = tm.fs_hz if not isinstance(tm, TrainedModel) else tm.spec.fs_hz  # an EnvelopeModel has its own rate
    return Recordings(np.asarray(data), rate if fs_hz is None else fs_hz)


def _collect(parts: Sequence[tuple[Recordings, float | None, str | None, str]], cut, rpm_column: bool = False):
    """Windows of every part with the per-window bank columns: ``(windows, frame, labels, defect ids)``.

    ``parts``: ``(recordings, rpm, label, name)``; ``label`` is a known state of unlabelled
    recordings and ``name`` the recording's name in the bank. ``cut(rec, rpm, name)`` returns the
    part's :class:`~diagnostics.ingest.Windows`. The ``rpm`` column is written when a speed was given
    (always with ``rpm_column``).
    """
    wins, rows, labels, ids, metas = [], [], [], [], []
    offset = 0
    have_labels = True
    for rec, rpm, label, name in parts:
        w = cut(rec, rpm, name)
        wins.append(w)
        if rec.labels is not None:
            if label is not None:
                raise InputError("label", label, "the data already carry labels")
            lab = np.array([DIAGNOSTIC_LABELS[i] for i in rec.labels[w.source]], dtype=object)
        elif label is not None:
            lab = np.full(len(w.source), label, dtype=object)
        else:
            lab = None
            have_labels = False
        labels.append(lab)
        ids.append(rec.defect_ids[w.source] if rec.defect_ids is not None else np.full(len(w.source), -1))
        rows.append(pd.DataFrame({
            "recording": w.source + offset,
            "recording_name": [name if rec.n == 1 else f"{name}[{i}]" for i in w.source],
            "window_start_s": w.start_s,
            "unit": rec.unit,
        }))
        if w.rpm is not None and (rpm is not None or rpm_column):
            rows[-1]["rpm"] = w.rpm
        metas.append(None if rec.meta is None else rec.meta.iloc[w.source].reset_index(drop=True))
        offset += rec.n
    frame = pd.concat(rows, ignore_index=True)
    if any(m is not None for m in metas):
        meta = pd.concat([m if m is not None else pd.DataFrame(index=range(len(r))) for m, r in zip(metas, rows,
                          strict=True)], ignore_index=True)
        frame = pd.concat([frame, meta.drop(columns=[c for c in meta.columns if c in frame.columns])], axis=1)
    y = np.concatenate(labels) if have_labels else None
    return wins, frame, y, np.concatenate(ids)


def _windows_frame(tm: TrainedModel, parts: Sequence[tuple[Recordings, float | None, str | None, str]],
                   hop_s: float | None):
    """Network features of every window of every part (:func:`_collect`), the raw windows in
    ``frame.attrs["windows"]``."""
    wins, frame, y, ids = _collect(parts, lambda rec, rpm, name: model_windows(
        rec, tm.spec, rpm=rpm, rpm_nominal=tm.rpm_nominal, hop_s=hop_s))
    x = np.concatenate([tm.features(w.x, w.rpm) for w in wins], axis=0)
    frame.attrs["windows"] = np.concatenate([w.x for w in wins], axis=0)
    return x, frame, y, ids


#: A manifest is diagnosed in chunks of recordings holding about this many samples (float32: 32 MiB);
#: a chunk's recordings and raw windows are released once its features and OOD terms are computed.
CHUNK_SAMPLES = 2**23


def _is_manifest(data) -> bool:
    return isinstance(data, (list, tuple)) and bool(data) and all(isinstance(e, ManifestEntry) for e in data)


def _chunks(tm, data, fs_hz, rpm, label, var, fs_var, unit):
    """The parts of :func:`_parts` in chunks of about :data:`CHUNK_SAMPLES` samples: a manifest's
    recordings are read one chunk at a time (any other data is one chunk)."""
    if not _is_manifest(data):
        yield _parts(tm, data, fs_hz, rpm, label, var, fs_var, unit)
        return
    _manifest_options(fs_hz, rpm, label, var, fs_var, unit)
    chunk, size = [], 0
    for e in data:
        rec = e.read()
        chunk.append((rec, e.rpm, e.label, e.name))
        size += rec.signals.size
        if size >= CHUNK_SAMPLES:
            yield chunk
            chunk, size = [], 0
    if chunk:
        yield chunk


def _network_inputs(tm: TrainedModel, data, fs_hz, rpm, label, var, fs_var, unit, hop_s):
    """Features, bank columns, labels, defect ids and OOD terms of every window (:func:`_windows_frame`),
    computed chunk by chunk (:func:`_chunks`): the raw windows live one chunk at a time."""
    xs, frames, ys, ids, oods = [], [], [], [], []
    offset = 0
    for parts in _chunks(tm, data, fs_hz, rpm, label, var, fs_var, unit):
        x, cols, y, idx = _windows_frame(tm, parts, hop_s)
        oods.append(tm.ood_components(x, cols.attrs.pop("windows")))
        cols["recording"] += offset
        offset += sum(rec.n for rec, *_ in parts)
        xs.append(x)
        frames.append(cols)
        ys.append(y)
        ids.append(idx)
    cols = frames[0] if len(frames) == 1 else pd.concat(frames, ignore_index=True)
    y = None if any(v is None for v in ys) else np.concatenate(ys)
    ood = None if oods[0] is None else {k: np.concatenate([o[k] for o in oods]) for k in oods[0]}
    return (xs[0] if len(xs) == 1 else np.concatenate(xs)), cols, y, np.concatenate(ids), ood


def _manifest_options(fs_hz, rpm, label, var, fs_var, unit) -> None:
    if any(v is not None for v in (fs_hz, rpm, label, var, fs_var, unit)):
        raise InputError("manifest", "", "a manifest gives each recording's fs, rpm, label, var and unit; "
                         "do not give them as options too")


def _parts(tm, data, fs_hz, rpm, label, var, fs_var, unit):
    if _is_manifest(data):
        _manifest_options(fs_hz, rpm, label, var, fs_var, unit)
        return [(e.read(), e.rpm, e.label, e.name) for e in data]
    rec = _as_recordings(tm, data, fs_hz, var, fs_var, unit)
    name = Path(rec.source).name if rec.source else "data"
    if isinstance(data, (str, Path)) and var:
        name = f"{name}:{var}"
    return [(rec, rpm, None if label is None else _check_label(label, tm), name)]


def _check_label(label: str, tm: TrainedModel) -> str:
    lab = str(label).strip().upper()
    if lab not in tm.classes:
        raise InputError("label", label, f"not a label of the model ({', '.join(tm.classes)})")
    return lab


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
    """Posterior over the model's labels by ``method`` (see the module docstring).

    Parameters
    ----------
    model:
        A :class:`TrainedModel` or a model directory.
    X:
        A data file (``.npz``/``.csv``/``.npy``/``.mat``), :class:`Recordings`, an ``(N, C, T)`` signal
        array at ``fs_hz`` (default: the model rate), or with ``standardized=True`` ready features
        ``(N, C, n_bins)``. Recordings longer than the model window give one row per window.
    method:
        One of :data:`METHODS`.
    k, seed:
        MC-dropout passes and the seed of their masks (``mc_dropout`` only).
    rpm:
        Shaft speed of user recordings (rpm).
    var:
        Variable (or struct path) of a ``.mat`` file that holds several arrays.
    """
    if method not in METHODS:
        raise InputError("method", method, f"must be one of {', '.join(METHODS)}")
    tm = _as_model(model, device)
    if standardized:
        x = np.asarray(X, dtype=np.float32)
        if x.ndim != 3 or x.shape[1:] != (tm.spec.n_inputs, tm.spec.n_bins):
            raise InputError("X", x.shape, f"standardised features must be (N, {tm.spec.n_inputs}, "
                             f"{tm.spec.n_bins})")
    else:
        x = _windows_frame(tm, _parts(tm, X, fs_hz, rpm, None, var, None, None), None)[0]
    return _posterior(tm, x, method, k, seed)


def _posterior(tm: TrainedModel, x: np.ndarray, method: str, k: int, seed: int,
               max_memory: float | None = None) -> Posterior:
    if method == "mc_dropout":
        post = mc_dropout(tm.model, x, k=k, seed=seed, max_memory=max_memory)
    elif method == "ensemble":
        post = ensemble_posterior(tm.members, x)
    else:
        t = tm.temperature if method == "temperature" else 1.0
        post = posterior_from_samples(softmax_eval(tm.model, x, temperature=t)[None], method)
    if not np.all(np.isfinite(post.probs)):
        raise InputError("model", "posterior", "the model gives non-finite probabilities (check its weights)")
    return post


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
    fs_var: str | None = None,
    unit: str | None = None,
    hop_s: float | None = None,
    reject: float | None = None,
    keep_spectra: bool = False,
    max_memory_bytes: float | None = None,
) -> pd.DataFrame:
    """Diagnose recordings and return the posterior-bank frame (:func:`diagnostics.bank.bank_frame`).

    A manifest is read and windowed in chunks of recordings (:data:`CHUNK_SAMPLES`): its raw
    recordings and windows are held one chunk at a time, the network features of all windows at once.

    Parameters
    ----------
    data:
        A recording file, :class:`Recordings`, an ``(N, C, T)`` array, or the entries of a manifest
        (:func:`diagnostics.ingest.read_manifest`), which give each recording's rate, speed, unit
        and label themselves.
    label:
        A known true state (H/O/I/B) of recordings without labels.
    var, fs_var, unit:
        ``.mat`` variable and rate field (struct paths such as ``bearing.gs``); unit ``m/s2`` or ``g``.
    hop_s:
        Window hop in seconds (default: the window length, no overlap).
    reject:
        OOD threshold: rows with ``ood_score > reject`` get ``pred = "unknown"``.
    keep_spectra:
        ``envelope`` only: keep the envelope spectra in ``attrs`` (:func:`diagnose_envelope`).
    max_memory_bytes:
        Limit (bytes) on the MC-dropout passes' estimated memory, checked before they run
        (:func:`diagnostics.uncertainty.mc_dropout`; ``None``: the default 4 GiB).
    """
    from diagnostics.bank import bank_frame
    from diagnostics.envelope import EnvelopeModel

    if method not in ALL_METHODS:
        raise InputError("method", method, f"must be one of {', '.join(ALL_METHODS)}")
    if (method == "envelope") != isinstance(model, EnvelopeModel):
        raise InputError("method", method, "the envelope method needs an EnvelopeModel (cbm calibrate's machine "
                         "configuration), the other methods a trained network")
    if method == "envelope":
        return diagnose_envelope(model, data, fs_hz=fs_hz, rpm=rpm, label=label, var=var, fs_var=fs_var, unit=unit,
                                 hop_s=hop_s, reject=reject, keep_spectra=keep_spectra)
    if reject is not None and not (isinstance(reject, (int, float)) and math.isfinite(reject) and reject > 0):
        raise InputError("reject", reject, "must be a positive OOD score (1 = the 99th percentile in-domain)")
    tm = _as_model(model, device)
    if reject is not None and tm.ood is None:
        raise InputError("reject", reject, "this model has no OOD statistics (train it again)")
    x, cols, y, ids, parts = _network_inputs(tm, data, fs_hz, rpm, label, var, fs_var, unit, hop_s)
    post = _posterior(tm, x, method, k, seed, max_memory_bytes)
    score = None
    if parts is not None:
        score = np.max(np.stack(list(parts.values())), axis=0)
        if not np.all(np.isfinite(score)):
            raise InputError("model", "ood.npz", "the OOD score is not finite (check the model)")
        feat = [parts[k] for k in ("embedding", "input") if k in parts]
        cols["ood_features"] = np.max(np.stack(feat), axis=0)
        if "spectrum" in parts:
            cols["ood_spectrum"] = parts["spectrum"]
    frame = bank_frame(post, labels=y, defect_ids=ids, recording=cols["recording"].to_numpy(),
                       meta=cols.drop(columns=["recording"]), classes=tm.classes, ood_score=score, reject=reject)
    frame.attrs["source"] = parts_source(data)
    return frame


def diagnose_envelope(
    model,
    data,
    fs_hz: float | None = None,
    rpm: float | None = None,
    label: str | None = None,
    var: str | None = None,
    fs_var: str | None = None,
    unit: str | None = None,
    hop_s: float | None = None,
    reject: float | None = None,
    keep_spectra: bool = False,
) -> pd.DataFrame:
    """The posterior bank of the envelope method (:mod:`diagnostics.envelope`); arguments as :func:`diagnose`.

    Every window needs its shaft speed (``rpm``, a manifest's ``rpm`` or the data's ``speed_rpm``).
    With ``keep_spectra`` the frame's ``attrs["spectra"]`` holds ``(ses (N, C, F), df_hz)`` for the report.
    """
    from diagnostics.bank import bank_frame
    from diagnostics.envelope import FAMILIES

    if reject is not None and not (isinstance(reject, (int, float)) and math.isfinite(reject) and reject > 0):
        raise InputError("reject", reject, "must be a positive OOD score (1 = the 99th percentile in-domain)")
    if reject is not None and model.ood is None:
        raise InputError("reject", reject, "this envelope model has no OOD statistics (run cbm calibrate again)")

    def cut(rec, r, name):
        w = model_windows(rec, model.spec(rec.n_channels), rpm=r, hop_s=hop_s, source_name=name)
        if w.rpm is None:
            raise InputError("rpm", None, f"{name}: the envelope method needs the shaft speed (give --rpm, a manifest "
                             "rpm column or a speed_rpm column)")
        return w

    # a manifest whose every row gives its speed is read in chunks: the fastest speed, which sets the bands
    # every window is read in, is known before any recording is
    top = None
    if _is_manifest(data) and all(e.rpm is not None for e in data):
        top = max(e.rpm for e in data)
        chunks = _chunks(model, data, fs_hz, rpm, label, var, fs_var, unit)
    else:
        chunks = [_parts(model, data, fs_hz, rpm, label, var, fs_var, unit)]
    inds, specs, scores, frames, ys, idss, offset = [], [], [], [], [], [], 0
    for parts in chunks:
        wins, cols, y, ids = _collect(parts, cut, rpm_column=True)
        x = np.concatenate([w.x[:, :1] for w in wins])  # the first channel (a_x, along the load), as calibrated
        got = model.indicators(x, np.concatenate([w.rpm for w in wins]), keep_spectra=keep_spectra, top_rpm=top)
        inds.append(got[0] if keep_spectra else got)
        specs.append(got[1] if keep_spectra else None)
        scores.append(model.ood_score(x))
        cols["recording"] += offset
        offset += sum(rec.n for rec, *_ in parts)
        frames.append(cols)
        ys.append(y)
        idss.append(ids)
    cols = frames[0] if len(frames) == 1 else pd.concat(frames, ignore_index=True)
    y = None if any(v is None for v in ys) else np.concatenate(ys)
    ids = np.concatenate(idss)
    ind = inds[0] if len(inds) == 1 else _join_indicators(inds)
    spectra = None
    if keep_spectra:
        spectra = specs[0] if len(specs) == 1 else (np.concatenate([sp[0] for sp in specs]), specs[0][1])
    score = None if scores[0] is None else np.concatenate(scores)
    post = posterior_from_samples(model.posterior(ind)[None], "envelope")  # one prediction: MI = 0
    t = model.standardized(ind)
    for j, c in enumerate(model.classes[1:]):
        cols[f"t_{c}"] = t[:, j]
    for j, c in enumerate(FAMILIES):
        if c in model.classes:
            cols[f"peak_{c}"] = ind.peak[:, j]
    # the band of the fault family that stands out most (each family is read in its own band)
    top = np.array([FAMILIES.index(c) for c in model.classes[1:]])[np.argmax(t, axis=1)]
    cols["band_lo_hz"] = ind.band_hz[np.arange(len(t)), top, 0]
    cols["band_hi_hz"] = ind.band_hz[np.arange(len(t)), top, 1]
    frame = bank_frame(post, labels=y, defect_ids=ids, recording=cols["recording"].to_numpy(),
                       meta=cols.drop(columns=["recording"]), classes=model.classes, ood_score=score, reject=reject)
    frame.attrs["source"] = parts_source(data)
    if spectra is not None:
        frame.attrs["spectra"] = spectra
        frame.attrs["indicators"] = ind
    return frame


def _join_indicators(parts):
    """One :class:`~diagnostics.envelope.Indicators` of the windows of several chunks, in order."""
    from diagnostics.envelope import Indicators

    first = parts[0]
    return Indicators(*(np.concatenate([getattr(p, f) for p in parts]) for f in ("z", "peak", "speed_factor")),
                      ratios={k: np.concatenate([p.ratios[k] for p in parts]) for k in first.ratios},
                      band_hz=None if first.band_hz is None else np.concatenate([p.band_hz for p in parts]))


def parts_source(data) -> str:
    """A short description of ``data`` for reports."""
    if isinstance(data, (list, tuple)):
        return f"manifest ({len(data)} recordings)"
    if isinstance(data, Recordings):
        return data.source
    return str(data) if isinstance(data, (str, Path)) else "array"


def write_diagnosis(model: TrainedModel | str | Path, data, out: str | Path, **kwargs) -> pd.DataFrame:
    """Diagnose ``data`` (:func:`diagnose`, same keyword arguments) and write the bank to ``out``.

    The one place a posterior bank is written from a model (``cbm diagnose`` and ``cbm reproduce``);
    the bank is complete and checked before the file appears (atomic write). Returns the frame.
    """
    from diagnostics.bank import write_bank

    frame = diagnose(model, data, **kwargs)
    write_bank(frame, out)
    return frame
