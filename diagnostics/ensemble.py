"""Deep ensembles (Lakshminarayanan et al. 2017), the second alternative to MC dropout.

``M`` Table-2 networks are trained from independent seeds (:class:`~diagnostics.train.TrainConfig`
``n_members``; the seeds are ``SeedSequence`` children of the training seed) on the same split and
features as the main model. The ensemble posterior is the average of the members' deterministic
(eval-mode) softmax outputs, ``p(s | X) = (1/M) sum_m p(s | X, theta_m)``; entropy, expected entropy
and mutual information follow from the ``(M, N, C)`` member probabilities exactly as for MC dropout
(:func:`diagnostics.uncertainty.posterior_from_samples`).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from cbm_common import InputError
from diagnostics.uncertainty import EMBED_CHUNK, Posterior, posterior_from_samples

__all__ = ["ensemble_posterior", "ensemble_samples", "eval_batches", "softmax_eval"]


def eval_batches(net: nn.Module, x: np.ndarray | torch.Tensor, fn, batch_size: int = EMBED_CHUNK) -> np.ndarray:
    """``fn(batch)`` over ``x`` in eval mode (no dropout, no gradients), as float64 numpy, concatenated.

    ``fn`` maps a batch on the network's device to a tensor; the network's mode is restored.
    """
    dev = next(net.parameters()).device
    xt = torch.as_tensor(x if isinstance(x, torch.Tensor) else np.asarray(x, dtype=np.float32))
    was = net.training
    net.eval()
    out = []
    try:
        with torch.no_grad():
            for lo in range(0, xt.shape[0], batch_size):
                out.append(fn(xt[lo : lo + batch_size].to(dev)).double().cpu().numpy())
    finally:
        net.train(was)
    return np.concatenate(out, axis=0) if out else np.zeros((0, 0))


def softmax_eval(net: nn.Module, x: np.ndarray | torch.Tensor, temperature: float = 1.0,
                 batch_size: int = EMBED_CHUNK) -> np.ndarray:
    """``(N, C)`` eval-mode (no dropout) probabilities ``softmax(logits / temperature)``."""
    return eval_batches(net, x, lambda b: torch.softmax(net(b).double() / float(temperature), dim=1), batch_size)


def ensemble_samples(members: tuple | list, x: np.ndarray | torch.Tensor) -> np.ndarray:
    """``(M, N, C)`` member probabilities."""
    if len(members) == 0:
        raise InputError("method", "ensemble", "this model has no ensemble members (train with --ensemble M)")
    return np.stack([softmax_eval(m, x) for m in members])


def ensemble_posterior(members: tuple | list, x: np.ndarray | torch.Tensor) -> Posterior:
    """Ensemble-average posterior with entropy decomposition."""
    return posterior_from_samples(ensemble_samples(members, x), "ensemble")
