"""simulator: physics-based rolling-bearing vibration (stage 1).

A Patil-type bearing model (paper section 3.1): geometry and kinematics (fault frequencies),
Hertzian ball contacts, the 2-DOF equations of motion of the shaft integrated by a compiled
fixed-step RK4, outer-race, inner-race and ball defects, operating uncertainty, and labelled
dataset generation (signal banks as ``.npz``, read back with :func:`load_signals`).
"""

from simulator.config import Operation, load_config
from simulator.dataset import PROTOCOLS, plan, simulate
from simulator.defects import DEFECT_TYPES, Defect, depth_cap, position_to_frame
from simulator.envelope import envelope_spectrum
from simulator.geometry import BearingGeometry
from simulator.io import SCHEMA_VERSION, SignalBank, load_signals
from simulator.kinematics import Frequencies, characteristic_frequencies
from simulator.signal import Signal, simulate_batch, simulate_signal
from simulator.statics import static_equilibrium

__all__ = [
    "DEFECT_TYPES",
    "PROTOCOLS",
    "SCHEMA_VERSION",
    "BearingGeometry",
    "Defect",
    "Frequencies",
    "Operation",
    "Signal",
    "SignalBank",
    "characteristic_frequencies",
    "depth_cap",
    "envelope_spectrum",
    "load_config",
    "load_signals",
    "plan",
    "position_to_frame",
    "simulate",
    "simulate_batch",
    "simulate_signal",
    "static_equilibrium",
]
