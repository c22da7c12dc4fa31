"""The ``attitude`` command line (:mod:`attitude_lab.cli.main`): one entry point for every tool.

It sits above the three packages and imports each only when its subcommand runs:
``propagation`` (the numerics: ``propagate``, ``presets``, ``convert``), ``viewer`` (``view``,
``screenshot``; viser is never loaded by ``attitude propagate``) and ``sweeps`` (``sweep``,
``sweep-plot``; dask is loaded only by them). ``python -m attitude_lab`` is the same command.
"""
