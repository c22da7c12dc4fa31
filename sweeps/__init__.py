"""Parameter sweeps and Monte Carlo dispersions of Attitude Lab scenarios on dask.distributed.

``sweeps.spec`` reads and validates a sweep file and expands it into a deterministic plan of
runs; ``sweeps.runner`` runs the plan on a local or remote Dask cluster and writes the
per-run reductions (:mod:`propagation.analysis.metrics`) to a Parquet dataset, resumably;
``sweeps.plot`` draws stability maps and histograms; ``cli.sweep`` is the command line
(``attitude sweep ...`` / ``sweep-plot ...``).
"""
