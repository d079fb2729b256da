"""Building blocks of the Rerun recordings (see :mod:`relattr_viz.viz.recording` for the entry point).

``session`` holds :class:`SessionView`; ``paths`` the entity path tree; ``static`` the data logged
once (grid, trajectories, summary, per-trial mAP); ``queries`` the per-query scene; ``blueprint``
the default layout.
"""
