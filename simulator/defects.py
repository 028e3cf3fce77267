"""Localised defects: dents in the outer race, the inner race or one ball (Patil et al., 2010).

A defect is a dent of surface width w (chord, m) and depth D_d with the trigonometric profile of
the paper's eq. (5), β(a) = D_eff cos(π a / φ) for |a| <= φ/2, where a is the angle from the dent
centre and φ its angular width; a rectangular profile (β = D_eff) is an option.

* **Depth cap.** A ball of diameter d cannot sink deeper into a dent of width w than the chord
  allows, u = d/2 − sqrt((d/2)² − (w/2)²) (2.0 µm at 0.3 mm, 5.5 µm at 0.5 mm, 14.2 µm at 0.8 mm
  for d = 11.27 mm); the effective depth is D_eff = min(depth, u).
* **Outer race:** fixed at the angle φ_o; φ = w / ((D + d)/2).
* **Inner race:** turns with the shaft, φ_i(t) = φ_0 + ω_i t; φ = w / ((D − d)/2).
* **Ball:** ball 0 carries the dent. Its spin angle relative to the ball's radial axis is
  ζ(t) = ψ_b + ω_b t (ω_b: spin relative to the cage); it touches the outer race at ζ = 0 and the
  inner race at ζ = π, with φ = 2 arcsin(w/d). So it strikes at 2·BSF and passes the load zone once
  per cage revolution (FTF modulation). The paper's eq. (4), ζ = ψ_b + ω_b t + θ_j(t), adds the cage
  angle; it is offered as ``ball_kinematics="paper"`` and shifts the strikes to 2·(BSF + FTF).

**Angle convention.** Positions are given in degrees with −90° = the direction of the mean
external load (bottom of the load zone), counter-clockwise positive, the direction the shaft and
cage turn. The simulator's x/y frame has the mean load along −x (L_X ~ N(−100, 10²) N), so a
position ψ maps to the frame angle θ = ψ − 90° (−90° -> 180° = −x; 0° -> −90° = −y; +90° -> 0° = +x,
opposite the load, outside the load zone).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cbm_common import InputError
from cbm_common.labels import DEFECT_LABELS
from simulator._tables import is_finite_number
from simulator.geometry import BearingGeometry

__all__ = [
    "DEFECT_CODES",
    "DEFECT_TYPES",
    "Defect",
    "angular_width",
    "depth_cap",
    "position_to_frame",
]

#: The defect kinds, in the order of their labels (cbm_common.labels.DEFECT_LABELS: none -> H, ...).
DEFECT_TYPES = tuple(DEFECT_LABELS)
DEFECT_CODES = {kind: code for code, kind in enumerate(DEFECT_TYPES)}
PROFILES = ("cosine", "rectangular")
BALL_KINEMATICS = ("physical", "paper")


def position_to_frame(position_deg: float) -> float:
    """Defect position (deg, −90° = mean load direction) -> angle in the simulator's x/y frame (rad)."""
    return math.radians(position_deg - 90.0)


def depth_cap(width_m: float, ball_diameter_m: float) -> float:
    """Deepest a ball can sink into a dent of chord ``width_m``: d/2 − sqrt((d/2)² − (w/2)²) (m)."""
    r = 0.5 * ball_diameter_m
    return r - math.sqrt(max(r * r - 0.25 * width_m * width_m, 0.0))


def angular_width(kind: str, width_m: float, geometry: BearingGeometry) -> float:
    """Angular width φ (rad) of a dent of surface width ``width_m`` on the given element."""
    if kind == "outer":
        return width_m / (0.5 * geometry.outer_race_diameter_m)
    if kind == "inner":
        return width_m / (0.5 * geometry.inner_race_diameter_m)
    if kind == "ball":
        return 2.0 * math.asin(width_m / geometry.ball_diameter_m)
    return 0.0


@dataclass(frozen=True)
class Defect:
    """One localised defect (or none).

    Parameters
    ----------
    kind:
        ``"none"``, ``"outer"``, ``"inner"`` or ``"ball"``.
    width_mm:
        Surface width w of the dent in mm; 0 < w < ball diameter (ignored for ``"none"``).
    position_deg:
        Angular position in degrees, −90° = direction of the mean load (module docstring). Outer
        race: the fixed dent angle. Inner race: the dent angle at the start of the recording. Ball:
        the cage angle of the faulty ball at the start of the recording.
    depth_m:
        Nominal dent depth in m; ``None`` takes the operation's default. The effective depth is
        ``min(depth, depth_cap(width, d))``.
    """

    kind: str = "none"
    width_mm: float = 0.0
    position_deg: float = 0.0
    depth_m: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in DEFECT_TYPES:
            raise InputError("defect", self.kind, f"unknown defect type (allowed: {', '.join(DEFECT_TYPES)})")
        for name in ("width_mm", "position_deg"):
            v = getattr(self, name)
            if not is_finite_number(v):
                raise InputError(name, v, "must be a finite number")
        if self.kind != "none" and self.width_mm <= 0:
            raise InputError("width_mm", self.width_mm, "must be > 0 mm")
        if self.depth_m is not None and (not is_finite_number(self.depth_m) or self.depth_m <= 0):
            raise InputError("depth_m", self.depth_m, "must be > 0 m")

    @property
    def label(self) -> str:
        """State label: H, O, I or B."""
        return DEFECT_LABELS[self.kind]

    @property
    def code(self) -> int:
        """Kernel code: 0 none, 1 outer, 2 inner, 3 ball."""
        return DEFECT_CODES[self.kind]

    def check(self, geometry: BearingGeometry) -> None:
        """Raise :class:`InputError` if the dent does not fit the bearing (w must be below d)."""
        if self.kind != "none" and self.width_mm * 1e-3 >= geometry.ball_diameter_m:
            raise InputError(
                "width_mm", self.width_mm, f"must be below the ball diameter ({geometry.ball_diameter_m * 1e3:g} mm)"
            )

    def effective_depth(self, geometry: BearingGeometry, default_depth_m: float) -> float:
        """min(nominal depth, depth cap) in m (0 for no defect)."""
        if self.kind == "none":
            return 0.0
        depth = default_depth_m if self.depth_m is None else self.depth_m
        return min(depth, depth_cap(self.width_mm * 1e-3, geometry.ball_diameter_m))
