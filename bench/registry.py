"""Plugin registries for controllers, plants, cases and disturbances.

Each kind has one :class:`Registry`. Names are registered with a decorator
(``@controllers.register("smc")``) or a call (``cases.register("line", case)``);
a duplicate name raises :class:`DuplicateNameError`, an unknown one
:class:`UnknownNameError` (a ``LookupError``) with a "did you mean" suggestion.

Third-party plugins (and the project's own) are declared in the entry-point
groups ``auv_bench.controllers``, ``auv_bench.plants``, ``auv_bench.cases`` and
``auv_bench.disturbances``. They are loaded lazily, the first time a registry is
asked for a name or a listing, never at import. An entry point may name

* an object: it is registered under the entry point's name (unless the import
  already registered that very object under that name), or
* a *provider*, a callable decorated with :func:`provider`: it is called and
  returns ``{name: object}`` (how data-driven kinds such as TOML cases come in).

A plugin that fails to load raises :class:`PluginLoadError` naming its
distribution; it is never swallowed.
"""

from __future__ import annotations

import difflib
from collections.abc import Callable, Iterator
from importlib import metadata
from typing import Any, Generic, TypeVar

__all__ = [
    "DuplicateNameError",
    "PluginLoadError",
    "Registry",
    "UnknownNameError",
    "cases",
    "controllers",
    "disturbances",
    "plants",
    "provider",
    "registry_for",
]

T = TypeVar("T")


class UnknownNameError(LookupError):
    """An unknown registered name, with the nearest known names as a suggestion."""

    def __init__(self, kind: str, name: str, known: list[str]):
        self.kind, self.name, self.known = kind, name, sorted(known)
        close = difflib.get_close_matches(name, self.known, n=1, cutoff=0.5)
        hint = f"; did you mean '{close[0]}'?" if close else f"; expected one of: {', '.join(self.known) or '(none)'}"
        super().__init__(f"unknown {kind} '{name}'{hint}")

    def __str__(self) -> str:  # LookupError would quote the message
        return self.args[0]


class DuplicateNameError(ValueError):
    """A name registered twice for different objects."""


class PluginLoadError(ImportError):
    """An entry point that could not be loaded."""


def provider(func: Callable[[], dict[str, Any]]) -> Callable[[], dict[str, Any]]:
    """Mark ``func`` as a provider entry point: called, returns ``{name: object}``."""
    func.__auv_bench_provider__ = True  # type: ignore[attr-defined]
    return func


def _description(obj: Any) -> str:
    text = getattr(obj, "description", None)
    if not isinstance(text, str):
        text = (getattr(obj, "__doc__", None) or "").strip()
    return text.strip().splitlines()[0] if text and text.strip() else ""


class Registry(Generic[T]):
    """Names to objects of one kind, with lazy entry-point plugins."""

    def __init__(self, kind: str, group: str):
        self.kind = kind
        self.group = group
        self._items: dict[str, T] = {}
        self._plugins_loaded = False
        self._loading = False

    # registration ---------------------------------------------------------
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
        self._items[name] = obj
        return obj

    def unregister(self, name: str) -> None:
        self._items.pop(name, None)

    # plugins ---------------------------------------------------------------
    def load_plugins(self) -> None:
        """Load every entry point of the group once (idempotent)."""
        if self._plugins_loaded or self._loading:
            return
        self._loading = True
        try:
            for ep in sorted(metadata.entry_points(group=self.group), key=lambda e: e.name):
                dist = getattr(getattr(ep, "dist", None), "name", "?")
                try:
                    obj = ep.load()
                except Exception as exc:  # report, never swallow
                    raise PluginLoadError(
                        f"{self.kind} plugin '{ep.name}' ({ep.value}) from distribution '{dist}' failed to load: {exc}"
                    ) from exc
                if getattr(obj, "__auv_bench_provider__", False):
                    for name, item in obj().items():
                        self.register(name, item)
                elif self._items.get(ep.name) is not obj:
                    self.register(ep.name, obj)
            self._plugins_loaded = True
        finally:
            self._loading = False

    # lookup ----------------------------------------------------------------
    def get(self, name: str) -> T:
        if name not in self._items:
            self.load_plugins()
        try:
            return self._items[name]
        except KeyError:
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


controllers: Registry[Any] = Registry("controller", "auv_bench.controllers")
plants: Registry[Any] = Registry("plant", "auv_bench.plants")
cases: Registry[Any] = Registry("case", "auv_bench.cases")
disturbances: Registry[Any] = Registry("disturbance", "auv_bench.disturbances")

_BY_KIND = {"controller": controllers, "plant": plants, "case": cases, "disturbance": disturbances}


def registry_for(kind: str) -> Registry[Any]:
    try:
        return _BY_KIND[kind]
    except KeyError:
        raise UnknownNameError("registry kind", kind, list(_BY_KIND)) from None
