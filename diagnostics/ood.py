"""Out-of-distribution (domain-shift) score: Mahalanobis distance on the penultimate layer.

Following Lee et al. (2018), the deterministic ``fc1`` features ``h = embed(x)`` (32 ReLU units of
the Table-2 CNN) of the *training* split are modelled as class-conditional Gaussians with class
means ``mu_c`` and one shared covariance ``Sigma``, shrunk towards its mean variance so that it is
invertible even when some units are dead (``Sigma_s = (1 - a) Sigma + a tr(Sigma)/D I``, ``a =
SHRINKAGE``). The raw score of a window is the smallest squared distance to a class mean,

    d^2(h) = min_c (h - mu_c)^T Sigma_s^{-1} (h - mu_c),

and it is *calibrated on the validation split*: ``d^2 / q``, with ``q`` the 99th percentile of
``d^2`` over the validation windows (whole defects the network never saw).

A network can map a shifted input onto a familiar embedding (ReLU features saturate), so the input
is checked as well: with per-class means ``m_ck`` and standard deviations ``s_ck`` of the
standardised training features ``z_k`` (floored at ``STD_FLOOR``, in units of the pooled standard
deviation), the class-conditional diagonal Mahalanobis distance
``z^2 = min_c mean_k ((z_k - m_ck) / s_ck)^2`` is calibrated in the same way. The reported score is the
larger of the two calibrated distances, so a score of 1 is (at most) the 99th percentile of
in-domain data, and ``cbm diagnose --reject 1`` turns about 1-2 % of in-domain windows (and every
window much further out) into ``unknown``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from cbm_common import InputError, atomic_output

__all__ = ["QUANTILE", "SHRINKAGE", "STD_FLOOR", "OODModel", "embeddings"]

#: Shrinkage of the shared covariance towards its mean variance.
SHRINKAGE = 0.1
#: The validation quantile that maps to a score of 1.
QUANTILE = 0.99
#: Floor of the per-class feature standard deviations (standardised units) of the input distance.
STD_FLOOR = 0.1


def embeddings(net: torch.nn.Module, x: np.ndarray | torch.Tensor, batch_size: int = 256) -> np.ndarray:
    """``(N, D)`` float64 deterministic penultimate-layer features ``net.embed(x)`` (eval mode)."""
    from diagnostics.ensemble import eval_batches

    return eval_batches(net, x, net.embed, batch_size)


@dataclass(frozen=True, eq=False)
class OODModel:
    """Class means, shrunk shared precision and validation scale of the Mahalanobis score.

    Attributes
    ----------
    means:
        ``(C, D)`` class means of the training embeddings.
    precision:
        ``(D, D)`` inverse of the shrunk shared covariance.
    scale:
        ``QUANTILE`` quantile of the raw ``d^2`` on the validation split (> 0).
    input_scale:
        ``QUANTILE`` quantile of the input distance on the validation split (``inf``: no input term).
    input_mean, input_std:
        ``(C_classes, C, n_bins)`` per-class mean and floored standard deviation of the standardised
        training features (``None``: no input term).
    """

    means: np.ndarray
    precision: np.ndarray
    scale: float
    input_scale: float = float("inf")
    input_mean: np.ndarray | None = None
    input_std: np.ndarray | None = None

    def __post_init__(self) -> None:
        m = np.asarray(self.means, dtype=np.float64)
        p = np.asarray(self.precision, dtype=np.float64)
        if m.ndim != 2 or p.shape != (m.shape[1], m.shape[1]):
            raise InputError("ood", (m.shape, p.shape), "means must be (C, D) and precision (D, D)")
        if not (np.all(np.isfinite(m)) and np.all(np.isfinite(p)) and np.isfinite(self.scale) and self.scale > 0
                and self.input_scale > 0 and not np.isnan(self.input_scale)):
            raise InputError("ood", "NaN", "OOD statistics must be finite with a positive scale")
        object.__setattr__(self, "input_scale", float(self.input_scale))
        if (self.input_mean is None) != (self.input_std is None):
            raise InputError("ood", "input", "input_mean and input_std go together")
        if self.input_mean is not None:
            im = np.asarray(self.input_mean, dtype=np.float64)
            isd = np.asarray(self.input_std, dtype=np.float64)
            if (im.shape != isd.shape or im.ndim != 3 or im.shape[0] != m.shape[0] or not np.all(np.isfinite(im))
                    or not np.all(isd > 0) or not np.all(np.isfinite(isd)) or not np.isfinite(self.input_scale)):
                raise InputError("ood", "input", "input statistics must be finite (classes, C, n_bins) arrays")
            object.__setattr__(self, "input_mean", im)
            object.__setattr__(self, "input_std", isd)
        object.__setattr__(self, "means", m)
        object.__setattr__(self, "precision", p)
        object.__setattr__(self, "scale", float(self.scale))

    @staticmethod
    def _fit_gaussians(h: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        classes = np.unique(y)
        means = np.stack([h[y == c].mean(axis=0) for c in classes])
        centred = h - means[np.searchsorted(classes, y)]
        cov = centred.T @ centred / max(len(h) - len(classes), 1)
        d = cov.shape[0]
        shrunk = (1 - SHRINKAGE) * cov + SHRINKAGE * max(np.trace(cov) / d, 1e-12) * np.eye(d)
        return means, np.linalg.inv(shrunk)

    @classmethod
    def fit(cls, h_train: np.ndarray, y_train: np.ndarray, h_val: np.ndarray, z_train: np.ndarray | None = None,
            z_val: np.ndarray | None = None) -> OODModel:
        """Fit on training embeddings (and standardised features ``z_train``, ``(N, C, n_bins)``) with
        their classes; calibrate on the validation embeddings ``h_val`` and features ``z_val``."""
        y = np.asarray(y_train)
        means, prec = cls._fit_gaussians(np.asarray(h_train, float), y)
        scale = max(float(np.quantile(cls(means, prec, 1.0).raw(h_val), QUANTILE)), 1e-12)
        if z_train is None or z_val is None:
            return cls(means, prec, scale)
        z = np.asarray(z_train, dtype=np.float64)
        im = np.stack([z[y == c].mean(axis=0) for c in np.unique(y)])
        isd = np.stack([np.maximum(z[y == c].std(axis=0), STD_FLOOR) for c in np.unique(y)])
        probe = cls(means, prec, scale, 1.0, im, isd)
        return cls(means, prec, scale, max(float(np.quantile(probe.input_raw(z_val), QUANTILE)), 1e-12), im, isd)

    def input_raw(self, z: np.ndarray) -> np.ndarray:
        """``(N,)`` class-conditional diagonal distance of standardised features ``(N, C, n_bins)``."""
        z = np.asarray(z, dtype=np.float64)
        d = ((z[:, None] - self.input_mean[None]) / self.input_std[None]) ** 2
        return d.reshape(d.shape[0], d.shape[1], -1).mean(axis=2).min(axis=1)

    def raw(self, h: np.ndarray) -> np.ndarray:
        """``(N,)`` smallest squared Mahalanobis distance to a class mean."""
        diff = np.asarray(h, dtype=np.float64)[:, None, :] - self.means[None]
        return np.einsum("ncd,de,nce->nc", diff, self.precision, diff).min(axis=1)

    def score(self, h: np.ndarray, z: np.ndarray | None = None) -> np.ndarray:
        """``(N,)`` calibrated score: ``max(d^2 / scale, z^2 / input_scale)`` (1 = the validation quantile)."""
        s = self.raw(h) / self.scale
        if z is not None and self.input_mean is not None:
            s = np.maximum(s, self.input_raw(z) / self.input_scale)
        return s

    def save(self, path: str | Path) -> None:
        """Write atomically to an ``.npz`` (``means``, ``precision``, ``scale``)."""
        with atomic_output(path, "--out") as tmp:
            with open(tmp, "wb") as fh:
                extra = {} if self.input_mean is None else {"input_scale": np.float64(self.input_scale),
                                                            "input_mean": self.input_mean, "input_std": self.input_std}
                np.savez(fh, means=self.means, precision=self.precision, scale=np.float64(self.scale), **extra)

    @classmethod
    def load(cls, path: str | Path) -> OODModel:
        """Read a file written by :meth:`save` (no pickles)."""
        try:
            with np.load(path, allow_pickle=False) as z:
                if "input_mean" not in z.files:
                    return cls(z["means"], z["precision"], float(z["scale"]))
                return cls(z["means"], z["precision"], float(z["scale"]), float(z["input_scale"]), z["input_mean"],
                           z["input_std"])
        except InputError:
            raise
        except (OSError, ValueError, KeyError, EOFError, TypeError):
            raise InputError("--model", str(path), "not an OOD statistics file (.npz with means, precision, "
                             "scale)") from None
