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


def origin(entry: Any) -> str:
    """Where a lazy entry comes from, for messages: ``"plug-in from DIST VERSION"`` for an entry point."""
    dist = getattr(entry, "dist", None)
    if dist is None:
        return ""
    return f"plug-in from {dist.metadata['Name'] or dist.name} {dist.version}"


class Registry:
    """A registry of named factories of one ``kind`` (used in error messages).

    ``group``: an entry-point group whose entry points are registered too, by their names (read the first
    time the registry is consulted; an entry point is imported only when its name is used).  ``check``: why
    a loaded entry (a plug-in, a ``module:Name``) is not one of this kind, or ``None`` (e.g. not a
    :class:`~bedtask.pickpoints.PickPointStrategy` subclass, or bad ``PARAMS``); ``adapt``: ``(name, obj) ->
    entry``, what a checked object is registered as (a behaviour class -> its node type).
    """

    def __init__(self, kind: str, group: str | None = None, check: Callable[[Any], str | None] | None = None,
                 adapt: Callable[[str, Any], Any] | None = None) -> None:
        self.kind = kind
        self.group = group
        self.check = check
        self.adapt = adapt
        self._entries: dict[str, Callable[..., Any] | str | importlib.metadata.EntryPoint] = {}
        self._discovered = group is None
        #: ``module:Name`` entries, loaded (not listed by :meth:`names`)
        self._paths: dict[str, Any] = {}
        #: name -> the one-line reason it cannot be used (a broken plug-in, a bad ``module:Name``)
        self._broken: dict[str, str] = {}
        #: the entry points registered by name, and those whose name a built-in (or an earlier one) holds
        self._plugins: dict[str, importlib.metadata.EntryPoint] = {}
        self._shadowed: list[importlib.metadata.EntryPoint] = []

    def _discover(self) -> None:
        """Register the entry points of :attr:`group` (once; names registered from code keep theirs)."""
        if self._discovered:
            return
        self._discovered = True
        for ep in importlib.metadata.entry_points(group=self.group):
            if ep.name in self._entries:
                self._shadowed.append(ep)
            else:
                self._entries[ep.name] = self._plugins[ep.name] = ep

    def register(self, name: str, factory: Callable[..., Any] | str | None = None):
        """Register ``factory`` under ``name``; usable as a decorator when ``factory`` is omitted."""
        if factory is None:
            def deco(obj):
                self.register(name, obj)
                return obj
            return deco
        current = self._entries.get(name)
        if isinstance(current, importlib.metadata.EntryPoint):  # code registration wins over a plug-in's name
            self._shadowed.append(self._plugins.pop(name))
            self._broken.pop(name, None)
        elif name in self._entries and current is not factory:
            raise ConfigError(f"{self.kind} {name!r} is already registered")
        self._entries[name] = factory
        return factory

    def names(self) -> list[str]:
        """Registered names, sorted."""
        self._discover()
        return sorted(self._entries)

    def __contains__(self, name: str) -> bool:
        """Whether ``name`` is registered (nothing is imported), or is a ``module:Name`` that imports."""
        self._discover()
        return name in self._entries or self._by_path(name) is not None

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def unknown(self, name: str) -> ConfigError:
        """The error for an unknown ``name``, suggesting the closest registered one (for a ``module:Name`` or a
        broken plug-in: why it cannot be used)."""
        if name in self._broken:
            return ConfigError(self._broken[name])
        names = self.names()
        close = difflib.get_close_matches(str(name), names, n=1, cutoff=0.5)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        known = ", ".join(names) if names else f"none: is bedtask installed? (no {self.group} entry points)"
        return ConfigError(f"unknown {self.kind} {name!r}{hint} (known: {known})")

    def get(self, name: str) -> Callable[..., Any]:
        """The factory registered as ``name``, or named by ``name`` = ``"package.module:Name"``, importing it if
        needed: the one lookup of this kind (a :class:`~bedtask.errors.ConfigError` line if it is unknown or
        cannot be used)."""
        if name in self._broken:
            raise ConfigError(self._broken[name])
        if name not in self:
            raise self.unknown(name)
        if name in self._paths:
            return self._paths[name]
        entry = self._entries[name]
        if isinstance(entry, str | importlib.metadata.EntryPoint):
            try:
                entry = self._load(name, entry)
            except ConfigError as exc:
                self._broken[name] = str(exc)
                raise
            self._entries[name] = entry
        return entry

    def name_of(self, obj: Any) -> str:
        """The name ``obj`` (a factory, e.g. a class) is registered under, else its ``package.module:Name`` (which
        :meth:`get` takes too); nothing is imported."""
        path = f"{getattr(obj, '__module__', '')}:{getattr(obj, '__qualname__', '')}"
        self._discover()
        for name, entry in self._entries.items():
            value = entry.value if isinstance(entry, importlib.metadata.EntryPoint) else entry
            if entry is obj or (isinstance(value, str) and value.replace(" ", "") == path):
                return name
        return path

    def problem(self, name: str) -> str | None:
        """Why ``name`` cannot be used (unknown, or it fails to load), or ``None``: :meth:`get` as a check."""
        try:
            self.get(name)
        except ConfigError as exc:
            return str(exc)
        return None

    def _by_path(self, name: Any) -> Any:
        """The entry ``name`` = ``"package.module:Name"`` names (imported and checked once), or ``None`` if it
        is not of that form or cannot be used (the reason kept for :meth:`unknown`)."""
        if name in self._paths:
            return self._paths[name]
        if not isinstance(name, str) or ":" not in name or name in self._broken:
            return None
        try:
            self._paths[name] = self._load(name, name)
        except ConfigError as exc:
            self._broken[name] = str(exc)
            return None
        return self._paths[name]

    def _load(self, name: str, entry: str | importlib.metadata.EntryPoint) -> Callable[..., Any]:
        """Import a lazy entry (``"module:attribute"`` or an entry point) and check it: a missing module, an
        import that fails, a missing attribute or an object of the wrong kind is one line."""
        value = entry.value if isinstance(entry, importlib.metadata.EntryPoint) else entry
        where = origin(entry)
        what = f"{self.kind} {name!r}" + (f" ({where})" if where else "")
        module, _, attr = value.partition(":")
        module, attr = module.strip(), attr.strip()
        if not module:
            raise ConfigError(f"{what}: {value!r} is not package.module:Name")
        try:
            mod = importlib.import_module(module)
        except ImportError as exc:
            raise missing_dependency(what, exc, module) from exc
        except Exception as exc:  # noqa: BLE001 - a broken plug-in is one line, never a traceback
            raise ConfigError(f"{what}: importing {module} failed: {type(exc).__name__}: {exc}") from exc
        obj = mod
        for part in attr.split(".") if attr else ():
            obj = getattr(obj, part, None)
            if obj is None:
                raise ConfigError(f"{what}: module {module!r} has no attribute {attr!r}")
        problem = self.check(obj) if self.check is not None else None
        if problem:
            raise ConfigError(f"{what}: {attr or module} {problem}")
        if self.adapt is not None:
            try:
                obj = self.adapt(name, obj)
            except (TypeError, ValueError) as exc:
                raise ConfigError(f"{what}: {exc}") from None
        return obj

    def plugins(self) -> list[tuple[str, str, str | None]]:
        """The entry points of :attr:`group`, each loaded: ``(name, "DIST VERSION", why it cannot be used or
        None)``, by name (one whose name a built-in holds is reported so)."""
        self._discover()
        rows = [(name, origin(ep).removeprefix("plug-in from "), self.problem(name))
                for name, ep in self._plugins.items()]
        for ep in self._shadowed:
            rows.append((ep.name, origin(ep).removeprefix("plug-in from "),
                         f"{self.kind} {ep.name!r} ({origin(ep)}): the name is bedtask's own; not used"))
        return sorted(rows)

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
