"""The model directory written by ``cbm train`` and read by ``cbm diagnose`` (``docs/formats.md``).

=====================  ===================================================================
file                   content
=====================  ===================================================================
``config.json``        ``schema_version``, feature spec (``fs_hz``, ``n_samples``,
                       ``f_cutoff_hz``, ``window``, ``scale``, ``kind``, ``n_channels``),
                       ``dropout``, ``classes``, ``channels``, ``temperature``,
                       ``rpm_nominal``, ``n_members``, training config;
                       written last, so its presence marks a complete directory
``weights.pt``         ``state_dict`` of the Table-2 CNN (``torch.load(weights_only=True)``)
``normalization.npz``  ``mean``, ``std``: ``(C, n_bins)`` float32 training statistics
``ood.npz``            nearest-neighbour references and scales of the OOD score (:mod:`diagnostics.ood`)
``members/member_<i>.pt``  state_dicts of the deep-ensemble members (when trained)
``metrics.json``       training record: history, best epoch, wall time, validation metrics
=====================  ===================================================================

Every file is written atomically (temporary file + rename). Reading checks every file before
anything is used: a file that is not what it should be (a pickle instead of a tensor file, a
``config.json`` that is not an object, NaN weights, a temperature that is not a positive number)
is an :class:`InputError` naming it.
"""

from __future__ import annotations

import json
import math
import pickle
import warnings
from pathlib import Path

import torch

from cbm_common import InputError, atomic_output
from cbm_common.labels import DIAGNOSTIC_LABELS
from diagnostics.features import FeatureSpec, Normalizer
from diagnostics.ingest import CHANNEL_NAMES
from diagnostics.model import Table2CNN
from diagnostics.ood import OODModel
from diagnostics.train import TrainConfig, TrainedModel, resolve_device

__all__ = ["MODEL_SCHEMA_VERSION", "check_model_dir", "load_model", "save_model"]

MODEL_SCHEMA_VERSION = 1
KIND = "cbm-pomdp diagnostics model"


def _write_json(obj: dict, path: Path) -> None:
    with atomic_output(path, "out") as tmp:
        tmp.write_text(json.dumps(obj, indent=2, allow_nan=False) + "\n")


def _write_state(net: torch.nn.Module, path: Path) -> None:
    state = {k: v.detach().cpu() for k, v in net.state_dict().items()}
    with atomic_output(path, "out") as tmp:
        torch.save(state, tmp)


def check_model_dir(out_dir: str | Path) -> Path:
    """Raise :class:`InputError` (field ``--out``) unless ``out_dir`` can become a model directory."""
    d = Path(out_dir)
    if d.exists() and not d.is_dir():
        raise InputError("out", str(d), "exists and is not a directory")
    for anc in d.parents:  # the first existing ancestor must be a writable directory
        if anc.exists():
            if not anc.is_dir():
                raise InputError("out", str(d), f"{str(anc)!r} is not a directory")
            break
    return d


def save_model(trained: TrainedModel, out_dir: str | Path) -> Path:
    """Write ``trained`` to the directory ``out_dir`` (created with its missing parents)."""
    d = check_model_dir(out_dir)
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError("out", str(d), f"cannot create the directory ({exc.strerror or exc})") from None
    _write_state(trained.model, d / "weights.pt")
    trained.normalizer.save(d / "normalization.npz")
    if trained.members:
        (d / "members").mkdir(exist_ok=True)
        for i, m in enumerate(trained.members):
            _write_state(m, d / "members" / f"member_{i}.pt")
    if trained.ood is not None:
        trained.ood.save(d / "ood.npz")
    _write_json(trained.metrics, d / "metrics.json")
    cfg = {
        "schema_version": MODEL_SCHEMA_VERSION,
        "kind": KIND,
        "architecture": "table2-cnn",
        "classes": list(trained.classes),
        "channels": list(trained.channels),
        "features": trained.spec.to_dict(),
        "dropout": trained.config.dropout,
        "temperature": trained.temperature,
        "rpm_nominal": trained.rpm_nominal,
        "n_members": len(trained.members),
        "train": trained.config.to_dict(),
        "torch_version": torch.__version__,
    }
    _write_json(cfg, d / "config.json")
    return d


def _load_state(path: Path, net: Table2CNN, device: torch.device) -> Table2CNN:
    if not path.is_file():
        raise InputError("model", str(path), "weights file missing")
    try:
        with warnings.catch_warnings():  # e.g. "Detected pickle protocol 4": the refusal below says it all
            warnings.simplefilter("ignore")
            state = torch.load(path, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, OSError, ValueError, KeyError, EOFError, AttributeError,
            TypeError, ImportError):
        raise InputError("model", str(path), "not a weights file (a torch state_dict of tensors)") from None
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise InputError("model", str(path), "not a weights file (a torch state_dict of tensors)")
    try:
        net.load_state_dict(state)
    except (RuntimeError, KeyError, ValueError) as exc:
        raise InputError("model", str(path), f"weights do not fit the model: {' '.join(str(exc).split())[:160]}"
                         ) from None
    bad = [k for k, v in state.items() if v.is_floating_point() and not bool(torch.isfinite(v).all())]
    if bad:
        raise InputError("model", str(path), f"weights are not finite (NaN or inf in {bad[0]})")
    return net.to(device).eval()


def _config(d: Path) -> dict:
    cfg_path = d / "config.json"
    if not cfg_path.is_file():
        raise InputError("model", str(d), "not a model directory (no config.json; run `cbm train`)")
    try:
        cfg = json.loads(cfg_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError("model", str(cfg_path), f"invalid JSON: {exc}") from None
    if not isinstance(cfg, dict):
        raise InputError("model", str(cfg_path), f"must hold a JSON object, found a {type(cfg).__name__}")
    if cfg.get("schema_version") != MODEL_SCHEMA_VERSION:
        raise InputError(
            "model", cfg.get("schema_version"), f"unsupported schema_version (expected {MODEL_SCHEMA_VERSION})"
        )
    for key in ("features", "dropout", "temperature"):
        if key not in cfg:
            raise InputError(f"config.json.{key}", None, f"missing in {cfg_path}")
    return cfg


def _number(cfg: dict, key: str, ok, msg: str) -> float:
    v = cfg.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not ok(v):
        raise InputError(f"config.json.{key}", v, msg)
    return float(v)


def load_model(model_dir: str | Path, device: str = "auto") -> TrainedModel:
    """Read and check a model directory written by :func:`save_model`."""
    d = Path(model_dir)
    if not d.is_dir():
        raise InputError("model", str(d), "model directory not found")
    cfg = _config(d)
    dev = resolve_device(device)
    spec = FeatureSpec.from_dict(cfg["features"])
    dropout = _number(cfg, "dropout", lambda v: 0 <= v < 1, "must be a number in [0, 1)")
    temperature = _number(cfg, "temperature", lambda v: v > 0, "must be a positive finite number")
    classes = cfg.get("classes", list(DIAGNOSTIC_LABELS))
    if (not isinstance(classes, list) or len(classes) < 2 or len(set(map(str, classes))) != len(classes)
            or any(c not in DIAGNOSTIC_LABELS for c in classes)):
        raise InputError("config.json.classes", classes, "must list two or more distinct labels of H, O, I, B")
    classes = tuple(classes)
    channels = cfg.get("channels", list(CHANNEL_NAMES[spec.n_channels]))
    if not isinstance(channels, list) or len(channels) != spec.n_channels or not all(isinstance(c, str)
                                                                                      for c in channels):
        raise InputError("config.json.channels", channels, f"must list {spec.n_channels} channel name(s)")
    channels = tuple(channels)
    n_members = cfg.get("n_members", 0)
    if isinstance(n_members, bool) or not isinstance(n_members, int) or not 0 <= n_members <= 1000:
        raise InputError("config.json.n_members", n_members, "must be an integer in 0..1000")

    def net() -> Table2CNN:
        return Table2CNN(dropout=dropout, in_channels=spec.n_inputs, n_classes=len(classes))

    model = _load_state(d / "weights.pt", net(), dev)
    members = tuple(_load_state(d / "members" / f"member_{i}.pt", net(), dev) for i in range(n_members))
    norm = Normalizer.load(d / "normalization.npz")
    if norm.mean.shape != (spec.n_channels, spec.n_bins):
        raise InputError("model", str(d), f"normalization has shape {norm.mean.shape}, expected "
                         f"({spec.n_channels}, {spec.n_bins})")
    ood = OODModel.load(d / "ood.npz") if (d / "ood.npz").is_file() else None
    train = cfg.get("train", {})
    if not isinstance(train, dict):
        raise InputError("config.json.train", type(train).__name__, "must be a JSON object")
    known = {k: v for k, v in train.items() if k in TrainConfig.__dataclass_fields__}
    if isinstance(known.get("classes"), list):
        known["classes"] = tuple(known["classes"])
    try:
        train_cfg = TrainConfig(**known)
    except (TypeError, ValueError) as exc:
        raise InputError("config.json.train", str(train)[:60], f"invalid ({exc})") from None
    metrics_path = d / "metrics.json"
    try:
        metrics = json.loads(metrics_path.read_text()) if metrics_path.is_file() else {}
    except (json.JSONDecodeError, UnicodeDecodeError):
        metrics = {}
    rpm_nominal = cfg.get("rpm_nominal")
    if rpm_nominal is not None:
        rpm_nominal = _number(cfg, "rpm_nominal", lambda v: v > 0, "must be a positive number (rpm) or null")
    tm = TrainedModel(model, spec, norm, train_cfg, temperature, rpm_nominal, members, metrics, classes, channels,
                      ood)
    _check_outputs(tm)
    return tm


def _check_outputs(tm: TrainedModel) -> None:
    """Raise :class:`InputError` unless the network gives finite logits on a standardised zero input."""
    x = torch.zeros((1, tm.spec.n_inputs, tm.spec.n_bins), device=tm.device)
    with torch.no_grad():
        for i, net in enumerate((tm.model, *tm.members)):
            z = net(x)
            if not bool(torch.isfinite(z).all()):
                raise InputError("model", "member" if i else "weights.pt", "the network's outputs are not finite")
