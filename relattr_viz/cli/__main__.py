"""``python -m relattr_viz.cli``: the ``relattr-viz`` command line."""

from relattr_viz.cli import main

main()
