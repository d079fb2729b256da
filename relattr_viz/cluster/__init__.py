"""Ray infrastructure for the many-session stages (``convert-many``, ``localize-many``): where the
work runs and how it is spread, never what a session or pair computes. The Ray tasks themselves
are the stages' (:mod:`relattr_viz.stages.convert_many`, :mod:`relattr_viz.stages.localize_many`),
which run the single-session stages, and are given to the drivers here as parameters.

Ray (the extra ``relattr-viz[cluster]``) is imported only when these run, so the rest of the
package works without it.

- :mod:`~relattr_viz.cluster.engine`: an embedded local Ray instance, or an existing cluster.
- :mod:`~relattr_viz.cluster.plan`: the sessions a ``convert-many`` run converts, one job each.
- :mod:`~relattr_viz.cluster.describer`: the attribute model in a pool of Ray actors.
- :mod:`~relattr_viz.cluster.board`: the session tasks' progress, collected for the display.
- :mod:`~relattr_viz.cluster.runner`: the ``convert-many`` driver, one Ray task per session.
- :mod:`~relattr_viz.cluster.verify`: does an existing output match what this run would write?
- :mod:`~relattr_viz.cluster.resume`: a rerun's verified outputs, skipped before Ray starts.
- :mod:`~relattr_viz.cluster.matrix`: the ``localize-many`` driver, one Ray task per
  (database, query) pair.
"""
