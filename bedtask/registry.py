"""Name -> factory registries with lazy imports and "did you mean" errors.

One mechanism serves drivers, pick-point strategies and tree node types: an
entry is a callable, a ``"module:attribute"`` string, or an entry point of an
installed distribution, and the last two are imported the first time they
are used (so MuJoCo or a ROS stack is only needed when that driver is chosen).

Drivers are plugins: :data:`DRIVERS` reads the ``bedtask.drivers`` entry-point
group (``[project.entry-points."bedtask.drivers"]`` in a ``pyproject.toml``),
so a package adds a robot by declaring one line, and ``bedtask`` itself names
no driver module.  ``DRIVERS.register(name, factory)`` adds one from code.
"""

from __future__ import annotations

import difflib
import importlib
import importlib.metadata
from collections.abc import Callable, Iterator
from typing import Any

from .errors import ConfigError

#: Optional dependencies, by top-level module, and the extra of ``bedtask`` that installs each.
EXTRAS = {"mujoco": "sim", "torch": "learning", "matplotlib": "learning"}


def missing_dependency(what: str, exc: ImportError, module: str | None = None) -> ConfigError:
    """The one-line error for ``what`` (e.g. ``"driver 'sim-hsr'"``) needing a module that is not installed;
    it names the extra that installs the module where there is one (see :data:`EXTRAS`)."""
    name = exc.name or module or "a module"
    extra = EXTRAS.get(name.split(".")[0])
    how = f": pip install 'bedtask[{extra}]'" if extra else f": {exc}"
    return ConfigError(f"{what} needs {name}, which is not installed{how}")


def _is_missing_extra(exc: ImportError) -> bool:
    return isinstance(exc, ModuleNotFoundError) and (exc.name or "").split(".")[0] in EXTRAS


class Registry:
    """A registry of named factories of one ``kind`` (used in error messages).

    ``group``: an entry-point group whose entry points are registered too, by their names (read the first
    time the registry is consulted; an entry point is imported only when its name is used).
    """

    def __init__(self, kind: str, group: str | None = None) -> None:
        self.kind = kind
        self.group = group
        self._entries: dict[str, Callable[..., Any] | str | importlib.metadata.EntryPoint] = {}
        self._discovered = group is None

    def _discover(self) -> None:
        """Register the entry points of :attr:`group` (once; names registered from code keep theirs)."""
        if self._discovered:
            return
        self._discovered = True
        for ep in importlib.metadata.entry_points(group=self.group):
            self._entries.setdefault(ep.name, ep)

    def register(self, name: str, factory: Callable[..., Any] | str | None = None):
        """Register ``factory`` under ``name``; usable as a decorator when ``factory`` is omitted."""
        if factory is None:
            def deco(obj):
                self.register(name, obj)
                return obj
            return deco
        self._discover()
        if name in self._entries and self._entries[name] is not factory:
            raise ConfigError(f"{self.kind} {name!r} is already registered")
        self._entries[name] = factory
        return factory

    def names(self) -> list[str]:
        """Registered names, sorted."""
        self._discover()
        return sorted(self._entries)

    def __contains__(self, name: str) -> bool:
        self._discover()
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def unknown(self, name: str) -> ConfigError:
        """The error for an unknown ``name``, suggesting the closest registered one."""
        names = self.names()
        close = difflib.get_close_matches(str(name), names, n=1, cutoff=0.5)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        known = ", ".join(names) if names else f"none: is bedtask installed? (no {self.group} entry points)"
        return ConfigError(f"unknown {self.kind} {name!r}{hint} (known: {known})")

    def get(self, name: str) -> Callable[..., Any]:
        """The factory registered as ``name``, importing it if needed."""
        if name not in self:
            raise self.unknown(name)
        entry = self._entries[name]
        if isinstance(entry, str | importlib.metadata.EntryPoint):
            entry = self._load(name, entry)
            self._entries[name] = entry
        return entry

    def _load(self, name: str, entry: str | importlib.metadata.EntryPoint) -> Callable[..., Any]:
        """Import a lazy entry (``"module:attribute"`` or an entry point); a missing module is one line."""
        value = entry.value if isinstance(entry, importlib.metadata.EntryPoint) else entry
        module, _, attr = value.partition(":")
        module, attr = module.strip(), attr.strip()
        try:
            mod = importlib.import_module(module)
        except ImportError as exc:
            raise missing_dependency(f"{self.kind} {name!r}", exc, module) from exc
        obj = mod
        for part in attr.split(".") if attr else ():
            obj = getattr(obj, part, None)
            if obj is None:
                raise ConfigError(f"{self.kind} {name!r}: module {module!r} has no attribute {attr!r}")
        return obj

    def create(self, name: str, **params: Any) -> Any:
        """Build the ``name`` entry with ``params``; a wrong parameter lists the accepted ones, and a missing
        optional dependency (torch for a learned strategy, say) is one line naming the extra to install."""
        factory = self.get(name)
        try:
            return factory(**params)
        except ImportError as exc:
            if _is_missing_extra(exc):
                raise missing_dependency(f"{self.kind} {name!r}", exc) from exc
            raise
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


#: Drivers by name: the ``bedtask.drivers`` entry points (sim-hsr, sim-fetch and stub come with bedtask's
#: pyproject.toml), and any registered from code.
DRIVERS = Registry("driver", group="bedtask.drivers")


def driver_capabilities(name: str) -> frozenset[str]:
    """What driver ``name`` declares it can do (its class's ``capabilities``; see
    :data:`bedtask.manipulator.CAPABILITIES`), without building it."""
    return frozenset(getattr(DRIVERS.get(name), "capabilities", ()))


def make_driver(name: str, **params: Any):
    """Create the driver registered as ``name`` (e.g. ``"sim-hsr"``) with ``params``."""
    return DRIVERS.create(name, **params)
