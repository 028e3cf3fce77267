"""Bearing geometry and contact constants (the paper's Table 1), as a frozen SI dataclass.

Table 1 of the paper (after Patil et al., 2010) describes a deep-groove ball bearing of the 6305
size: pitch diameter D = 43.39 mm, ball diameter d = 11.27 mm, Z = 7 balls, radial clearance
C_r = 11.29 µm, contact angle α = 0 and the ball–race load–deflection constant
K = 8.375e9 N/m^1.5 (Hertz: F = K δ^1.5). The two diameters are named explicitly because
swapping them makes BPFO negative; ``d < D`` is enforced. Derived raceway diameters: inner
D − d = 32.12 mm, outer D + d = 54.66 mm.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

from cbm_common import InputError
from simulator._tables import from_table, is_finite_number, section_of

__all__ = ["BEARING", "BearingGeometry"]


def _check_positive(name: str, value: float) -> None:
    if not is_finite_number(value) or value <= 0:
        raise InputError(f"bearing.{name}", value, "must be a finite number > 0")


@dataclass(frozen=True)
class BearingGeometry:
    """Geometry and Hertzian contact constant of a radially loaded ball bearing.

    Parameters
    ----------
    n_balls:
        Number of rolling elements Z (>= 3).
    pitch_diameter_m:
        Pitch (cage) diameter D in metres: the diameter of the circle through the ball centres.
    ball_diameter_m:
        Ball diameter d in metres; must be below ``pitch_diameter_m``.
    contact_angle_deg:
        Contact angle α in degrees, 0 <= α < 90 (0 for a radially loaded deep-groove bearing).
    clearance_m:
        Radial clearance C_r in metres (>= 0): the shaft moves this far before a ball is loaded.
    stiffness_n_m15:
        Load–deflection constant K of one ball between both races, in N/m^1.5 (F = K δ^1.5).
    """

    n_balls: int = 7
    pitch_diameter_m: float = 43.39e-3
    ball_diameter_m: float = 11.27e-3
    contact_angle_deg: float = 0.0
    clearance_m: float = 11.29e-6
    stiffness_n_m15: float = 8.375e9

    def __post_init__(self) -> None:
        if not isinstance(self.n_balls, int) or isinstance(self.n_balls, bool) or self.n_balls < 3:
            raise InputError("bearing.n_balls", self.n_balls, "must be an integer >= 3")
        _check_positive("pitch_diameter_m", self.pitch_diameter_m)
        _check_positive("ball_diameter_m", self.ball_diameter_m)
        _check_positive("stiffness_n_m15", self.stiffness_n_m15)
        if self.ball_diameter_m >= self.pitch_diameter_m:
            raise InputError(
                "bearing.ball_diameter_m",
                self.ball_diameter_m,
                f"must be below pitch_diameter_m = {self.pitch_diameter_m} (were the two diameters swapped?)",
            )
        a = self.contact_angle_deg
        if not is_finite_number(a) or not (0.0 <= a < 90.0):
            raise InputError("bearing.contact_angle_deg", a, "must be in [0, 90) degrees")
        c = self.clearance_m
        if not is_finite_number(c) or c < 0:
            raise InputError("bearing.clearance_m", c, "must be a finite number >= 0")
        if self.n_balls * self.ball_diameter_m >= math.pi * self.pitch_diameter_m:
            raise InputError(
                "bearing.n_balls", self.n_balls, "the balls do not fit on the pitch circle (Z d >= pi D)"
            )

    @property
    def contact_angle_rad(self) -> float:
        """Contact angle α in radians."""
        return math.radians(self.contact_angle_deg)

    @property
    def ratio(self) -> float:
        """(d / D) cos α, the ratio that enters every characteristic frequency."""
        return self.ball_diameter_m / self.pitch_diameter_m * math.cos(self.contact_angle_rad)

    @property
    def inner_race_diameter_m(self) -> float:
        """Diameter of the inner raceway contact circle, D − d (m)."""
        return self.pitch_diameter_m - self.ball_diameter_m

    @property
    def outer_race_diameter_m(self) -> float:
        """Diameter of the outer raceway contact circle, D + d (m)."""
        return self.pitch_diameter_m + self.ball_diameter_m

    def to_dict(self) -> dict[str, Any]:
        """The ``[bearing]`` table, as read by :meth:`from_dict`."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> BearingGeometry:
        """Build from a ``[bearing]`` table; missing keys take the Table-1 values, unknown keys are errors."""
        return from_table(cls, data, BEARING)


#: The ``[bearing]`` section of a config file: the fields of :class:`BearingGeometry`.
BEARING = section_of(BearingGeometry, "bearing")
