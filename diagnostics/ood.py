"""Out-of-distribution (domain-shift) score: how far a window lies from the training data.

Three distances, each the distance to the ``K``-th nearest training window (Sun et al. 2022, "deep
nearest neighbours"), divided by its 99th percentile (``QUANTILE``) over held-out in-domain windows,
so that 1 is the 99th percentile of in-domain data; the reported ``ood_score`` is the largest:

``embedding``
    The penultimate-layer features ``h = embed(x)`` (the 32 ReLU units of ``fc1``), scaled to unit
    length.
``input``
    A network can map a shifted input onto a familiar embedding (ReLU units saturate), so the
    standardised features themselves are checked, averaged over blocks of adjacent bins down to at
    most ``INPUT_BINS`` per channel (:func:`coarse_input`; root-mean-square distance per block).
``spectrum``
    Features built to be robust (the envelope-order spectra) look alike on two machines on purpose,
    so the raw window is checked too: its log power in ``N_BANDS`` logarithmically spaced bands
    (:func:`band_levels`), standardised by the training windows' mean and spread per band. It flags a
    machine whose floor, resonances or level differ from the training machine's.

Calibration. Distances to the nearest neighbours grow with the variety of defects (a dent of an
unseen size lies far from every training dent), and a validation split holds a dozen defects per
class, too few for a 99th percentile. So each training window's held-out distance is computed
*leaving out its own defect* (every training window of the same ``defect_id``; a healthy window
leaves out only itself), and the scale is the 99th percentile of these distances over the training
and validation windows: the distance a window of an unseen in-domain defect has.

``ood_features`` in the bank is the larger of the first two, ``ood_spectrum`` the third.
``cbm diagnose --reject T`` turns rows with ``ood_score > T`` into ``pred = "unknown"``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from cbm_common import InputError, atomic_output

__all__ = ["INPUT_BINS", "K", "N_BANDS", "QUANTILE", "KNNTerm", "OODModel", "band_levels", "coarse_input", "embeddings"]

#: The held-out quantile that maps to a score of 1.
QUANTILE = 0.99
#: Neighbour whose distance is the score (the K-th nearest training window).
K = 5
#: Largest number of bins per channel of the input descriptor.
INPUT_BINS = 128
#: Bands of the spectrum descriptor, log-spaced from ``BAND_LO_HZ`` to the Nyquist frequency.
N_BANDS = 24
BAND_LO_HZ = 20.0
#: Floor of the per-band spread (decades) used to standardise the spectrum descriptor.
BAND_STD_FLOOR = 0.05
_CHUNK = 256


def embeddings(net: torch.nn.Module, x: np.ndarray | torch.Tensor, batch_size: int = 256) -> np.ndarray:
    """``(N, D)`` float64 deterministic penultimate-layer features ``net.embed(x)`` (eval mode)."""
    from diagnostics.ensemble import eval_batches

    return eval_batches(net, x, net.embed, batch_size)


def coarse_input(z: np.ndarray) -> np.ndarray:
    """``(N, C, n_bins)`` standardised features -> ``(N, C, <= INPUT_BINS)`` block means of adjacent bins."""
    z = np.asarray(z, dtype=np.float64)
    step = int(np.ceil(z.shape[-1] / INPUT_BINS))
    if step <= 1:
        return z
    n = z.shape[-1] // step * step
    return z[..., :n].reshape(*z.shape[:-1], n // step, step).mean(axis=-1)


def band_levels(windows: np.ndarray, fs_hz: float) -> np.ndarray:
    """``(N, C, N_BANDS)`` log10 mean power (m²/s⁴) of ``(N, C, T)`` windows in log-spaced bands."""
    x = np.asarray(windows, dtype=np.float64)
    x = x - x.mean(axis=-1, keepdims=True)
    p = np.abs(np.fft.rfft(x, axis=-1)) ** 2 / x.shape[-1] ** 2
    f = np.fft.rfftfreq(x.shape[-1], 1.0 / fs_hz)
    edges = np.geomspace(BAND_LO_HZ, fs_hz / 2, N_BANDS + 1)
    idx = np.clip(np.searchsorted(f, edges), 1, len(f))
    cs = np.concatenate([np.zeros(p.shape[:-1] + (1,)), np.cumsum(p, axis=-1)], axis=-1)
    power = (cs[..., idx[1:]] - cs[..., idx[:-1]]) / np.maximum(idx[1:] - idx[:-1], 1)
    return np.log10(power + 1e-12)


def _kth_distance(x: np.ndarray, ref: np.ndarray, k: int, x_groups: np.ndarray | None = None,
                  ref_groups: np.ndarray | None = None) -> np.ndarray:
    """``(N,)`` RMS (per dimension) distance of each row of ``x`` to its ``k``-th nearest row of ``ref``.

    With groups, reference rows of the same group as the query row are left out.
    """
    x = np.asarray(x, dtype=np.float64).reshape(len(x), -1)
    ref = np.asarray(ref, dtype=np.float64).reshape(len(ref), -1)
    r2 = (ref**2).sum(axis=1)
    out = np.empty(len(x))
    kk = min(k, len(ref))
    for lo in range(0, len(x), _CHUNK):
        xb = x[lo: lo + _CHUNK]
        d2 = np.maximum((xb**2).sum(axis=1)[:, None] + r2[None] - 2.0 * xb @ ref.T, 0.0)
        if x_groups is not None:
            d2[x_groups[lo: lo + _CHUNK, None] == ref_groups[None]] = np.inf
        part = np.partition(d2, kk - 1, axis=1)[:, kk - 1]
        out[lo: lo + _CHUNK] = np.sqrt(part / x.shape[1])
    return out


@dataclass(frozen=True, eq=False)
class KNNTerm:
    """One calibrated nearest-neighbour distance.

    Attributes
    ----------
    reference:
        ``(N, D)`` float32 descriptors of the training windows (after :meth:`transform`).
    mean, std:
        ``(D,)`` standardisation applied before the distance.
    unit_rows:
        Scale each standardised descriptor to unit length (for the embedding).
    scale:
        ``QUANTILE`` quantile of the held-out distances (module docstring).
    """

    reference: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    unit_rows: bool
    scale: float

    def __post_init__(self) -> None:
        ref = np.asarray(self.reference, dtype=np.float32)
        mean = np.asarray(self.mean, dtype=np.float64).reshape(-1)
        std = np.asarray(self.std, dtype=np.float64).reshape(-1)
        if (ref.ndim != 2 or len(ref) < 1 or mean.shape != (ref.shape[1],) or std.shape != mean.shape
                or not (np.all(np.isfinite(ref)) and np.all(np.isfinite(mean)) and np.all(np.isfinite(std))
                        and np.all(std > 0) and np.isfinite(self.scale) and self.scale > 0)):
            raise InputError("ood", "term", "reference, mean, std must be finite (N, D), (D,), (D,); scale > 0")
        object.__setattr__(self, "reference", ref)
        object.__setattr__(self, "mean", mean)
        object.__setattr__(self, "std", std)
        object.__setattr__(self, "unit_rows", bool(self.unit_rows))
        object.__setattr__(self, "scale", float(self.scale))

    def transform(self, d: np.ndarray) -> np.ndarray:
        """Standardise (and with ``unit_rows`` normalise) ``(N, ...)`` descriptors -> ``(N, D)``."""
        z = (np.asarray(d, dtype=np.float64).reshape(len(d), -1) - self.mean) / self.std
        if self.unit_rows:
            z = z / np.maximum(np.linalg.norm(z, axis=1, keepdims=True), 1e-12)
        return z

    @classmethod
    def fit(cls, train: np.ndarray, groups: np.ndarray, extra: np.ndarray, standardize: bool, unit_rows: bool
            ) -> KNNTerm:
        """Reference = ``train``; scale from leave-own-defect-out distances of ``train`` and distances of
        the held-out ``extra`` (validation) windows (module docstring)."""
        flat = np.asarray(train, dtype=np.float64).reshape(len(train), -1)
        if standardize:
            mean, std = flat.mean(axis=0), np.maximum(flat.std(axis=0), BAND_STD_FLOOR)
        else:
            mean, std = np.zeros(flat.shape[1]), np.ones(flat.shape[1])
        probe = cls(np.zeros((1, flat.shape[1])), mean, std, unit_rows, 1.0)
        ref = probe.transform(flat)
        held = [_kth_distance(ref, ref, K, groups, groups)]
        if len(extra):
            held.append(_kth_distance(probe.transform(extra), ref, K))
        d = np.concatenate(held)
        d = d[np.isfinite(d)]
        scale = max(float(np.quantile(d, QUANTILE)), 1e-12) if len(d) else 1.0
        return cls(ref.astype(np.float32), mean, std, unit_rows, scale)

    def score(self, d: np.ndarray) -> np.ndarray:
        """``(N,)`` calibrated distance (1 = the held-out quantile)."""
        return _kth_distance(self.transform(d), self.reference, K) / self.scale


_SETTINGS = {"embedding": (False, True), "input": (False, False), "spectrum": (True, False)}


@dataclass(frozen=True, eq=False)
class OODModel:
    """The calibrated distances of the module docstring, by name (``embedding``, ``input``, ``spectrum``)."""

    terms: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if "embedding" not in self.terms:
            raise InputError("ood", sorted(self.terms), "needs the embedding term")
        for name, t in self.terms.items():
            if name not in _SETTINGS or not isinstance(t, KNNTerm):
                raise InputError("ood", name, f"unknown term (allowed: {', '.join(_SETTINGS)})")

    @classmethod
    def fit(cls, groups: np.ndarray, train: dict[str, np.ndarray], val: dict[str, np.ndarray]) -> OODModel:
        """Fit on the training windows (``groups``: their defect ids, healthy rows negative) and the
        validation windows; ``train``/``val`` map term names to ``(N, ...)`` descriptors."""
        g = np.asarray(groups, dtype=np.int64)
        g = np.where(g >= 0, g, -1 - np.arange(len(g)))  # a healthy window is its own group
        return cls({k: KNNTerm.fit(train[k], g, val.get(k, np.zeros((0,) + np.shape(train[k])[1:])),
                                   *_SETTINGS[k]) for k in _SETTINGS if k in train})

    def components(self, data: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Calibrated distances per term, for the terms present in both the model and ``data``."""
        return {k: t.score(data[k]) for k, t in self.terms.items() if k in data}

    def score(self, data: dict[str, np.ndarray]) -> np.ndarray:
        """``(N,)`` ``ood_score``: the largest calibrated distance."""
        return np.max(np.stack(list(self.components(data).values())), axis=0)

    def save(self, path: str | Path) -> None:
        """Write atomically to an ``.npz`` (``<term>_reference|mean|std|unit_rows|scale``)."""
        arrays = {}
        for k, t in self.terms.items():
            arrays.update({f"{k}_reference": t.reference, f"{k}_mean": t.mean, f"{k}_std": t.std,
                           f"{k}_unit_rows": np.bool_(t.unit_rows), f"{k}_scale": np.float64(t.scale)})
        with atomic_output(path, "out") as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, **arrays)

    @classmethod
    def load(cls, path: str | Path) -> OODModel:
        """Read a file written by :meth:`save` (no pickles)."""
        try:
            with np.load(path, allow_pickle=False) as z:
                terms = {k: KNNTerm(z[f"{k}_reference"], z[f"{k}_mean"], z[f"{k}_std"], bool(z[f"{k}_unit_rows"]),
                                    float(z[f"{k}_scale"])) for k in _SETTINGS if f"{k}_reference" in z.files}
                return cls(terms)
        except InputError:
            raise
        except (OSError, ValueError, KeyError, EOFError, TypeError):
            raise InputError("model", str(path), "not an OOD statistics file (.npz of nearest-neighbour "
                             "references)") from None
