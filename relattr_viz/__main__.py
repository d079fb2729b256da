"""``python -m relattr_viz``: the ``relattr-viz`` command line."""

from relattr_viz.cli import main

main()
