"""``cbm train``: train the Table-2 CNN diagnostics model on a simulated signal bank."""

from __future__ import annotations

from pathlib import Path

import typer

from analysis.cli.options import Format, FormatOpt, SeedOpt, echo_err, echo_json, handle_errors

__all__ = ["register"]


def register(app: typer.Typer) -> None:
    @app.command("train")
    def train(
        data: Path = typer.Option(
            ..., "--data", help="Training signal bank (.npz from `cbm simulate`).", dir_okay=False
        ),
        out: Path = typer.Option(..., "--out", help="Model directory to write (created with missing parents; files "
                                 "replaced atomically)."),
        seed: int = SeedOpt,
        features: str = typer.Option("fft", "--features", help="Model input: fft (the paper's FFT magnitudes up to "
                                     "--f-cutoff) or envelope-order (squared-envelope spectrum in shaft orders, in "
                                     "the band a fast kurtogram picks; robust to the transfer path)."),
        max_order: float = typer.Option(12.0, "--max-order", help="envelope-order: highest shaft order kept."),
        band_min: float = typer.Option(2000.0, "--band-min", help="envelope-order: lowest frequency (Hz) where the "
                                       "kurtogram's band may start (below: shaft harmonics, contact resonance)."),
        classes: str = typer.Option(None, "--classes", help="Labels to train on, e.g. H,O,I (rows of other labels "
                                    "are left out) [the labels present in --data]."),
        f_cutoff: float = typer.Option(2000.0, "--f-cutoff", help="Highest FFT frequency kept (Hz), below fs/2."),
        dropout: float = typer.Option(0.5, "--dropout", help="Dropout probability after fc1."),
        lr: float = typer.Option(0.01, "--lr", help="Adam step size."),
        epochs: int = typer.Option(150, "--epochs", min=1, help="Maximum number of epochs."),
        patience: int = typer.Option(25, "--patience", min=1, help="Early-stopping patience (epochs)."),
        weight_decay: float = typer.Option(1e-3, "--weight-decay", help="L2 coefficient."),
        val_fraction: float = typer.Option(0.2, "--val-fraction", help="Share of defects held out for validation."),
        ensemble: int = typer.Option(0, "--ensemble", min=0, help="Also train M deep-ensemble members "
                                     "(for `cbm diagnose --method ensemble`)."),
        threads: int = typer.Option(1, "--threads", min=1, help="Torch CPU threads (1 is fastest for this small net)."),
        device: str = typer.Option("auto", "--device", help="auto (CUDA if available), cpu or cuda."),
        fmt: Format = FormatOpt,
    ) -> None:
        """Train the Table-2 CNN on labelled signals; write weights, normalisation, config and metrics to --out.

        --data is a signal bank from `cbm simulate` (or an .npz with signals, fs, labels and
        optionally defect_id), with one or two channels; the model records its channel layout and
        labels (two or more of H, O, I, B). The model keeps the bank's rate and signal length as its
        window. The validation split holds out whole defects (grouped by defect_id); training stops
        early on the validation NLL. See docs/diagnostics.md.

        Example: `cbm train --data train.npz --out model/ --ensemble 5`.
        """
        with handle_errors():
            from diagnostics.ingest import read_recordings
            from diagnostics.modeldir import check_model_dir, save_model
            from diagnostics.train import TrainConfig, check_trainable, fit, model_classes

            cls = None if classes is None else tuple(c for c in classes.split(",") if c.strip())
            cfg = TrainConfig(seed=seed, f_cutoff_hz=f_cutoff, dropout=dropout, lr=lr, max_epochs=epochs,
                              patience=patience, weight_decay=weight_decay, val_fraction=val_fraction,
                              n_members=ensemble, n_threads=threads, device=device, features=features,
                              max_order=max_order, classes=cls, band_min_hz=band_min)
            check_model_dir(out)  # every check before the (long) training
            rec = read_recordings(data)
            check_trainable(rec, cfg)
            echo_err(f"training on {rec.n} signals ({', '.join(model_classes(rec, cfg))}; {rec.n_channels} "
                     f"channel(s); {features} features) from {data} ...")
            trained = fit(rec, cfg)
            save_model(trained, out)
            m = trained.metrics
            summary = {
                "model_dir": str(out), "classes": ",".join(trained.classes), "channels": ",".join(trained.channels),
                "features": trained.spec.kind, "n_train": m["n_train"], "n_val": m["n_val"],
                "best_epoch": m["best_epoch"],
                "epochs_run": m["epochs_run"], "train_wall_time_s": round(m["train_wall_time_s"], 3),
                "temperature": round(trained.temperature, 4), "n_members": len(trained.members),
                "val_accuracy": m["val_mc_dropout"]["accuracy"], "val_nll": m["val_mc_dropout"]["nll"],
            }
            if fmt == Format.json:
                echo_json(summary)
            else:
                for k, v in summary.items():
                    typer.echo(f"{k:>18}: {v}")
