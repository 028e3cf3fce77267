"""simulator: physics-based rolling-bearing vibration (stage 1).

A Patil-type bearing model (paper section 3.1): geometry and kinematics (fault frequencies),
Hertzian ball contacts, the 2-DOF equations of motion of the shaft integrated by a compiled
fixed-step RK4, outer-race, inner-race and ball defects, operating uncertainty, and labelled
dataset generation (signal banks as ``.npz``, read back with :func:`load_signals`).

Files:

* ``geometry.py``: :class:`BearingGeometry` (Table 1, SI), the ``[bearing]`` section;
* ``kinematics.py``: fault frequencies (FTF, BPFO, BPFI, BSF) without slip;
* ``statics.py``: static equilibrium and linearised stiffness (start state, step check);
* ``defects.py``: outer-race, inner-race and ball dents, their depth cap and angular frame;
* ``config.py``: :class:`Operation`, the ``[operation]`` section (speed, loads, noise, sampling);
* ``machine.py``: the transfer path and healthy background around the bearing (``[transfer]``, ``[background]``);
* ``_kernels.py``: the compiled Hertzian forces and fixed-step RK4 (numba);
* ``signal.py``: one batch of signals: draw the conditions, integrate, decimate, add noise;
* ``severity.py``: dent depths searched so that each signal reaches a drawn RMS ratio;
* ``dataset.py``: the paper's protocols and random defect-persistent datasets;
* ``io.py``: signal bank files (``.npz``);
* ``envelope.py``: envelope analysis (band-pass, squared envelope, its spectrum);
* ``reference.py``: the same model for :func:`scipy.integrate.solve_ivp` (the kernels' check);
* ``convergence.py``: the step-size convergence study;
* ``_tables.py``: the config tables' helpers shared by the frozen input dataclasses.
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
