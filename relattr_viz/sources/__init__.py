"""The readers layer: every dataset the tool reads, as posed frames. Readers know frames, poses and
their own options (:class:`~.types.ReadOptions`), never a stage's: they sit above the MCAP formats
and below features, conversion and every stage.

- :mod:`.types`: what a reader is asked and gives (:class:`~.types.ReadOptions`,
  :class:`~.types.FrameSource`, :class:`~.types.OpenedSession`, :class:`~.types.PosedFrame`,
  :class:`~.types.RawFrame`) and the skip reasons a summary counts;
- :mod:`.registry`: :func:`~.registry.open_source`, which picks the reader of a path;
- :mod:`.nclt`: NCLT sessions (Ladybug3 frames posed by the ground truth);
- :mod:`.vpr`: VPR image folders (positions in the names) and, in :mod:`.vpr.layouts`, the place
  layouts without positions (place = subfolder, same file name, VPR-Bench).

A new reader is a module (or package) here whose source implements :class:`~.types.FrameSource`,
recognised in :func:`~.registry.open_source`.
"""
