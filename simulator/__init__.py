"""simulator: physics-based rolling-bearing vibration (stage 1).

Will hold the Patil-type bearing model: geometry and kinematics (fault frequencies), Hertzian
contacts, the 2-DOF equations of motion integrated by a compiled RK4, outer-race, inner-race and
ball defects, operating uncertainty, and labelled dataset generation (signal banks as ``.npz``).
"""
