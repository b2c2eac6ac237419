"""One registry helper for plugins by name (detectors, ordering policies).

A :class:`Registry` keeps explicit registrations and reads one entry-point group; explicit
registrations win over entry points of the same name. A factory is a callable, or a
``"module:attr"`` string imported on first use (so built-ins stay cheap to list)::

    ORDERS = Registry("order", "grare_sim.orders")
    ORDERS.register("mine", "mypkg.orders:MyOrder")
    ORDERS.make("mine", seed=0)
"""

from __future__ import annotations

import importlib
import importlib.metadata
import inspect
from collections.abc import Callable

from grare_sim.errors import ConfigError, GrareSimError, unknown


class Registry:
    """Named factories of one kind, plus the entry points of ``group``.

    Args:
        kind: what the names are ("detector", "order"), used in every message.
        group: the entry-point group scanned for third-party factories.
        entries: the dict holding explicit registrations (shared, not copied).
        error: the error type for a factory that cannot load or build.
        passthrough: error types a factory may raise that pass unchanged.
    """

    def __init__(self, kind: str, group: str, entries: dict | None = None, error: type = ConfigError,
                 passthrough: tuple = (GrareSimError,)):
        self.kind = kind
        self.group = group
        self.entries = {} if entries is None else entries
        self.error = error
        self.passthrough = passthrough

    def register(self, name: str, factory, *, overwrite: bool = False) -> None:
        """Register ``factory`` (a callable or a ``"module:attr"`` string) under ``name``.

        Raises:
            ConfigError: ``name`` is empty or taken (and ``overwrite`` is False), or the factory is not
                callable.
        """
        if not isinstance(name, str) or not name:
            raise ConfigError(f"{self.kind} name must be a non-empty string, got {name!r}")
        if not (callable(factory) or (isinstance(factory, str) and ":" in factory)):
            raise ConfigError(f"{self.kind} factory for {name!r} is not callable: {factory!r}")
        if name in self.entries and not overwrite:
            raise ConfigError(f"{self.kind} {name!r} is already registered; pass overwrite=True to replace it")
        self.entries[name] = factory

    def entry_points(self) -> dict[str, importlib.metadata.EntryPoint]:
        """Entry points of the group, by name (first one wins)."""
        try:
            eps = importlib.metadata.entry_points(group=self.group)
        except Exception:  # a broken distribution must not break the built-ins
            return {}
        found: dict[str, importlib.metadata.EntryPoint] = {}
        for ep in eps:
            found.setdefault(ep.name, ep)
        return found

    def names(self) -> list[str]:
        """Sorted names of registered and entry-point factories."""
        return sorted(set(self.entries) | set(self.entry_points()))

    def factory(self, name: str) -> Callable:
        """The factory behind ``name``, imported if needed.

        Raises:
            ConfigError: unknown ``name`` (the message lists the known ones).
            self.error: the entry point or ``"module:attr"`` cannot be imported.
        """
        factory = self.entries.get(name)
        if factory is None:
            ep = self.entry_points().get(name)
            if ep is None:
                raise unknown(self.kind, name, self.names())
            try:
                return ep.load()
            except Exception as exc:
                raise self.error(f"cannot load {self.kind} entry point {name!r} ({ep.value}): "
                                 f"{one_line(exc)}") from exc
        if isinstance(factory, str):
            module, _, attr = factory.partition(":")
            try:
                return getattr(importlib.import_module(module), attr)
            except Exception as exc:
                raise self.error(f"cannot load {self.kind} {name!r} ({factory}): {one_line(exc)}") from exc
        return factory

    def make(self, name: str, /, **kwargs):
        """Build ``name`` with ``kwargs``; a keyword the factory does not take is a one-line
        :class:`ConfigError` listing the ones it does (:func:`options`)."""
        return self.build(name, self.factory(name), kwargs)

    def build(self, name: str, factory: Callable, kwargs: dict):
        try:
            return factory(**kwargs)
        except self.passthrough:
            raise
        except TypeError as exc:
            if "unexpected keyword argument" not in str(exc):
                raise self.error(f"cannot build {self.kind} {name!r} with arguments {sorted(kwargs)}: "
                                 f"{one_line(exc)}") from exc
            bad = str(exc).rsplit("argument", 1)[-1].strip(" '\"")
            opts = options(factory)
            valid = f"valid options: {', '.join(opts)}" if opts else f"see the {self.kind}'s documentation"
            raise ConfigError(f"{self.kind} {name!r} has no option {bad!r}; {valid}") from exc
        except Exception as exc:
            raise self.error(f"cannot build {self.kind} {name!r} with arguments {sorted(kwargs)}: "
                             f"{one_line(exc)}") from exc


def _signatures(factory) -> list[inspect.Signature]:
    """Signatures a factory's keywords come from: a class's ``__init__`` through its hierarchy (or the
    class named by a lazy factory's ``detector_class``), else the callable's own."""
    target = getattr(factory, "detector_class", None) or factory
    if isinstance(target, str):
        module, _, attr = target.partition(":")
        try:
            target = getattr(importlib.import_module(module), attr)
        except Exception:
            return []
    if inspect.isclass(target):
        # __init__ read off each class (not an instance), as the signatures want
        funcs = [c.__init__ for c in inspect.getmro(target)  # type: ignore[misc]
                 if "__init__" in vars(c) and c is not object]
        if not funcs:
            return [inspect.Signature()]  # object's __init__: no keywords at all
    else:
        funcs = [target]
    sigs = []
    for f in funcs:
        try:
            sigs.append(inspect.signature(f))
        except (TypeError, ValueError):
            continue
    return sigs


def options(factory) -> list[str]:
    """Sorted keyword options a factory takes (see :func:`_signatures`)."""
    names = [p.name for s in _signatures(factory) for p in s.parameters.values()
             if p.name != "self" and p.kind not in (p.VAR_KEYWORD, p.VAR_POSITIONAL)]
    return sorted(set(names))


def accepted(factory, kwargs: dict) -> dict:
    """The items of ``kwargs`` that ``factory`` takes (all of them when it takes ``**kwargs``)."""
    sigs = _signatures(factory)
    if not sigs or any(p.kind == p.VAR_KEYWORD for s in sigs for p in s.parameters.values()):
        return dict(kwargs)
    names = set(options(factory))
    return {k: v for k, v in kwargs.items() if k in names}


def one_line(exc: BaseException) -> str:
    """An exception as one line: its type and its message with the whitespace folded."""
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__
