"""Whole-dataset runs on Ray: many sessions converted at once, every session pair localized.

Ray (the extra ``relattr-viz[cluster]``) is imported only when these run, so the rest of the
package works without it.

- :mod:`~relattr_viz.cluster.engine`: an embedded local Ray instance, or an existing cluster.
- :mod:`~relattr_viz.cluster.describer`: the attribute model in a pool of Ray actors.
- :mod:`~relattr_viz.cluster.runner`: ``convert-many``, one Ray task per session.
- :mod:`~relattr_viz.cluster.verify`: does an existing output match what this run would write?
- :mod:`~relattr_viz.cluster.matrix`: ``localize-many``, one Ray task per (database, query) pair.
- :mod:`~relattr_viz.cluster.stages`: one stage function per verb (``run_convert_many``,
  ``run_localize_many``), which the CLI calls.
"""
