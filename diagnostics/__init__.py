"""diagnostics: uncertainty-aware fault diagnostics (stage 2).

Will hold FFT features, the Table-2 1D CNN with Monte Carlo dropout, calibration metrics and
alternative UQ methods, and the writer of posterior banks (the hand-off to :mod:`cbm_pomdp`).
"""
