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
        fmt: Format = FormatOpt,
    ) -> None:
        """Fit noise floor, spectral shape and dominant resonances to healthy recordings; write machine.toml.

        The file holds [operation] (rate, speed, sensor noise), [transfer] (structural resonances:
        frequency, damping, gain) and [background] (broadband level, shaft harmonics, level spread)
        for `cbm simulate --config machine.toml`, so that simulated training data see this machine's
        transfer path. Method and assumptions: docs/simulator.md.

        Example: `cbm calibrate --healthy run1.mat --healthy run2.mat --var bearing.gs --fs-var bearing.sr
        --unit g --rpm 1750 --out machine.toml`.
        """
        with handle_errors():
            from cbm_common import InputError, check_writable
            from diagnostics.calibrate import calibrate as fit
            from diagnostics.calibrate import write_machine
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
                speeds = [e.rpm for e in entries]
                sources = [e.name for e in entries]
                if any(s is not None for s in speeds) and rpm is None:
                    known = [s for s in speeds if s is not None]
                    rpm = float(sorted(known)[len(known) // 2])
            else:
                recs = [read_recordings(p, fs_hz=fs, var=var, fs_var=fs_var, unit=unit) for p in healthy]
                sources = [str(p) for p in healthy]
            cal = fit(recs, rpm=rpm)
            write_machine(cal, out, sources)
            summary = {
                "out": str(out), "recordings": len(recs), "fs_hz": cal.fs_hz, "rpm": cal.rpm,
                "median_rms_m_s2": float(sorted(cal.rms_m_s2)[len(cal.rms_m_s2) // 2]),
                "broadband_m_s2": cal.broadband_m_s2,
                "resonances": [{"frequency_hz": round(f, 1), "damping": round(z, 4), "gain": round(g, 3)}
                               for f, z, g in cal.resonances],
                "shaft_harmonics_m_s2": [round(a, 4) for a in cal.shaft_harmonics_m_s2],
                "level_spread": round(cal.level_spread, 4),
            }
            if fmt == Format.json:
                echo_json(summary)
            else:
                for k, v in summary.items():
                    typer.echo(f"{k:>20}: {v}")
