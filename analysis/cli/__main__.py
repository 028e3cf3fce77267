"""``python -m analysis.cli``: the ``cbm`` command line."""

from analysis.cli.app import main

main()
