"""One module per ``cbm`` command; each exposes ``register(app: typer.Typer)``.

Modules are discovered by :mod:`analysis.cli.app`; a module whose name starts with ``_`` is skipped.
Command modules import the library lazily inside the command body, so ``cbm --help`` stays fast.

Files, by stage: ``simulate.py``, ``calibrate.py`` (stage 1); ``train.py``, ``diagnose.py`` (stage 2);
``config.py`` (``cbm config show``), ``evaluate.py``, ``optimize.py``, ``solve.py``, ``fit.py``,
``decide.py`` (stage 3); ``report.py``, ``explain.py``, ``sweep.py``, ``psa.py``, ``study.py``,
``reproduce.py`` (stage 4).
"""
