"""Name -> factory registries with lazy imports and "did you mean" errors.

One mechanism serves drivers, pick-point strategies and tree node types: an
entry is either a callable or an ``"module:attribute"`` string imported the
first time it is used (so MuJoCo or a ROS stack is only needed when that
driver is chosen).
"""

from __future__ import annotations

import difflib
import importlib
from collections.abc import Callable, Iterator
from typing import Any

from .errors import ConfigError


class Registry:
    """A registry of named factories of one ``kind`` (used in error messages)."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self._entries: dict[str, Callable[..., Any] | str] = {}

    def register(self, name: str, factory: Callable[..., Any] | str | None = None):
        """Register ``factory`` under ``name``; usable as a decorator when ``factory`` is omitted."""
        if factory is None:
            def deco(obj):
                self.register(name, obj)
                return obj
            return deco
        if name in self._entries and self._entries[name] is not factory:
            raise ConfigError(f"{self.kind} {name!r} is already registered")
        self._entries[name] = factory
        return factory

    def names(self) -> list[str]:
        """Registered names, sorted."""
        return sorted(self._entries)

    def __contains__(self, name: str) -> bool:
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def unknown(self, name: str) -> ConfigError:
        """The error for an unknown ``name``, suggesting the closest registered one."""
        close = difflib.get_close_matches(str(name), self.names(), n=1, cutoff=0.5)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        return ConfigError(f"unknown {self.kind} {name!r}{hint} (known: {', '.join(self.names())})")

    def get(self, name: str) -> Callable[..., Any]:
        """The factory registered as ``name``, importing it if needed."""
        if name not in self._entries:
            raise self.unknown(name)
        entry = self._entries[name]
        if isinstance(entry, str):
            module, _, attr = entry.partition(":")
            try:
                mod = importlib.import_module(module)
            except ImportError as exc:
                raise ConfigError(f"{self.kind} {name!r} needs {exc.name or module}, which is not installed: {exc}") \
                    from exc
            entry = getattr(mod, attr, None)
            if entry is None:
                raise ConfigError(f"{self.kind} {name!r}: module {module!r} has no attribute {attr!r}")
            self._entries[name] = entry
        return entry

    def create(self, name: str, **params: Any) -> Any:
        """Build the ``name`` entry with ``params``; a wrong parameter lists the accepted ones."""
        factory = self.get(name)
        try:
            return factory(**params)
        except TypeError:
            import inspect

            try:
                sig = inspect.signature(factory)
                accepted = [p for p in sig.parameters if p not in ("self", "args", "kwargs")]
            except (TypeError, ValueError):
                accepted = None
            bad = [k for k in params if accepted is not None and k not in accepted]
            if bad:
                raise ConfigError(
                    f"{self.kind} {name!r} has no parameter {', '.join(map(repr, bad))} "
                    f"(accepted: {', '.join(accepted) or 'none'})") from None
            raise


#: Drivers by name.  ``bedtask`` never imports ``drivers`` at module level.
DRIVERS = Registry("driver")
DRIVERS.register("sim-hsr", "drivers.sim:SimHSR")
DRIVERS.register("sim-fetch", "drivers.sim:SimFetch")
DRIVERS.register("stub", "drivers.stub:StubDriver")


def driver_capabilities(name: str) -> frozenset[str]:
    """What driver ``name`` declares it can do (its class's ``capabilities``; see
    :data:`bedtask.manipulator.CAPABILITIES`), without building it."""
    return frozenset(getattr(DRIVERS.get(name), "capabilities", ()))


def make_driver(name: str, **params: Any):
    """Create the driver registered as ``name`` (e.g. ``"sim-hsr"``) with ``params``."""
    return DRIVERS.create(name, **params)
