"""``cbm calibrate``: fit the simulator's machine model to healthy recordings; write a config TOML."""

from __future__ import annotations

from pathlib import Path

import typer

from analysis.cli.options import Format, FormatOpt, echo_json, handle_errors

__all__ = ["register"]


def register(app: typer.Typer) -> None:
    @app.command("calibrate")
    def calibrate(
        healthy: list[Path] = typer.Option(None, "--healthy", dir_okay=False, help="Healthy recording (.npz, .csv, "
                                           ".npy or .mat; repeat the option for several)."),
        manifest: Path = typer.Option(None, "--manifest", dir_okay=False, help="CSV listing healthy recordings "
                                      "(columns path, var, fs, fs_var, rpm, unit, label), instead of --healthy."),
        out: Path = typer.Option(..., "--out", help="Simulator configuration to write (.toml)."),
        fs: float = typer.Option(None, "--fs", help="Sampling rate of the recordings (Hz)."),
        fs_var: str = typer.Option(None, "--fs-var", help="Field of a .mat file holding the rate (e.g. bearing.sr)."),
        var: str = typer.Option(None, "--var", help="Variable or struct path of a .mat file (e.g. bearing.gs)."),
        unit: str = typer.Option(None, "--unit", help="Unit of the recordings: m/s2 or g [m/s2]."),
        rpm: float = typer.Option(None, "--rpm", help="Shaft speed (rpm); needed for the shaft harmonics unless "
                                  "the recordings carry it."),
        config: Path = typer.Option(None, "--config", dir_okay=False, help="TOML with the machine's [bearing] "
                                    "(and [operation]): with a known speed, the envelope method is calibrated too "
                                    "and written as [diagnosis] (cbm diagnose --method envelope --config OUT)."),
        classes: str = typer.Option("H,O,I,B", "--classes", help="Labels of the envelope method: H and any of O, I, "
                                    "B (drop B for a bearing whose ball faults you do not diagnose)."),
        window: float = typer.Option(1.0, "--window", help="Envelope method: window length in seconds."),
        fault_signals: int = typer.Option(30, "--fault-signals", min=3, help="Envelope method: simulated faults "
                                          "per fault label for the fault side."),
        severity_range: str = typer.Option("1.1,3", "--severity-range", help="Envelope method: severities of the "
                                           "simulated faults, LOW,HIGH (fault RMS over healthy RMS)."),
        band: str = typer.Option(None, "--band", help="Envelope method: fixed band LOW,HIGH in Hz [fast "
                                 "kurtogram]."),
        seed: int = typer.Option(0, "--seed", min=0, help="Seed of the simulated fault side."),
        fmt: Format = FormatOpt,
    ) -> None:
        """Fit noise floor, spectral shape and dominant resonances to healthy recordings; write machine.toml.

        The file holds [operation] (rate, speed, sensor noise), [transfer] (structural resonances:
        frequency, damping, gain) and [background] (broadband level, shaft harmonics, level spread)
        for `cbm simulate --config machine.toml`, so that simulated training data see this machine's
        transfer path. Method and assumptions: docs/simulator.md.

        Recordings at several rates are brought down to the lowest (none is upsampled). With
        --config naming the bearing ([bearing] table) and a known speed, the physics-first envelope
        method is calibrated as well: its null from windows of these healthy recordings, its fault
        side from faults simulated on the fitted machine (docs/diagnostics.md); the [diagnosis]
        table and OUT_envelope_ood.npz are written with the machine.

        Example: `cbm calibrate --healthy run1.mat --healthy run2.mat --var bearing.gs --fs-var bearing.sr
        --unit g --rpm 1750 --config bearing.toml --out machine.toml`.
        """
        with handle_errors():
            from cbm_common import InputError, check_writable
            from diagnostics.calibrate import calibrate as fit
            from diagnostics.calibrate import check_rpm, write_machine
            from diagnostics.ingest import read_manifest, read_recordings

            check_writable(out, "--out")
            if out.suffix.lower() != ".toml":
                raise InputError("--out", str(out), "the machine configuration is a .toml file")
            if bool(healthy) == (manifest is not None):
                raise InputError("--healthy", None, "give --healthy recordings or a --manifest (one of them)")
            if manifest is not None:
                entries = read_manifest(manifest)
                bad = [e for e in entries if e.label not in (None, "H")]
                if bad:
                    raise InputError(f"manifest row {bad[0].row}.label", bad[0].label, "calibrate needs healthy "
                                     "recordings (label H or empty)")
                recs = [e.read() for e in entries]
                speeds = [e.rpm for e in entries]  # per recording, for the envelope method's null
                sources = [e.name for e in entries]
                if any(s is not None for s in speeds) and rpm is None:
                    known = [s for s in speeds if s is not None]
                    rpm = float(sorted(known)[len(known) // 2])
            else:
                recs = [read_recordings(p, fs_hz=fs, var=var, fs_var=fs_var, unit=unit) for p in healthy]
                sources = [str(p) for p in healthy]
            model = geometry = None
            if config is not None:
                from simulator.config import load_config

                geometry, operation = load_config(config)
            if manifest is not None:  # each row's speed, as simulate will read the machine file's
                low = min(r.fs_hz for r in recs)
                for e in entries:
                    if e.rpm is not None:
                        check_rpm(e.rpm, low, f"manifest row {e.row}.rpm", geometry)
            cal = fit(recs, rpm=rpm, geometry=geometry)
            if config is not None:
                from analysis.cli.commands.simulate import _pair
                from diagnostics.calibrate import calibrate_envelope
                from diagnostics.envelope import EnvelopeSettings

                labels = tuple(v.strip().upper() for v in classes.split(",") if v.strip())
                pair = _pair(band, "--band", 1.0)
                model = calibrate_envelope(recs, cal, geometry, operation=operation, window_s=window,
                                           classes=labels, n_faults=fault_signals,
                                           severity_range=_pair(severity_range, "--severity-range", 1.0),
                                           seed=seed, settings=EnvelopeSettings(band_hz=pair), progress=True,
                                           rpm=speeds if manifest is not None else None)
            write_machine(cal, out, sources, diagnosis=model, geometry=geometry)
            summary = {
                "out": str(out), "recordings": len(recs), "fs_hz": cal.fs_hz, "rpm": cal.rpm,
                "median_rms_m_s2": float(sorted(cal.rms_m_s2)[len(cal.rms_m_s2) // 2]),
                "broadband_m_s2": cal.broadband_m_s2,
                "resonances": [{"frequency_hz": round(f, 1), "damping": round(z, 4), "gain": round(g, 3)}
                               for f, z, g in cal.resonances],
                "shaft_harmonics_m_s2": [round(a, 4) for a in cal.shaft_harmonics_m_s2],
                "level_spread": round(cal.level_spread, 4),
            }
            if model is not None:
                summary["diagnosis"] = {"classes": list(model.classes), "fs_hz": model.fs_hz,
                                        "window_s": model.duration_s,
                                        "null": {c: [round(v, 4) for v in model.null[c]] for c in model.classes[1:]}}
            if fmt == Format.json:
                echo_json(summary)
            else:
                for k, v in summary.items():
                    typer.echo(f"{k:>20}: {v}")
