"""Runs over converted sessions: the sessions as localize reads them (:mod:`.sessions`), a
localize run (:mod:`.localize`) and its results file (:mod:`.results`), the compression frontier
(:mod:`.frontier`) and the many-session matrix (:mod:`.matrix`)."""
