"""The ``cbm`` command line (the top room of :mod:`analysis`; it may import every other room).

Files:

* ``app.py``: the Typer app, command discovery, the error contract, :func:`main` (the console script);
* ``options.py``: shared options and flags, :func:`~analysis.cli.options.handle_errors` (one line, exit 2);
* ``inputs.py``: ``--config`` read once and checked against every stage's sections, and its case with ``--bank``;
* ``config_doc.py``: the embedded default configuration that ``cbm config show`` prints;
* ``commands/``: one module per ``cbm`` command, each with ``register(app)``;
* ``__main__.py``: ``python -m analysis.cli`` (the same as the ``cbm`` script).
"""

from analysis.cli.app import main

__all__ = ["main"]
