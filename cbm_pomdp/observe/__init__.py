"""What the decision layer sees: posterior banks, observation models, the POMDP and its belief filter.

=================== ==========================================================================
module              what it holds
=================== ==========================================================================
``bank``            :class:`PosteriorBank`: posteriors with their true state (the diagnostics
                    hand-off, ``docs/formats.md``); i.i.d. or defect-persistent draws
``source``          :class:`ObservationSource`: where a problem's observations come from (the
                    ``[observation]`` section: a bank, a confusion matrix, none), bound to it
``observation``     :class:`ObservationModel`: posteriors -> symbols (argmax x max-posterior bins,
                    argmax, k-means) and ``Z = P(symbol | state)`` with smoothing
``belief``          :class:`MaintenancePOMDP` (problem + observation model, built once) and the
                    vectorised belief filter every solver and policy uses
``estimation``      EM for the transition matrix (and optionally the confusion matrix) from
                    censored histories under imperfect inspection; multi-start
``logs``            the maintenance-log format (``docs/fitting.md``): reader, validator, simulator
``fit``             :func:`fit_logs`: a log fitted with bootstrap intervals, and the fitted config
=================== ==========================================================================
"""
