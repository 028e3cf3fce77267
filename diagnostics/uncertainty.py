"""Monte Carlo dropout and information-theoretic uncertainty (paper section 3.2.3).

Math
----
With ``K`` dropout realisations ``w^(k)`` of the weights, the predictive posterior is (eq. 11)

    p(s | X) ~= (1/K) sum_k p(s | X, w^(k)),          s_hat = argmax_s p(s | X)   (eq. 12).

Per sample we report

* predictive entropy   ``H[p] = -sum_s p(s) log p(s)``           (total uncertainty, nats),
* expected entropy     ``E_k H[p(. | X, w^(k))]``                 (aleatoric part),
* mutual information   ``MI = H[p] - E_k H[p_k] >= 0``            (epistemic part, Jensen).

All are in nats, ``0 <= MI <= H[p] <= log C`` for ``C`` classes (4 in the paper).

Batching
--------
Dropout sits only after ``fc1`` (Table 2), so all layers before it are deterministic. The ``K``
passes are batched without a Python loop: the ``(B, 32)`` embedding is computed once in eval mode,
replicated ``K`` times to ``(K*B, 32)`` and sent through dropout (train mode) and ``fc2``. This is
exactly the same computation as replicating the input batch ``K`` times through the whole network
(``replicate="input"``, kept as a reference), only cheaper. The trunk runs in chunks of
:data:`EMBED_CHUNK` samples (cache-friendly); the dropout head in chunks of ``batch_size``.
Every layer except dropout stays in eval mode; the model's modes are restored afterwards.
Randomness comes from ``torch.manual_seed(seed)`` inside :func:`torch.random.fork_rng`, so the
global torch RNG is left untouched.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from cbm_common import InputError

__all__ = [
    "EMBED_CHUNK",
    "Posterior",
    "entropy",
    "mc_dropout",
    "mc_dropout_samples",
    "only_dropout_active",
    "posterior_from_samples",
]


#: Samples per call of the convolutional trunk: small chunks keep the conv activations in cache, which
#: is several times faster than one call on all inputs (docs/diagnostics.md, "Performance").
EMBED_CHUNK = 64


def entropy(p: np.ndarray, axis: int = -1) -> np.ndarray:
    """Shannon entropy in nats along ``axis`` (``0 log 0 = 0``)."""
    p = np.asarray(p, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(p > 0, -p * np.log(p), 0.0)
    return terms.sum(axis=axis)


@dataclass(frozen=True, eq=False)
class Posterior:
    """Posterior over the model's ``C`` labels (H, O, I, B in the paper) for ``N`` samples.

    Attributes
    ----------
    probs:
        ``(N, C)`` float64 posterior mean (eq. 11), rows sum to 1.
    entropy, expected_entropy, mutual_info:
        ``(N,)`` nats; see the module docstring. For a single deterministic prediction
        ``expected_entropy == entropy`` and ``mutual_info == 0``.
    method:
        ``"mc_dropout"``, ``"temperature"``, ``"ensemble"`` or ``"deterministic"``.
    n_samples:
        Number of stochastic passes or members averaged (1 for deterministic methods).
    """

    probs: np.ndarray
    entropy: np.ndarray
    expected_entropy: np.ndarray
    mutual_info: np.ndarray
    method: str
    n_samples: int

    @property
    def pred(self) -> np.ndarray:
        """``(N,)`` point estimates (eq. 12), ties towards the lower index."""
        return np.argmax(self.probs, axis=1)


def posterior_from_samples(samples: np.ndarray, method: str) -> Posterior:
    """Summarise ``(K, N, C)`` per-pass (or per-member) class probabilities."""
    s = np.asarray(samples, dtype=np.float64)
    if s.ndim != 3:
        raise InputError("samples", s.shape, "must be (K, N, n_classes)")
    mean = s.mean(axis=0)
    mean /= mean.sum(axis=1, keepdims=True)
    h = entropy(mean)
    if s.shape[0] == 1:  # one deterministic prediction: no epistemic part (exactly, not up to rounding)
        return Posterior(mean, h, h.copy(), np.zeros_like(h), method, 1)
    eh = entropy(s).mean(axis=0)
    mi = np.maximum(h - eh, 0.0)  # >= 0 by Jensen; clip rounding at ~1e-16
    return Posterior(mean, h, eh, mi, method, int(s.shape[0]))


@contextlib.contextmanager
def only_dropout_active(model: nn.Module) -> Iterator[nn.Module]:
    """Put ``model`` in eval mode except its dropout layers (train mode); restore modes on exit."""
    modes = {m: m.training for m in model.modules()}
    model.eval()
    for m in model.modules():
        if isinstance(m, nn.modules.dropout._DropoutNd):
            m.train()
    try:
        yield model
    finally:
        for m, t in modes.items():
            m.train(t)


def _device_of(model: nn.Module) -> torch.device:
    return next(model.parameters()).device


def mc_dropout_samples(
    model: nn.Module,
    x: np.ndarray | torch.Tensor,
    k: int = 100,
    seed: int = 0,
    batch_size: int = 4096,
    replicate: str = "embedding",
    max_memory: float | None = None,
) -> np.ndarray:
    """``(K, N, C)`` class probabilities of ``K`` dropout passes, batched (no loop over ``K``).

    Parameters
    ----------
    model:
        A :class:`~diagnostics.model.Table2CNN` (``embed``/``head`` split) or, with
        ``replicate="input"``, any classifier with dropout layers.
    x:
        ``(N, 2, L)`` standardised features.
    k:
        Number of stochastic passes ``K >= 1``.
    seed:
        Seed of the dropout masks (results are reproducible; the global RNG is not touched).
    batch_size:
        Samples per chunk; each chunk runs ``K * chunk`` rows at once.
    replicate:
        ``"embedding"`` (default, replicate the deterministic ``fc1`` output) or ``"input"``
        (replicate the input through the whole network; same result, ``K`` times the conv work).
    max_memory:
        Limit in bytes on the estimated memory, checked before any pass
        (:func:`cbm_common.memory.require_memory`; ``None``: its default): the ``(K, N, C)`` result
        and one chunk's ``K * chunk`` rows.
    """
    n = int(np.shape(x)[0])
    out = None
    for lo, probs in _mc_batches(model, x, k, seed, batch_size, replicate, max_memory, keep=n):
        if out is None:
            out = np.empty((probs.shape[0], n, probs.shape[2]), dtype=np.float32)
        out[:, lo : lo + probs.shape[1]] = probs
    if out is None:  # no samples
        out = np.empty((int(k), 0, int(getattr(getattr(model, "fc2", None), "out_features", 0)) or 1), np.float32)
    return out


def _mc_batches(model, x, k, seed, batch_size, replicate, max_memory, keep: int = 0):
    """``(start, (K, b, C) probabilities)`` of each chunk of ``x`` in order, from one stream of masks (the
    same numbers whatever the caller keeps of them); ``keep``: samples whose results the caller holds."""
    from cbm_common.memory import require_memory

    if (isinstance(k, bool) or not isinstance(k, (int, float, np.integer, np.floating)) or not math.isfinite(k)
            or int(k) != k or k < 1):
        raise InputError("k", k, "number of MC dropout passes must be an integer >= 1")
    if replicate not in ("embedding", "input"):
        raise InputError("replicate", replicate, "must be 'embedding' or 'input'")
    k = int(k)
    dev = _device_of(model)
    xt = torch.as_tensor(np.asarray(x, dtype=np.float32) if not isinstance(x, torch.Tensor) else x)
    n = xt.shape[0]
    n_classes = int(getattr(getattr(model, "fc2", None), "out_features", 0)) or 4
    width = int(getattr(getattr(model, "fc1", None), "out_features", 0)) or 32
    step = max(1, batch_size // k) if replicate == "input" else max(1, batch_size)
    rows = k * min(step, max(n, 1))
    # float32: the kept result, one chunk's replicated embedding, its dropout copy and logits; float64: the
    # summary's copies of one chunk's probabilities (posterior_from_samples)
    need = 4.0 * (keep * k * n_classes + rows * (3 * width + 2 * n_classes)) + 24.0 * rows * n_classes
    require_memory(need, max_memory, "k", k, f"{k} MC-dropout passes over {n} windows")
    devices = [dev] if dev.type == "cuda" else []
    with torch.random.fork_rng(devices=devices), torch.no_grad(), only_dropout_active(model):
        torch.manual_seed(int(seed))
        for lo in range(0, n, step):
            xb = xt[lo : lo + step].to(dev)
            b = xb.shape[0]
            if replicate == "embedding":
                h = torch.cat([model.embed(xb[j : j + EMBED_CHUNK]) for j in range(0, b, EMBED_CHUNK)])
                logits = model.head(h.unsqueeze(0).expand(k, b, h.shape[1]).reshape(k * b, h.shape[1]))
            else:
                logits = model(xb.unsqueeze(0).expand(k, *xb.shape).reshape(k * b, *xb.shape[1:]))
            yield lo, torch.softmax(logits.float(), dim=1).reshape(k, b, -1).cpu().numpy()


def mc_dropout(model: nn.Module, x: np.ndarray | torch.Tensor, k: int = 100, seed: int = 0,
               batch_size: int = 4096, max_memory: float | None = None) -> Posterior:
    """MC-dropout posterior (eq. 11) with entropy and mutual information; see :func:`mc_dropout_samples`.

    Each chunk's passes are summarised as they come, so the memory is one chunk's, not ``(K, N, C)``;
    the numbers are those of :func:`posterior_from_samples` on all the samples at once."""
    parts = [posterior_from_samples(p, "mc_dropout")
             for _, p in _mc_batches(model, x, k, seed, batch_size, "embedding", max_memory)]
    if len(parts) == 1:
        return parts[0]
    if not parts:
        return posterior_from_samples(np.empty((int(k), 0, 1), dtype=np.float32), "mc_dropout")
    return Posterior(*(np.concatenate([getattr(q, f) for q in parts])
                       for f in ("probs", "entropy", "expected_entropy", "mutual_info")), "mc_dropout",
                     parts[0].n_samples)

