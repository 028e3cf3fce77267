"""The model directory written by ``cbm train`` and read by ``cbm diagnose`` (``docs/formats.md``).

=====================  ===================================================================
file                   content
=====================  ===================================================================
``config.json``        ``schema_version``, feature spec (``fs_hz``, ``n_samples``,
                       ``f_cutoff_hz``, ``window``, ``scale``), ``dropout``, ``classes``,
                       ``temperature``, ``rpm_nominal``, ``n_members``, training config;
                       written last, so its presence marks a complete directory
``weights.pt``         ``state_dict`` of the Table-2 CNN (``torch.load(weights_only=True)``)
``normalization.npz``  ``mean``, ``std``: ``(2, n_bins)`` float32 training statistics
``members/member_<i>.pt``  state_dicts of the deep-ensemble members (when trained)
``metrics.json``       training record: history, best epoch, wall time, validation metrics
=====================  ===================================================================

Every file is written atomically (temporary file + rename).
"""

from __future__ import annotations

import json
from pathlib import Path

import torch

from cbm_common import InputError, atomic_output
from diagnostics.features import FeatureSpec, Normalizer
from diagnostics.model import Table2CNN
from diagnostics.train import TrainConfig, TrainedModel, resolve_device

__all__ = ["MODEL_SCHEMA_VERSION", "check_model_dir", "load_model", "save_model"]

MODEL_SCHEMA_VERSION = 1
KIND = "cbm-pomdp diagnostics model"


def _write_json(obj: dict, path: Path) -> None:
    with atomic_output(path, "--out") as tmp:
        tmp.write_text(json.dumps(obj, indent=2, allow_nan=False) + "\n")


def _write_state(net: torch.nn.Module, path: Path) -> None:
    state = {k: v.detach().cpu() for k, v in net.state_dict().items()}
    with atomic_output(path, "--out") as tmp:
        torch.save(state, tmp)


def check_model_dir(out_dir: str | Path) -> Path:
    """Raise :class:`InputError` (field ``--out``) unless ``out_dir`` can become a model directory."""
    d = Path(out_dir)
    if d.exists() and not d.is_dir():
        raise InputError("--out", str(d), "exists and is not a directory")
    if not d.parent.is_dir():
        raise InputError("--out", str(d), f"parent directory {str(d.parent)!r} does not exist")
    return d


def save_model(trained: TrainedModel, out_dir: str | Path) -> Path:
    """Write ``trained`` to the directory ``out_dir`` (created if needed)."""
    d = check_model_dir(out_dir)
    d.mkdir(exist_ok=True)
    _write_state(trained.model, d / "weights.pt")
    trained.normalizer.save(d / "normalization.npz")
    if trained.members:
        (d / "members").mkdir(exist_ok=True)
        for i, m in enumerate(trained.members):
            _write_state(m, d / "members" / f"member_{i}.pt")
    _write_json(trained.metrics, d / "metrics.json")
    cfg = {
        "schema_version": MODEL_SCHEMA_VERSION,
        "kind": KIND,
        "architecture": "table2-cnn",
        "classes": ["H", "O", "I", "B"],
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


def _load_state(path: Path, dropout: float, device: torch.device) -> Table2CNN:
    if not path.is_file():
        raise InputError("--model", str(path), "weights file missing")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
        net = Table2CNN(dropout=dropout)
        net.load_state_dict(state)
    except (RuntimeError, OSError, ValueError, KeyError, EOFError) as exc:
        raise InputError("--model", str(path), f"cannot load weights: {' '.join(str(exc).split())[:200]}") from None
    return net.to(device).eval()


def load_model(model_dir: str | Path, device: str = "auto") -> TrainedModel:
    """Read a model directory written by :func:`save_model`."""
    d = Path(model_dir)
    if not d.is_dir():
        raise InputError("--model", str(d), "model directory not found")
    cfg_path = d / "config.json"
    if not cfg_path.is_file():
        raise InputError("--model", str(d), "not a model directory (no config.json; run `cbm train`)")
    try:
        cfg = json.loads(cfg_path.read_text())
    except json.JSONDecodeError as exc:
        raise InputError("--model", str(cfg_path), f"invalid JSON: {exc}") from None
    if cfg.get("schema_version") != MODEL_SCHEMA_VERSION:
        raise InputError(
            "--model", cfg.get("schema_version"), f"unsupported schema_version (expected {MODEL_SCHEMA_VERSION})"
        )
    dev = resolve_device(device)
    spec = FeatureSpec.from_dict(cfg["features"])
    dropout = float(cfg["dropout"])
    net = _load_state(d / "weights.pt", dropout, dev)
    members = tuple(_load_state(d / "members" / f"member_{i}.pt", dropout, dev) for i in range(int(cfg["n_members"])))
    norm = Normalizer.load(d / "normalization.npz")
    if norm.mean.shape != (2, spec.n_bins):
        raise InputError("--model", str(d), f"normalization has shape {norm.mean.shape}, expected (2, {spec.n_bins})")
    train_cfg = TrainConfig(**{k: v for k, v in cfg["train"].items() if k in TrainConfig.__dataclass_fields__})
    metrics_path = d / "metrics.json"
    metrics = json.loads(metrics_path.read_text()) if metrics_path.is_file() else {}
    return TrainedModel(net, spec, norm, train_cfg, float(cfg["temperature"]), cfg.get("rpm_nominal"), members, metrics)
