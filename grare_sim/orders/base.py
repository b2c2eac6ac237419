"""Ordering policies: the protocol, the registry and the names every comparison pivots on.

An order gives one score per grasp candidate; candidates are tried in descending score. It has a
``name``, says whether it is ``privileged`` (reads the simulator's ground-truth labels, which
:meth:`Order.score` then receives), restarts every random choice from ``reset(seed)`` and checks
in ``preflight()`` that it can run. Optional roles, read with ``getattr``: ``upper_bound`` (the
far end of the gap-closed share, the oracle), ``model_card`` (its checkpoint ``path`` has a card
that ``eval --card`` fills in), ``lam`` (a fusion weight ``eval --lams`` sweeps) and ``fingerprint``
(a short hash of the weights it scores with: a bench run records it, so resuming a run with other
weights fails instead of mixing two models' episodes).

Third-party packages add orders through the ``grare_sim.orders`` entry point group; each entry
point loads a factory (usually the class); :func:`make_order` passes it only the keywords it
takes, so ``__init__(self, seed=0)`` is enough::

    [project.entry-points."grare_sim.orders"]
    mine = "mypkg.orders:MyOrder"
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from grare_sim.detectors.common import DEFAULT_DETECTOR
from grare_sim.errors import ConfigError, GrareSimError, unknown
from grare_sim.perception import DEFAULT_MASKS
from grare_sim.registry import Registry, accepted
from grare_sim.rerank.fusion import DEFAULT_LAM
from grare_sim.types import GraspCandidates, GraspLabels, RGBDFrame

#: Entry point group scanned for third-party orders.
ENTRY_POINT_GROUP = "grare_sim.orders"

#: The paired baseline: every order is compared against the detector's own order (paper Sec. V).
BASELINE = "detector"


@runtime_checkable
class Order(Protocol):
    """What the loop, ``bench`` and ``eval`` need of an ordering policy."""

    name: str
    privileged: bool

    def score(self, frame: RGBDFrame, cands: GraspCandidates, labels: GraspLabels | None = None) -> np.ndarray:
        """One finite score per candidate (higher is tried first); ``labels`` only for privileged orders."""
        ...

    def reset(self, seed) -> None:
        """Restart every random choice from ``seed`` (an int or a sequence of ints, as numpy's
        ``default_rng`` takes); a no-op where nothing is random."""
        ...

    def preflight(self) -> None:
        """Raise one of the project's errors, one line, if the order cannot run."""
        ...


class BaseOrder:
    """Defaults for the protocol: not privileged, nothing random, nothing to check."""

    name = "base"
    privileged = False

    def reset(self, seed) -> None:
        pass

    def preflight(self) -> None:
        pass


_REGISTRY: dict = {}
_ORDERS = Registry("order", ENTRY_POINT_GROUP, _REGISTRY)


def register(name: str, factory, *, overwrite: bool = False) -> None:
    """Register an order factory (a class, a callable or a lazy ``"module:attr"``) under ``name``.

    Raises:
        ConfigError: the name is taken (without ``overwrite``) or holds ``,``, ``@`` or spaces
            (``,`` separates ``--orders``, ``@`` marks a swept setting such as ``grare@0.5``).
    """
    if isinstance(name, str) and any(c in name for c in ",@ \t"):
        raise ConfigError(f"order name {name!r} must not contain ',', '@' or spaces")
    _ORDERS.register(name, factory, overwrite=overwrite)


def available_orders() -> list[str]:
    """Sorted names of registered and entry-point orders."""
    return _ORDERS.names()


def order_factory(name: str):
    """The factory (for the built-ins, the class) behind an order name, to read its declared roles."""
    return _ORDERS.factory(name)


def orders_where(test) -> list[str]:
    """Registered orders whose factory passes ``test`` (e.g. declares ``model_card``); an order whose
    factory cannot load is left out (it fails with its own message when asked for)."""
    out = []
    for name in available_orders():
        try:
            factory = _ORDERS.factory(name)
        except GrareSimError:
            continue
        if test(factory):
            out.append(name)
    return out


def make_order(name: str, *, seed=0, detector: str = DEFAULT_DETECTOR, checkpoint=None, lam: float = DEFAULT_LAM,
               masks: str = DEFAULT_MASKS, **options) -> Order:
    """Build the order ``name``, giving it those of ``seed``, ``detector``, ``checkpoint``, ``lam`` and
    ``masks`` its factory takes (GraRe's ``masks``: ``own``, the default, or ``truth``), plus ``options``.

    Raises:
        ConfigError: unknown name (the message lists the choices), an option the order does not
            take, or a factory that fails or returns no :class:`Order`.
    """
    factory = _ORDERS.factory(name)
    kwargs = accepted(factory, {"seed": seed, "detector": detector, "checkpoint": checkpoint, "lam": lam,
                                "masks": masks})
    policy = _ORDERS.build(name, factory, {**kwargs, **options})
    if not isinstance(policy, Order):
        missing = [m for m in ("name", "privileged", "score", "reset", "preflight") if not hasattr(policy, m)]
        raise ConfigError(f"factory of order {name!r} returned {type(policy).__name__}, which has no "
                          f"{'/'.join(missing)}")
    return policy


def parse_orders(text: str) -> list[str]:
    """'detector,grare' -> ['detector', 'grare'], each a known order."""
    names = [t.strip() for t in text.split(",") if t.strip()]
    known = available_orders()
    if not names:
        raise ConfigError(f"no order given; valid choices: {', '.join(known)}")
    for n in names:
        if n not in known:
            raise unknown("order", n, known)
    return names


register("detector", "grare_sim.orders.detector:DetectorOrder")
register("grare", "grare_sim.orders.grare:GraReOrder")
register("oracle", "grare_sim.orders.oracle:OracleOrder")
register("random", "grare_sim.orders.random:RandomOrder")
