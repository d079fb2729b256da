"""Dataset readers: every session the tool reads, as posed frames (:mod:`.types`), and
:func:`~.registry.open_source`, which picks the reader of a path. NCLT is :mod:`.nclt`, VPR image
folders and the other place layouts are :mod:`.vpr`."""
