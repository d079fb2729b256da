"""Every Rerun recording of the package and its building blocks.

The recordings: :mod:`~relattr_viz.viz.recording` (one trial of a localize run, its entry point
:func:`~relattr_viz.viz.recording.visualize`; :mod:`~relattr_viz.viz.explain` works out what it
shows of a run), :mod:`~relattr_viz.viz.frontier_view` (the compression frontier) and
:mod:`~relattr_viz.viz.matrix_view` (the long-term matrix); each publishes its file through
:mod:`~relattr_viz.viz.sinks`. The blocks: ``session`` holds :class:`SessionView`; ``paths`` the
entity path tree; ``static`` the data logged once (grid, trajectories, summary, per-trial mAP);
``queries`` the per-query scene; ``blueprint`` the default layout.
"""
