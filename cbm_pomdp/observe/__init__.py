"""What the decision layer sees: posterior banks, observation models, the POMDP and its belief filter.

=================== ==========================================================================
module              what it holds
=================== ==========================================================================
``bank``            :class:`PosteriorBank`: posteriors with their true state (the diagnostics
                    hand-off, ``docs/formats.md``); i.i.d. or defect-persistent draws
``observation``     :class:`ObservationModel`: posteriors -> symbols (argmax x max-posterior bins,
                    argmax, k-means) and ``Z = P(symbol | state)`` with smoothing
``belief``          :class:`MaintenancePOMDP` (problem + observation model, built once) and the
                    vectorised belief filter every solver and policy uses
``estimation``      EM for the transition matrix from censored inspection histories
=================== ==========================================================================
"""
