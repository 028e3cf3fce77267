"""Operating conditions and numerical settings: the ``[operation]`` table of the config TOML.

The paper fixes the geometry (``[bearing]``, :class:`~simulator.geometry.BearingGeometry`) and the
operating uncertainty (speed ~ N(1200, 12²) rpm, L_X ~ N(−100, 10²) N, L_Y ~ N(0, 10²) N) but not
the shaft mass M, the damping c, the sensor noise, the sampling rate, the duration or the dent
depth; the defaults below are argued in ``docs/simulator.md``. All values are SI unless the name
says otherwise.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from cbm_common import InputError
from simulator._tables import from_table, is_finite_number, read_toml
from simulator.defects import BALL_KINEMATICS, PROFILES
from simulator.geometry import BearingGeometry

__all__ = ["SECTIONS", "Operation", "config_sections", "default_sections", "load_config"]


@dataclass(frozen=True)
class Operation:
    """Operating conditions, unknown model constants and numerical settings.

    Parameters
    ----------
    speed_rpm, speed_std_rpm:
        Mean and standard deviation of the shaft speed (rpm), drawn once per signal.
    load_x_n, load_x_std_n, load_y_n, load_y_std_n:
        Mean and standard deviation of the external loads L_X and L_Y (N), drawn once per signal.
        The mean load direction is −90° in the defect-position convention.
    mass_kg:
        Mass M carried by the shaft (kg).
    damping_n_s_m:
        Radial damping c of the bearing (N s/m).
    noise_std_m_s2:
        Standard deviation of the Gaussian sensor noise added to each axis (m/s²), eq. (10).
    fs_hz:
        Output sampling rate (Hz); the integration runs at an integer multiple of it.
    duration_s:
        Recorded length of each signal (s), after the settling time.
    dt_s:
        Largest allowed RK4 step (s). The step used is fs_hz⁻¹ / q with q = ceil(1 / (dt_s fs_hz)).
    settle_s:
        Integration time before the recording starts (s); the start is the static equilibrium, and
        this drops what is left of the start transient and the decimation filter's edge.
    slip_jitter:
        Relative standard deviation of random slip (0 = the paper's no-slip kinematics; real bearings
        show 0.005–0.02). The cage and spin speeds are scaled by 1 + s, s ~ N(0, slip_jitter²) redrawn
        every ball pass period.
    defect_depth_m:
        Nominal dent depth (m); the geometric cap usually binds, so the width sets the severity.
    profile:
        Dent profile: ``"cosine"`` (eq. 5) or ``"rectangular"``.
    ball_kinematics:
        Ball-defect spin angle: ``"physical"`` (relative to the radial axis) or ``"paper"`` (eq. 4).
    """

    speed_rpm: float = 1200.0
    speed_std_rpm: float = 12.0
    load_x_n: float = -100.0
    load_x_std_n: float = 10.0
    load_y_n: float = 0.0
    load_y_std_n: float = 10.0
    mass_kg: float = 1.0
    damping_n_s_m: float = 500.0
    noise_std_m_s2: float = 0.5
    fs_hz: float = 20000.0
    duration_s: float = 1.0
    dt_s: float = 1.7e-5
    settle_s: float = 0.05
    slip_jitter: float = 0.0
    defect_depth_m: float = 50e-6
    profile: str = "cosine"
    ball_kinematics: str = "physical"

    def __post_init__(self) -> None:
        def num(name: str) -> float:
            v = getattr(self, name)
            if not is_finite_number(v):
                raise InputError(f"operation.{name}", v, "must be a finite number")
            return float(v)

        for name in ("speed_rpm", "mass_kg", "fs_hz", "duration_s", "dt_s", "defect_depth_m"):
            if num(name) <= 0:
                raise InputError(f"operation.{name}", getattr(self, name), "must be > 0")
        for name in ("speed_std_rpm", "load_x_std_n", "load_y_std_n", "damping_n_s_m", "noise_std_m_s2",
                     "settle_s", "slip_jitter"):
            if num(name) < 0:
                raise InputError(f"operation.{name}", getattr(self, name), "must be >= 0")
        num("load_x_n")
        num("load_y_n")
        if self.slip_jitter >= 0.2:
            raise InputError("operation.slip_jitter", self.slip_jitter, "must be below 0.2 (typical 0.005-0.02)")
        if self.fs_hz * self.duration_s < 16:
            raise InputError("operation.duration_s", self.duration_s, "gives fewer than 16 output samples")
        if self.profile not in PROFILES:
            raise InputError("operation.profile", self.profile, f"must be one of {', '.join(PROFILES)}")
        if self.ball_kinematics not in BALL_KINEMATICS:
            raise InputError("operation.ball_kinematics", self.ball_kinematics,
                             f"must be one of {', '.join(BALL_KINEMATICS)}")

    @property
    def steps_per_sample(self) -> int:
        """Integer oversampling q of the integration grid relative to the output rate."""
        return max(1, math.ceil(1.0 / (self.dt_s * self.fs_hz) - 1e-9))

    @property
    def step_s(self) -> float:
        """The RK4 step actually used, 1 / (q fs_hz) <= dt_s (s)."""
        return 1.0 / (self.steps_per_sample * self.fs_hz)

    @property
    def n_samples(self) -> int:
        """Number of output samples per axis, round(duration_s fs_hz)."""
        return int(round(self.duration_s * self.fs_hz))

    def replace(self, **changes: Any) -> Operation:
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """The ``[operation]`` table, as read by :meth:`from_dict`."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Operation:
        """Build from an ``[operation]`` table; missing keys take the defaults, unknown keys are errors."""
        return from_table(cls, data, "operation")


#: The TOML sections the simulator reads (``[transfer]`` and ``[background]`` are optional,
#: :mod:`simulator.machine`); a reader that refuses unknown sections must know these.
SECTIONS = ("bearing", "operation", "transfer", "background", "diagnosis")


def default_sections() -> dict[str, dict[str, Any]]:
    """The default ``[bearing]`` and ``[operation]`` tables (Table 1 and the documented defaults)."""
    return {"bearing": BearingGeometry().to_dict(), "operation": Operation().to_dict()}


def config_sections(path: str | Path) -> dict[str, dict[str, Any]]:
    """The checked simulator tables of a TOML file: ``bearing``, ``operation`` (defaults filled in), and
    ``transfer``/``background`` when present. Unknown keys and bad values are :class:`InputError`.
    """
    from simulator.machine import load_machine

    geometry, operation = load_config(path)
    out: dict[str, dict[str, Any]] = {"bearing": geometry.to_dict(), "operation": operation.to_dict()}
    transfer, background = load_machine(path)
    if transfer is not None:
        out["transfer"] = transfer.to_dict()
    if background is not None:
        out["background"] = background.to_dict()
    return out


def load_config(path: str | Path | None) -> tuple[BearingGeometry, Operation]:
    """Read ``[bearing]`` and ``[operation]`` from a TOML file (other sections are ignored).

    ``None`` gives the defaults. A missing file, a syntax error or a bad value is an :class:`InputError`.
    """
    if path is None:
        return BearingGeometry(), Operation()
    data = read_toml(path)
    return BearingGeometry.from_dict(data.get("bearing", {})), Operation.from_dict(data.get("operation", {}))
