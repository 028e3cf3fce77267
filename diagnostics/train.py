"""Training the Table-2 CNN: grouped validation split, cross-entropy + L2, early stopping.

Objective
---------
Mini-batch Adam on the mean cross-entropy of the logits. The L2 term is Adam's coupled weight decay
``lambda`` on every parameter, i.e. the gradient of ``CE + (lambda / 2) ||theta||^2`` (paper
section 3.2.2: "cross-entropy loss ... augmented with an L2 regularization term").

Validation split and stopping rule
----------------------------------
The validation split is *grouped by defect*: all signals of one physical defect (same ``defect_id``)
go to the same side, so validation measures generalisation to unseen defects, not to a new noise
realisation of a defect seen in training. Healthy signals (``defect_id = -1``) are their own
groups. Groups are drawn per class (stratified), ``round(val_fraction * n_groups)`` of each class
(at least one when the class has two or more groups).

After every epoch the validation NLL of the deterministic (eval-mode) network is computed. Training
stops after ``patience`` epochs without an improvement of at least ``1e-4`` or at ``max_epochs``;
the weights of the best epoch are restored. The temperature for temperature scaling is then fitted
on the same validation split (:func:`diagnostics.calibration.fit_temperature`).

Determinism
-----------
Seeds ``torch.manual_seed(seed)``, a seeded shuffling generator, and runs under
``torch.use_deterministic_algorithms(True)`` with a fixed thread count (restored afterwards), so
on the CPU a seed (and thread count) fixes the weights bit for bit on one CPU model. Across instruction
sets (AVX-512 against AVX2, say) the float32 kernels round differently and the weights differ
(docs/assumptions.md, section 4, gives the effect on the reproduction).
"""

from __future__ import annotations

import contextlib
import copy
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field

import numpy as np
import torch
from torch import nn

from cbm_common import InputError, as_generator, spawn
from cbm_common.labels import DIAGNOSTIC_LABELS
from cbm_common.progress import progress_bar
from diagnostics.calibration import calibration_report, fit_temperature
from diagnostics.features import (
    DEFAULT_BAND_MIN_HZ,
    DEFAULT_F_CUTOFF_HZ,
    DEFAULT_MAX_ORDER,
    FEATURE_KINDS,
    FeatureSpec,
    Normalizer,
    with_coordinate,
)
from diagnostics.features import features as compute_features
from diagnostics.ingest import Recordings, shaft_speed_rpm
from diagnostics.model import Table2CNN
from diagnostics.ood import OODModel, band_levels, coarse_input, embeddings
from diagnostics.uncertainty import mc_dropout

__all__ = ["TrainConfig", "TrainedModel", "check_trainable", "deterministic_torch", "fit", "grouped_split",
           "model_classes", "resolve_device"]


@dataclass(frozen=True)
class TrainConfig:
    """Training hyper-parameters (defaults used for the paper reproduction).

    Attributes
    ----------
    seed:
        Seeds the split, the initial weights, the shuffling and dropout.
    f_cutoff_hz, window, scale:
        Feature cut-off (Hz), FFT window and amplitude scale (:class:`~diagnostics.features.FeatureSpec`).
    dropout:
        Drop probability after ``fc1`` (not given in the paper).
    lr, weight_decay:
        Adam step size and L2 coefficient ``lambda``.
    batch_size, max_epochs, patience:
        Mini-batch size; epoch limit; early-stopping patience (epochs).
    val_fraction:
        Share of defect groups (per class) held out for validation.
    n_members:
        Deep-ensemble members trained in addition to the main model (0: none).
    n_threads:
        Torch CPU threads during training (``None``: leave torch's setting). Default 1: the network is
        small, so one thread is about as fast as two on a quiet machine and many times faster on a
        busy one (docs/diagnostics.md, "Performance"), and the weights are then the same on every
        machine.
    device:
        ``"auto"`` (CUDA when available, else CPU), ``"cpu"`` or ``"cuda"``.
    features:
        ``"fft"`` (default, the paper) or ``"envelope-order"`` (:mod:`diagnostics.features`).
    max_order, band_min_hz:
        Envelope-order features: highest shaft order kept, and the lowest frequency (Hz) where a
        kurtogram band may start (below it lie the shaft harmonics and the contact resonance).
    classes:
        Labels to train on, a subset of H, O, I, B (``None``: the labels present in the data);
        rows of other labels are left out.
    """

    seed: int = 0
    f_cutoff_hz: float = DEFAULT_F_CUTOFF_HZ
    window: str = "hann"
    scale: str = "linear"
    dropout: float = 0.5
    lr: float = 1e-2
    weight_decay: float = 1e-3
    batch_size: int = 32
    max_epochs: int = 150
    patience: int = 25
    val_fraction: float = 0.2
    n_members: int = 0
    n_threads: int | None = 1
    device: str = "auto"
    features: str = "fft"
    max_order: float = DEFAULT_MAX_ORDER
    classes: tuple[str, ...] | None = None
    band_min_hz: float = DEFAULT_BAND_MIN_HZ

    def __post_init__(self) -> None:
        if self.classes is not None:
            cl = tuple(str(c).strip().upper() for c in self.classes)
            bad = [c for c in cl if c not in DIAGNOSTIC_LABELS]
            if bad or len(set(cl)) != len(cl) or len(cl) < 2:
                raise InputError("classes", ",".join(cl), "need two or more distinct labels of H, O, I, B")
            object.__setattr__(self, "classes", tuple(c for c in DIAGNOSTIC_LABELS if c in cl))
        checks = [
            ("seed", self.seed, isinstance(self.seed, int) and self.seed >= 0, "must be an integer >= 0"),
            ("dropout", self.dropout, 0 <= self.dropout < 1, "must lie in [0, 1)"),
            ("lr", self.lr, self.lr > 0, "must be > 0"),
            ("weight_decay", self.weight_decay, self.weight_decay >= 0, "must be >= 0"),
            ("batch_size", self.batch_size, self.batch_size >= 1, "must be >= 1"),
            ("max_epochs", self.max_epochs, self.max_epochs >= 1, "must be >= 1"),
            ("patience", self.patience, self.patience >= 1, "must be >= 1"),
            ("val_fraction", self.val_fraction, 0 < self.val_fraction < 1, "must lie in (0, 1)"),
            ("n_members", self.n_members, self.n_members >= 0, "must be >= 0"),
            ("device", self.device, self.device in ("auto", "cpu", "cuda"), "must be auto, cpu or cuda"),
            ("features", self.features, self.features in FEATURE_KINDS, f"must be one of {', '.join(FEATURE_KINDS)}"),
        ]
        for name, value, ok, msg in checks:
            if not ok:
                raise InputError(name, value, msg)

    def to_dict(self) -> dict:
        """The ``train`` entry of a model's ``config.json``."""
        d = asdict(self)
        d["classes"] = None if self.classes is None else list(self.classes)
        return d


@dataclass(frozen=True, eq=False)
class TrainedModel:
    """A trained diagnostics model with everything needed to apply it.

    Attributes
    ----------
    model:
        The Table-2 network (eval mode, on ``device``).
    spec, normalizer:
        Feature definition and training statistics.
    config:
        The :class:`TrainConfig` used.
    temperature:
        Temperature fitted on the validation split (1.0 when not fitted).
    rpm_nominal:
        Median training shaft speed (rpm) used for ``--rpm`` normalisation (``None`` if unknown).
    members:
        Deep-ensemble members (empty tuple when none).
    metrics:
        JSON-ready training record (history, best epoch, wall time, validation metrics).
    classes:
        The model's labels in output order (a subset of H, O, I, B).
    channels:
        Channel layout of the input, e.g. ``("a_x", "a_y")`` or ``("a_x",)``.
    ood:
        Out-of-distribution statistics (:class:`~diagnostics.ood.OODModel`), ``None`` for models
        trained before they existed.
    """

    model: Table2CNN
    spec: FeatureSpec
    normalizer: Normalizer
    config: TrainConfig
    temperature: float = 1.0
    rpm_nominal: float | None = None
    members: tuple = ()
    metrics: dict = field(default_factory=dict)
    classes: tuple[str, ...] = DIAGNOSTIC_LABELS
    channels: tuple[str, ...] = ("a_x", "a_y")
    ood: OODModel | None = None

    @property
    def device(self) -> torch.device:
        """Device the network's parameters live on."""
        return next(self.model.parameters()).device

    def features(self, windows: np.ndarray, rpm: np.ndarray | float | None = None) -> np.ndarray:
        """Standardised ``(M, C, n_bins)`` features of ``(M, C, n_samples)`` windows at the model rate.

        ``rpm`` (scalar or ``(M,)``): shaft speed of each window, used by the envelope-order
        features (default: the model's nominal speed); the fft features ignore it.
        """
        shaft = None
        if self.spec.kind != "fft":
            r = self.rpm_nominal if rpm is None else rpm
            shaft = None if r is None else np.asarray(r, dtype=np.float64) / 60.0
        return with_coordinate(self.normalizer(compute_features(windows, self.spec, shaft)), self.spec)

    def ood_components(self, x: np.ndarray, windows: np.ndarray | None = None) -> dict[str, np.ndarray] | None:
        """Calibrated OOD distances (:mod:`diagnostics.ood`) of network inputs ``x`` and, for the
        spectrum term, of their raw ``windows`` at the model rate; ``None`` without OOD statistics."""
        if self.ood is None:
            return None
        data = {"embedding": embeddings(self.model, x), "input": coarse_input(np.asarray(x)[:, : self.spec.n_channels])}
        if windows is not None:
            data["spectrum"] = band_levels(windows, self.spec.fs_hz)
        return self.ood.components(data)


def resolve_device(device: str = "auto") -> torch.device:
    """``"auto"`` -> CUDA when available, else CPU."""
    if not isinstance(device, str) or not (device in ("auto", "cpu", "cuda") or device.startswith("cuda:")):
        raise InputError("device", device, "must be auto, cpu or cuda")
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise InputError("device", device, "CUDA is not available on this machine")
    return torch.device(device)


@contextlib.contextmanager
def deterministic_torch(seed: int, n_threads: int | None = None) -> Iterator[None]:
    """Seed torch, enable deterministic algorithms and fix the thread count; restore on exit."""
    prev_det = torch.are_deterministic_algorithms_enabled()
    prev_threads = torch.get_num_threads()
    torch.use_deterministic_algorithms(True, warn_only=True)
    if n_threads is not None:
        torch.set_num_threads(int(n_threads))
    try:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(seed))
            yield
    finally:
        torch.use_deterministic_algorithms(prev_det)
        torch.set_num_threads(prev_threads)


def grouped_split(
    labels: np.ndarray, defect_ids: np.ndarray | None, val_fraction: float, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Stratified train/validation split with whole defects on one side.

    Parameters
    ----------
    labels:
        ``(N,)`` class indices.
    defect_ids:
        ``(N,)`` defect ids, ``< 0`` for signals without a defect (each its own group); ``None``
        makes every signal its own group.

    Returns
    -------
    ``(train_idx, val_idx)`` sorted index arrays.
    """
    y = np.asarray(labels, dtype=np.int64)
    n = len(y)
    ids = np.full(n, -1, dtype=np.int64) if defect_ids is None else np.asarray(defect_ids, dtype=np.int64)
    groups = np.where(ids >= 0, ids, -1 - np.arange(n))
    rng = as_generator(seed)
    val = []
    for c in np.unique(y):
        g = np.unique(groups[y == c])
        mixed = np.unique(y[np.isin(groups, g)])
        if len(mixed) > 1:
            raise InputError("defect_id", int(g[0]), "a defect id is shared by signals of different classes")
        n_val = int(round(val_fraction * len(g)))
        if len(g) >= 2:
            n_val = min(max(n_val, 1), len(g) - 1)
        else:
            n_val = 0
        val.extend(rng.permutation(g)[:n_val].tolist())
    is_val = np.isin(groups, np.asarray(val, dtype=np.int64))
    return np.flatnonzero(~is_val), np.flatnonzero(is_val)


def _train_network(
    x_tr: torch.Tensor, y_tr: torch.Tensor, x_va: torch.Tensor, y_va: torch.Tensor,
    cfg: TrainConfig, seed: int, device: torch.device, desc: str, n_classes: int = 4,
) -> tuple[Table2CNN, list[dict], int]:
    """Train one network from ``seed``; return it (best epoch restored), the history and the best epoch."""
    with deterministic_torch(seed, cfg.n_threads):
        net = Table2CNN(dropout=cfg.dropout, in_channels=int(x_tr.shape[1]), n_classes=n_classes).to(device)
        opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        loss_fn = nn.CrossEntropyLoss()
        gen = torch.Generator().manual_seed(int(seed))
        best, best_loss, best_epoch, history = None, np.inf, 0, []
        n = x_tr.shape[0]
        bar = progress_bar(range(cfg.max_epochs), desc=desc)
        for epoch in bar:
            net.train()
            perm = torch.randperm(n, generator=gen)
            tot = 0.0
            for lo in range(0, n, cfg.batch_size):
                idx = perm[lo : lo + cfg.batch_size].to(device)
                opt.zero_grad(set_to_none=True)
                loss = loss_fn(net(x_tr[idx]), y_tr[idx])
                loss.backward()
                opt.step()
                tot += float(loss.detach()) * len(idx)
            net.eval()
            with torch.no_grad():
                logits = net(x_va)
                val_loss = float(loss_fn(logits, y_va))
                val_acc = float((logits.argmax(1) == y_va).float().mean())
            history.append({"epoch": epoch + 1, "train_loss": tot / n, "val_loss": val_loss, "val_acc": val_acc})
            bar.set_postfix(val_loss=f"{val_loss:.3f}", val_acc=f"{val_acc:.2f}")
            if val_loss < best_loss - 1e-4:
                best_loss, best_epoch, best = val_loss, epoch + 1, copy.deepcopy(net.state_dict())
            elif epoch + 1 - best_epoch >= cfg.patience:
                break
        bar.close()
        net.load_state_dict(best)
        net.eval()
    return net, history, best_epoch


def model_classes(rec: Recordings, config: TrainConfig) -> tuple[str, ...]:
    """The labels a model trained on ``rec`` with ``config`` has (the data's, or ``config.classes``)."""
    if rec.labels is None:
        raise InputError("data", rec.source, "training data need labels (H, O, I, B)")
    present = tuple(DIAGNOSTIC_LABELS[c] for c in range(len(DIAGNOSTIC_LABELS)) if np.any(rec.labels == c))
    classes = present if config.classes is None else config.classes
    missing = [c for c in classes if c not in present]
    if missing:
        raise InputError("labels", missing, "training data lack these classes")
    if len(classes) < 2:
        raise InputError("labels", list(classes), "training needs at least two classes")
    return classes


def check_trainable(rec: Recordings, config: TrainConfig) -> FeatureSpec:
    """Raise :class:`InputError` unless ``rec`` can train a model with ``config``; return the feature spec.

    The recordings need labels of at least two classes (all of ``config.classes`` when given), and
    the cut-off must fit their rate and length (:class:`~diagnostics.features.FeatureSpec`); the
    envelope-order features also need each signal's shaft speed. Cheap, so callers can check first.
    """
    model_classes(rec, config)
    spec = FeatureSpec(rec.fs_hz, rec.signals.shape[2], config.f_cutoff_hz, config.window, config.scale,
                       config.features, rec.n_channels, config.max_order, band_min_hz=config.band_min_hz)
    if spec.kind != "fft" and shaft_speed_rpm(rec) is None:
        raise InputError("features", spec.kind, "needs each signal's shaft speed (a speed_rpm or rpm column)")
    return spec


def fit(rec: Recordings, config: TrainConfig | None = None) -> TrainedModel:
    """Train the diagnostics model on labelled recordings.

    Parameters
    ----------
    rec:
        Labelled recordings (``rec.labels`` required; ``rec.defect_ids`` for the grouped split),
        with 1 or 2 channels. The feature window is the recordings' full length ``T`` at their rate.
    config:
        Hyper-parameters (default :class:`TrainConfig`).
    """
    cfg = config or TrainConfig()
    spec = check_trainable(rec, cfg)
    classes = model_classes(rec, cfg)
    t0 = time.perf_counter()
    keep = np.isin(rec.labels, [DIAGNOSTIC_LABELS.index(c) for c in classes])
    if not keep.all():
        rec = rec.subset(np.flatnonzero(keep))
    device = resolve_device(cfg.device)
    rpm = shaft_speed_rpm(rec)
    feats = compute_features(rec.signals, spec, None if rpm is None else rpm / 60.0)
    y_all = np.searchsorted(np.array([DIAGNOSTIC_LABELS.index(c) for c in classes]), rec.labels)
    tr, va = grouped_split(y_all, rec.defect_ids, cfg.val_fraction, cfg.seed)
    if len(va) == 0:
        raise InputError("val_fraction", cfg.val_fraction, "validation split is empty (too few defect groups)")
    norm = Normalizer.fit(feats[tr])
    x = torch.as_tensor(with_coordinate(norm(feats), spec)).to(device)
    y = torch.as_tensor(y_all).to(device)
    k = len(classes)
    seeds = [int(s.generate_state(1)[0]) for s in spawn(cfg.seed, 1 + cfg.n_members)]
    net, history, best_epoch = _train_network(x[tr], y[tr], x[va], y[va], cfg, seeds[0], device, "train", k)
    t_main = time.perf_counter() - t0
    members = []
    for m, s in enumerate(seeds[1:]):
        members.append(_train_network(x[tr], y[tr], x[va], y[va], cfg, s, device, f"member {m + 1}", k)[0])
    with torch.no_grad():
        val_logits = net(x[va]).double().cpu().numpy()
    temperature = fit_temperature(val_logits, y_all[va])
    rpm_nominal = None if rpm is None else float(np.median(rpm))
    post = mc_dropout(net, x[va], k=100, seed=cfg.seed)
    z = coarse_input(x[:, : spec.n_channels].cpu().numpy())
    bands = band_levels(rec.signals, spec.fs_hz)
    groups = rec.defect_ids if rec.defect_ids is not None else np.full(rec.n, -1)
    ood = OODModel.fit(groups[tr], {"embedding": embeddings(net, x[tr]), "input": z[tr], "spectrum": bands[tr]},
                       {"embedding": embeddings(net, x[va]), "input": z[va], "spectrum": bands[va]})
    metrics = {
        "n_train": int(len(tr)), "n_val": int(len(va)),
        "n_val_defects": int(len(np.unique(rec.defect_ids[va][rec.defect_ids[va] >= 0])))
        if rec.defect_ids is not None else None,
        "best_epoch": best_epoch, "epochs_run": len(history),
        "train_wall_time_s": t_main, "total_wall_time_s": time.perf_counter() - t0,
        "device": str(device), "temperature": temperature, "classes": list(classes),
        "n_left_out": int((~keep).sum()),
        "val_mc_dropout": calibration_report(post.probs, y_all[va], classes=classes),
        "history": history,
    }
    return TrainedModel(net, spec, norm, cfg, temperature, rpm_nominal, tuple(members), metrics, classes,
                        rec.channel_names, ood)
