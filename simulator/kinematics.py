"""Rolling-bearing kinematics without slip, outer race fixed.

With shaft (inner-race) speed ω_i, f_r = ω_i / 2π and r = (d/D) cos α:

* cage speed             ω_c = (ω_i / 2)(1 − r),          FTF  = (f_r / 2)(1 − r);
* ball spin (rel. cage)  ω_b = ω_i (D / 2d)(1 − r²),       BSF  = (D / 2d) f_r (1 − r²);
* ball pass, outer race  BPFO = Z · FTF = (Z f_r / 2)(1 − r);
* ball pass, inner race  BPFI = Z (f_r − FTF) = (Z f_r / 2)(1 + r);

so BPFO + BPFI = Z f_r. At 1200 rpm with the Table-1 bearing: FTF 7.4026, BPFO 51.818,
BPFI 88.182, BSF 35.903 Hz. A ball defect strikes both races once per spin revolution, at 2·BSF.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from simulator.geometry import BearingGeometry

__all__ = ["Frequencies", "characteristic_frequencies", "rpm_to_hz"]


def rpm_to_hz(speed_rpm: float) -> float:
    """Shaft speed in rpm -> rotation frequency f_r in Hz."""
    return float(speed_rpm) / 60.0


@dataclass(frozen=True)
class Frequencies:
    """Characteristic frequencies in Hz at one shaft speed."""

    shaft: float
    ftf: float
    bpfo: float
    bpfi: float
    bsf: float

    @property
    def cage_rad_s(self) -> float:
        """Cage angular speed ω_c (rad/s)."""
        return 2.0 * math.pi * self.ftf

    @property
    def spin_rad_s(self) -> float:
        """Ball spin speed relative to the cage ω_b (rad/s)."""
        return 2.0 * math.pi * self.bsf


def characteristic_frequencies(geometry: BearingGeometry, speed_rpm: float) -> Frequencies:
    """FTF, BPFO, BPFI and BSF (Hz) of ``geometry`` at ``speed_rpm`` (formulas in the module docstring)."""
    fr = rpm_to_hz(speed_rpm)
    r = geometry.ratio
    ftf = 0.5 * fr * (1.0 - r)
    bpfo = geometry.n_balls * ftf
    bpfi = 0.5 * geometry.n_balls * fr * (1.0 + r)
    bsf = geometry.pitch_diameter_m / (2.0 * geometry.ball_diameter_m) * fr * (1.0 - r * r)
    if not (bpfo > 0 and math.isclose(bpfo + bpfi, geometry.n_balls * fr, rel_tol=1e-12)):
        raise AssertionError(f"kinematics broken: BPFO {bpfo} + BPFI {bpfi} != Z f_r = {geometry.n_balls * fr}")
    return Frequencies(shaft=fr, ftf=ftf, bpfo=bpfo, bpfi=bpfi, bsf=bsf)
