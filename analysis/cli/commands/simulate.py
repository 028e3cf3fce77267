"""``cbm simulate``: simulate labelled bearing vibration signals into a signal bank (``.npz``)."""

from __future__ import annotations

import math
from pathlib import Path

import typer

from analysis.cli.options import Format, FormatOpt, SeedOpt, echo_json, handle_errors
from cbm_common.labels import DIAGNOSTIC_LABELS

__all__ = ["register"]


def _pair(text: str | None, field: str, factor: float = 1.0) -> tuple[float, float] | None:
    """``"lo,hi"`` -> (lo * factor, hi * factor); ``None`` stays ``None``."""
    if text is None:
        return None
    from cbm_common import InputError

    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise InputError(field, text, "must be two comma-separated numbers LOW,HIGH") from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise InputError(field, text, "needs finite numbers LOW,HIGH")
    if not lo <= hi:
        raise InputError(field, text, "needs LOW <= HIGH")
    return lo * factor, hi * factor


# option name -> (section, key, factor from the option's unit to the config's SI unit); the "[...]" at the end of
# each option's help is the library default in the option's unit (tests/analysis/test_cli_simulate.py checks it)
_OVERRIDES = {
    "n_balls": ("bearing", "n_balls", None),
    "pitch_diameter_mm": ("bearing", "pitch_diameter_m", 1e-3),
    "ball_diameter_mm": ("bearing", "ball_diameter_m", 1e-3),
    "contact_angle_deg": ("bearing", "contact_angle_deg", 1.0),
    "clearance_um": ("bearing", "clearance_m", 1e-6),
    "stiffness": ("bearing", "stiffness_n_m15", 1.0),
    "mass": ("operation", "mass_kg", 1.0),
    "damping": ("operation", "damping_n_s_m", 1.0),
    "speed": ("operation", "speed_rpm", 1.0),
    "speed_std": ("operation", "speed_std_rpm", 1.0),
    "load_x": ("operation", "load_x_n", 1.0),
    "load_y": ("operation", "load_y_n", 1.0),
    "load_std": ("operation", ("load_x_std_n", "load_y_std_n"), 1.0),
    "noise": ("operation", "noise_std_m_s2", 1.0),
    "fs": ("operation", "fs_hz", 1.0),
    "duration": ("operation", "duration_s", 1.0),
    "dt": ("operation", "dt_s", 1.0),
    "slip": ("operation", "slip_jitter", 1.0),
    "depth_um": ("operation", "defect_depth_m", 1e-6),
    "ball_kinematics": ("operation", "ball_kinematics", None),
}


def register(app: typer.Typer) -> None:
    @app.command("simulate")
    def simulate(
        ctx: typer.Context,
        out: Path = typer.Option(..., "--out", help="Output signal bank (.npz, see docs/formats.md)."),
        protocol: str | None = typer.Option(
            None, "--protocol", help="Dataset protocol: paper-train (270 signals), paper-test (60) or random (--n). "
            "Without it, simulate --n signals of the single --defect."),
        n: int | None = typer.Option(None, "--n", min=1, help="Number of signals: random protocol (required), "
                                     "or copies of the single defect (each with its own speed, loads and noise) [1]."),
        seed: int = SeedOpt,
        workers: int | None = typer.Option(None, "--workers", min=1, help="Threads (the result does not depend on it)"),
        config: str | None = typer.Option(
            None, "--config", dir_okay=False, help="TOML file with [bearing] and [operation] tables, and optionally "
            "[transfer] and [background] (a machine.toml of `cbm calibrate`); the other sections are left to their "
            "commands (their names and keys are still checked); see `cbm config show`. The options below override it."),
        defect: str | None = typer.Option(None, "--defect", help="Single-defect run (no --protocol): none, outer, "
                                          "inner or ball [none]."),
        width: float | None = typer.Option(None, "--width", help="Dent width in mm, 0 < w < ball diameter (needed "
                                           "with --defect outer|inner|ball)."),
        position: float | None = typer.Option(
            None, "--position", help="Dent position in degrees, -90 = mean load direction (bottom of the load zone), "
            "counter-clockwise; ball: cage angle of the faulty ball at t = 0 [-90]."),
        depth_um: float | None = typer.Option(None, "--depth", help="Nominal dent depth in µm; the geometric cap "
                                              "(2.0/5.5/14.2 µm at 0.3/0.5/0.8 mm) usually binds [50]."),
        duration: float | None = typer.Option(None, "--duration", help="Recorded seconds per signal [1.0]."),
        fs: float | None = typer.Option(None, "--fs", help="Output sampling rate in Hz [20000]."),
        noise: float | None = typer.Option(None, "--noise", help="Sensor noise standard deviation in m/s^2 [0.5]."),
        speed: float | None = typer.Option(None, "--speed", help="Mean shaft speed in rpm [1200]."),
        speed_std: float | None = typer.Option(None, "--speed-std", help="Shaft speed standard deviation, rpm [12]."),
        load_x: float | None = typer.Option(None, "--load-x", help="Mean load L_X in N [-100]."),
        load_y: float | None = typer.Option(None, "--load-y", help="Mean load L_Y in N [0]."),
        load_std: float | None = typer.Option(None, "--load-std", help="Standard deviation of L_X and L_Y in N [10]."),
        mass: float | None = typer.Option(None, "--mass", help="Shaft mass M in kg [1]."),
        damping: float | None = typer.Option(None, "--damping", help="Bearing damping c in N s/m [500]."),
        dt: float | None = typer.Option(None, "--dt", help="Largest RK4 step in s; the step used is 1/(q fs) <= dt "
                                        "with integer q [1.7e-5]."),
        slip: float | None = typer.Option(None, "--slip", help="Relative slip jitter, e.g. 0.01 [0]."),
        ball_kinematics: str | None = typer.Option(
            None, "--ball-kinematics", help="Ball-defect spin angle: physical or paper (eq. 4) [physical]."),
        n_balls: int | None = typer.Option(None, "--n-balls", help="Number of balls Z [7]."),
        pitch_diameter_mm: float | None = typer.Option(None, "--pitch-diameter", help="Pitch diameter D, mm [43.39]."),
        ball_diameter_mm: float | None = typer.Option(None, "--ball-diameter", help="Ball diameter d in mm [11.27]."),
        contact_angle_deg: float | None = typer.Option(None, "--contact-angle", help="Contact angle in degrees [0]."),
        clearance_um: float | None = typer.Option(None, "--clearance", help="Radial clearance C_r in µm [11.29]."),
        stiffness: float | None = typer.Option(None, "--stiffness", help="Hertz constant K in N/m^1.5 [8.375e9]."),
        mix: str = typer.Option("0.25,0.25,0.25,0.25", "--mix", help="Random protocol: shares of H,O,I,B."),
        width_range: str | None = typer.Option(None, "--width-range", help="Random dents: uniform width range "
                                               "LOW,HIGH in mm [0.3,0.8]."),
        position_range: str | None = typer.Option(
            None, "--position-range", help="Random dents: uniform position range LOW,HIGH in degrees, -90 = mean "
            "load direction; e.g. -120,-60 keeps outer-race dents in the load zone [-90,90]."),
        depth_range: str | None = typer.Option(None, "--depth-range", help="Random dents: log-uniform nominal depth "
                                               "range LOW,HIGH in µm [the fixed --depth]."),
        severity_range: str | None = typer.Option(
            None, "--severity-range", help="Random dents: each faulty signal draws its severity, its RMS over the "
            "RMS of the same signal without the dent, uniformly in LOW,HIGH (e.g. 1.05,3 as real faults), and its "
            "depth (0.01 um up to the width's cap) is set to reach it; the severity column holds the value reached "
            "[off]."),
        channels: int = typer.Option(2, "--channels", help="2 (a_x, a_y) or 1 (a_x only, along the mean load)."),
        merge: list[Path] | None = typer.Option(None, "--merge", dir_okay=False, help="Instead of simulating, join "
                                                "these signal banks (repeat the option) into --out."),
        max_memory: float = typer.Option(4.0, "--max-memory", help="Refuse runs whose estimated memory exceeds "
                                         "this many GiB."),
        signals_per_defect: int = typer.Option(3, "--signals-per-defect", min=1,
                                               help="Random protocol: signals that share one defect (defect_id)."),
        progress: bool = typer.Option(True, "--progress/--no-progress", help="Progress bar on stderr."),
        fmt: Format = FormatOpt,
    ) -> None:
        """Simulate bearing vibration (a_x, a_y in m/s^2) with the Patil-type model and write a signal bank.

        Either a dataset (--protocol) or --n signals of one defect (--defect, --width, --position),
        or (--merge) several banks joined. Every signal draws its own speed and loads; the same
        --seed gives the same file for any --workers. A --config may add a structural transfer path
        ([transfer]) and a healthy background ([background]), e.g. the machine.toml of
        `cbm calibrate`. Values in [brackets] are the defaults (docs/simulator.md says why).

        Examples: `cbm simulate --protocol paper-train --out train.npz`;
        `cbm simulate --defect inner --width 0.5 --position 0 --duration 2 --out one.npz`.
        """
        with handle_errors():
            from analysis.cli.inputs import read_config
            from cbm_common import InputError, check_distinct, check_once, check_writable
            from simulator.config import Operation, load_config
            from simulator.dataset import merge as merge_banks
            from simulator.dataset import simulate as run
            from simulator.defects import DEFECT_TYPES, Defect
            from simulator.geometry import BearingGeometry
            from simulator.io import load_signals
            from simulator.machine import load_machine

            check_writable(out, "--out")
            if out.suffix.lower() != ".npz":  # train/diagnose pick the reader by the extension
                raise InputError("--out", str(out), "a signal bank is an .npz file")
            if not (max_memory > 0):
                raise InputError("--max-memory", max_memory, "must be a positive number of GiB")
            if merge:
                for name, value in (("--protocol", protocol), ("--defect", defect), ("--n", n), ("--config", config)):
                    if value is not None:
                        raise InputError(name, value, "--merge joins existing banks; it simulates nothing")
                check_once(merge, "--merge")
                check_distinct(out, {f"--merge {p}": p for p in merge}, "--out")
                bank = merge_banks([load_signals(p) for p in merge], [str(p) for p in merge])
                bank.write(out)
                typer.echo(f"wrote {len(bank)} signals from {len(merge)} banks to {out}")
                return
            doc = read_config(config)  # parsed once, read by both
            geometry, operation = load_config(doc)
            transfer, background = load_machine(doc)
            if defect is not None and defect not in DEFECT_TYPES:
                raise InputError("--defect", defect, f"unknown defect type (allowed: {', '.join(DEFECT_TYPES)})")
            tables = {"bearing": geometry.to_dict(), "operation": operation.to_dict()}
            for opt, (section, key, factor) in _OVERRIDES.items():
                value = ctx.params[opt]  # the parsed options, by parameter name
                if value is None:
                    continue
                if factor is not None:
                    value = value * factor
                for k in key if isinstance(key, tuple) else (key,):
                    tables[section][k] = value
            geometry = BearingGeometry.from_dict(tables["bearing"])
            operation = Operation.from_dict(tables["operation"])
            try:
                shares = [float(v) for v in mix.split(",")]
            except ValueError:
                raise InputError("--mix", mix, "must be 4 comma-separated numbers (H,O,I,B)") from None
            single = None
            if protocol is None:
                kind = defect or "none"
                if kind != "none" and width is None:
                    raise InputError("--width", None, f"a {kind} defect needs a width in mm")
                if kind == "none":
                    for name, value in (("--width", width), ("--position", position)):
                        if value is not None:  # would be silently ignored: a healthy signal
                            raise InputError(name, value, "describes a dent: give --defect outer, inner or ball")
                pos = 0.0 if kind == "none" else -90.0 if position is None else position
                single = Defect(kind, width or 0.0, pos,
                                None if depth_um is None else depth_um * 1e-6)
            else:
                for name, value in (("--defect", defect), ("--width", width), ("--position", position)):
                    if value is not None:
                        raise InputError(name, value, "describes a single defect: give either it or --protocol")
            ranges = {}
            for name, text, key, factor in (("--width-range", width_range, "width_range_mm", 1.0),
                                            ("--position-range", position_range, "position_range_deg", 1.0),
                                            ("--depth-range", depth_range, "depth_range_m", 1e-6),
                                            ("--severity-range", severity_range, "severity_range", 1.0)):
                value = _pair(text, name, factor)
                if value is not None:
                    if protocol is None:
                        raise InputError(name, text, "applies to a protocol's random dents (give --protocol)")
                    if protocol == "paper-train" and key != "severity_range":
                        raise InputError(name, text, "paper-train puts its dents on the paper's grid of widths "
                                         "and positions; random dents are paper-test's and random's")
                    ranges[key] = value
            bank = run(protocol, n=n, defect=single, geometry=geometry,
                       operation=operation, seed=seed, workers=workers, mix=shares,
                       signals_per_defect=signals_per_defect, progress=progress, transfer=transfer,
                       background=background, channels=channels, max_memory_bytes=max_memory * 2**30, **ranges)
            bank.write(out)
            counts = bank.meta["label"].value_counts()
            summary = {
                "out": str(out),
                "n_signals": len(bank),
                "n_samples": int(bank.signals.shape[-1]),
                "fs_hz": bank.fs_hz,
                "labels": {k: int(counts.get(k, 0)) for k in DIAGNOSTIC_LABELS},
                "n_defects": int(bank.meta.loc[bank.meta["defect_id"] >= 0, "defect_id"].nunique()),
                "protocol": bank.header["protocol"],
                "seed": seed,
            }
            if fmt == Format.json:
                echo_json(summary)
            else:
                typer.echo(
                    f"wrote {summary['n_signals']} signals x {bank.signals.shape[1]} axes x "
                    f"{summary['n_samples']} samples at "
                    f"{summary['fs_hz']:g} Hz to {out} (H/O/I/B = "
                    + "/".join(str(summary["labels"][k]) for k in DIAGNOSTIC_LABELS) + ")"
                )
