"""Reports of one problem: ``cbm report``'s policy comparison, ``cbm explain``, ``cbm fit``'s report.

May import :mod:`analysis.output` only.

Files:

* ``policy.py``: the policy report's computation (every policy, bounds, the recommendation and its savings);
* ``policy_sections.py``: its sections, figures and files;
* ``explain.py``: the optimal policy explained (decision table, controller, plain rule, pictures);
* ``fit.py``: the fitted model's report (estimates with intervals, regret of the fitted policy);
* ``diagnosis.py``: ``cbm diagnose --report``: the envelope method's verdicts and spectra, per recording.
"""
