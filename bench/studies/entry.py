"""Entries anyone can re-run (issue 22 section 3; docs/entries.md): ``bench entry NAME`` and ``bench entry verify``.

:func:`pack_entry` runs one entry of the leaderboard (a law of its file, at its
defaults or as ``law@tuned`` / a variant of the file; or a registered law with
a gains file, e.g. ``policy``) on the leaderboard's protocol, alone (the
leaderboard's sweep of each suite, its seeds, draws, tube and bootstrap,
restricted to the entry; optionally fewer suites, cases or replicates), and
writes a folder with everything a re-run needs:

* ``entry.json``: the law, its distribution and version, its information
  contract, the gains file given and its SHA-256 (and, for ``policy``, the
  policy file and its SHA-256) with its tuning tables (``[tune]``,
  ``[tuning]``: the budget and log), the leaderboard (id, its file's SHA-256,
  tube, bootstrap), per suite the gains file that suite ran (copied), the
  sweep's seed, replicates, cases, disturbances and fingerprint, and the
  scores: per case and pooled, the mean score (m; the leaderboard's
  :func:`bench.studies.leaderboard_tables.run_scores`) with its stratified 95 %
  bootstrap interval (:func:`bench.analysis.ranking.stratified_interval`, strata
  (case, disturbance), the runs in the page's order: the same numbers as the
  page's); the machine and versions (:func:`bench.logs.manifest.package_versions`);
* ``scores.csv``: every run's score (suite, case, disturbance, replicate, status, score in m);
* the gains files and the policy file, copied (a gains file's ``file`` made relative to its copy);
* ``runs/<sweep>/``: the entry's runs (unless ``keep_runs`` is false).

``runs``: a folder of the leaderboard's sweeps (``bench leaderboard --out``):
the entry's chunks there whose fingerprint matches are reused, only the others
computed (:func:`bench.studies.sweep.run_sweep` resumes by fingerprint).
:func:`pack_entries` packs every entry of a resolved leaderboard that way
(``bench leaderboard --entries DIR``).

:func:`verify_entry` re-runs the folder's protocol (with the folder's gains and
policy files, their hashes checked first) into a scratch folder and says, per
score, whether the re-run's mean falls inside the stated interval.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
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

__all__ = ["ENTRY_FILE", "ENTRY_FORMAT", "SCORES_FILE", "pack_entries", "pack_entry", "verify_entry"]

ENTRY_FILE = "entry.json"
SCORES_FILE = "scores.csv"
ENTRY_FORMAT = 2  #: the layout of entry.json (2: per-suite gains, scores.csv, law@label entries)
_KEYS = ["case", "disturbance", "replicate"]  #: the page's order of the draws (leaderboard_tables._aligned)


def _sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _base(name: str) -> str:
    return name.split("@", 1)[0]


def _distribution(name: str) -> tuple[str, str]:
    from importlib import metadata

    for ep in metadata.entry_points(group=registry.controllers.group):
        if ep.name == name:
            dist = getattr(ep, "dist", None)
            return getattr(dist, "name", "") or "", getattr(dist, "version", "") or ""
    return "", ""


def _source(path: str | Path) -> str:
    """A gains file's name for the record: relative to the data folder's parent or the current folder."""
    from bench.scenarios.tables import data_dir

    p = Path(path).resolve()
    for root in (data_dir().parent, Path.cwd()):
        try:
            return p.relative_to(root.resolve()).as_posix()
        except ValueError:
            pass
    return p.name


def _copy_gains(base: str, gains: str | Path, folder: Path) -> tuple[Path, dict[str, Any]]:
    """Copy a gains file (and a file it names, the policy's) into ``folder``; returns the copy and its record."""
    from bench.logs.atomic import atomic_write_bytes, atomic_write_text
    from bench.scenarios.gains import load_gains
    from bench.scenarios.tables import read_toml

    src = Path(gains)
    law, values = load_gains(src)
    if law != base:
        raise InputError(f"option '--gains': {src} names controller '{law}', expected '{base}'")
    table = read_toml(src, f"gains file {src}", InputError)
    record: dict[str, Any] = {"source": _source(src), "source_sha256": _sha256(src)}
    for key in ("tune", "tuning"):
        if isinstance(table.get(key), dict):
            record[key] = table[key]
    text = src.read_text()
    files = {k: v for k, v in values.items() if isinstance(v, str) and v}
    for key, path in files.items():  # a file the law reads: copied beside, named relative
        p = Path(path)
        if not p.is_file():
            raise InputError(f"gains file {src}: field 'gains.{key}': found '{path}', expected an existing file")
        atomic_write_bytes(folder / p.name, p.read_bytes())
        record.setdefault("files", {})[key] = {"file": p.name, "sha256": _sha256(folder / p.name)}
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
    dest = folder / src.name
    atomic_write_text(dest, text)
    record["sha256"] = _sha256(dest)
    return dest, record


def _variant(name: str, base: str, path: str | Path):
    """``name`` running ``base`` with the gains of the file ``path`` (checked by the law's gains dataclass)."""
    from bench.studies.sweep import Variant, resolve_variants

    (v,) = resolve_variants((f"{base}@gains",), {f"{base}@gains": str(path)}, "option '--gains'")
    return Variant(name, base, v.gains_file, v.overrides)


def _leaderboard(leaderboard, name: str, gains_dir: str | Path = ""):
    """The leaderboard resolved with ``name``'s law among its entries (a law not in the file joins as an entry)."""
    from bench.scenarios.tables import read_toml
    from bench.studies.leaderboard import Entry, Leaderboard, leaderboard_path, load_leaderboard

    if isinstance(leaderboard, Leaderboard):
        return leaderboard
    path = leaderboard_path(leaderboard)
    own = [_base(c) for c in read_toml(path).get("controllers") or []]
    base = _base(name)
    if base not in registry.controllers:
        raise InputError(f"NAME: found {name!r}, expected a registered law ({', '.join(registry.controllers.names())})"
                         " or law@label of the leaderboard")
    entries = [] if base in own else [Entry(base)]
    return load_leaderboard(path, entries=entries, gains_dir=gains_dir or "", tuned=True)


def _specs(name: str, leaderboard, gains=None, suite_gains=None, suites=(), cases=(), replicates=None,
           gains_dir: str | Path = ""):
    """The leaderboard and ``[(suite, its sweep restricted to the entry name)]``: the leaderboard's own
    definition of ``name`` (the suite's gains file, the tuned file), or the gains file ``gains`` (every suite),
    or ``suite_gains[suite]`` (verify: the folder's copies)."""
    lb = _leaderboard(leaderboard, name, gains_dir)
    base = _base(name)
    given = _variant(name, base, gains) if gains else None
    per_suite = {s: _variant(name, base, p) for s, p in (suite_gains or {}).items()}
    if suites:
        missing = [s for s in suites if s not in lb.suites]
        if missing:
            raise InputError(f"option '--suite': found {missing[0]!r}, expected one of the leaderboard's suites: "
                             + ", ".join(lb.suites))
    specs = []
    for suite, spec in zip(lb.suites, lb.sweeps):
        if suites and suite not in suites:
            continue
        v = per_suite.get(suite) or given
        if v is None and name in spec.controllers:
            v = spec.variant(name)
        if v is None:  # a tuned entry where this suite has no tuned file
            continue
        spec = replace(spec, controllers=(name,), variants=(v,))
        if cases:
            unknown = [c for c in cases if c not in [k.id for k in spec.cases]]
            if unknown:
                raise InputError(f"option '--case': found {unknown[0]!r}, expected a case of suite {suite}: "
                                 + ", ".join(k.id for k in spec.cases))
            spec = replace(spec, cases=tuple(k for k in spec.cases if k.id in cases))
        if replicates is not None:
            spec = replace(spec, replicates=int(replicates))
        specs.append((suite, spec))
    if not specs:
        raise InputError(f"NAME: found {name!r}, expected an entry of leaderboard {lb.id!r} on "
                         f"{', '.join(suites or lb.suites)} (a law of its file, law@tuned where a tuned gains file "
                         "exists, or a registered law with --gains)")
    return lb, specs


def _scores(runs, tube: float, bootstrap: int, seed: int) -> dict[str, dict[str, float]]:
    """Per case and, over several, pooled (``"all"``): ``mean``, ``lo``, ``hi`` (m) and ``n`` of the runs' scores
    (``runs`` in the page's order, :data:`_KEYS`: the page's resamples, hence its intervals)."""
    from bench.analysis.ranking import stratified_interval
    from bench.studies.leaderboard_tables import run_scores

    s = np.asarray(run_scores(runs, tube), dtype=float)
    strata = list(zip(runs["case"], runs["disturbance"]))
    out = {}
    cases = sorted(set(runs["case"]))
    for case in cases + (["all"] if len(cases) > 1 else []):
        m = np.ones(len(s), bool) if case == "all" else (runs["case"] == case).to_numpy()
        mean, lo, hi = stratified_interval(s[m], [st if case == "all" else st[1] for st, k in zip(strata, m) if k],
                                           bootstrap, seed)
        out[case] = {"mean": float(mean), "lo": float(lo), "hi": float(hi), "n": int(m.sum())}
    return out


def _run(specs, out: Path, lb, workers, progress: bool, reuse: Path | None = None, label: str = ""):
    """Run (or reuse from ``reuse``) each suite's sweep of the entry into ``out``; returns (suites record, per-run
    score rows, runs reused, runs computed)."""
    import pandas as pd

    from bench.studies.leaderboard import stage
    from bench.studies.leaderboard_tables import run_scores
    from bench.studies.sweep import run_sweep

    suites, rows, kept, computed = {}, [], 0, 0
    for suite, spec in specs:
        name = spec.controllers[0]
        dest = Path(out) / spec.id
        src = Path(reuse) / spec.id / "chunks" / name if reuse is not None else None
        if src is not None and src.is_dir():  # the sweep resumes the chunks whose fingerprint matches
            shutil.copytree(src, dest / "chunks" / name, dirs_exist_ok=True)
        manifest = run_sweep(spec, dest, workers=workers, progress=progress, log=lambda *a: None)
        kept, computed = kept + manifest["resumed_runs"], computed + manifest["computed_runs"]
        if label:
            stage(f"entry {label}: suite {suite}: {manifest['resumed_runs']} runs reused, "
                  f"{manifest['computed_runs']} computed", progress)
        runs = pd.read_parquet(manifest["runs_file"]).sort_values(_KEYS, kind="stable").reset_index(drop=True)
        per_run = np.asarray(run_scores(runs, lb.tube), dtype=float)
        rows += [{"suite": suite, "case": c, "disturbance": d, "replicate": int(r), "status": st, "score": repr(x)}
                 for c, d, r, st, x in zip(runs["case"], runs["disturbance"], runs["replicate"], runs["status"],
                                           per_run.tolist())]
        suites[suite] = {"sweep": spec.id, "seed": spec.seed, "replicates": spec.replicates,
                         "cases": [c.id for c in spec.cases], "disturbances": [d.id for d in spec.disturbances],
                         "fingerprint": spec.fingerprint(name),
                         "scores": _scores(runs, lb.tube, lb.bootstrap, spec.seed)}
    return suites, rows, kept, computed


def _scores_csv(rows) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, ["suite", "case", "disturbance", "replicate", "status", "score"], lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


def _lb_record(lb) -> dict[str, Any]:
    from bench.scenarios.tables import data_dir

    src = Path(lb.source)
    rec = {"id": lb.id, "file": src.name, "sha256": _sha256(src), "tube": lb.tube, "bootstrap": lb.bootstrap}
    if src.resolve() != (data_dir() / "leaderboards" / f"{lb.id}.toml").resolve():
        rec["path"] = str(src)  # not the shipped file: verify reads it from there
    return rec


def pack_entry(name: str, folder: str | Path, gains: str | Path | None = None, leaderboard="leaderboard",
               suites: Sequence[str] = (), cases: Sequence[str] = (), replicates: int | None = None,
               workers: int | None = None, progress: bool = True, runs: str | Path | None = None,
               keep_runs: bool = True, gains_dir: str | Path = "") -> Path:
    """Run ``name`` on the leaderboard's protocol and write its entry folder (module docstring); returns entry.json.

    ``leaderboard``: a file or id, or a resolved :class:`bench.studies.leaderboard.Leaderboard` (its
    entries, tuned variants and replicates as resolved); ``runs``: the leaderboard's ``--out`` to reuse."""
    from bench.control import Information
    from bench.logs.atomic import atomic_write_text
    from bench.logs.folder import check_writable
    from bench.logs.manifest import package_versions, utc_now

    if replicates is not None and (isinstance(replicates, bool) or not isinstance(replicates, int) or replicates < 2):
        raise InputError(f"option '--replicates': found {replicates!r}, expected a whole number >= 2 (an interval)")
    folder = Path(folder)
    check_writable(folder, "option '--out'")
    if gains is not None and not Path(gains).is_file():
        raise InputError(f"option '--gains': found {str(gains)!r}, expected an existing gains file")
    if _base(name) not in registry.controllers:
        raise InputError(f"NAME: found {name!r}, expected a registered law ({', '.join(registry.controllers.names())})"
                         " or law@label of the leaderboard")
    cls = registry.controllers.get(_base(name))
    lb, specs = _specs(name, leaderboard, gains, None, suites, cases, replicates, gains_dir)
    for suite, spec in specs:  # bad input (a gains file, a policy file) is one line before anything is written
        try:
            spec.variant(name).build(cls, spec.model)
        except (TypeError, ValueError) as exc:
            raise InputError(f"controller '{name}' on suite {suite}: cannot be built with these gains "
                             f"({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})") from None
    folder.mkdir(parents=True, exist_ok=True)
    gains_record: dict[str, Any] = {}
    if gains is not None:
        copy, gains_record = _copy_gains(_base(name), gains, folder)
        gains_record["file"] = copy.name
    per_suite = {}
    for suite, spec in specs:  # the gains file each suite runs, copied (the given one once, at the top)
        v = spec.variant(name)
        if not v.gains_file:
            continue
        if gains is not None:
            per_suite[suite] = {"file": gains_record["file"], "sha256": gains_record["sha256"]}
            continue
        copy, rec = _copy_gains(_base(name), v.gains_file, folder / "gains" / suite)
        per_suite[suite] = rec | {"file": copy.relative_to(folder).as_posix()}
        for f in (rec.get("files") or {}).values():
            f["file"] = (copy.parent / f["file"]).relative_to(folder).as_posix()
    scratch = None if keep_runs else Path(tempfile.mkdtemp(prefix="bench-entry-"))
    try:
        suites_out, rows, _, _ = _run(specs, scratch or folder / "runs", lb, workers, progress,
                                      Path(runs) if runs is not None else None, label=name)
    finally:
        if scratch is not None:
            shutil.rmtree(scratch, ignore_errors=True)
    for suite, rec in per_suite.items():
        suites_out[suite]["gains"] = rec
    dist, version = _distribution(_base(name))
    info = getattr(cls, "information", None)
    entry = {
        "format": ENTRY_FORMAT, "entry": name, "law": _base(name), "class": f"{cls.__module__}.{cls.__qualname__}",
        "distribution": dist, "version": version,
        "information": info.as_dict() if isinstance(info, Information) else {},
        "gains": gains_record, "created": utc_now().isoformat(), "leaderboard": _lb_record(lb),
        "selection": {"suites": list(suites), "cases": list(cases), "replicates": replicates},
        "suites": suites_out, "scores_file": SCORES_FILE,
        "machine": {"python": sys.version.split()[0], "platform": platform.platform(),
                    "machine": platform.machine(), "versions": package_versions()},
    }
    atomic_write_text(folder / SCORES_FILE, _scores_csv(rows))
    path = folder / ENTRY_FILE
    atomic_write_text(path, json.dumps(entry, indent=2, sort_keys=True, default=str) + "\n")
    return path


def pack_entries(lb, folder: str | Path, runs: str | Path, suites: Sequence[str] = (),
                 replicates: int | None = None, workers: int | None = None, progress: bool = True) -> list[Path]:
    """Every entry of the resolved leaderboard ``lb`` (its laws, ``law@tuned``, variants, third-party entries)
    packed into ``folder/<entry>/`` from the runs in ``runs`` (its ``--out``; without the runs themselves:
    ``scores.csv`` holds each run's score). ``suites``, ``replicates``: the narrowing ``lb`` was resolved with,
    recorded so that ``verify`` repeats it. Returns the entry.json files."""
    names = list(dict.fromkeys(c for spec in lb.sweeps for c in spec.controllers))
    gains = {e.name: e.gains for e in lb.entries if e.gains}
    return [pack_entry(n, Path(folder) / n, gains.get(n), lb, suites, replicates=replicates, workers=workers,
                       progress=progress, runs=runs, keep_runs=False) for n in names]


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


def _check_files(folder: Path, entry: dict) -> None:
    """Every copied file against its stated SHA-256 (one line naming the first that differs)."""
    recs = []
    for g in [entry.get("gains") or {}] + [s.get("gains") or {} for s in entry["suites"].values()]:
        if g:
            recs += [g] + list((g.get("files") or {}).values())
    for rec in recs:
        p = folder / rec["file"]
        if not p.is_file() or _sha256(p) != rec["sha256"]:
            raise InputError(f"entry folder {folder}: {rec['file']} missing or its SHA-256 differs from the one stated")


def _packed_scores(folder: Path) -> dict[tuple, float]:
    path = folder / SCORES_FILE
    if not path.is_file():
        return {}
    with path.open() as f:
        return {(r["suite"], r["case"], r["disturbance"], int(r["replicate"])): float(r["score"])
                for r in csv.DictReader(f)}


def _leaderboard_ref(entry: dict, notes: list[str]):
    """What verify re-runs on: the recorded path of a file that is not the shipped one, else the id."""
    rec = entry["leaderboard"]
    from bench.studies.leaderboard import leaderboard_path

    path = Path(rec["path"]) if rec.get("path") and Path(rec["path"]).is_file() else leaderboard_path(rec["id"])
    if not path.is_file():
        raise InputError(f"entry.json: field 'leaderboard': found {rec.get('path') or rec['id']!r}, expected a "
                         "leaderboard file here")
    if _sha256(path) != rec["sha256"]:
        notes.append(f"leaderboard file {path.name}: its SHA-256 differs from the one packed (another protocol?)")
    return path


def verify_entry(folder: str | Path, workers: int | None = None, progress: bool = True,
                 scratch: str | Path | None = None, suites: Sequence[str] = (),
                 cases: Sequence[str] = ()) -> tuple[bool, list[dict[str, Any]], list[str]]:
    """Re-run an entry folder; returns ``(all inside, rows, notes)``: a row per suite x score with the stated
    interval and the re-run's mean, notes on what differs from the packing machine (versions, fingerprints,
    per-run scores). ``suites``, ``cases``: re-run only those (a quick check; the pooled scores are then not
    compared when cases are left out)."""
    from bench.logs.manifest import package_versions

    folder = Path(folder)
    entry = _read_entry(folder)
    name = entry["entry"]
    if _base(name) not in registry.controllers:
        raise InputError(f"{folder / ENTRY_FILE}: field 'entry': law {_base(name)!r} is not registered here (install "
                         f"{entry.get('distribution') or 'its plugin'} {entry.get('version', '')})")
    _check_files(folder, entry)
    stated_suites = entry["suites"]
    for opt, given, known in (("--suite", suites, list(stated_suites)),
                              ("--case", cases, [c for s in stated_suites.values() for c in s["cases"]])):
        bad = [x for x in given if x not in known]
        if bad:
            raise InputError(f"option '{opt}': found {bad[0]!r}, expected one of the entry's: {', '.join(known)}")
    notes: list[str] = []
    dist, version = _distribution(_base(name))
    if version != entry.get("version"):
        notes.append(f"{_base(name)}: version {version or '(none)'} here, {entry.get('version') or '(none)'} packed")
    here = package_versions()
    for k, v in (entry.get("machine", {}).get("versions") or {}).items():
        if here.get(k) != v:
            notes.append(f"{k}: {here.get(k)} here, {v} packed")
    lb_ref = _leaderboard_ref(entry, notes)
    sel = entry.get("selection", {})
    packed = _packed_scores(folder)
    rows, ok = [], True
    tmp = Path(tempfile.mkdtemp(prefix="bench-entry-", dir=scratch))
    try:
        for suite, stated in stated_suites.items():
            if suites and suite not in suites:
                continue
            only = [c for c in stated["cases"] if c in cases] if cases else list(sel.get("cases") or ())
            if cases and not only:
                continue
            g = stated.get("gains")
            lb, specs = _specs(name, lb_ref, None, {suite: folder / g["file"]} if g else None, [suite], only,
                               sel.get("replicates"))
            found, run_rows, _, _ = _run(specs, tmp, lb, workers, progress)
            if found[suite]["fingerprint"] != stated["fingerprint"]:
                notes.append(f"{suite}: the sweep's fingerprint differs (another protocol, law code or gains path)")
            same = [float(r["score"]) == packed[(suite, r["case"], r["disturbance"], r["replicate"])]
                    for r in run_rows if (suite, r["case"], r["disturbance"], r["replicate"]) in packed]
            if packed:
                notes.append(f"{suite}: {sum(same)} of {len(run_rows)} runs score exactly as packed")
            for case, s in stated["scores"].items():
                if cases and case not in only:
                    continue  # narrowed: the pooled score is over cases not re-run
                got = found[suite]["scores"].get(case, {}).get("mean", math.nan)
                inside = bool(s["lo"] - 1e-9 <= got <= s["hi"] + 1e-9)
                ok &= inside
                rows.append({"suite": suite, "case": case, "lo": s["lo"], "hi": s["hi"], "stated": s["mean"],
                             "found": got, "inside": inside})
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return ok, rows, notes
