"""``bench perf``: measure the engine, the matrix and the sweeps on this machine; write ``reports/perf.md``.

A benchmark command, not a test: it prints figures and compares them with the
targets of issue 6; it does not fail when a target is missed, it profiles the
miss and reports where the time goes. Everything is measured in one run, on the
same machine, with 30 s runs and a 1 ms plant step and control period:

(a) plain per-run ``scipy.integrate.solve_ivp`` loops of the same closed loop,
    written the way a user would without this project, the law and the plant as
    Python functions on floats:
    (a1) the continuous loop (the law evaluated at every instant, its integrators
    as ODE states), one ``solve_ivp`` (RK45) call per run, at the default
    tolerances and at ``rtol=1e-6``; (a2) the sampled-data loop the benchmark
    defines (the control held over each 1 ms period), one ``solve_ivp`` call
    per control period;
(b) the batched engine (:func:`bench.sim.harness.simulate_batch`) at B = 1, 48 and
    1000, on one thread and on all cores, numba and numpy loops;
(c) ``bench run --all`` end to end as a subprocess, with logs (default) and
    without (``--no-recordings --no-report``), and its simulation alone;
(d) sweeps with ``bench sweep`` on the local cores: a 10,000-run sweep (one
    controller, one case), and memory at 10,000 and 100,000 runs;
(e) dask: one sweep on a ``distributed.LocalCluster`` of 1 and of 2 workers;
(f) compile time of the compiled loops, cold (empty cache) and warm.

A *run-step* is one control period of one run (1 ms of simulated time, one RK4
step): a 30 s run is 30,000 run-steps. Times are the best of ``--repeat``
repetitions. The machine may be shared: each measurement also records the
CPU time it used and the cores other processes kept busy meanwhile.
"""

from __future__ import annotations

import argparse
import contextlib
import cProfile
import io
import json
import math
import os
import platform
import pstats
import resource
import subprocess
import sys
import tempfile
import time
import tracemalloc
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["SECTIONS", "run_perf", "solve_ivp_continuous", "solve_ivp_sampled"]

DURATION = 30.0  # s
STEPS_PER_RUN = 30_000  # 30 s at 1 ms
CELLS = [(c, d) for c in ("line", "offset-line", "circle") for d in ("none", "constant", "sinusoidal", "pulse")]
TARGETS = {
    "engine_b1000_1core": 3.0e6,  # run-steps/s
    "matrix_simulation": 1.0,  # s
    "run_all_no_logs": 2.0,  # s, whole process
    "run_all_full": 10.0,  # s
    "sweep_10k": 60.0,  # s on 2 cores
    "sweep_memory": 2.0 * 2**30,  # bytes
    "speedup_vs_solve_ivp": 50.0,
    "dask_scaling": 1.7,
}


@dataclass
class Row:
    label: str
    wall: float  #: s (for a 30 s run, or scaled to it: see note)
    runs: int
    memory: float | None = None  #: bytes
    note: str = ""
    cpu: float | None = None  #: s of CPU used by the measured code (its threads and processes)
    others: float | None = None  #: cores kept busy by other processes meanwhile
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def steps_per_s(self) -> float:
        return self.runs * STEPS_PER_RUN / self.wall if self.wall > 0 else math.nan

    @property
    def ms_per_run(self) -> float:
        return 1e3 * self.wall / self.runs if self.runs else math.nan


def _mb(b: float | None) -> str:
    return "-" if b is None or not math.isfinite(b) else f"{b / 2**20:,.0f} MB"


def _fmt(x: float | None, unit: str = "") -> str:
    if x is None or not math.isfinite(x):
        return "-"
    s = f"{x:,.0f}" if abs(x) >= 100 else f"{x:.1f}" if abs(x) >= 10 else f"{x:.3g}"
    return s + (f" {unit}" if unit else "")


def _load() -> str:
    try:
        return "/".join(f"{v:.2f}" for v in os.getloadavg())
    except OSError:  # pragma: no cover
        return "?"


def _cpu_name() -> str:
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor() or "?"


# ---------------------------------------------------------------------------
# measuring
# ---------------------------------------------------------------------------
class Meter:
    """Wall time; CPU time of this process and its descendants; other processes' load (cores)."""

    def __enter__(self):
        self.t0 = time.perf_counter()
        self.c0, self.b0 = self._own(), self._busy()
        return self

    @staticmethod
    def _own() -> float:
        import psutil

        me, ch = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
        total = me.ru_utime + me.ru_stime + ch.ru_utime + ch.ru_stime
        for p in psutil.Process().children(recursive=True):  # live descendants (not yet reaped)
            with contextlib.suppress(psutil.Error):
                t = p.cpu_times()
                total += t.user + t.system
        return total

    @staticmethod
    def _busy() -> float:
        import psutil

        t = psutil.cpu_times()
        return sum(t) - t.idle - getattr(t, "iowait", 0.0)

    def __exit__(self, *exc):
        self.wall = time.perf_counter() - self.t0
        self.cpu = self._own() - self.c0
        self.others = max(0.0, (self._busy() - self.b0 - self.cpu) / self.wall) if self.wall > 0 else math.nan
        return False


def _tree_rss(proc) -> int:
    import psutil

    total = 0
    with contextlib.suppress(psutil.Error):
        for p in [proc] + proc.children(recursive=True):
            with contextlib.suppress(psutil.Error):
                total += p.memory_info().rss
    return total


def run_subprocess(cmd: list[str], env: dict[str, str] | None = None) -> dict[str, Any]:
    """Run ``cmd``: Meter, peak RSS of its process tree (sampled every 20 ms), exit code, output."""
    import psutil

    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err, Meter() as m:
        proc = psutil.Popen(cmd, stdout=out, stderr=err, env=env)
        peak = 0
        while proc.poll() is None:
            peak = max(peak, _tree_rss(proc))
            time.sleep(0.02)
        out.seek(0)
        err.seek(0)
        stdout, stderr = out.read(), err.read()
    return {"meter": m, "wall": m.wall, "peak_rss": peak, "rc": proc.returncode, "stdout": stdout, "stderr": stderr}


def _best(fn, repeat: int):
    """The best of ``repeat`` calls of ``fn()`` by wall time: its Meter, peak traced memory, value.

    tracemalloc slows Python-level allocation (the harness's result assembly), so the peak
    memory is taken on the first call and, when ``repeat > 1``, the time on the others.
    """
    tracemalloc.start()
    with Meter() as m:
        value = fn()
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    best = (m, peak, value)
    for k in range(repeat - 1):
        with Meter() as m:
            value = fn()
        if k == 0 or m.wall < best[0].wall:
            best = (m, peak, value)
    return best


def _bench_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "bench.cli", *args]


def _trim_profile(text: str) -> str:
    lines = [ln.rstrip() for ln in text.splitlines() if ln.strip()]
    head = [ln for ln in lines if "function calls" in ln][:1]
    start = next((i for i, ln in enumerate(lines) if ln.lstrip().startswith("ncalls")), len(lines))
    return "\n".join(_relative_paths(ln) for ln in head + lines[start:])


def _relative_paths(line: str) -> str:
    """``line`` with the repository's, the environment's and Python's own folders taken out (no absolute path
    goes into a committed report)."""
    root = str(Path(__file__).resolve().parents[2]) + "/"
    for prefix in (root, sys.prefix + "/", sys.base_prefix + "/"):
        line = line.replace(prefix, "")
    return line


def _profile_subprocess(cmd_args: list[str], n: int = 18) -> str:
    """cProfile of a ``bench`` command in a subprocess: the top entries by cumulative time."""
    with tempfile.TemporaryDirectory() as tmp:
        prof = os.path.join(tmp, "p.prof")
        code = ("import sys, cProfile; from bench.cli import main; "
                f"cProfile.run('main(sys.argv[1:])', {prof!r})")
        subprocess.run([sys.executable, "-c", code, *cmd_args], capture_output=True, check=False)
        if not os.path.exists(prof):
            return "(profile failed)"
        s = io.StringIO()
        pstats.Stats(prof, stream=s).sort_stats("cumulative").print_stats(n)
        return _trim_profile(s.getvalue())


def _profile_call(fn, n: int = 14, sort: str = "cumulative") -> str:
    pr = cProfile.Profile()
    pr.enable()
    fn()
    pr.disable()
    s = io.StringIO()
    pstats.Stats(pr, stream=s).sort_stats(sort).print_stats(n)
    return _trim_profile(s.getvalue())


# ---------------------------------------------------------------------------
# (a) plain solve_ivp loops
# ---------------------------------------------------------------------------
def _user_functions(controller, case, disturbance, params):
    """The law, the plant, the reference and the disturbance as a user calls them: Python on floats."""
    from bench.scenarios import disturbance_kernel, reference_kernel
    from plants.remus import remus_rhs

    law = type(controller).kernel
    args = [float(a) for a in np.asarray(controller.kernel_args()).ravel()]
    rc, dc, P = case.coefficients(), disturbance.coefficients(), params.coefficients()

    def control(t, x, z):
        return law(*x, *z, *reference_kernel(t, *rc), *args)

    def plant(t, x, tau_u, tau_r):
        d_1, d_2 = disturbance_kernel(t, dc)
        return remus_rhs(x[2], x[3], x[4], x[5], tau_u, tau_r, d_1, d_2, *P)

    return control, plant


def solve_ivp_continuous(controller, case, disturbance, params, rtol=1e-3, atol=1e-6, duration=DURATION):
    """One ``solve_ivp`` call per run: the continuous closed loop, the integrators as ODE states."""
    from scipy.integrate import solve_ivp

    control, plant = _user_functions(controller, case, disturbance, params)
    nz = len(controller.state_names)

    def closed_loop(t, s):
        out = control(t, s[:6], s[6:])
        return [*plant(t, s, out[0], out[1]), *out[2:2 + nz]]

    y0 = np.concatenate([case.initial_state, np.zeros(nz)])
    t_eval = np.linspace(0.0, duration, int(round(duration * 100)) + 1)  # the same 100 Hz log
    return solve_ivp(closed_loop, (0.0, duration), y0, method="RK45", rtol=rtol, atol=atol, t_eval=t_eval)


def solve_ivp_sampled(controller, case, disturbance, params, duration=DURATION, period=1e-3):
    """The benchmark's sampled-data loop with ``solve_ivp``: control held over each period, one call each."""
    from scipy.integrate import solve_ivp

    control, plant = _user_functions(controller, case, disturbance, params)
    nz = len(controller.state_names)
    x = np.asarray(case.initial_state, dtype=float)
    z = np.zeros(nz)
    nfev = 0
    for k in range(int(round(duration / period))):
        t = k * period
        out = control(t, x, z)
        tau_u, tau_r = float(out[0]), float(out[1])
        sol = solve_ivp(lambda tt, xx: plant(tt, xx, tau_u, tau_r), (t, t + period), x, method="RK45",
                        rtol=1e-6, atol=1e-9)
        x = sol.y[:, -1]
        z = z + period * np.array([float(v) for v in out[2:2 + nz]])
        nfev += sol.nfev
    return x, nfev


def measure_solve_ivp(n_runs: int, log) -> list[Row]:
    from bench import registry
    from controllers.smc import PaperSMC
    from plants.remus import PAPER

    picks = [CELLS[i] for i in np.unique(np.linspace(0, len(CELLS) - 1, n_runs).round().astype(int))]
    rows = []
    for rtol, atol, what in ((1e-3, 1e-6, "default tolerances rtol 1e-3, atol 1e-6"),
                             (1e-6, 1e-9, "rtol 1e-6, atol 1e-9")):
        walls, cpus, others, nfev = [], [], [], []
        for c, d in picks:
            ctrl = PaperSMC()
            ctrl.design(registry.cases.get(c).coefficients()[:, None])
            with Meter() as m:
                sol = solve_ivp_continuous(ctrl, registry.cases.get(c), registry.disturbances.get(d), PAPER,
                                           rtol, atol)
            walls.append(m.wall)
            cpus.append(m.cpu)
            others.append(m.others)
            nfev.append(sol.nfev)
        log(f"  solve_ivp continuous, {what}: {np.mean(walls) * 1e3:.0f} ms per run, mean nfev {np.mean(nfev):,.0f}")
        rows.append(Row(f"(a1) solve_ivp loop, continuous control, RK45 {what}", float(np.sum(walls)), len(picks),
                        note=f"{len(picks)} cells of the matrix; {np.mean(nfev):,.0f} RHS evaluations per run "
                             f"({1e6 * np.sum(walls) / np.sum(nfev):.0f} us each)",
                        cpu=float(np.sum(cpus)), others=float(np.mean(others)), extra={"nfev": nfev}))
    # (a2) the sampled-data loop, on 3 s of one cell (scaled to 30 s)
    c, d = "offset-line", "sinusoidal"
    short = 3.0
    with Meter() as m:
        _, nfev = solve_ivp_sampled(PaperSMC(), registry.cases.get(c), registry.disturbances.get(d), PAPER, short)
    scale = DURATION / short
    log(f"  solve_ivp sampled-data: {m.wall * scale:.1f} s per 30 s run")
    rows.append(Row("(a2) solve_ivp loop, sampled-data (ZOH 1 ms, one call per period), RK45 rtol 1e-6",
                    m.wall * scale, 1, note=f"{c} x {d}, measured on {short:g} s, scaled to 30 s; "
                    f"{nfev * scale:,.0f} RHS evaluations per run", cpu=m.cpu * scale, others=m.others))
    return rows


# ---------------------------------------------------------------------------
# (b) the engine
# ---------------------------------------------------------------------------
def _batch(B: int):
    from bench import registry

    cells = [CELLS[i % len(CELLS)] for i in range(B)]
    return [registry.cases.get(c) for c, _ in cells], [registry.disturbances.get(d) for _, d in cells]


#: The cells of the engine row on ``remus-prestero``: the missions (their first 30 s) in still water and currents.
PRESTERO_CELLS = [(c, d) for c in ("transit", "loiter", "survey", "figure-eight")
                  for d in ("none", "current-0.3", "current-varying")]


def measure_engine(B: int, threads: int | None, engine: str, keep_trace: bool, repeat: int,
                   duration: float = DURATION, plant: str | None = None, law: str = "smc") -> Row:
    """One engine row: the paper's SMC (or ``law``) on ``B`` cells of the paper's matrix (default), or with ``plant``
    (``remus-prestero``) on the missions in still water and currents (:data:`PRESTERO_CELLS`), its actuator
    preset and the suite ``remus``'s steps (plant 1 ms, control 20 Hz)."""
    from bench import registry
    from bench.sim.harness import simulate_batch
    from bench.scenarios import SimSettings

    PaperSMC = registry.controllers.get(law)  # noqa: N806 - the law measured (smc unless stated)

    extra: dict[str, Any] = {}
    if plant is None:
        cases, dists = _batch(B)
        settings = SimSettings(duration=duration)
    else:
        from bench.scenarios.operation import parse_actuators

        cells = [PRESTERO_CELLS[i % len(PRESTERO_CELLS)] for i in range(B)]
        cases = [registry.cases.get(c) for c, _ in cells]
        dists = [registry.disturbances.get(d) for _, d in cells]
        settings = SimSettings(duration=duration, control_period=0.05, log_rate=20.0, error_bound=1e9,
                               actuators=parse_actuators(plant, "perf"))  # the suite remus's steps: 1 ms, 20 Hz
        extra = {"plant": registry.plants.get(plant)}
    simulate_batch(PaperSMC(), cases[:2], dists[:2], settings=replace(settings, duration=settings.control_period),
                   engine=engine,
                   threads=threads, **extra)  # compile or load outside the timing

    def go():
        return simulate_batch(PaperSMC(), cases, dists, settings=settings, engine=engine, threads=threads,
                              keep_trace=keep_trace, metrics=not keep_trace, **extra)

    m, peak, res = _best(go, repeat)
    scale = DURATION / duration
    if engine == "numpy":
        th = "one thread (numpy)"
    else:
        th = "all cores" if threads is None else f"{threads} thread" + ("s" if threads > 1 else "")
    label = (f"(b) engine {engine}, B = {B}, {th}, {'traces' if keep_trace else 'metrics only'}"
             + ("" if law == "smc" else f", law `{law}`"))
    note = "" if duration == DURATION else f"measured on {duration:g} s runs, scaled to 30 s"
    if plant is not None:
        stopped = sum(r.status != "ok" or r.t_end < duration - 1e-9 for r in res)
        label += f", plant {plant}"
        note = (note + "; " if note else "") + (f"missions in still water and currents, {plant} actuators, "
                                                  "plant step 1 ms, control 20 Hz (the suite remus)"
                                                  + (f"; {stopped} runs stopped early" if stopped else ""))
    return Row(label, m.wall * scale, B, peak, note=note, cpu=m.cpu * scale, others=m.others,
               extra={"engine_wall": res[0].wall_time * scale})


def _zero_law(x, y, psi, u, v, r, x_d, y_d, x_d1, y_d1, x_d2, y_d2, x_d3, y_d3):
    """No control at all: isolates the plant, RK4, reference and disturbance from the law's cost."""
    zero = 0.0 * x
    return zero, zero, zero > 1.0


def engine_breakdown(log) -> list[tuple[str, float]]:
    """CPU ns per run-step of the compiled loop, one thread, for a law and for no law, two kinds of cell."""
    from bench import registry
    from bench.control import Controller
    from bench.sim.harness import simulate_batch
    from bench.scenarios import SimSettings
    from controllers.smc import PaperSMC

    class ZeroLaw(Controller):
        name = "zero"
        kernel = staticmethod(_zero_law)

    out = []
    s = SimSettings(duration=3.0)
    for cls in (PaperSMC, ZeroLaw):
        for c, d in (("line", "none"), ("circle", "sinusoidal")):
            cases, dists = [registry.cases.get(c)] * 300, [registry.disturbances.get(d)] * 300
            simulate_batch(cls(), cases[:1], dists[:1], settings=SimSettings(duration=0.01), threads=1)
            best = math.inf
            for _ in range(3):
                t0 = time.process_time()
                simulate_batch(cls(), cases, dists, settings=s, threads=1, keep_trace=False, metrics=True)
                best = min(best, time.process_time() - t0)
            ns = best / (300 * 3000) * 1e9
            label = f"{'smc' if cls is PaperSMC else 'no law (tau = 0)'}, {c} x {d}"
            out.append((label, ns))
            log(f"  breakdown: {label}: {ns:.0f} ns per run-step")
    return out


# ---------------------------------------------------------------------------
# (c) bench run --all
# ---------------------------------------------------------------------------
def measure_matrix_simulation(repeat: int) -> Row:
    """The simulation of ``bench run --all`` alone, in-process, with ``bench.studies.matrix``'s planner."""
    from bench import registry
    from bench.sim.harness import simulate_batch
    from bench.scenarios import SimSettings

    names = ["smc", "smc-corrected", "smc-ashrafiuon", "lqr"]  # issue 6's matrix: the paper's four laws
    classes = [registry.controllers.get(n) for n in names]
    from bench.scenarios.suites import resolve_suite

    paper = resolve_suite("paper")  # the paper's matrix: its cases and disturbances (other suites add missions)
    cases = [registry.cases.get(c) for c in (paper.cases or registry.cases.names())]
    dists = [registry.disturbances.get(d) for d in (paper.disturbances or ("none", "constant", "sinusoidal", "pulse"))]
    for cls in classes:  # compile or load outside the timing
        simulate_batch(cls(), cases[:2], dists[:2], settings=SimSettings(duration=0.01))
    params = registry.plants.get("remus-3dof").params("paper")

    def by_hand():
        cells = [(c, d) for c in cases for d in dists]
        return [r for cls in classes for r in simulate_batch(cls(), [c for c, _ in cells], [d for _, d in cells],
                                                             params)]

    go, how = by_hand, "one batch per controller"
    try:  # the planner of `bench run` itself, when its interface is the one known here
        from bench.studies.matrix import run_plan

        def planned():
            return run_plan(classes, cases, dists, params, SimSettings(), progress=False)

        planned()
        go, how = planned, "`bench.studies.matrix.run_plan`"
    except (ImportError, TypeError):  # pragma: no cover - the same batches by hand
        pass
    m, peak, res = _best(go, repeat)
    return Row(f"(c) `bench run --all` simulation alone, the four original laws ({len(res)} runs, in-process)",
               m.wall, len(res), peak,
               note=f"{how}: {len(classes)} batches of {len(cases) * len(dists)}, traces kept, all cores",
               cpu=m.cpu, others=m.others)


def measure_run_all(tmp: Path, repeat: int, log) -> tuple[list[Row], dict[str, str]]:
    rows, profiles = [], {}
    for label, extra, target in (("--no-recordings --no-report", ["--no-recordings", "--no-report"],
                                  TARGETS["run_all_no_logs"]),
                                 ("default (MCAP, .rrd, tables, figures)", [], TARGETS["run_all_full"])):
        best = None
        for k in range(repeat):
            out = tmp / f"runall-{len(rows)}-{k}"
            args = ["run", "--all", "--out", str(out / "runs"), "--reports-dir", str(out / "reports"), "-q", *extra]
            r = run_subprocess(_bench_cmd(*args))
            if r["rc"] != 0:
                log(f"  bench run --all {label}: exit {r['rc']}: {r['stderr'].strip()[-300:]}")
            if best is None or r["wall"] < best["wall"]:
                best = r | {"args": args}
        m = best["meter"]
        log(f"  bench run --all {label}: {best['wall']:.2f} s, peak {_mb(best['peak_rss'])}")
        summary = next((ln.strip() for ln in best["stdout"].splitlines() if " runs in " in ln), "")
        n_runs = int(summary.split(" runs in ")[0].split()[-1]) if " runs in " in summary else 48
        rows.append(Row(f"(c) `bench run --all` {label}, whole process", best["wall"], n_runs, best["peak_rss"],
                        note=f"it printed: {summary}" if summary else "", cpu=m.cpu, others=m.others))
        if best["wall"] > target:
            args = best["args"][:]
            for opt in ("--out", "--reports-dir"):
                args[args.index(opt) + 1] += "-profile"
            profiles[f"`bench run --all` {label}"] = _profile_subprocess(args)
    return rows, profiles


# ---------------------------------------------------------------------------
# (d) sweeps, (e) dask
# ---------------------------------------------------------------------------
SWEEP_TOML = """
id = "{id}"
title = "bench perf: {runs} runs, one controller, one case"
controllers = ["smc"]
cases = ["offset-line"]
disturbances = ["sinusoidal"]
replicates = {runs}
seed = 1
chunk_size = {chunk}

[simulation]
duration = {duration}

[plant]
spread = 0.2

[disturbance]
amplitude_spread = 0.5
phase_spread = 3.141592653589793

[initial_state]
sigma = [0.5, 0.5, 0.2, 0.0, 0.0, 0.0]

[metrics]
ss_window = {window}
"""


def _sweep_file(tmp: Path, runs: int, duration: float, chunk: int) -> Path:
    sid = f"perf-{runs}-{duration:g}s-{chunk}"
    path = tmp / f"{sid}.toml"
    path.write_text(SWEEP_TOML.format(id=sid, runs=runs, chunk=chunk, duration=duration,
                                      window=min(10.0, duration / 3)))
    return path


def measure_sweep(tmp: Path, runs: int, duration: float, workers: int, log, label: str = "(d)") -> Row:
    chunk = max(1, min(500, math.ceil(runs / (4 * workers))))  # at least 4 chunks per worker
    path = _sweep_file(tmp, runs, duration, chunk)
    out = tmp / f"out-{path.stem}"
    r = run_subprocess(_bench_cmd("sweep", str(path), "--out", str(out), "--no-report", "-q",
                                  "--workers", str(workers)))
    if r["rc"] != 0:
        log(f"  sweep failed: {r['stderr'].strip()[-300:]}")
    manifest = json.loads((out / "sweep.json").read_text()) if (out / "sweep.json").exists() else {}
    loop = manifest.get("wall_time", math.nan)
    log(f"  sweep {runs:,} x {duration:g} s on {workers} processes: {r['wall']:.1f} s "
        f"(of which the sweep loop {loop:.1f} s), peak {_mb(r['peak_rss'])}")
    m = r["meter"]
    if duration == DURATION:
        return Row(f"{label} `bench sweep`, {runs:,} runs x 30 s, {workers} local processes, whole process",
                   r["wall"], runs, r["peak_rss"], note=f"chunks of {chunk}; the sweep loop alone {loop:.1f} s",
                   cpu=m.cpu, others=m.others, extra={"loop_wall": loop})
    # short runs: a memory measurement; the time is not comparable, do not scale it
    return Row(f"{label} `bench sweep`, {runs:,} runs x {duration:g} s (memory), {workers} local processes",
               math.nan, runs, r["peak_rss"], note=f"chunks of {chunk}; took {r['wall']:.1f} s",
               cpu=m.cpu, others=m.others, extra={"raw_wall": r["wall"]})


def _warm_worker() -> str:
    from bench import registry
    from bench.sim.harness import simulate_batch
    from bench.scenarios import SimSettings
    from controllers.smc import PaperSMC

    simulate_batch(PaperSMC(), [registry.cases.get("offset-line")], [registry.disturbances.get("sinusoidal")],
                   settings=SimSettings(duration=0.01), threads=1)
    return "ok"


def measure_dask(tmp: Path, runs: int, workers: int, log) -> Row:
    import dask
    from distributed import Client, LocalCluster

    from bench.studies.sweep import load_sweep, run_sweep

    spec = load_sweep(_sweep_file(tmp, runs, DURATION, chunk=max(1, min(100, runs // 8))))
    # dask's scratch (its locks and workers' spill folders) under tmp, removed with it: no dask-scratch-space left
    with dask.config.set({"temporary-directory": str(tmp)}), \
            LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                         dashboard_address=None, silence_logs=40) as cluster:
        with Client(cluster.scheduler_address) as client:
            client.run(_warm_worker)  # imports and the compiled loop's load, outside the timing
        import pandas  # noqa: F401  - the client's writing imports, outside the timing
        import pyarrow.parquet  # noqa: F401

        import bench.logs.traces  # noqa: F401

        me0 = resource.getrusage(resource.RUSAGE_SELF)
        with Meter() as m:
            run_sweep(spec, tmp / f"dask-{workers}", executor="dask", scheduler=cluster.scheduler_address,
                      progress=False, log=lambda *_: None)
        me1 = resource.getrusage(resource.RUSAGE_SELF)
    here = (me1.ru_utime + me1.ru_stime) - (me0.ru_utime + me0.ru_stime)  # client and scheduler (this process)
    busy = (m.cpu - here) / (workers * m.wall)
    log(f"  dask {workers} worker(s): {runs:,} runs in {m.wall:.1f} s ({runs / m.wall:.0f} runs/s); client and "
        f"scheduler {here:.1f} s CPU, workers {m.cpu - here:.1f} s CPU ({100 * busy:.0f}% busy)")
    return Row(f"(e) dask LocalCluster, {workers} worker process{'es' if workers > 1 else ''} x 1 thread, "
               f"{runs:,} runs (client included)", m.wall, runs, cpu=m.cpu, others=m.others,
               note=f"{runs / m.wall:.0f} runs/s; workers warmed up first; CPU: client and scheduler {here:.1f} s, "
                    f"workers {m.cpu - here:.1f} s ({100 * busy:.0f}% of their wall time)",
               extra={"runs_per_s": runs / m.wall, "client_cpu": here, "worker_busy": busy})


# ---------------------------------------------------------------------------
# (f) compile time
# ---------------------------------------------------------------------------
_COMPILE_SNIPPET = """
import json, sys, time
t0 = time.perf_counter()
from bench import registry
from bench.sim.harness import simulate_batch
from bench.scenarios import SimSettings
out = {"import": time.perf_counter() - t0}
line, none = registry.cases.get("line"), registry.disturbances.get("none")
for name in sys.argv[1:]:
    ctrl = registry.controllers.get(name)()
    for threads in (1, 2):
        t = time.perf_counter()
        simulate_batch(ctrl, [line, line], [none, none], settings=SimSettings(duration=0.01), threads=threads,
                       engine="numba")
        out[f"{name}: {'serial' if threads == 1 else 'parallel'} loop"] = time.perf_counter() - t
print(json.dumps(out))
"""


def measure_compile(tmp: Path, log) -> dict[str, Any]:
    from bench import registry

    kernels: dict[Any, str] = {}
    for n in registry.controllers.names():
        k = getattr(registry.controllers.get(n), "kernel", None)
        if k is not None:
            kernels.setdefault(k, n)  # one controller per distinct kernel
    names = list(kernels.values())
    env = dict(os.environ, AUV_BENCH_CACHE=str(tmp / "numba-cache"))
    result: dict[str, Any] = {"kernels": names}
    for phase in ("cold", "warm"):
        r = run_subprocess([sys.executable, "-c", _COMPILE_SNIPPET, *names], env=env)
        try:
            result[phase] = json.loads(r["stdout"].strip().splitlines()[-1])
        except (ValueError, IndexError):
            result[phase] = {}
            log(f"  compile {phase} failed: {r['stderr'][-300:]}")
        log(f"  compile {phase}: " + ", ".join(f"{k} {v:.2f} s" for k, v in result[phase].items()))
    return result


# ---------------------------------------------------------------------------
# (g) the peers (issue 13): compiled kernels, NMPC solve times
# ---------------------------------------------------------------------------
NMPC_TARGETS = {"median": 2e-3, "p99": 10e-3}  # s per solve at N = 20


def measure_nmpc_closed_loop(backend: str, actuators: str | None, log, duration: float = 30.0) -> dict[str, Any]:
    """Per-sample solve times of ``nmpc`` in closed loop on the paper's three cases (no disturbance).

    ``backend``: ``codegen`` (generated C) or ``casadi`` (CasADi's VM);
    ``actuators``: an actuator preset file (the QP then has bounds: qpOASES), or None (Cholesky).
    """
    from bench import registry
    from bench.scenarios import SimSettings
    from bench.scenarios.operation import load_actuators
    from bench.analysis.metrics import position_error
    from bench.sim.harness import simulate_batch
    from controllers import nmpc as nm

    act = load_actuators(actuators) if actuators else None
    settings = SimSettings(duration=duration) if act is None else \
        SimSettings(duration=duration, control_period=0.05, log_rate=20.0, actuators=act)
    cases = [registry.cases.get(c) for c in ("line", "offset-line", "circle")]
    none = registry.disturbances.get("none")
    ctrl = nm.NMPCController()
    ctrl._program = nm.program(ctrl.model.coefficients(), ctrl.gains.horizon, ctrl.gains.interval, backend)
    simulate_batch(ctrl, cases[:1], [none], settings=SimSettings(duration=0.1))  # load outside the timing
    t0 = time.perf_counter()
    res = simulate_batch(ctrl, cases, [none] * 3, settings=settings)
    wall = time.perf_counter() - t0
    times, its = [], []
    for r in res:  # one logged row per sample at 20 Hz; at 100 Hz logging every other sample is a repeat
        tr = r.trace
        step = max(1, int(round(ctrl.sample_period * float(settings.rate))))
        times.append(np.asarray(tr["solve_time"])[::step])
        its.append(np.asarray(tr["iterations"])[::step])
    t = np.concatenate(times)
    out = {"backend": backend, "qp": "qpOASES (bounds)" if act else "Cholesky (no bounds)",
           "median": float(np.median(t)), "p99": float(np.percentile(t, 99)), "max": float(t.max()),
           "iterations": float(np.mean(np.concatenate(its))), "samples": int(len(t)), "wall": wall,
           "status": [r.status for r in res],
           "ss_max": [float(position_error(r.trace)[np.asarray(r.trace["t"]) >= duration - 10].max())
                      if r.status == "ok" and duration >= 20 else math.nan for r in res]}
    log(f"  nmpc {backend}, {out['qp']}: median {1e3 * out['median']:.3f} ms, p99 {1e3 * out['p99']:.3f} ms "
        f"per solve ({out['samples']} samples, {out['iterations']:.2f} iterations each), batch {wall:.1f} s")
    return out


def measure_nmpc_ipopt(log, samples: int = 120) -> dict[str, Any]:
    """IPOPT on the same multiple-shooting NLP (M1)-(M3), warm-started from the previous solution, closed loop.

    The circle from rest, one solve every 50 ms, the plant integrated by RK4 at
    1 ms between samples (``samples`` x 50 ms). Returns per-solve times.
    """
    import casadi as ca

    from bench import registry
    from bench.scenarios.references import reference_kernel
    from bench.sim.engine import rk4_step
    from controllers.nmpc import NMPCGains
    from plants.remus import PAPER

    g = NMPCGains()
    N, T_s = g.horizon, g.interval
    M_1, M_2, M_3, X_u, Y_v, N_r, a_12, a_13, a_23 = PAPER.coefficients()

    def f(x, tau):
        return ca.vertcat(x[3] * ca.cos(x[2]) - x[4] * ca.sin(x[2]), x[3] * ca.sin(x[2]) + x[4] * ca.cos(x[2]), x[5],
                          M_1 * (X_u * x[3] + a_23 * x[4] * x[5] + tau[0]), M_2 * (Y_v * x[4] + a_13 * x[3] * x[5]),
                          M_3 * (N_r * x[5] + a_12 * x[3] * x[4] + tau[1]))

    opti = ca.Opti()
    X, U = opti.variable(6, N + 1), opti.variable(2, N)
    x0, tp, R = opti.parameter(6), opti.parameter(2), opti.parameter(6, N)
    J = 0
    for k in range(N):
        xk, uk = X[:, k], U[:, k]
        k1 = f(xk, uk)
        k2 = f(xk + T_s / 2 * k1, uk)
        k3 = f(xk + T_s / 2 * k2, uk)
        k4 = f(xk + T_s * k3, uk)
        opti.subject_to(X[:, k + 1] == xk + T_s / 6 * (k1 + 2 * k2 + 2 * k3 + k4))
        xn, Rk = X[:, k + 1], R[:, k]
        w = g.q_pos * (g.q_terminal if k == N - 1 else 1.0)
        prev = tp if k == 0 else U[:, k - 1]
        J += w * ((xn[0] - Rk[0]) ** 2 + (xn[1] - Rk[1]) ** 2) + g.q_heading * (1 - ca.cos(xn[2] - Rk[2])) \
            + g.q_u * (xn[3] - Rk[3]) ** 2 + g.q_r * (xn[5] - Rk[4]) ** 2 + g.q_umin * ca.fmin(xn[3] - g.u_min, 0) ** 2 \
            + g.r_tau * ca.sumsqr(uk) + g.r_dtau * ca.sumsqr(uk - prev)
    opti.subject_to(X[:, 0] == x0)
    opti.minimize(J)
    opti.solver("ipopt", {"expand": True, "print_time": False},
                {"print_level": 0, "sb": "yes", "warm_start_init_point": "yes", "max_iter": 100})
    coeffs = registry.cases.get("circle").coefficients()
    P = np.array(PAPER.coefficients())[:, None]
    D = np.zeros((16, 1))
    x = np.zeros((6, 1))
    tau = np.zeros(2)
    times, iters, errs = [], [], []
    for k in range(samples):
        t = k * 0.05
        tt = t + T_s * np.arange(1, N + 1)
        x_d, y_d, x1, y1, x2, y2, _, _ = (np.broadcast_to(v, tt.shape) for v in reference_kernel(tt, *coeffs))
        V = np.hypot(x1, y1)
        om = (x1 * y2 - y1 * x2) / V ** 2
        chi = np.arctan2(y1, x1) - np.arctan(-PAPER.a_13 * om / PAPER.Y_v)
        opti.set_value(x0, x[:, 0])
        opti.set_value(tp, tau)
        opti.set_value(R, np.vstack([x_d, y_d, chi, V, om, np.zeros(N)]))
        t0 = time.perf_counter()
        try:
            sol = opti.solve()
            stats = sol.stats()
            U_sol, X_sol = sol.value(U), sol.value(X)
        except RuntimeError:  # a failed solve: hold the previous command
            stats = opti.stats()
            U_sol, X_sol = opti.debug.value(U), opti.debug.value(X)
        times.append(time.perf_counter() - t0)
        iters.append(stats.get("iter_count", -1))
        opti.set_initial(U, np.hstack([U_sol[:, 1:], U_sol[:, -1:]]))
        opti.set_initial(X, np.hstack([X_sol[:, 1:], X_sol[:, -1:]]))
        tau = np.asarray(U_sol[:, 0]).ravel()
        for j in range(50):
            x = rk4_step(x, t + j * 1e-3, 1e-3, tau[:, None], P, D)
        ref = reference_kernel(t + 0.05, *coeffs)
        errs.append(float(np.hypot(x[0, 0] - ref[0], x[1, 0] - ref[1])))
    t_ = np.asarray(times)
    out = {"median": float(np.median(t_)), "p99": float(np.percentile(t_, 99)), "max": float(t_.max()),
           "iterations": float(np.mean(iters)), "samples": samples, "final_error": errs[-1]}
    log(f"  nmpc ipopt (warm-started, exact Hessian): median {1e3 * out['median']:.2f} ms, p99 "
        f"{1e3 * out['p99']:.2f} ms per solve, {out['iterations']:.1f} iterations; error at "
        f"{samples * 0.05:g} s {errs[-1]:.3g} m")
    return out


def measure_peers(repeat: int, log) -> dict[str, Any]:
    """(g): the compiled loop with ``los`` and ``backstepping`` (B = 1000, one thread), NMPC's solve times."""
    out: dict[str, Any] = {"engine": []}
    for law in ("los", "backstepping"):
        row = measure_engine(1000, 1, "numba", False, repeat, law=law)
        log(f"  {row.label}: {row.steps_per_s / 1e6:.2f} M run-steps/s")
        out["engine"].append(row)
    out["nmpc"] = [measure_nmpc_closed_loop("codegen", None, log),
                   measure_nmpc_closed_loop("codegen", "datasets/actuators/remus-limits.toml", log),
                   measure_nmpc_closed_loop("casadi", None, log, duration=5.0)]
    try:
        out["ipopt"] = measure_nmpc_ipopt(log)
    except Exception as exc:  # pragma: no cover - a missing plugin
        log(f"  nmpc ipopt failed: {type(exc).__name__}: {exc}")
    return out


def measure_run_all_laws(tmp: Path, repeat: int, log) -> list[Row]:
    """``bench run --all --no-recordings --no-report`` with the paper suite's four original laws only (warm)."""
    laws = ("smc", "smc-corrected", "smc-ashrafiuon", "lqr")
    best = None
    for k in range(repeat + 1):  # the first run warms the caches (compiled loops, LQR designs)
        out = tmp / f"runall4-{k}"
        args = ["run", "--all", *(a for n in laws for a in ("--controller", n)), "--out", str(out / "runs"),
                "--reports-dir", str(out / "reports"), "-q", "--no-recordings", "--no-report"]
        r = run_subprocess(_bench_cmd(*args))
        if k > 0 and (best is None or r["wall"] < best["wall"]):
            best = r
    m = best["meter"]
    summary = next((ln.strip() for ln in best["stdout"].splitlines() if " runs in " in ln), "")
    log(f"  bench run --all (four original laws) --no-recordings --no-report: {best['wall']:.2f} s")
    return [Row("(c) `bench run --all` --no-recordings --no-report, the four original laws, whole process (warm)",
                best["wall"], 48, best["peak_rss"], note=f"it printed: {summary}", cpu=m.cpu, others=m.others)]


# ---------------------------------------------------------------------------
# the command
# ---------------------------------------------------------------------------
SECTIONS = ("compile", "engine", "solve-ivp", "run-all", "sweep", "dask", "peers")


def run_perf(args: argparse.Namespace) -> int:
    """``bench perf`` with its parsed options (:mod:`bench.cli.perf`): measure, print, write ``perf.md``."""
    from bench.errors import InputError

    if args.quick:
        args.repeat, args.solve_ivp_runs = 1, min(args.solve_ivp_runs, 2)
        args.sweep_runs, args.large_sweep_runs, args.dask_runs = 200, 1_000, 80
    for opt in ("repeat", "solve_ivp_runs", "sweep_runs", "large_sweep_runs", "dask_runs"):
        if getattr(args, opt) < 1:
            raise InputError(f"option '--{opt.replace('_', '-')}': found {getattr(args, opt)!r}, "
                             "expected a positive integer")

    def log(msg: str) -> None:
        print(msg, flush=True)

    import numba

    cores = os.cpu_count() or 1
    from bench.logs.manifest import git_state

    git = git_state()
    source = (git.get("source_commit") or "")[:12]
    dirty = " with uncommitted changes" if git.get("source_dirty") else ""
    info = {"source": f"the source of commit {source}{dirty}" if source else "a source tree outside git",
            "cpu": _cpu_name(), "cores": cores,
            "python": platform.python_version(), "numpy": np.__version__, "numba": numba.__version__,
            "layer": "?", "load_start": _load(), "quick": args.quick, "repeat": args.repeat}
    log(f"bench perf on {info['cpu']}, {cores} cores, load {info['load_start']}")
    rows: list[Row] = []
    res: dict[str, Any] = {}
    profiles: dict[str, str] = {}
    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="auv-bench-perf-") as tmp_name:
        tmp = Path(tmp_name)
        if "compile" not in args.skip:
            log("(f) compile time")
            res["compile"] = measure_compile(tmp, log)
        if "solve-ivp" not in args.skip:
            log("(a) solve_ivp loops")
            res["solve_ivp"] = measure_solve_ivp(args.solve_ivp_runs, log)
            rows += res["solve_ivp"]
        if "engine" not in args.skip:
            log("(b) engine")
            for B, threads, engine, keep, dur in ((1, 1, "numba", True, DURATION), (48, 1, "numba", True, DURATION),
                                                  (48, None, "numba", True, DURATION),
                                                  (1000, 1, "numba", False, DURATION),
                                                  (1000, None, "numba", False, DURATION),
                                                  (1000, None, "numba", True, DURATION),
                                                  (1, None, "numpy", True, 1.0), (48, None, "numpy", True, 1.0),
                                                  (1000, None, "numpy", False, 1.0)):
                row = measure_engine(B, threads, engine, keep, args.repeat if engine == "numba" else 1, dur)
                rows.append(row)
                res[("engine", engine, B, threads, keep)] = row
                log(f"  {row.label}: {row.wall:.3f} s, {row.steps_per_s / 1e6:.2f} M run-steps/s, "
                    f"{row.ms_per_run:.2f} ms per run, peak {_mb(row.memory)}, other load {row.others:.2f} cores")
            for plant in ("remus-prestero",):  # issue 12: the finned plant, its allocation and a current
                row = measure_engine(1000, 1, "numba", False, args.repeat, DURATION, plant=plant)
                rows.append(row)
                res[("engine", "numba", 1000, 1, False, plant)] = row
                log(f"  {row.label}: {row.wall:.3f} s, {row.steps_per_s / 1e6:.2f} M run-steps/s, "
                    f"{row.ms_per_run:.2f} ms per run, peak {_mb(row.memory)}, other load {row.others:.2f} cores")
            with contextlib.suppress(Exception):
                info["layer"] = numba.threading_layer()
            key = ("engine", "numba", 1000, 1, False)
            res["breakdown"] = engine_breakdown(log)
            if res[key].steps_per_s < TARGETS["engine_b1000_1core"]:
                profiles["engine, B = 1000, one core"] = _profile_call(
                    lambda: measure_engine(1000, 1, "numba", False, 1, 3.0))
        if "solve_ivp" in res and "engine" not in args.skip:
            e = res[("engine", "numba", 1000, 1, False)].ms_per_run
            if min(r.ms_per_run / e for r in res["solve_ivp"]) < TARGETS["speedup_vs_solve_ivp"]:
                from bench import registry
                from controllers.smc import PaperSMC
                from plants.remus import PAPER

                def one():
                    ctrl = PaperSMC()
                    solve_ivp_continuous(ctrl, registry.cases.get("circle"), registry.disturbances.get("sinusoidal"),
                                         PAPER, 1e-6, 1e-9)
                a1 = [r for r in res["solve_ivp"] if r.label.startswith("(a1)")]
                evals = ", ".join(f"{np.mean(r.extra['nfev']):,.0f} ({r.label.split('RK45 ')[1]})" for r in a1)
                per_eval = [1e3 * r.ms_per_run / np.mean(r.extra["nfev"]) for r in a1]
                engine_ns = e * 1e6 / STEPS_PER_RUN
                profiles["solve_ivp loop (a1) against the engine: evaluations, not their cost"] = "\n".join([
                    f"RHS evaluations per 30 s run, RK45 on the continuous loop: {evals}: adaptive steps of "
                    f"{6e3 * DURATION / np.mean(a1[0].extra['nfev']):.0f} and "
                    f"{6e3 * DURATION / np.mean(a1[-1].extra['nfev']):.0f} ms (6 evaluations per step);",
                    "the engine, by the benchmark's definition (fixed 1 ms, ZOH): 30,000 law and 120,000 plant "
                    f"evaluations (RK4), {150_000 / np.mean(a1[-1].extra['nfev']):.0f}x to "
                    f"{150_000 / np.mean(a1[0].extra['nfev']):.0f}x more;",
                    f"cost: one solve_ivp evaluation (one law, plant and disturbance evaluation, in Python on numpy "
                    f"scalars, plus the solver's work) {per_eval[0]:.0f} us; one whole engine run-step (one law, "
                    f"four plant and six disturbance evaluations) {engine_ns:.0f} ns, {1e3 * per_eval[0] / engine_ns:,.0f}x "
                    "less.",
                    "The compiled loop is bound by libm (sin, cos, tanh: see 'Where the compiled loop's time goes'); "
                    "a 50x ratio to an adaptive continuous-time solve would need the engine to take fewer steps, "
                    "i.e. a different benchmark (the sampled-data loop, a2, is the same closed loop)."])
                profiles["solve_ivp loop (a1), one run (circle x sinusoidal, rtol 1e-6), by own time"] = \
                    _profile_call(one, 14, "tottime")
        if "run-all" not in args.skip:
            log("(c) bench run --all")
            res["matrix"] = measure_matrix_simulation(args.repeat)
            log(f"  simulation alone: {res['matrix'].wall:.3f} s")
            run_rows, prof = measure_run_all(tmp, min(args.repeat, 2), log)
            res["run_all_nolog"], res["run_all_full"] = run_rows
            res["run_all_four"] = measure_run_all_laws(tmp, min(args.repeat, 2), log)[0]
            rows += [res["matrix"], *run_rows, res["run_all_four"]]
            profiles |= prof
        if "peers" not in args.skip:
            log("(g) the peers: los, backstepping, nmpc")
            res["peers"] = measure_peers(args.repeat, log)
            rows += res["peers"]["engine"]
        if "sweep" not in args.skip:
            log("(d) sweeps")
            res["sweep"] = measure_sweep(tmp, args.sweep_runs, DURATION, cores, log)
            res["sweep_mem_small"] = measure_sweep(tmp, args.sweep_runs, 3.0, cores, log)
            res["sweep_mem_large"] = measure_sweep(tmp, args.large_sweep_runs, 3.0, cores, log)
            rows += [res["sweep"], res["sweep_mem_small"], res["sweep_mem_large"]]
        if "dask" not in args.skip:
            log("(e) dask")
            res["dask1"] = measure_dask(tmp, args.dask_runs, 1, log)
            res["dask2"] = measure_dask(tmp, args.dask_runs, 2, log)
            rows += [res["dask1"], res["dask2"]]
    info["load_end"] = _load()
    info["total"] = time.perf_counter() - t_start
    text = render(info, rows, res, profiles)
    print()
    print(text)
    from bench.logs.atomic import atomic_write_text

    path = Path(args.reports_dir) / "perf.md"
    atomic_write_text(path, text)
    print(f"written to {path}")
    return 0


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
    if "breakdown" in res:
        L += ["## Where the compiled loop's time goes", "",
              "CPU time per run-step (one thread, B = 300, 3 s runs, metrics only), with the paper's law and with "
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
    L += ["## Targets (issue 6)", "", "| target | measured | met |", "|---|---|---|"]

    def target(name: str, measured: str, ok: bool) -> None:
        L.append(f"| {name} | {measured} | {'yes' if ok else '**no**'} |")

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
        r = res["run_all_nolog"]
        every = f" (every registered law: {r.runs} runs; issue 6 set it for the four original laws' 48)"
        target("`bench run --all --no-recordings --no-report` whole process <= 2 s" + every, f"{r.wall:.2f} s",
               r.wall <= 2)
        r = res["run_all_full"]
        target("`bench run --all` end to end (MCAP, .rrd, tables, figures) <= 10 s" + every, f"{r.wall:.2f} s",
               r.wall <= 10)
    if "sweep" in res:
        r = res["sweep"]
        target(f"{r.runs:,}-run sweep (one controller, one case) <= 60 s on {info['cores']} cores",
               f"{r.wall:.1f} s", r.wall <= 60 and r.runs >= 10_000)
        target(f"{r.runs:,}-run sweep peak memory < 2 GB", _mb(r.memory), r.memory < TARGETS["sweep_memory"])
        small, large = res["sweep_mem_small"], res["sweep_mem_large"]
        target(f"{large.runs:,}-run sweep's memory no larger than the {small.runs:,}-run one's (3 s runs)",
               f"{_mb(large.memory)} vs {_mb(small.memory)}", large.memory <= small.memory * 1.05)
    if "solve_ivp" in res and key in res:
        e = res[key].ms_per_run
        for r in res["solve_ivp"]:
            target(f">= 50x faster per run than the solve_ivp loop at B = 1000: {r.label[:4]} "
                   f"{r.label.split('RK45 ')[-1]}", f"{r.ms_per_run / e:,.0f}x", r.ms_per_run / e >= 50)
    if "dask1" in res:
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
    L.append("")
    if profiles:
        L += ["## Profiles of the misses", "", "cProfile, the top entries; paths relative to the repository.", ""]
        for name, text in profiles.items():
            L += [f"### {name}", "", "```", text, "```", ""]
    return "\n".join(L)
