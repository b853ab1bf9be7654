"""Plugin registries for controllers, plants, cases and disturbances.

Each kind has one :class:`Registry`. Names are registered with a decorator
(``@controllers.register("smc")``) or a call (``cases.register("line", case)``);
a duplicate name raises :class:`DuplicateNameError`, an unknown one
:class:`UnknownNameError` (a ``LookupError``) with a "did you mean" suggestion.

One name only
-------------
The name a plugin is registered under is its only name. A registry of a kind
whose objects carry their name (``name`` for controllers and plants, ``id``
for cases and disturbances) enforces it: ``@controllers.register("my-law")``
sets the class's ``name`` to ``"my-law"`` when the class does not define one
itself (an inherited ``name`` does not count), and refuses, with a one-line
:class:`NameMismatchError`, a class that declares a different ``name``; an
object that cannot be given a name (a frozen plant) must already carry the
registered one. Results are stored under the registered name.

Entry points
------------
Third-party plugins (and the project's own) are declared in the entry-point
groups ``auv_bench.controllers``, ``auv_bench.plants``, ``auv_bench.cases`` and
``auv_bench.disturbances``. They are loaded lazily, the first time a registry is
asked for a name or a listing, never at import. An entry point may name

* an object: it is registered under the entry point's name, unless importing
  its module already registered that very object, which must then be under
  the entry point's name (an entry point ``my-law`` whose module registered
  its class as ``other-law`` is a broken plugin), or
* a *provider*, a callable decorated with :func:`provider`: it is called and
  returns ``{name: object}`` (how data-driven kinds such as TOML cases come in).

A plugin that fails to load (its import raises, its name breaks the rule
above, it clashes with a registered name) does not stop the others: it is
recorded in :attr:`Registry.broken` (entry point, distribution, one-line
reason), ``bench list`` shows it, and only asking for that very name raises
:class:`PluginLoadError` (one line naming the distribution and the reason).
"""

from __future__ import annotations

import difflib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from importlib import metadata
from typing import Any, Generic, TypeVar

from bench.errors import InputError

__all__ = [
    "BrokenPlugin",
    "DuplicateNameError",
    "NameMismatchError",
    "PluginLoadError",
    "Registry",
    "UnknownNameError",
    "broken_plugins",
    "cases",
    "controllers",
    "disturbances",
    "plants",
    "provider",
    "registry_for",
]

T = TypeVar("T")


class UnknownNameError(LookupError, InputError):
    """An unknown registered name, with the nearest known names as a suggestion."""

    def __init__(self, kind: str, name: str, known: list[str]):
        self.kind, self.name, self.known = kind, name, sorted(known)
        close = difflib.get_close_matches(name, self.known, n=1, cutoff=0.5) if isinstance(name, str) else []
        hint = f"; did you mean '{close[0]}'?" if close else f"; expected one of: {', '.join(self.known) or '(none)'}"
        super().__init__(f"unknown {kind} '{name}'{hint}")

    def __str__(self) -> str:  # LookupError would quote the message
        return self.args[0]


class DuplicateNameError(ValueError):
    """A name registered twice for different objects."""


class NameMismatchError(ValueError):
    """An object registered under a name other than the one it declares (the one-name rule)."""


class PluginLoadError(ImportError, InputError):
    """An entry point that could not be loaded (asked for by name), or a name it broke."""

    def __str__(self) -> str:
        return self.args[0] if self.args else ""


@dataclass(frozen=True)
class BrokenPlugin:
    """An entry point that failed to load: what ``bench list`` shows."""

    kind: str  #: controller, plant, case, disturbance
    name: str  #: the entry point's name
    value: str  #: ``module:attribute``
    distribution: str  #: the distribution that declares it
    reason: str  #: one line: the exception type and its first line

    @property
    def message(self) -> str:
        return (f"{self.kind} plugin '{self.name}' ({self.value}) from distribution '{self.distribution}' "
                f"failed to load: {self.reason}")


def provider(func: Callable[[], dict[str, Any]]) -> Callable[[], dict[str, Any]]:
    """Mark ``func`` as a provider entry point: called, returns ``{name: object}``."""
    func.__auv_bench_provider__ = True  # type: ignore[attr-defined]
    return func


def _description(obj: Any) -> str:
    """``obj.description`` when it is a non-empty string, else the first line of the object's own docstring."""
    text = getattr(obj, "description", None)
    if not isinstance(text, str) or not text.strip():
        doc = obj.__dict__.get("__doc__") if isinstance(obj, type) else getattr(obj, "__doc__", None)
        text = doc if isinstance(doc, str) else ""
    text = text.strip()
    return text.splitlines()[0].strip() if text else ""


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


class Registry(Generic[T]):
    """Names to objects of one kind, with lazy entry-point plugins.

    ``name_attr``: the attribute in which objects of this kind carry their
    name (``None``: they carry none); see "One name only" in the module docstring.
    """

    def __init__(self, kind: str, group: str, name_attr: str | None = None):
        self.kind = kind
        self.group = group
        self.name_attr = name_attr
        self._items: dict[str, T] = {}
        self._broken: dict[str, BrokenPlugin] = {}
        self._plugins_loaded = False
        self._loading = False

    # registration ---------------------------------------------------------
    def _own_name(self, name: str, obj: Any) -> None:
        """Apply the one-name rule to ``obj`` registered as ``name`` (may set a class's name)."""
        attr = self.name_attr
        if attr is None:
            return
        if isinstance(obj, type):
            declared = obj.__dict__.get(attr)
            if declared is None:
                setattr(obj, attr, name)
                return
        else:
            declared = getattr(obj, attr, None)
            if declared is None:
                return
        if declared != name:
            what = obj.__qualname__ if isinstance(obj, type) else type(obj).__qualname__
            raise NameMismatchError(f"{self.kind} '{name}': {what} declares {attr} = {declared!r}; the registered "
                                    f"name is its only name (drop the attribute or register it as '{declared}')")

    def register(self, name: str, obj: T | None = None, *, replace: bool = False):
        """Register ``obj`` under ``name``; without ``obj``, return a decorator."""
        if obj is None:

            def decorator(target: T) -> T:
                self.register(name, target, replace=replace)
                return target

            return decorator
        if not isinstance(name, str) or not name:
            raise ValueError(f"{self.kind} name: found {name!r}, expected a non-empty string")
        existing = self._items.get(name)
        if existing is not None and existing is not obj and not replace:
            raise DuplicateNameError(f"{self.kind} '{name}' is already registered ({existing!r})")
        self._own_name(name, obj)
        self._items[name] = obj
        return obj

    def unregister(self, name: str) -> None:
        self._items.pop(name, None)

    # plugins ---------------------------------------------------------------
    @property
    def broken(self) -> list[BrokenPlugin]:
        """The entry points of this kind that failed to load (loads the plugins first)."""
        self.load_plugins()
        return [self._broken[k] for k in sorted(self._broken)]

    def _load_entry_point(self, ep: metadata.EntryPoint) -> None:
        obj = ep.load()
        if getattr(obj, "__auv_bench_provider__", False):
            for name, item in obj().items():
                self.register(name, item)
            return
        registered = [n for n, o in self._items.items() if o is obj]
        if registered and ep.name not in registered:
            for n in registered:  # a plugin with two names has none: neither is usable until it is fixed
                self.unregister(n)
            raise NameMismatchError(f"entry point '{ep.name}' names an object its module registered as "
                                    f"'{registered[0]}'; the registered name is its only name")
        if not registered:
            self.register(ep.name, obj)

    def load_plugins(self) -> None:
        """Load every entry point of the group once (idempotent); failures go to :attr:`broken`."""
        if self._plugins_loaded or self._loading:
            return
        self._loading = True
        try:
            for ep in sorted(metadata.entry_points(group=self.group), key=lambda e: e.name):
                dist = getattr(getattr(ep, "dist", None), "name", None) or "?"
                try:
                    self._load_entry_point(ep)
                except Exception as exc:  # recorded and reported, never swallowed silently
                    self._broken[ep.name] = BrokenPlugin(self.kind, ep.name, ep.value, dist, _one_line(exc))
            self._plugins_loaded = True
        finally:
            self._loading = False

    # lookup ----------------------------------------------------------------
    def get(self, name: str) -> T:
        if not isinstance(name, str):
            raise UnknownNameError(self.kind, repr(name), list(self._items))
        if name not in self._items:
            self.load_plugins()
        try:
            return self._items[name]
        except (KeyError, TypeError):
            if isinstance(name, str) and name in self._broken:
                raise PluginLoadError(self._broken[name].message) from None
            raise UnknownNameError(self.kind, name, list(self._items)) from None

    def resolve(self, name_or_obj: str | T) -> T:
        """A registered name, or an object that meets the protocol, as is."""
        return self.get(name_or_obj) if isinstance(name_or_obj, str) else name_or_obj

    def names(self) -> list[str]:
        self.load_plugins()
        return sorted(self._items)

    def items(self) -> list[tuple[str, T]]:
        return [(n, self._items[n]) for n in self.names()]

    def describe(self) -> list[tuple[str, str]]:
        return [(n, _description(obj)) for n, obj in self.items()]

    def __contains__(self, name: object) -> bool:
        self.load_plugins()
        return name in self._items

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def __len__(self) -> int:
        return len(self.names())


controllers: Registry[Any] = Registry("controller", "auv_bench.controllers", name_attr="name")
plants: Registry[Any] = Registry("plant", "auv_bench.plants", name_attr="name")
cases: Registry[Any] = Registry("case", "auv_bench.cases", name_attr="id")
disturbances: Registry[Any] = Registry("disturbance", "auv_bench.disturbances", name_attr="id")

_BY_KIND = {"controller": controllers, "plant": plants, "case": cases, "disturbance": disturbances}


def broken_plugins() -> list[BrokenPlugin]:
    """The entry points of every kind that failed to load (loads the plugins): what a run over every registered
    law, case and disturbance leaves out, said on stderr and in the results' manifest and page."""
    return [b for reg in (controllers, plants, cases, disturbances) for b in reg.broken]


def registry_for(kind: str) -> Registry[Any]:
    try:
        return _BY_KIND[kind]
    except KeyError:
        raise UnknownNameError("registry kind", kind, list(_BY_KIND)) from None
