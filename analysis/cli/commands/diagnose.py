"""``cbm diagnose``: posterior bank (and figures) from a trained model and recordings."""

from __future__ import annotations

from pathlib import Path

import typer

from analysis.cli.options import Format, FormatOpt, SeedOpt, echo_json, handle_errors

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
        model: Path = typer.Option(None, "--model", help="Model directory written by `cbm train` (every method but "
                                   "envelope)."),
        config: Path = typer.Option(None, "--config", dir_okay=False, help="--method envelope: the machine "
                                    "configuration written by `cbm calibrate --config` (its [bearing] and "
                                    "[diagnosis] tables)."),
        data: Path = typer.Option(None, "--data", help="Signals: .npz signal bank, or a .csv/.npy/.mat recording "
                                  "(needs --fs or --fs-var).", dir_okay=False),
        manifest: Path = typer.Option(None, "--manifest", dir_okay=False,
                                      help="CSV listing many recordings: columns path (required), var, fs, fs_var, "
                                      "rpm, unit, label (docs/formats.md). Instead of --data."),
        out: Path = typer.Option(..., "--out", help="Posterior bank to write (.csv or .parquet; columns in "
                                 "docs/formats.md)."),
        mc: int = typer.Option(100, "--mc", min=1, help="MC-dropout passes K."),
        method: str = typer.Option("mc_dropout", "--method",
                                   help="mc_dropout, temperature, ensemble (needs `cbm train --ensemble M`), "
                                   "deterministic, or envelope (no network: the squared-envelope spectrum at the "
                                   "bearing's fault orders, calibrated by `cbm calibrate`; needs --config and the "
                                   "speed)."),
        fs: float = typer.Option(None, "--fs", help="Sampling rate of a user recording (Hz); it is resampled to the "
                                 "model's rate, whose Nyquist frequency must exceed the model's cut-off."),
        fs_var: str = typer.Option(None, "--fs-var", help="Field of a .mat file holding the sampling rate, as a "
                                   "struct path (e.g. bearing.sr)."),
        rpm: float = typer.Option(None, "--rpm", help="Shaft speed of a user recording (rpm), if not nominal."),
        label: str = typer.Option(None, "--label", help="Known true state (H/O/I/B) of an unlabelled recording."),
        var: str = typer.Option(None, "--var", help="Variable of a .mat file holding the signal, or a struct path "
                                "(e.g. bearing.gs)."),
        unit: str = typer.Option(None, "--unit", help="Unit of the recording: m/s2 or g (9.80665 m/s2) [m/s2]."),
        hop: float = typer.Option(None, "--hop", help="Start a window every HOP seconds (overlapping windows when "
                                  "shorter than the model window) [the window length]."),
        reject: float = typer.Option(None, "--reject", help="OOD threshold: rows with ood_score above it get pred = "
                                     "unknown (1 = the 99th percentile of held-out in-domain windows)."),
        plots: bool = typer.Option(True, "--plots/--no-plots", help="Write the PNG figures beside the bank."),
        report_dir: Path = typer.Option(None, "--report", file_okay=False, help="--method envelope: write an HTML "
                                    "report into this new directory: per recording the verdict, posterior, "
                                    "indicators and envelope spectrum in shaft orders with BPFO/BPFI/BSF/FTF "
                                    "markers."),
        device: str = typer.Option("auto", "--device", help="auto (CUDA if available), cpu or cuda."),
        threads: int = typer.Option(1, "--threads", min=1, help="Torch CPU threads (1 is fastest for this small net; "
                                    "at most the machine's CPU cores)."),
        max_memory: float = typer.Option(4.0, "--max-memory", help="Refuse MC-dropout runs (--mc) whose estimated "
                                         "memory exceeds this many GiB."),
        seed: int = SeedOpt,
        fmt: Format = FormatOpt,
    ) -> None:
        """Diagnose every recording (window) and write the posterior bank.

        A recording longer than the model's window (1 s for the simulator's banks) gives one row per
        window; each row names its recording and the window's start. Beside BANK.csv|.parquet it
        writes BANK_posteriors.png (stacked bars, paper Fig. 7) and, when the true states are known,
        BANK_confusion.png, BANK_reliability.png and BANK_metrics.json (accuracy, recall, NLL,
        Brier, ECE). Nothing is left behind when it fails.

        With --method envelope --config machine.toml (written by `cbm calibrate --config`) no
        network is used: the squared-envelope spectrum of each window is read at the bearing's
        fault orders (BPFO, BPFI +-1, 2BSF +-FTF) against its healthy statistics
        (docs/diagnostics.md); --report DIR adds an HTML page with every recording's verdict,
        posterior, indicators and envelope spectrum. Example: `cbm diagnose --method envelope
        --config machine.toml --manifest recordings.csv --report report/ --out bank.csv`.
        """
        with handle_errors():
            import json
            import os

            import numpy as np
            import torch

            from cbm_common import InputError, atomic_output, check_writable
            from diagnostics.bank import BANK_SUFFIXES
            from diagnostics.calibration import calibration_report
            from diagnostics.ingest import read_manifest
            from diagnostics.modeldir import load_model
            from diagnostics.predict import write_diagnosis

            if not (max_memory > 0):
                raise InputError("--max-memory", max_memory, "must be a positive number of GiB")
            cores = os.cpu_count() or 1
            if threads > cores:  # torch would start them all, and they would only contend
                raise InputError("--threads", threads, f"this machine has {cores} CPU cores")
            if out.suffix.lower() not in BANK_SUFFIXES:
                raise InputError("--out", str(out), "unknown extension (use .csv or .parquet)")
            check_writable(out, "--out")
            if (data is None) == (manifest is None):
                raise InputError("--data", data, "give exactly one of --data and --manifest")
            if report_dir is not None:
                from analysis.reports.diagnosis import check_report_dir

                if method != "envelope":
                    raise InputError("--report", str(report_dir), "the report shows envelope spectra: use it with "
                                     "--method envelope")
                check_report_dir(report_dir)
            if method == "envelope":
                from diagnostics.envelope import load_envelope

                if config is None or model is not None:
                    raise InputError("--config", config, "--method envelope reads the machine file of cbm calibrate "
                                     "(--config), not a --model")
                tm = load_envelope(config)
            else:
                if model is None:
                    raise InputError("--model", None, f"--method {method} needs a model directory (cbm train)")
                if config is not None:
                    raise InputError("--config", str(config), "only --method envelope reads a machine file")
                tm = load_model(model, device=device)
            torch.set_num_threads(threads)
            paths = figure_paths(out)
            written: list[Path] = []
            extra = {"keep_spectra": True} if report_dir is not None else {}
            if method != "envelope":
                extra["max_memory_bytes"] = max_memory * 2**30
            try:
                if manifest is not None:
                    frame = write_diagnosis(tm, read_manifest(manifest), out, method=method, k=mc, seed=seed,
                                            fs_hz=fs, rpm=rpm, label=label, var=var, fs_var=fs_var, unit=unit,
                                            hop_s=hop, reject=reject, **extra)
                else:
                    frame = write_diagnosis(tm, data, out, method=method, k=mc, seed=seed, fs_hz=fs, rpm=rpm,
                                            label=label, var=var, fs_var=fs_var, unit=unit, hop_s=hop,
                                            reject=reject, **extra)
                written.append(out)
                probs = frame[[f"p_{c}" for c in tm.classes]].to_numpy()
                y = None
                if "state" in frame.columns:
                    y = frame["state"].map({c: i for i, c in enumerate(tm.classes)}).to_numpy(dtype=np.int64)
                summary = {"bank": str(out), "rows": len(frame), "method": method, "classes": list(tm.classes)}
                if "ood_score" in frame.columns:
                    summary["median_ood_score"] = float(frame["ood_score"].median())
                if reject is not None:
                    summary["rejected"] = int((frame["pred"] == "unknown").sum())
                if y is not None:
                    report = calibration_report(probs, y, classes=tm.classes)
                    summary.update({k: report[k] for k in ("accuracy", "recall", "nll", "brier", "ece")})
                    with atomic_output(paths["metrics"], "--out") as tmp:
                        tmp.write_text(json.dumps({"method": method, "mc": mc, **report}, indent=2) + "\n")
                    written.append(paths["metrics"])
                if plots:
                    from diagnostics.plots import plot_confusion, plot_posteriors, plot_reliability

                    written.append(plot_posteriors(probs, y, paths["posteriors"], title=f"posteriors ({method})",
                                                   classes=tm.classes))
                    if y is not None:
                        written.append(plot_confusion(y, probs, paths["confusion"], classes=tm.classes))
                        written.append(plot_reliability(y, probs, paths["reliability"]))
                if report_dir is not None:
                    from analysis.reports.diagnosis import write_diagnosis_report

                    write_diagnosis_report(frame, tm, report_dir)
                    summary["report"] = str(Path(report_dir) / "report.html")
            except BaseException:
                for p in written:  # no partial output: the bank and its side files go together
                    p.unlink(missing_ok=True)
                raise
            if fmt == Format.json:
                echo_json(summary)
            else:
                for k, v in summary.items():
                    typer.echo(f"{k:>16}: {v}")
