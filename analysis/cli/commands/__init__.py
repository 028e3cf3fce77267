"""One module per ``cbm`` command; each exposes ``register(app: typer.Typer)``.

Modules are discovered by :mod:`analysis.cli.app`; a module whose name starts with ``_`` is skipped.
Command modules import the library lazily inside the command body, so ``cbm --help`` stays fast.
"""
