"""Named benchmark suites (``datasets/suites/*.toml``): what runs, on which plant, under which settings.

A suite names the claim ids that apply to its results as data; whether they
are ids of real claims is checked with the claims
(:func:`bench.analysis.claims.check_claim_ids`), not here.

A suite may name a gains file per law (``gains = { los = "datasets/gains/los-remus.toml" }``):
that law runs with the file's gains whenever the suite runs (``bench run
--suite``, the leaderboard), as if ``--gains FILE`` had been given for it. A
value is the id of a file in ``datasets/gains/`` (``"los-remus"``) or a path
ending in ``.toml``; a relative path is taken from the current folder, and one
that starts with ``datasets/`` from the data folder
(:func:`bench.scenarios.tables.data_dir`, so that an installed wheel finds
the copies it ships) when it is not found there. Whether the file exists, names
that law and holds gains the law accepts is checked when the suite is planned
(:func:`bench.scenarios.gains.suite_gains`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bench.registry import UnknownNameError
from bench.scenarios.settings import SimSettings, simulation_table
from bench.scenarios.tables import check_keys, data_dir, fail, read_toml

__all__ = ["Suite", "gains_file_path", "load_suite", "resolve_model", "resolve_suite", "suite_names"]


# ---------------------------------------------------------------------------
# named benchmark suites (datasets/suites/*.toml)
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Suite:
    """A named benchmark matrix: what runs, on which plant, under which settings, where it goes.

    ``controllers``, ``cases``, ``disturbances``: empty means every registered
    one. ``plant`` is the registered plant, ``params`` its parameter set,
    ``model`` the controllers' nominal model (different: model mismatch): a
    parameter set of the plant, or ``"PLANT:SET"`` for a set of another plant
    (the suite ``remus`` runs ``remus-prestero`` with laws designed on
    ``remus-3dof:prestero-identified``, fitted by ``bench identify``; a law that
    declares ``information.model == "plant"`` designs on the plant instead,
    :class:`bench.control.Information`). ``claims``: ``"all"`` (every claim of
    :data:`bench.analysis.claims.CLAIMS`) or a list of claim ids that apply
    to the suite's results (possibly empty), checked by
    :func:`bench.analysis.claims.suite_claim_ids`.
    """

    id: str
    title: str = ""
    description: str = ""
    out: str = "datasets/runs"
    reports_dir: str = "reports"
    controllers: tuple[str, ...] = ()
    cases: tuple[str, ...] = ()
    disturbances: tuple[str, ...] = ()
    params: str = "paper"
    model: str = "paper"
    plant: str = "remus-3dof"  #: the registered plant the suite runs on (``params`` is one of its sets)
    claims: str | tuple[str, ...] = "all"
    simulation: SimSettings = field(default_factory=SimSettings)
    source: str = ""
    #: ``(law, gains file)`` pairs: the law runs with the file's gains in this suite (see the module docstring)
    gains: tuple[tuple[str, str], ...] = ()

    def gains_files(self) -> dict[str, Path]:
        """Law name -> the path of its gains file (ids and ``datasets/`` paths resolved, see the module docstring)."""
        return {law: gains_file_path(value) for law, value in self.gains}


_SUITE_STR = ("id", "title", "description", "out", "reports_dir", "params", "model", "plant")
_SUITE_LISTS = ("controllers", "cases", "disturbances")
_SUITE_KEYS = tuple(sorted(_SUITE_STR + _SUITE_LISTS + ("claims", "simulation", "actuators", "noise", "gains")))


def gains_file_path(value: str) -> Path:
    """A suite's gains entry as a path: an id of ``datasets/gains/``, or a ``.toml`` path (``datasets/...``
    falls back to the data folder when it is not found from the current folder)."""
    if not value.endswith(".toml"):
        return data_dir() / "gains" / f"{value}.toml"
    path = Path(value)
    if path.is_absolute() or path.is_file():
        return path
    parts = path.parts
    if parts and parts[0] == "datasets":
        return data_dir().joinpath(*parts[1:])
    return path


def load_suite(path: str | Path) -> Suite:
    """Read a suite file (``datasets/suites/*.toml``); see :class:`Suite` for the keys."""
    path = Path(path)
    where = str(path)
    table = dict(read_toml(path))
    check_keys(table, _SUITE_KEYS, where)
    kw: dict[str, Any] = {"id": path.stem}
    for key in _SUITE_STR:
        if key in table:
            if not isinstance(table[key], str) or (key != "description" and key != "title" and not table[key]):
                raise fail(where, key, table[key], "a non-empty string")
            kw[key] = table[key]
    for key in _SUITE_LISTS:
        if key in table:
            v = table[key]
            if not isinstance(v, list) or not all(isinstance(x, str) and x for x in v):
                raise fail(where, key, v, "a list of names (empty: every registered one)")
            kw[key] = tuple(v)
    if "claims" in table:
        v = table["claims"]
        if v != "all" and not (isinstance(v, list) and all(isinstance(x, str) for x in v)):
            raise fail(where, "claims", v, "'all' or a list of claim ids")
        kw["claims"] = v if v == "all" else tuple(v)
    if "gains" in table:
        v = table["gains"]
        if not isinstance(v, dict) or not all(isinstance(k, str) and k and isinstance(x, str) and x
                                              for k, x in v.items()):
            raise fail(where, "gains", v, "a table of law name = gains file (an id of datasets/gains/ or a .toml "
                       "path), e.g. gains = { los = \"datasets/gains/los-remus.toml\" }")
        kw["gains"] = tuple(v.items())
    return Suite(**kw, simulation=simulation_table(table, where), source=where)


def suite_names() -> list[str]:
    """Ids of the suites under ``datasets/suites/*.toml``."""
    return sorted(p.stem for p in (data_dir() / "suites").glob("*.toml"))


def resolve_suite(name_or_path: str | Suite) -> Suite:
    """A suite id (``datasets/suites/<id>.toml``), a path to a suite TOML file, or a :class:`Suite`."""
    if isinstance(name_or_path, Suite):
        return name_or_path
    if isinstance(name_or_path, Path):
        name_or_path = str(name_or_path)
    if not isinstance(name_or_path, str):
        raise UnknownNameError("suite", repr(name_or_path), suite_names())
    if name_or_path.endswith(".toml"):
        return load_suite(name_or_path)
    names = suite_names()
    if name_or_path not in names:
        raise UnknownNameError("suite", name_or_path, names)
    return load_suite(data_dir() / "suites" / f"{name_or_path}.toml")


def resolve_model(name: str | None, plant: Any):
    """The controllers' nominal model: a parameter set of ``plant`` (default: its default set), or
    ``"PLANT:SET"``, a set of another plant (the suite ``remus``:
    ``remus-3dof:prestero-identified`` on ``remus-prestero``).

    Used by the planner (:func:`bench.studies.matrix.plan_runs`), sweeps and the leaderboard alike.
    """
    from bench import registry

    if name and ":" in name:
        other, _, set_name = name.partition(":")
        return registry.plants.get(other).params(set_name or None)
    return plant.params(name)
