"""One module per verb (hloc-style): each holds its request type, its ``run_*`` function and the
checks that run before any work. The CLI, the demo, the benchmarks and the many-session stages
call these; no module below this package imports it."""
