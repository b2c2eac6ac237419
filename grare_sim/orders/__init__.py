"""Ordering policies as plugins: ``detector``, ``grare``, ``oracle``, ``random`` and any order a package
exposes through the ``grare_sim.orders`` entry point group (see :mod:`grare_sim.orders.base`).
Built-ins are imported only when built."""

from grare_sim.orders.base import (
    BASELINE,
    ENTRY_POINT_GROUP,
    BaseOrder,
    Order,
    available_orders,
    make_order,
    order_factory,
    orders_where,
    parse_orders,
    register,
)

__all__ = ["BASELINE", "ENTRY_POINT_GROUP", "BaseOrder", "Order", "available_orders", "make_order",
           "order_factory", "orders_where", "parse_orders", "register"]
