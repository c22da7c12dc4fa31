"""Attitude Lab: spacecraft attitude propagation and a browser lab for rigid-body rotation.

One import namespace over four layers, each importing only the layers below it
(docs/architecture.md; tests/test_layers.py enforces it):

* :mod:`attitude_lab.propagation`: the numerics (numpy, scipy, numba; never viser);
* :mod:`attitude_lab.sweeps`: parameter sweeps on Dask;
* :mod:`attitude_lab.viewer`: the browser app (its ``compute`` side imports no viser);
* :mod:`attitude_lab.cli`: the ``attitude`` command.

Importing this package imports none of them.
"""

__version__ = "0.1.0"
