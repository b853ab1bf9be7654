"""Gains files: a law's gains as data (``bench tune`` writes them, ``bench run --gains`` reads them).

A gains file is TOML with ``controller`` (a registered name), a ``[gains]``
table (gain name -> number, or a list of numbers for a law's derived gains,
such as the LQR's ``Q_diag``) and an optional ``[tune]`` or ``[tuning]`` table
(provenance, not read back: ``bench tune --case`` writes the first, ``bench
tune --suite`` the second). :func:`load_gains` reads one (every number as a float); :func:`gain_overrides` checks
the gains against the law's own gains dataclass (names, whole numbers for its ``int`` fields, which it hands
on as ints: :func:`bench.control.whole_number_gains`; the law's checks),
after the law's :meth:`bench.control.Controller.gains_from_table` has mapped
derived gains back onto its fields; :func:`gains_template` is the file
``bench list --gains NAME`` prints: the law's defaults, accepted by ``--gains``;
:func:`suite_gains` reads the gains files a suite names per law (its ``gains``
table, :class:`bench.scenarios.suites.Suite`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, fields, is_dataclass
from pathlib import Path

from bench.control import whole_number_gains
from bench.errors import InputError
from bench.scenarios.tables import check_keys, read_toml

__all__ = ["GAINS_KEYS", "gain_overrides", "gains_template", "load_gains", "suite_gains"]

GAINS_KEYS = ("controller", "gains", "tune", "tuning")


def load_gains(path: str | Path) -> tuple[str, dict[str, float]]:
    """Read a gains file: ``(controller name, {gain: value})``; bad input raises a one-line input error (exit 2)."""
    path = Path(path)
    where = f"gains file {path}"
    table = read_toml(path, where, InputError)
    check_keys(table, GAINS_KEYS, where)
    name = table.get("controller")
    if not isinstance(name, str):
        raise InputError(f"{where}: field 'controller': found {name!r}, expected a registered controller name")
    gains = table.get("gains", {})
    if not isinstance(gains, dict):
        raise InputError(f"{where}: field 'gains': found {gains!r}, expected a table")
    for key in ("tune", "tuning"):  # provenance: `bench tune --case` writes [tune], `bench tune --suite` [tuning]
        if not isinstance(table.get(key, {}), dict):
            raise InputError(f"{where}: field '{key}': expected a table")
    out: dict[str, float | list[float]] = {}
    for k, v in gains.items():
        if isinstance(v, list) and v and all(_finite(x) for x in v):
            out[k] = [float(x) for x in v]
        elif _finite(v):
            out[k] = float(v)
        elif isinstance(v, str):  # a file the law reads (the policy law's `file`), relative to this file
            out[k] = v if not v or Path(v).is_absolute() else str(path.parent / v)
        else:
            raise InputError(f"{where}: field 'gains.{k}': found {v!r}, expected a finite number (or a list of "
                             "them, for a derived gain such as Q_diag, or a file path)")
    return name, out


def _finite(v) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)


def gain_overrides(cls: type, gains: dict[str, float], where: str) -> dict[str, float]:
    """Check ``gains`` against ``cls``'s gains dataclass (names, the law's own checks); returns them."""
    G = getattr(cls, "Gains", None)
    if G is None or not is_dataclass(G):
        raise InputError(f"{where}: controller '{cls.name}' has no gains to set")
    known = [f.name for f in fields(G)]
    derived = sorted(set(_listed_gains(cls)) - set(known))
    try:
        gains = cls.gains_from_table(gains) if hasattr(cls, "gains_from_table") else dict(gains)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{where}: {exc}") from None
    for k in gains:
        if k not in known:
            raise InputError(f"{where}: unknown gain '{k}' for controller '{cls.name}', expected one of: "
                             f"{', '.join(known + derived)}")
    try:
        gains = whole_number_gains(G, gains)  # a file's numbers are floats: 20.0 for an int field is 20
        G(**{**asdict(G()), **gains})
    except (TypeError, ValueError) as exc:
        raise InputError(f"{where}: {exc}") from None
    return dict(gains)


def _listed_gains(cls: type) -> dict:
    """The gains the law's logged configuration (and so the report) lists, with their default values."""
    try:
        gains = cls().config().get("gains", {})
    except Exception:  # a law that cannot be built with its defaults lists what its dataclass holds
        G = getattr(cls, "Gains", None)
        gains = asdict(G()) if G is not None and is_dataclass(G) else {}
    return dict(gains) if isinstance(gains, dict) else {}


def _toml(v) -> str:
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    if isinstance(v, float):
        return "inf" if v == math.inf else "-inf" if v == -math.inf else repr(v)
    return repr(v)


def gains_template(cls: type) -> str:
    """A gains file with the law's default gains, which ``bench run --gains`` accepts as is.

    Every field of the law's gains dataclass, then, commented out, every other
    gain the logged configuration lists (derived ones, such as the LQR's
    ``Q_diag``), settable instead of the fields they derive from.
    """
    G = getattr(cls, "Gains", None)
    if G is None or not is_dataclass(G):
        raise InputError(f"controller '{cls.name}' has no gains to set (no Gains dataclass)")
    defaults = asdict(G())
    lines = [f"# Gains of '{cls.name}' ({cls.__module__}.{cls.__qualname__}): its defaults.",
             f"# Edit and pass with `bench run --controller {cls.name} --gains FILE`; a gain left out keeps its "
             "default.",
             f'controller = "{cls.name}"', "", "[gains]"]
    lines += [f"{k} = {_toml(v)}" for k, v in defaults.items()]
    derived = {k: v for k, v in _listed_gains(cls).items() if k not in defaults}
    if derived:
        lines += ["", "# Derived gains the report lists; each may be set instead of the fields it is computed from:"]
        lines += [f"# {k} = {_toml(v)}" for k, v in derived.items()]
    return "\n".join(lines) + "\n"


def suite_gains(suite, classes: dict[str, type] | None = None) -> dict[str, dict[str, float]]:
    """The gains a suite names per law (``gains = { law = "file" }``): ``{law: {gain: value}}``.

    Every entry is checked, whether or not the law runs this time: the law is
    registered (or in ``classes``, name -> class), the file exists, names that
    law as its ``controller`` and holds gains the law accepts. Bad input is one
    line naming the suite file and the entry (:class:`bench.errors.InputError`, exit 2).
    """
    from bench import registry

    classes = classes or {}
    out: dict[str, dict[str, float]] = {}
    for law, path in suite.gains_files().items():
        where = f"{suite.source or suite.id}: field 'gains.{law}'"
        try:
            cls = classes.get(law) or registry.controllers.get(law)
        except LookupError as exc:
            raise InputError(f"{where}: found {law!r}, expected a registered controller ({exc})") from None
        try:
            name, values = load_gains(path)
            if name != law:
                raise InputError(f"gains file {path}: names controller '{name}', expected '{law}'")
            out[law] = gain_overrides(cls, values, f"gains file {path}")
        except InputError as exc:
            raise InputError(f"{where}: {exc}") from None
    return out
