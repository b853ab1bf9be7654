"""Entries anyone can re-run (issue 22 section 3; docs/entries.md): ``bench entry NAME`` and ``bench entry verify``.

:func:`pack_entry` runs one law (a registered law, with a gains file or its
defaults; for ``policy``, the gains file names the policy file) on the
leaderboard's protocol, alone (the leaderboard's sweep of each suite, its
seeds, draws, tube and bootstrap, restricted to the entry; optionally fewer
suites, cases or replicates), and writes a folder with everything a re-run
needs:

* ``entry.json``: the law, its distribution and version, its information
  contract, the gains file and its SHA-256 (and, for ``policy``, the policy
  file and its SHA-256), the gains file's tuning tables (``[tune]``,
  ``[tuning]``: the budget and log), the leaderboard (id, its file's SHA-256,
  tube, bootstrap), per suite the sweep's seed, replicates, cases,
  disturbances and fingerprint, and the scores: per case and pooled, the mean
  score (m; the leaderboard's :func:`bench.studies.leaderboard_tables.run_scores`)
  with its stratified 95 % bootstrap interval
  (:func:`bench.analysis.ranking.stratified_interval`, strata (case,
  disturbance)); the machine and versions (:func:`bench.logs.manifest.package_versions`,
  platform, Python);
* the gains file and the policy file, copied (the gains file's ``file`` made
  relative to the folder), and ``runs/<sweep>/``: the entry's runs.

:func:`verify_entry` re-runs the folder's protocol (with the folder's gains and
policy files, their hashes checked first) into a scratch folder and says, per
score, whether the re-run's mean falls inside the stated interval.
"""

from __future__ import annotations

import hashlib
import json
import platform
import shutil
import sys
import tempfile
from dataclasses import replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from bench import registry
from bench.errors import InputError

__all__ = ["ENTRY_FILE", "ENTRY_FORMAT", "pack_entry", "verify_entry"]

ENTRY_FILE = "entry.json"
ENTRY_FORMAT = 1  #: the layout of entry.json


def _sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _distribution(name: str) -> tuple[str, str]:
    from importlib import metadata

    for ep in metadata.entry_points(group=registry.controllers.group):
        if ep.name == name:
            dist = getattr(ep, "dist", None)
            return getattr(dist, "name", "") or "", getattr(dist, "version", "") or ""
    return "", ""


def _copy_gains(name: str, gains: str | Path | None, folder: Path) -> tuple[Path | None, dict[str, Any]]:
    """Copy the gains file (and a file it names, the policy's) into ``folder``; returns the copy and its record."""
    from bench.scenarios.gains import load_gains
    from bench.scenarios.tables import read_toml

    if gains is None:
        return None, {}
    src = Path(gains)
    law, values = load_gains(src)
    if law != name:
        raise InputError(f"option '--gains': {src} names controller '{law}', expected '{name}'")
    table = read_toml(src, f"gains file {src}", InputError)
    record: dict[str, Any] = {"file": src.name, "sha256": _sha256(src)}
    for key in ("tune", "tuning"):
        if isinstance(table.get(key), dict):
            record[key] = table[key]
    text = src.read_text()
    files = {k: v for k, v in values.items() if isinstance(v, str)}
    for key, path in files.items():  # a file the law reads: copied beside, named relative
        p = Path(path)
        if not p.is_file():
            raise InputError(f"gains file {src}: field 'gains.{key}': found '{path}', expected an existing file")
        shutil.copy2(p, folder / p.name)
        record.setdefault("files", {})[key] = {"file": p.name, "sha256": _sha256(folder / p.name)}
    dest = folder / src.name
    if files:  # the copy names the copies: one line per file gain, rewritten
        out, in_gains = [], False
        for ln in text.splitlines():
            s = ln.strip()
            if s.startswith("["):
                in_gains = s == "[gains]"
            key = s.split("=", 1)[0].strip() if "=" in s else None
            if in_gains and key in files:
                ln = f'{key} = "{Path(files[key]).name}"'
            out.append(ln)
        text = "\n".join(out) + "\n"
    from bench.logs.atomic import atomic_write_text

    atomic_write_text(dest, text)
    record["source_sha256"], record["sha256"] = record["sha256"], _sha256(dest)
    return dest, record


def _specs(name: str, gains: Path | None, leaderboard: str | Path, suites, cases, replicates):
    from bench.scenarios.tables import read_toml
    from bench.studies.leaderboard import Entry, leaderboard_path, load_leaderboard
    from bench.studies.sweep import Variant, resolve_variants

    shipped = name in (read_toml(leaderboard_path(leaderboard)).get("controllers") or [])
    if shipped:  # a law of the file: its own definition (the suite's gains file), or the gains given
        lb = load_leaderboard(leaderboard, tuned=False)
    else:
        lb = load_leaderboard(leaderboard, entries=[Entry(name, str(gains) if gains else "")], tuned=False)
    given = None
    if shipped and gains:
        (given,) = resolve_variants((f"{name}@gains",), {f"{name}@gains": str(gains)}, "option '--gains'")
    specs = []
    for suite, spec in zip(lb.suites, lb.sweeps):
        if suites and suite not in suites:
            continue
        own = [v for v in spec.variants if v.name == name] or [spec.variant(name)]
        if given is not None:
            own = [Variant(name, name, given.gains_file, given.overrides)]
        spec = replace(spec, controllers=(name,), variants=tuple(own))
        if cases:
            unknown = [c for c in cases if c not in [k.id for k in spec.cases]]
            if unknown:
                raise InputError(f"option '--case': found {unknown[0]!r}, expected a case of suite {suite}: "
                                 + ", ".join(k.id for k in spec.cases))
            spec = replace(spec, cases=tuple(k for k in spec.cases if k.id in cases))
        if replicates is not None:
            spec = replace(spec, replicates=int(replicates))
        specs.append((suite, spec))
    if suites:
        missing = [s for s in suites if s not in lb.suites]
        if missing:
            raise InputError(f"option '--suite': found {missing[0]!r}, expected one of the leaderboard's suites: "
                             + ", ".join(lb.suites))
    return lb, specs


def _scores(runs, tube: float, bootstrap: int, seed: int) -> dict[str, dict[str, float]]:
    """Per case and, over several, pooled (``"all"``): ``mean``, ``lo``, ``hi`` (m) and ``n`` of the runs' scores."""
    from bench.analysis.ranking import stratified_interval
    from bench.studies.leaderboard_tables import run_scores

    s = np.asarray(run_scores(runs, tube), dtype=float)
    strata = list(zip(runs["case"], runs["disturbance"]))
    out = {}
    cases = sorted(set(runs["case"]))
    for case in cases + (["all"] if len(cases) > 1 else []):
        m = np.ones(len(s), bool) if case == "all" else (runs["case"] == case).to_numpy()
        mean, lo, hi = stratified_interval(s[m], [st for st, k in zip(strata, m) if k], bootstrap, seed)
        out[case] = {"mean": float(mean), "lo": float(lo), "hi": float(hi), "n": int(m.sum())}
    return out


def _run(specs, out: Path, lb, workers, progress: bool) -> dict[str, Any]:
    import pandas as pd

    from bench.studies.sweep import run_sweep

    suites = {}
    for suite, spec in specs:
        manifest = run_sweep(spec, out / spec.id, workers=workers, progress=progress, log=lambda *a: None)
        runs = pd.read_parquet(manifest["runs_file"])
        suites[suite] = {"sweep": spec.id, "seed": spec.seed, "replicates": spec.replicates,
                         "cases": [c.id for c in spec.cases], "disturbances": [d.id for d in spec.disturbances],
                         "fingerprint": spec.fingerprint(spec.controllers[0]),
                         "scores": _scores(runs, lb.tube, lb.bootstrap, spec.seed)}
    return suites


def pack_entry(name: str, folder: str | Path, gains: str | Path | None = None, leaderboard: str | Path = "leaderboard",
               suites: Sequence[str] = (), cases: Sequence[str] = (), replicates: int | None = None,
               workers: int | None = None, progress: bool = True) -> Path:
    """Run ``name`` on the leaderboard's protocol and write its entry folder (module docstring); returns entry.json."""
    from bench.control import Information
    from bench.logs.atomic import atomic_write_text
    from bench.logs.manifest import package_versions, utc_now
    from bench.studies.leaderboard import leaderboard_path

    cls = registry.controllers.get(name)
    if replicates is not None and (isinstance(replicates, bool) or not isinstance(replicates, int) or replicates < 2):
        raise InputError(f"option '--replicates': found {replicates!r}, expected a whole number >= 2 (an interval)")
    folder = Path(folder)
    _, checked = _specs(name, Path(gains) if gains else None, leaderboard, suites, cases, replicates)
    for suite, spec in checked:  # bad input (a gains file, a policy file) is one line before anything is written
        try:
            spec.variant(name).build(cls, spec.model)
        except (TypeError, ValueError) as exc:
            raise InputError(f"controller '{name}' on suite {suite}: cannot be built with these gains "
                             f"({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})") from None
    folder.mkdir(parents=True, exist_ok=True)
    copied, gains_record = _copy_gains(name, gains, folder)
    lb, specs = _specs(name, copied, leaderboard, suites, cases, replicates)
    suites_out = _run(specs, folder / "runs", lb, workers, progress)
    dist, version = _distribution(name)
    info = getattr(cls, "information", None)
    lb_file = leaderboard_path(leaderboard)
    entry = {
        "format": ENTRY_FORMAT, "entry": name, "class": f"{cls.__module__}.{cls.__qualname__}",
        "distribution": dist, "version": version,
        "information": info.as_dict() if isinstance(info, Information) else {},
        "gains": gains_record, "created": utc_now().isoformat(),
        "leaderboard": {"id": lb.id, "file": lb_file.name, "sha256": _sha256(lb_file), "tube": lb.tube,
                        "bootstrap": lb.bootstrap},
        "selection": {"suites": list(suites), "cases": list(cases), "replicates": replicates},
        "suites": suites_out,
        "machine": {"python": sys.version.split()[0], "platform": platform.platform(),
                    "machine": platform.machine(), "versions": package_versions()},
    }
    path = folder / ENTRY_FILE
    atomic_write_text(path, json.dumps(entry, indent=2, sort_keys=True, default=str) + "\n")
    return path


def _read_entry(folder: Path) -> dict[str, Any]:
    path = folder / ENTRY_FILE
    if not path.is_file():
        raise InputError(f"entry folder {folder}: {ENTRY_FILE} missing, expected a folder written by `bench entry`")
    try:
        entry = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: not JSON ({exc.msg} at line {exc.lineno})") from None
    if not isinstance(entry, dict) or entry.get("format") != ENTRY_FORMAT:
        raise InputError(f"{path}: field 'format': found {entry.get('format') if isinstance(entry, dict) else entry!r}"
                         f", expected {ENTRY_FORMAT}")
    return entry


def verify_entry(folder: str | Path, workers: int | None = None, progress: bool = True,
                 scratch: str | Path | None = None) -> tuple[bool, list[dict[str, Any]], list[str]]:
    """Re-run an entry folder; returns ``(all inside, rows, notes)``: a row per suite x score with the stated
    interval and the re-run's mean, notes on what differs from the packing machine (versions)."""
    from bench.logs.manifest import package_versions

    folder = Path(folder)
    entry = _read_entry(folder)
    name = entry["entry"]
    if name not in registry.controllers:
        raise InputError(f"{folder / ENTRY_FILE}: field 'entry': law {name!r} is not registered here (install "
                         f"{entry.get('distribution') or 'its plugin'} {entry.get('version', '')})")
    notes = []
    g = entry.get("gains") or {}
    gains = None
    if g:
        gains = folder / g["file"]
        for rec in [g] + list((g.get("files") or {}).values()):
            p = folder / rec["file"]
            if not p.is_file() or _sha256(p) != rec["sha256"]:
                raise InputError(f"entry folder {folder}: {rec['file']} missing or its SHA-256 differs from the "
                                 "one stated")
    dist, version = _distribution(name)
    if version != entry.get("version"):
        notes.append(f"{name}: version {version or '(none)'} here, {entry.get('version') or '(none)'} packed")
    here = package_versions()
    for k, v in (entry.get("machine", {}).get("versions") or {}).items():
        if here.get(k) != v:
            notes.append(f"{k}: {here.get(k)} here, {v} packed")
    sel = entry.get("selection", {})
    lb_id = entry["leaderboard"]["id"]
    lb, specs = _specs(name, gains, lb_id, sel.get("suites") or (), sel.get("cases") or (), sel.get("replicates"))
    tmp = Path(tempfile.mkdtemp(prefix="bench-entry-", dir=scratch))
    try:
        found = _run(specs, tmp, lb, workers, progress)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    rows, ok = [], True
    for suite, stated in entry["suites"].items():
        if suite not in found:
            raise InputError(f"{folder / ENTRY_FILE}: suite {suite!r} is not in leaderboard {lb_id!r} here")
        if found[suite]["fingerprint"] != stated["fingerprint"]:
            notes.append(f"{suite}: the sweep's fingerprint differs (another protocol or law configuration)")
        for case, s in stated["scores"].items():
            got = found[suite]["scores"].get(case, {}).get("mean", float("nan"))
            inside = bool(s["lo"] - 1e-9 <= got <= s["hi"] + 1e-9)
            ok &= inside
            rows.append({"suite": suite, "case": case, "lo": s["lo"], "hi": s["hi"], "stated": s["mean"],
                         "found": got, "inside": inside})
    return ok, rows, notes
