"""``bench perf``'s page: ``reports/perf.md`` from the measured rows (figures, ratios, targets, profiles of misses)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from bench.studies.perf_measure import STEPS_PER_RUN, TARGETS, Row, _fmt, _mb
from bench.studies.perf_peers import NMPC_TARGETS

__all__ = ["TARGETS_18", "leaderboard_timing", "render"]

#: issue 18: `bench run --all --no-recordings --no-report` (four original laws, 48 runs, one process) against 48
#: whole processes of the solve_ivp loop (a3); `bench perf --quick`'s own time; the leaderboard at its defaults
#: (three suites, every registered law, 10 replicates) and with tuning (30 trials per law and suite)
TARGETS_18 = {"matrix_vs_solve_ivp_processes": 25.0, "perf_quick": 60.0, "leaderboard": 180.0,
              "leaderboard_tuned": 1800.0}  # x, s, s, s


#: the suites issue 18's leaderboard targets name
ISSUE_18_SUITES = ("paper", "realistic", "remus")


def leaderboard_timing(out: Path = Path("build/leaderboard"), name: str = "leaderboard") -> dict[str, Any]:
    """What the tree records of the leaderboard's time (``bench perf`` does not run it: minutes of CPU): per
    suite of ``datasets/leaderboards/<name>.toml``, its sweep's manifest (``<out>/<name>-<suite>/sweep.json``:
    ``wall_time``, s, of the sweep's loop, and the runs it computed rather than kept from an earlier run)."""
    import json
    import tomllib

    from bench.scenarios.tables import data_dir

    try:
        spec = tomllib.loads((data_dir() / "leaderboards" / f"{name}.toml").read_text())
    except (OSError, ValueError):
        return {}
    suites = {}
    for suite in spec.get("suites", []):
        try:
            m = json.loads((Path(out) / f"{spec.get('id', name)}-{suite}" / "sweep.json").read_text())
        except (OSError, ValueError):
            m = {}
        suites[suite] = {"wall_time": m.get("wall_time"), "computed": m.get("computed_runs"),
                         "kept": m.get("resumed_runs")}
    return {"out": str(out), "suites": suites}


def _leaderboard_rows(lb: dict[str, Any], target) -> None:
    """The issue-18 leaderboard targets: the sweeps' own time when every suite computed all its runs, else where
    the figure comes from."""
    # the issue's three suites (the file's fourth, ocean, joined the page after the target was set)
    suites = {k: v for k, v in (lb.get("suites") or {}).items() if k in ISSUE_18_SUITES}
    full = bool(suites) and all(v["computed"] and not v["kept"] and v["wall_time"] is not None
                                for v in suites.values())
    name = ("the leaderboard (three suites, every registered law, 10 replicates, defaults) <= 3 min")
    if full:
        total = sum(v["wall_time"] for v in suites.values())
        target(name, f"{total:.0f} s: the sweeps' loops ({lb['out']}/*/sweep.json `wall_time`; the tables and "
               "figures not included)", total <= TARGETS_18["leaderboard"])
    else:
        where = ", ".join(f"{k} {v['computed']} computed, {v['kept']} kept" for k, v in suites.items()
                          if v["computed"] is not None) or "none"
        target(name, "not measured by `bench perf`: `time bench leaderboard --suite paper --suite realistic --suite remus "
               "--no-tuned --out DIR --reports-dir DIR/reports` "
               "on an empty DIR measures it (the "
               f"sweep manifests in {lb.get('out', 'build/leaderboard')} record only what their last run computed: "
               f"{where})", None)
    target("the leaderboard with tuning (30 trials per law and suite) <= 30 min",
           "not measured by `bench perf`: `time bench leaderboard --tune 30 --out DIR --gains-dir DIR/gains "
           "--reports-dir DIR/reports` on an empty DIR",
           None)


def render(info: dict[str, Any], rows: list[Row], res: dict[Any, Any], profiles: dict[str, str]) -> str:
    L = ["# Performance", "",
         f"Written by `bench perf`{' --quick' if info['quick'] else ''} (best of {info['repeat']}; "
         f"{info['total'] / 60:.0f} min in all). A benchmark, not a test: the figures depend on the machine and "
         "its load. 30 s runs, 1 ms plant step and control period, controller `smc` unless stated; batches "
         "cycle through the 12 case x disturbance cells. A run-step is one control period of one run "
         "(30,000 per run).", "",
         f"- machine: {info['cpu']}, {info['cores']} cores; Python {info['python']}, numpy {info['numpy']}, "
         f"numba {info['numba']} (threading layer {info['layer']})",
         f"- measured on {info['source']}; load average (1/5/15 min) {info['load_start']} at the start, "
         f"{info['load_end']} at "
         "the end. The machine is shared: *other load* is the number of cores other processes kept busy "
         "during the measurement; *CPU* the CPU time the measured code used (all its threads and processes).",
         *(["- `PYTHONDONTWRITEBYTECODE` is set here: the measured subprocesses kept their bytecode cache in "
            "perf's temporary folder (`PYTHONPYCACHEPREFIX`), as an installed package has one, each kind warmed "
            "by an untimed first process"] if info.get("bytecode_prefix") else []),
         *([f"- not measured in this run: {', '.join(info['skipped'])} (`--quick` leaves out compile and dask; "
            "`--skip` the others)"] if info.get("skipped") else []),
         "", "## Figures", "",
         "| measurement | wall (s) | CPU (s) | other load (cores) | runs | run-steps/s | ms per 30 s run "
         "| peak memory | note |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        L.append(f"| {r.label} | {_fmt(r.wall)} | {_fmt(r.cpu)} | {_fmt(r.others)} | {r.runs:,} | "
                 f"{_fmt(r.steps_per_s)} | {_fmt(r.ms_per_run)} | {_mb(r.memory)} | {r.note} |")
    L += ["", "Peak memory: the resident set of the whole process tree for subprocesses (`bench run`, "
          "`bench sweep`, sampled every 20 ms); the peak of traced allocations (`tracemalloc`) for in-process "
          "engine calls (the traces, 20 columns x 3,001 rows x 8 bytes = 0.48 MB per run, dominate).", ""]
    engine_rows = [(k, r) for k, r in res.items() if isinstance(k, tuple) and k[0] == "engine"]
    if "solve_ivp" in res and engine_rows:
        a = res["solve_ivp"]
        L += ["## Ratios (a)/(b): the solve_ivp loop's time per run over the engine's", "",
              "| engine | " + " | ".join(r.label.split(",")[0].replace("solve_ivp loop", "").strip("( )")
                                         + ("" if "sampled" in r.label else f" {r.label.split('RK45 ')[1]}")
                                         for r in a) + " |",
              "|---|" + "---|" * len(a)]
        for _, r in engine_rows:
            L.append(f"| {r.label[4:]} ({_fmt(r.ms_per_run)} ms) | "
                     + " | ".join(f"{_fmt(x.ms_per_run / r.ms_per_run)}x" for x in a) + " |")
        L.append("")
    if "solve_ivp_processes" in res and "run_all_four" in res:
        a3, four = res["solve_ivp_processes"], res["run_all_four"]
        L += ["## The paper matrix as whole processes (issue 18)", "",
              f"`bench run --all --no-recordings --no-report` for the four original laws ({four.runs} runs, one "
              f"process, warm) against {four.runs} whole processes of the solve_ivp loop (a3: one `python` per run, "
              f"measured on {a3.runs} cells, scaled to {four.runs}). Wall time depends on the load; the CPU times "
              "are beside it.", "",
              "| | wall (s) | CPU (s) |", "|---|---|---|",
              f"| (a3) solve_ivp loop, {four.runs} processes | {_fmt(a3.wall / a3.runs * four.runs)} | "
              f"{_fmt(a3.cpu / a3.runs * four.runs)} |",
              f"| `bench run --all`, four original laws, one process | {_fmt(four.wall)} | {_fmt(four.cpu)} |",
              f"| ratio | {_fmt(a3.wall / a3.runs * four.runs / four.wall)}x | "
              f"{_fmt(a3.cpu / a3.runs * four.runs / four.cpu)}x |", ""]
    if "breakdown" in res:
        L += ["## Where the compiled loop's time goes", "",
              f"CPU time per run-step (one thread, B = {res.get('breakdown_size', (300, 3.0))[0]}, "
              f"{res.get('breakdown_size', (300, 3.0))[1]:g} s runs, metrics only), with the paper's law and with "
              "no law at all (a kernel returning tau = 0), on a cell without trigonometry in its reference and "
              "disturbance (line x none: their cosines are of 0) and one with (circle x sinusoidal). A run-step is "
              "one law evaluation and one RK4 step (four plant evaluations, six disturbance evaluations), each "
              "plant evaluation a sine and a cosine of the heading, the law two more and four tanh.", "",
              "| configuration | ns per run-step |", "|---|---|"]
        L += [f"| {label} | {ns:.0f} |" for label, ns in res["breakdown"]]
        L.append("")
    if "compile" in res:
        c = res["compile"]
        L += ["## Compile time (f)", "",
              "First call in a fresh process with an empty cache (cold: numba compiles the loop and writes its "
              "cache beside the generated source) and again with that cache (warm: loaded from disk); each "
              "includes two 10 ms runs. One controller per distinct kernel: "
              + ", ".join(f"`{k}`" for k in c["kernels"]) + " (`smc-ashrafiuon` and `smc-corrected` share "
              "`smc`'s kernel).", "", "| step | cold (s) | warm (s) |", "|---|---|---|"]
        for k, v in c.get("cold", {}).items():
            L.append(f"| {k} | {v:.2f} | {c.get('warm', {}).get(k, math.nan):.2f} |")
        L.append("")
    if "peers" in res and res["peers"].get("nmpc"):
        p = res["peers"]
        L += ["## NMPC solve time per sample (issue 13)", "",
              "`nmpc` in closed loop on the paper's three cases without disturbance, N = 20 shooting intervals of "
              "0.3 s, one solve every 50 ms (30 s runs: 1,800 samples; the CasADi-VM row 5 s runs, too short for a "
              "steady state); with bounds: `remus-limits` at 20 Hz control on the paper plant; the time of "
              "each solve (`solve_time`, perf_counter around the Gauss-Newton SQP: QP evaluation, QP solve, update). "
              "IPOPT: the same multiple-shooting NLP in `casadi.Opti` (exact Hessian, `expand`), warm-started from "
              "the shifted solution, the circle from rest for 6 s.", "",
              "| solver | QP | median (ms) | p99 (ms) | max (ms) | iterations per sample | samples | steady-state max "
              "error line / offset / circle (m) |", "|---|---|---|---|---|---|---|---|"]
        for r in p["nmpc"]:
            err = " / ".join(_fmt(e) for e in r["ss_max"]) if r["samples"] and len(r["ss_max"]) else "-"
            L.append(f"| Gauss-Newton SQP, {'generated C' if r['backend'] == 'codegen' else 'CasADi VM'} | {r['qp']} | "
                     f"{1e3 * r['median']:.3f} | {1e3 * r['p99']:.3f} | {1e3 * r['max']:.2f} | {r['iterations']:.2f} | "
                     f"{r['samples']:,} | {err} |")
        if "ipopt" in p:
            r = p["ipopt"]
            L.append(f"| IPOPT, warm-started | (interior point) | {1e3 * r['median']:.3f} | {1e3 * r['p99']:.3f} | "
                     f"{1e3 * r['max']:.2f} | {r['iterations']:.1f} | {r['samples']:,} | circle at 6 s: "
                     f"{_fmt(r['final_error'])} |")
        L.append("")
    if res.get("nmpc_markdown"):
        L += [res["nmpc_markdown"].rstrip(), ""]
    L += ["## Targets (issue 6)", "", "| target | measured | met |", "|---|---|---|"]

    def target(name: str, measured: str, ok: bool | None) -> None:
        L.append(f"| {name} | {measured} | {'-' if ok is None else 'yes' if ok else '**no**'} |")

    key = ("engine", "numba", 1000, 1, False)
    if key in res:
        r = res[key]
        target("engine, B = 1000, one core: >= 3,000,000 run-steps/s", f"{r.steps_per_s:,.0f} "
               f"(per CPU second: {r.runs * STEPS_PER_RUN / r.cpu:,.0f})", r.steps_per_s >= 3e6)
    key = ("engine", "numba", 1000, 1, False, "remus-prestero")
    if key in res:
        r = res[key]
        target("engine on remus-prestero (issue 12), B = 1000, one core: >= 3,000,000 run-steps/s",
               f"{r.steps_per_s:,.0f}", r.steps_per_s >= 3e6)
    if "matrix" in res:
        r = res["matrix"]
        target("`bench run --all` simulation (48 runs) <= 1 s", f"{r.wall:.2f} s", r.wall <= 1.0)
        if "run_all_nolog" in res:  # not in --quick
            r = res["run_all_nolog"]
            every = f" (every registered law: {r.runs} runs; issue 6 set it for the four original laws' 48)"
            target("`bench run --all --no-recordings --no-report` whole process <= 2 s" + every, f"{r.wall:.2f} s",
                   r.wall <= 2)
        if "run_all_full" in res:  # not in --quick
            r = res["run_all_full"]
            target("`bench run --all` end to end (MCAP, .rrd, tables, figures) <= 10 s" + every, f"{r.wall:.2f} s",
                   r.wall <= 10)
    if "sweep" in res:
        r = res["sweep"]
        target(f"{r.runs:,}-run sweep (one controller, one case) <= 60 s on {info['cores']} cores",
               f"{r.wall:.1f} s", r.wall <= 60 and r.runs >= 10_000)
        target(f"{r.runs:,}-run sweep peak memory < 2 GB", _mb(r.memory), r.memory < TARGETS["sweep_memory"])
    if "sweep_mem_large" in res:  # not in --quick
        small, large = res["sweep_mem_small"], res["sweep_mem_large"]
        target(f"{large.runs:,}-run sweep's memory no larger than the {small.runs:,}-run one's (3 s runs)",
               f"{_mb(large.memory)} vs {_mb(small.memory)}", large.memory <= small.memory * 1.05)
    if "solve_ivp" in res and key in res:
        e = res[key].ms_per_run
        for r in res["solve_ivp"]:
            target(f">= 50x faster per run than the solve_ivp loop at B = 1000: {r.label[:4]} "
                   f"{r.label.split('RK45 ')[-1]}", f"{r.ms_per_run / e:,.0f}x", r.ms_per_run / e >= 50)
    if "dask1" in res and "dask2" in res:  # --quick: the 2-worker row only
        s = res["dask2"].extra["runs_per_s"] / res["dask1"].extra["runs_per_s"]
        target(f"dask, 2 local workers >= 1.7x the throughput of 1 ({res['dask1'].runs:,} runs)", f"{s:.2f}x",
               s >= TARGETS["dask_scaling"])
        if s < TARGETS["dask_scaling"]:
            d1, d2 = res["dask1"], res["dask2"]
            profiles["dask scaling: where the CPU went"] = "\n".join([
                f"1 worker : wall {d1.wall:.1f} s, workers {100 * d1.extra['worker_busy']:.0f}% busy, client and "
                f"scheduler {d1.extra['client_cpu']:.1f} s CPU, other processes {d1.others:.2f} cores",
                f"2 workers: wall {d2.wall:.1f} s, workers {100 * d2.extra['worker_busy']:.0f}% busy, client and "
                f"scheduler {d2.extra['client_cpu']:.1f} s CPU, other processes {d2.others:.2f} cores",
                f"on {info['cores']} cores the client and scheduler (this process: receiving and writing the "
                "chunks, scheduling) compete with the workers once there are as many workers as cores"])
    if "peers" in res or "run_all_four" in res:
        L += ["", "## Targets (issue 13)", "", "| target | measured | met |", "|---|---|---|"]
        for row in res.get("peers", {}).get("engine", []):
            law = row.label.split("law `")[1].rstrip("`")
            target(f"`{law}` compiled, B = 1000, one core: >= 3,000,000 run-steps/s", f"{row.steps_per_s:,.0f}",
                   row.steps_per_s >= 3e6)
        for r in res.get("peers", {}).get("nmpc", []):
            if r["backend"] == "codegen":
                target(f"`nmpc` N = 20, {r['qp']}: median solve <= 2 ms, p99 <= 10 ms",
                       f"{1e3 * r['median']:.3f} ms, {1e3 * r['p99']:.3f} ms",
                       r["median"] <= NMPC_TARGETS["median"] and r["p99"] <= NMPC_TARGETS["p99"])
        if "run_all_four" in res:
            r = res["run_all_four"]
            target("`bench run --all --no-recordings --no-report`, the four original laws, warm, <= 1.0 s",
                   f"{r.wall:.2f} s", r.wall <= 1.0)
        if "run_all_full" in res:
            r = res["run_all_full"]
            target(f"`bench run --all` end to end, all {r.runs // 12} laws, <= 15 s on {info['cores']} cores",
                   f"{r.wall:.2f} s", r.wall <= 15.0)
    # every issue-18 target, measured or not (then where its figure comes from)
    L += ["", "## Targets (issue 18)", "", "| target | measured | met |", "|---|---|---|"]
    if res.get("nmpc_targets"):
        for name, measured, ok in res["nmpc_targets"]:
            target(name, measured, ok)
    if "solve_ivp_processes" in res and "run_all_four" in res:
        a3, four = res["solve_ivp_processes"], res["run_all_four"]
        wall, cpu = a3.wall / a3.runs * four.runs / four.wall, a3.cpu / a3.runs * four.runs / four.cpu
        target(f"`bench run --all --no-recordings --no-report`, the four original laws, whole process: >= 25x "
               f"faster than the per-run solve_ivp loop as whole processes ({four.runs} of them)",
               f"{wall:,.1f}x wall, {cpu:,.1f}x CPU", wall >= TARGETS_18["matrix_vs_solve_ivp_processes"])
    elif "run_all_four" not in res or "solve_ivp_processes" not in res:
        target("`bench run --all --no-recordings --no-report`, the four original laws, whole process: >= 25x "
               "faster than the per-run solve_ivp loop as whole processes", "not measured in this run "
               "(sections `run-all` and `solve-ivp`)", None)
    if info["quick"]:
        target("`bench perf --quick` <= 60 s", f"{info['total']:.0f} s", info["total"] <= TARGETS_18["perf_quick"])
    else:
        target("`bench perf --quick` <= 60 s", "not measured in this run (`bench perf --quick` reports it)", None)
    _leaderboard_rows(res.get("leaderboard") or {}, target)
    target("`make test` <= 6 min on a quiet 2-core machine", "not measured by `bench perf`: `time make test`",
           None)
    L.append("")
    if profiles:
        L += ["## Profiles of the misses", "", "cProfile, the top entries; paths relative to the repository.", ""]
        for name, text in profiles.items():
            L += [f"### {name}", "", "```", text, "```", ""]
    return "\n".join(L)
