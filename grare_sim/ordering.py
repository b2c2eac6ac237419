"""Compatibility: ordering policies now live in :mod:`grare_sim.orders` (one file per built-in order).

``ORDERS`` is read from the registry each time (built-ins plus entry points).
"""

from __future__ import annotations

from grare_sim.orders.base import (  # noqa: F401
    BASELINE,
    BaseOrder,
    Order,
    available_orders,
    make_order,
    parse_orders,
    register,
)
from grare_sim.orders.detector import DetectorOrder  # noqa: F401
from grare_sim.orders.grare import GraReOrder  # noqa: F401
from grare_sim.orders.oracle import OracleOrder  # noqa: F401
from grare_sim.orders.random import RandomOrder  # noqa: F401


def __getattr__(name: str):
    if name == "ORDERS":
        return tuple(available_orders())
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
