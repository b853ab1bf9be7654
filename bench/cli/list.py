"""``bench list``: everything a flag can name, and the plugins that failed to load.

Controllers (``--controller``, each with its information contract,
``[model=... velocity=... current=... preview=... s]``,
:class:`bench.control.Information`), plants with their parameter sets (``--plant``,
``--params``, ``--model``), cases (``--case``), disturbances
(``--disturbance``), suites (``--suite``), actuator presets (``--actuators``,
``actuators = "..."``), sweeps (``bench sweep ID``) and leaderboards
(``bench leaderboard ID``); then, for each kind,
the entry points that failed to load, with their distribution and the reason
(the other commands keep working: only one that needs a broken plugin fails).
``bench list --gains NAME`` prints a gains file with the law's defaults, which
``bench run --gains FILE`` accepts.
"""

from __future__ import annotations

import argparse

from bench import registry
from bench.registry import _description

__all__ = ["KINDS", "add_arguments", "run"]

KINDS = ("controllers", "plants", "cases", "disturbances", "suites", "actuators", "sweeps", "leaderboards")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("kind", nargs="?", choices=KINDS, help="list only this kind")
    p.add_argument("--gains", metavar="NAME", help="print a gains file template (the law's defaults) that "
                   "`bench run --gains FILE` accepts")


def _information(law) -> str:
    """The law's information contract, compact (:meth:`bench.control.Information.compact`), or why not."""
    from bench.control import Information

    info = getattr(law, "information", None)
    return info.compact() if isinstance(info, Information) else f"information: not declared ({info!r})"


def _rows(kind: str) -> list[tuple[str, str]]:
    if kind == "controllers":
        return [(name, f"{_description(law)} [{_information(law)}]") for name, law in registry.controllers.items()]
    if kind in ("cases", "disturbances"):
        return getattr(registry, kind).describe()
    if kind == "plants":
        rows = []
        for name, plant in registry.plants.items():
            sets = list(getattr(plant, "parameter_sets", {}) or {})
            rows.append((name, _description(plant) + (f" [parameter sets: {', '.join(sets)}]" if sets else "")))
        return rows
    from bench.scenarios.tables import data_dir, read_toml

    rows = []
    for path in sorted((data_dir() / kind).glob("*.toml")):  # datasets/<kind>/<id>.toml
        try:
            table = read_toml(path)
            text = table.get("title") or table.get("description") or ""
        except ValueError as exc:  # a broken data file is listed as such, the listing goes on
            text = f"(unreadable: {exc})"
        rows.append((path.stem, str(text).strip().splitlines()[0] if str(text).strip() else ""))
    return rows


def run(args: argparse.Namespace) -> int:
    if args.gains:
        from bench.scenarios.gains import gains_template

        print(gains_template(registry.controllers.get(args.gains)), end="")
        return 0
    kinds = [args.kind] if args.kind else list(KINDS)
    broken = []
    for kind in kinds:
        rows = _rows(kind)
        print(f"{kind}:")
        width = max((len(n) for n, _ in rows), default=0)
        for name, text in rows:
            print(f"  {name:<{width}}  {text}".rstrip())
        if not rows:
            print("  (none)")
        if kind in ("controllers", "plants", "cases", "disturbances"):
            broken += getattr(registry, kind).broken
    if broken:
        print("broken plugins (not loaded; every command that does not need them works):")
        for b in broken:
            print(f"  {b.kind} '{b.name}' ({b.value}) from distribution '{b.distribution}': {b.reason}")
    return 0
