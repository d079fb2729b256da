"""One module per verb (hloc-style): each holds its request type, its ``run_*`` function and the
checks that run before any work. The CLI, the demo, the benchmarks and the many-session stages
call these; no module below this package imports it.

- :mod:`~relattr_viz.stages.convert`: ``run_convert(ConvertRequest)``, one session -> one MCAP.
- :mod:`~relattr_viz.stages.localize`: ``run_localize(LocalizeRequest)``, two sessions -> results.
- :mod:`~relattr_viz.stages.record`: ``run_record(run, RecordOptions)``, a run -> a Rerun recording.
- :mod:`~relattr_viz.stages.frontier`: ``run_frontier(FrontierRequest)``, the compression frontier.
- :mod:`~relattr_viz.stages.demo`: ``run_demo()``, the whole job on the built-in sample.
- :mod:`~relattr_viz.stages.convert_many`: ``run_convert_many(ConvertManyRequest)`` on Ray, each
  session task the convert stage.
- :mod:`~relattr_viz.stages.localize_many`: ``run_localize_many(LocalizeManyRequest)`` on Ray,
  each pair task the localize stage.

The names are imported from their modules (``from relattr_viz.stages.convert import run_convert``):
importing one stage loads only what it needs, so this package re-exports nothing.
"""
