"""The static registry of propagation methods: name -> :class:`~propagation.methods.base.Method`.

Each entry names the method's ``run`` function and its cost model, imported here like any other
function (no strings resolved at run time). :mod:`propagation.dispatch` runs and prices the
methods through :data:`METHODS`; the methods themselves import only the contract
(:mod:`propagation.methods.base`), never this module or the dispatcher.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType

from attitude_lab.propagation.methods import dop853, exact, rk45, slewing, standard
from attitude_lab.propagation.methods.base import Method

__all__ = ["METHODS", "get_method"]

_ENTRIES = (
    Method(
        name="rk45",
        run=rk45.run,
        cost=rk45.cost,
        summary="compiled Dormand-Prince 5(4), scipy's RK45 step control (numba)",
        preflight=True,
    ),
    Method(
        name="dop853",
        run=dop853.run,
        cost=dop853.cost,
        summary="compiled Dormand-Prince 8(5,3), scipy's DOP853 step control (numba)",
    ),
    Method(
        name="scipy-rk45",
        run=rk45.run_scipy,
        cost=rk45.cost_scipy,
        summary="reference: scipy's solve_ivp RK45 on the numpy right-hand side",
        preflight=True,
    ),
    Method(
        name="slewing",
        run=slewing.run,
        cost=slewing.cost,
        summary="Patera's slewing method (closed forms, Section 7 recipe)",
    ),
    Method(
        name="standard",
        run=standard.run,
        cost=standard.cost,
        summary="Patera's comparison method: product of Euler-vector increments",
    ),
    Method(
        name="exact",
        run=exact.run,
        cost=exact.cost,
        summary="torque-free closed form (Jacobi elliptic functions)",
    ),
)

#: Every method, by name, in the order users see them (``method=`` of ``propagate``).
METHODS: Mapping[str, Method] = MappingProxyType({m.name: m for m in _ENTRIES})


def get_method(name: str) -> Method:
    """The entry of ``name``; ``ValueError`` naming the methods for an unknown one."""
    try:
        return METHODS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown method '{name}'; choose one of: {', '.join(METHODS)}") from None
