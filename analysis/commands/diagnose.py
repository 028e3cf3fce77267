"""``cbm diagnose``: posterior bank (and figures) from a trained model and recordings."""

from __future__ import annotations

from pathlib import Path

import typer

from analysis._options import Format, FormatOpt, SeedOpt, echo_json, handle_errors

__all__ = ["register"]


def figure_paths(out: Path) -> dict[str, Path]:
    """PNG/JSON files written beside the bank ``out`` (``<stem>_confusion.png`` ...)."""
    stem = out.with_suffix("")
    return {
        "confusion": Path(f"{stem}_confusion.png"),
        "posteriors": Path(f"{stem}_posteriors.png"),
        "reliability": Path(f"{stem}_reliability.png"),
        "metrics": Path(f"{stem}_metrics.json"),
    }


def register(app: typer.Typer) -> None:
    @app.command("diagnose")
    def diagnose(
        model: Path = typer.Option(..., "--model", help="Model directory written by `cbm train`."),
        data: Path = typer.Option(..., "--data", help="Signals: .npz signal bank, or a .csv/.npy/.mat recording "
                                  "(needs --fs).", dir_okay=False),
        out: Path = typer.Option(..., "--out", help="Posterior bank to write (.csv or .parquet; columns in "
                                 "docs/formats.md)."),
        mc: int = typer.Option(100, "--mc", min=1, help="MC-dropout passes K."),
        method: str = typer.Option("mc_dropout", "--method",
                                   help="mc_dropout, temperature, ensemble (needs `cbm train --ensemble M`) or "
                                   "deterministic."),
        fs: float = typer.Option(None, "--fs", help="Sampling rate of a user recording (Hz); it is resampled to the "
                                 "model's rate, whose Nyquist frequency must exceed the model's cut-off."),
        rpm: float = typer.Option(None, "--rpm", help="Shaft speed of a user recording (rpm), if not nominal."),
        label: str = typer.Option(None, "--label", help="Known true state (H/O/I/B) of an unlabelled recording."),
        var: str = typer.Option(None, "--var", help="Variable of a .mat file holding several arrays."),
        plots: bool = typer.Option(True, "--plots/--no-plots", help="Write the PNG figures beside the bank."),
        device: str = typer.Option("auto", "--device", help="auto (CUDA if available), cpu or cuda."),
        threads: int = typer.Option(1, "--threads", min=1, help="Torch CPU threads (1 is fastest for this small net)."),
        seed: int = SeedOpt,
        fmt: Format = FormatOpt,
    ) -> None:
        """Diagnose every recording (window) and write the posterior bank.

        A recording longer than the model's window (1 s for the simulator's banks) gives one row per
        window. Beside BANK.csv|.parquet it writes BANK_posteriors.png (stacked bars, paper Fig. 7) and,
        when the true states are known, BANK_confusion.png, BANK_reliability.png and
        BANK_metrics.json (accuracy, recall, NLL, Brier, ECE).
        """
        with handle_errors():
            import json

            import numpy as np
            import torch

            from cbm_common import InputError, atomic_output, check_writable
            from diagnostics.bank import write_bank
            from diagnostics.calibration import calibration_report
            from diagnostics.ingest import CLASS_NAMES
            from diagnostics.predict import diagnose as run_diagnose

            torch.set_num_threads(threads)

            if out.suffix.lower() not in (".csv", ".parquet", ".pq"):
                raise InputError("--out", str(out), "unknown extension (use .csv or .parquet)")
            check_writable(out, "--out")
            frame = run_diagnose(model, data, method=method, k=mc, seed=seed, fs_hz=fs, rpm=rpm, label=label,
                                 device=device, var=var)
            probs = frame[["p_H", "p_O", "p_I", "p_B"]].to_numpy()
            y = None
            if "state" in frame.columns:
                y = frame["state"].map({c: i for i, c in enumerate(CLASS_NAMES)}).to_numpy(dtype=np.int64)
            paths = figure_paths(out)
            summary = {"bank": str(out), "rows": len(frame), "method": method}
            if y is not None:
                report = calibration_report(probs, y)
                summary.update({k: report[k] for k in ("accuracy", "recall", "nll", "brier", "ece")})
                with atomic_output(paths["metrics"], "--out") as tmp:
                    tmp.write_text(json.dumps({"method": method, "mc": mc, **report}, indent=2) + "\n")
            if plots:
                from diagnostics.plots import plot_confusion, plot_posteriors, plot_reliability

                plot_posteriors(probs, y, paths["posteriors"], title=f"posteriors ({method})")
                if y is not None:
                    plot_confusion(y, probs, paths["confusion"])
                    plot_reliability(y, probs, paths["reliability"])
            write_bank(frame, out)
            if fmt == Format.json:
                echo_json(summary)
            else:
                for k, v in summary.items():
                    typer.echo(f"{k:>10}: {v}")
