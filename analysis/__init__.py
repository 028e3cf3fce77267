"""analysis: end-to-end studies, sweeps, figures, reports and the ``cbm`` command line (stage 4)."""
