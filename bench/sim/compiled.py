"""The compiled stepping loop's assembly: rendered from its template, written to the cache, compiled by numba.

:mod:`bench.sim.engine` runs the loop (:func:`~bench.sim.engine.run_numba`,
:func:`~bench.sim.engine.run_hybrid`); here is how it is built. The template
:mod:`bench.sim.loop_template` (:data:`TEMPLATE_PATH`) is specialised by
:func:`_render` for a law's numbers of integrator states, signals and kernel
arguments and for the plant's kernels; :func:`compiled_loop` and
:func:`compiled_external_loop` write it to the cache folder (:func:`cache_dir`)
under a name that hashes every source file the compiled code depends on and
compile it with ``cache=True``; :func:`jit_function` compiles a plain elementwise
function (a plant's, a law's kernel) and what it calls; :func:`_loop_args` and
:func:`_dispatch` hand a :class:`~bench.sim.batch.BatchInput` to the loop.
Re-exported by :mod:`bench.sim.engine`.
"""

from __future__ import annotations

import hashlib
import inspect
import math
import os
import re
import sys
import threading
import types
from pathlib import Path
from typing import Any

import numpy as np

from bench.scenarios.disturbances import channel_kernel
from bench.scenarios.operation import IDEAL
from bench.scenarios.references import reference_vector
from bench.sim.actuators import actuator_step, actuators_step
from bench.sim.batch import N_ACC, N_BASE_COLUMNS, BatchInput, BatchOutput, surge_signal_index
from bench.sim.navigation import NAV_COLUMNS, dead_reckon, fix_update
from bench.sim.noise import measure, water_velocity
from bench.plants.base import Plant
from bench.plants.remus import REMUS_3DOF

__all__ = ["KernelRuntimeError", "TEMPLATE_PATH", "cache_dir", "compiled_external_loop", "compiled_loop",
           "jit_function", "numba_available"]

#: The compiled loop's template: valid Python, tagged lines replaced by :func:`_render`.
TEMPLATE_PATH = Path(__file__).with_name("loop_template.py")

#: Bump to invalidate every compiled loop (the template's hash does this too).
_ENGINE_VERSION = "4"
_NOT_JITTED_PREFIXES = ("numpy", "numba", "math", "builtins", "scipy")


def numba_available() -> bool:
    try:
        import numba  # noqa: F401
    except ImportError:  # pragma: no cover - numba is a dependency
        return False
    return True


def cache_dir() -> Path:
    """Where generated loops (and numba's cache beside them) live."""
    env = os.environ.get("AUV_BENCH_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "auv-bench"


_SCALAR_NP: types.ModuleType | None = None
_HELPERS: dict[str, Any] = {}
_LOCK = threading.RLock()


def _helpers() -> dict[str, Any]:
    """``_f`` (a kernel output as a float; 0-d arrays too) and the scalar ``where``."""
    if _HELPERS:
        return _HELPERS
    import numba
    from numba import types as nt
    from numba.extending import overload

    def _f(v):  # pragma: no cover - replaced by the overload under numba
        return float(v)

    @overload(_f, jit_options={"error_model": "numpy"})
    def _f_impl(v):
        if isinstance(v, nt.Array):
            return lambda v: float(v.item())
        return lambda v: float(v)

    def where(c, a, b):  # pragma: no cover - replaced by the overload under numba
        return np.where(c, a, b)

    @overload(where, jit_options={"error_model": "numpy"})
    def _where_impl(c, a, b):
        if isinstance(c, nt.Array) or isinstance(a, nt.Array) or isinstance(b, nt.Array):
            return lambda c, a, b: np.where(c, a, b)
        return lambda c, a, b: a if c else b

    _HELPERS.update(_f=_f, where=where, numba=numba)
    return _HELPERS


def _scalar_numpy() -> types.ModuleType:
    """``numpy`` as seen by compiled kernels: ``np.where`` on scalars returns a scalar.

    (numba's ``np.where(c, a, b)`` returns a 0-d array for scalar arguments, an
    allocation per call.)
    """
    global _SCALAR_NP
    if _SCALAR_NP is None:
        mod = types.ModuleType("numpy")
        # numpy's namespace as loaded (dir(np) would import its lazy submodules, ~0.1 s); the rest on demand
        mod.__dict__.update({k: v for k, v in np.__dict__.items() if not k.startswith("__")})
        mod.__getattr__ = lambda name: getattr(np, name)  # PEP 562: a lazy submodule (np.linalg, ...) when asked
        mod.where = _helpers()["where"]
        _SCALAR_NP = mod
    return _SCALAR_NP


def _call_graph(func: types.FunctionType, seen: dict | None = None) -> dict[Any, types.FunctionType]:
    """Every plain Python function ``func`` reaches through its globals (itself included)."""
    seen = {} if seen is None else seen
    if func in seen:
        return seen
    seen[func] = func
    codes = [func.__code__]
    names: set[str] = set()
    while codes:
        code = codes.pop()
        names.update(code.co_names)
        codes.extend(c for c in code.co_consts if isinstance(c, types.CodeType))
    for name in sorted(names):
        obj = func.__globals__.get(name)
        if isinstance(obj, types.FunctionType) and not (obj.__module__ or "").startswith(_NOT_JITTED_PREFIXES):
            _call_graph(obj, seen)
    return seen


_JITTED: dict[Any, Any] = {}


def jit_function(func):
    """A numba-compiled copy of the elementwise ``func`` and of every plain function it calls.

    The copies see ``numpy`` through :func:`_scalar_numpy` and use numpy's
    floating-point error model (division by zero gives inf or NaN, as in the
    numpy loop, instead of raising). Already-compiled dispatchers are returned
    as they are.
    """
    import numba

    if isinstance(func, numba.core.registry.CPUDispatcher):
        return func
    with _LOCK:
        if func in _JITTED:
            return _JITTED[func]
        graph = _call_graph(func)
        copies: dict[Any, Any] = {}
        np_scalar = _scalar_numpy()
        for f in graph:
            g = dict(f.__globals__)
            for k, v in g.items():
                if v is np:
                    g[k] = np_scalar
            new = types.FunctionType(f.__code__, g, f.__name__, f.__defaults__, f.__closure__)
            new.__qualname__ = f.__qualname__
            new.__module__ = f.__module__
            copies[f] = (new, g)
        for f, (new, g) in copies.items():
            _JITTED[f] = numba.njit(error_model="numpy")(new)
        for f, (new, g) in copies.items():
            for name, value in list(g.items()):
                if isinstance(value, types.FunctionType) and value in copies:
                    g[name] = _JITTED[value]
        return _JITTED[func]


def _source_key(funcs) -> str | None:
    """A hash of the contents of every source file the functions come from, wherever it lies (a second clone, an
    installed wheel: the same sources give the same loop and reuse its compiled code); None if one has none (no
    caching)."""
    h = hashlib.sha256()
    files = set()
    for f in funcs:
        if getattr(f, "__closure__", None):
            return None
        try:
            files.add(inspect.getsourcefile(f))
        except TypeError:
            return None
    if None in files:
        return None
    digests = []
    for path in files:
        try:
            digests.append(hashlib.sha256(Path(path).read_bytes()).hexdigest())
        except OSError:
            return None
    for d in sorted(digests):
        h.update(d.encode())
    return h.hexdigest()


_TAG = re.compile(r"^(?P<indent> *)(?P<code>.*?)\s*# @(?P<name>[A-Z_]+)@$")
_STAR = re.compile(r", \*(?P<name>[A-Z]+)_ARGS\b")


def _render(n_states: int, n_signals: int, n_args: int, n_p: int = 9, alloc: bool = False, forces: bool = False,
            still_water: bool = True, external: bool = False, water: bool = False, surge: int | None = None,
            power: bool = False) -> str:
    """The template (:data:`TEMPLATE_PATH`) specialised: a law with ``n_states`` integrator states,
    ``n_signals`` signals and ``n_args`` kernel arguments, on a plant of ``n_p`` coefficients with an
    allocation (``alloc``: its ``ALLOC`` kernel) and a force map (``forces``: ``FORCES``), or without
    (:mod:`bench.plants.base`; with neither the plant is direct); ``still_water``: the plant has a still-water
    kernel (``RHS_SW``), which batches without a current step. ``external``: the law is not
    compiled (a ``compute()`` law, :func:`run_hybrid`): its output at each sample is the row ``O[i]``
    (``tau_u, tau_r``, its signals, the singular flag, the measured surge speed), no integrator
    states, no arguments, and its number of signals is read from ``O`` (``n_signals`` is ignored).
    ``water``: the law measures the velocity through the water (``WATER``, in a current);
    ``surge``: the index of the law's ``u_water`` signal, which the allocation then divides by instead of the
    measured ``u`` (an external law's row ``O[i]`` carries the surge already).

    What a batch sets at run time is not specialised, so one loop serves all: the reference's number of
    pieces (``R``'s rows), a current or none (``cur_on``), navigation or none (``nav_on``: its columns
    :data:`~bench.sim.navigation.NAV_COLUMNS` come after the plant's, the signals' after them)."""
    if external:
        n_states = n_args = n_signals = 0
        water, surge = False, None
    direct = not (alloc or forces)
    n_extra = 0 if direct else 5 + int(power)  # the power column (``POWER``, W) after tau_v
    nav0 = N_BASE_COLUMNS + n_extra  # first navigation column (with navigation)
    sig0 = f"{nav0} + nvc"  # first signal column: after the navigation's columns when there are some
    nav_values = ("px", "py", "psi_nav", "math.hypot(px - x0, py - x1)")
    assert len(nav_values) == len(NAV_COLUMNS)
    star = {"Z": [f"z{j}" for j in range(n_states)], "A": [f"a{j}" for j in range(n_args)],
            "P": [f"p{j}" for j in range(n_p)]}
    extra = ("al_u", "al_r", "au1", "ar1", "fv", "pw")
    p_args = "".join(f", p{j}" for j in range(n_p))
    stage = "psi, u, v, r, a_1, a_2, d_1, d_2"
    out_signals = (["sgv = np.zeros(O.shape[1] - 4)"] if external else [f"sg{j} = 0.0" for j in range(n_signals)])

    def signals(dest: str) -> list[str]:
        if external:  # as many as the law's row carries
            return ["for q in range(sgv.shape[0]):", f"    {dest.format(col=f'{sig0} + q')} = sgv[q]"]
        return [f"{dest.format(col=f'{sig0} + {j}')} = sg{j}" for j in range(n_signals)]

    def extras(dest: str) -> list[str]:
        return ([f"{dest.format(col=N_BASE_COLUMNS + j)} = {v}" for j, v in enumerate(extra[:n_extra])]
                + ["if nav_on:"] + [f"    {dest.format(col=nav0 + j)} = {v}" for j, v in enumerate(nav_values)])

    generated = {
        "RHS_BODY": ["if cur_on:", f"    return RHS({stage}, c_x, c_y, cd_x, cd_y{p_args})",
                     f"return RHS_SW({stage}{p_args})"] if still_water else None,
        "NAV_COLS": [f"nvc = {len(NAV_COLUMNS)} if nav_on else 0"],
        "Z_LOAD": [f"z{j} = Z0[{j}, i]" for j in range(n_states)],
        "A_LOAD": [f"a{j} = A[{j}, i]" for j in range(n_args)],
        "P_LOAD": [f"p{j} = P[{j}, i]" for j in range(n_p)],
        "OUT_INIT": [f"zd{j} = 0.0" for j in range(n_states)] + out_signals,
        "OUT_LOAD": (["for q in range(sgv.shape[0]):", "    sgv[q] = _f(o[2 + q])", "sing = bool(o[O.shape[1] - 2])"]
                     if external else
                     [f"zd{j} = _f(o[{2 + j}])" for j in range(n_states)]
                     + [f"sg{j} = _f(o[{2 + n_states + j}])" for j in range(n_signals)]
                     + [f"sing = bool(o[{2 + n_states + n_signals}])"]),
        "ALLOCATE": [f"al_u, al_r = ALLOC(tu, tr, {'y3' if surge is None else f'sg{surge}'}{p_args})"] if alloc
        else ["al_u = tu; al_r = tr"],
        "WATER_MEAS": ["if cur_on:", "    m3, m4 = WATER(x2, x3, x4, C[i, k, 0], C[i, k, 1])", "else:",
                       "    m3 = x3; m4 = x4"] if water else None,
        "FORCES": ([f"fu, fr, fv = FORCES(x3, x4, x5, au1, ar1{p_args})"] if forces else ["fu = au1; fr = ar1; fv = 0.0"])
        + ([f"pw = _f(POWER(x3, x4, x5, au1, ar1{p_args}))"] if power else []),
        "LAST_EXTRA": extras("last[i, {col}]"),
        "TRACE_EXTRA": extras("trace[i, {col}, n]"),
        "LAST_SIGNALS": signals("last[i, {col}]"),
        "TRACE_SIGNALS": signals("trace[i, {col}, n]"),
        "Z_STEP": [f"z{j} = z{j} + Ts * zd{j}" for j in range(n_states)],
        "KERNEL_CALL": ["o = O[i]"] if external else None,  # None: the line as written (its stars expanded)
        "EXTERNAL_MEAS": ["y3 = o[O.shape[1] - 1]"] if external else [],  # the surge speed the law saw
    }
    out = []
    for line in TEMPLATE_PATH.read_text().splitlines():
        line = _STAR.sub(lambda mo: "".join(f", {v}" for v in star[mo["name"]]), line)
        tag = _TAG.match(line)
        if tag is None:
            out.append(line)
            continue
        lines = generated[tag["name"]]
        lines = [tag["code"]] if lines is None else (lines or ["pass"])
        out.extend(tag["indent"] + text for text in lines)
    header = (
        "# Generated by bench/sim/compiled.py from bench/sim/loop_template.py: the compiled stepping loop for\n"
        + ("# a law outside the loop (its output and signals given at each sample) on a\n" if external else
           f"# one controller kernel ({n_states} integrator states, {n_signals} signals, {n_args} arguments) on a\n")
        + f"# plant of {n_p} coefficients (allocation: {alloc}, force map: {forces}, still-water kernel: "
        f"{still_water}); any reference,\n# with or without a current and navigation"
        + ("; the law measures the velocity through the water" if water else "")
        + (f"; the allocation divides by its signal {surge}" if surge is not None else "") + ".\n"
        "# Do not edit; delete the folder to force a recompilation.\n"
    )
    return header + "\n".join(out) + "\n"


_LOOPS: dict[tuple, dict[str, Any]] = {}


def compiled_loop(controller, n_args: int, plant: Plant = REMUS_3DOF, n_p: int | None = None,
                  water: bool = False) -> dict[str, Any]:
    """The compiled loops (``run_serial``, ``run_parallel``) for ``controller``'s kernel on ``plant``.

    ``n_p``: the number of plant coefficients (default: the plant's default
    parameter set's); ``water``: the law measures the velocity through the water
    (:attr:`BatchInput.water`); a law that publishes a ``u_water`` signal has
    its allocation divide by it (:func:`allocation_surge`). One loop serves every
    reference, batches with and without a current and with and without navigation
    (:func:`_render`). Returns
    ``{"serial": dispatcher, "parallel": dispatcher, "cached":
    bool, "path": str | None}``. Compilation happens on the first call of a
    dispatcher (and is then loaded from numba's on-disk cache in later
    processes when ``cached``).
    """
    kernel = type(controller).kernel
    kernel = getattr(kernel, "__func__", kernel)  # staticmethod objects on old Pythons
    n_states, n_signals = len(controller.state_names), len(controller.signal_names)
    return _loops(kernel, n_states, n_signals, n_args, plant, n_p, bool(water), surge_signal_index(controller))


def compiled_external_loop(plant: Plant = REMUS_3DOF, n_p: int | None = None) -> dict[str, Any]:
    """The compiled loops for a law that is not compiled (:func:`run_hybrid`): one per plant, for any number of
    signals (the row ``O[i]`` carries them)."""
    return _loops(None, 0, 0, 0, plant, n_p)


def _loops(kernel, n_states: int, n_signals: int, n_args: int, plant: Plant, n_p: int | None,
           water: bool = False, surge: int | None = None) -> dict[str, Any]:
    """Render, write to the cache folder, and compile the loops of :func:`compiled_loop` (``kernel``) or of
    :func:`compiled_external_loop` (``kernel`` None)."""
    import numba

    external = kernel is None
    if n_p is None:
        n_p = len(plant.params().coefficients())
    plant_funcs = [plant.kernel, plant.still_water, plant.allocate, plant.forces, plant.power]
    if external:
        water, surge = False, None  # an external law's measurement and surge are computed in Python
    key = (kernel, n_states, n_signals, n_args, n_p, water, surge, *plant_funcs)
    with _LOCK:
        if key in _LOOPS:
            return _LOOPS[key]
        py_kernel = None if external else getattr(kernel, "py_func", kernel)
        graph = ({reference_vector, channel_kernel, actuators_step, actuator_step, measure, dead_reckon, fix_update}
                 | set(_call_graph(water_velocity)))
        if not external:
            graph |= set(_call_graph(py_kernel))
        for f in plant_funcs:
            if f is not None:
                graph |= set(_call_graph(getattr(f, "py_func", f)))
        cacheable = external or isinstance(py_kernel, types.FunctionType)
        src_key = _source_key(list(graph) + [sys.modules[__name__], sys.modules["bench.sim.batch"]]) if cacheable else None
        source = _render(n_states, n_signals, n_args, n_p, plant.allocate is not None, plant.forces is not None,
                         plant.still_water is not None, external, water, surge, plant.power is not None)
        namespace: dict[str, Any] = {
            "np": np, "math": math, "prange": numba.prange,
            "RHS": jit_function(plant.kernel), "REF": jit_function(reference_vector), "CHAN": jit_function(channel_kernel),
            "ACT": jit_function(actuators_step), "MEAS": jit_function(measure), "_f": _helpers()["_f"],
            "WATER": jit_function(water_velocity), "DR": jit_function(dead_reckon), "NAVFIX": jit_function(fix_update),
        }
        if not external:
            namespace["KERNEL"] = jit_function(kernel)
        if plant.still_water is not None:
            namespace["RHS_SW"] = jit_function(plant.still_water)
        if plant.allocate is not None:
            namespace["ALLOC"] = jit_function(plant.allocate)
        if plant.forces is not None:
            namespace["FORCES"] = jit_function(plant.forces)
        if plant.power is not None:
            namespace["POWER"] = jit_function(plant.power)
        label = "external" if external else py_kernel.__name__
        path: Path | None = None
        if src_key is not None:
            who = "external" if external else f"{py_kernel.__module__}.{py_kernel.__qualname__}"
            ident = "|".join([_ENGINE_VERSION, numba.__version__, np.__version__, sys.version, who, plant.name,
                              str(key[1:7]), src_key, source])
            digest = hashlib.sha256(ident.encode()).hexdigest()[:20]
            path = cache_dir() / "engine" / f"loop_{label}_{digest}.py"
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                if not path.exists() or path.read_text() != source:
                    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
                    tmp.write_text(source)
                    os.replace(tmp, path)
            except OSError:
                path = None
        # A real module (in sys.modules, with a file), so numba can cache it and rebuild it from the cache.
        modname = f"auv_bench_engine_{path.stem}" if path else f"auv_bench_engine_uncached_{len(_LOOPS)}"
        module = types.ModuleType(modname)
        module.__file__ = str(path) if path else None
        module.__dict__.update(namespace)
        sys.modules[modname] = module
        exec(compile(source, str(path) if path else f"<{modname}>", "exec"), module.__dict__)
        namespace = module.__dict__
        cache = path is not None
        opts = {"error_model": "numpy", "nogil": True}
        namespace["plant_rhs"] = numba.njit(**opts)(namespace["plant_rhs"])
        namespace["run_one"] = numba.njit(**opts)(namespace["run_one"])
        loops = {
            "serial": numba.njit(cache=cache, **opts)(namespace["run_serial"]),
            "parallel": numba.njit(cache=cache, parallel=True, **opts)(namespace["run_parallel"]),
            "cached": cache,
            "path": str(path) if path else None,
        }
        _LOOPS[key] = loops
        return loops


def _kernel_args(controller, B: int) -> np.ndarray:
    args = np.asarray(controller.kernel_args(), dtype=float)
    if args.ndim == 1:
        args = np.repeat(args[:, None], B, axis=1)
    if args.ndim != 2 or args.shape[1] != B:
        raise ValueError(f"{controller.name}: kernel_args() has shape {args.shape}, expected (n_args,) or (n_args, {B})")
    return np.ascontiguousarray(args)


class KernelRuntimeError(RuntimeError):
    """The compiled loop raised while running (the numpy loop then records the run as an ``error``)."""


def _loop_args(inp: BatchInput, out: BatchOutput, A: np.ndarray, measure_in_loop: bool = True) -> list:
    """The arguments of a compiled loop (``run_serial``/``run_parallel``) for ``inp``, writing into ``out``;
    the last five (``k_begin, k_end, external, S, O``) are those of a whole run of a compiled law."""
    B = inp.B
    trace = out.trace if out.trace is not None else np.zeros((1, 1, 1))
    acc = out.acc if out.acc is not None else np.zeros((1, N_ACC))
    band, ss_window = inp.metrics if inp.metrics is not None else (0.0, 0.0)
    f64 = lambda a: np.ascontiguousarray(a, dtype=np.float64)  # noqa: E731
    act_on, noise_on = inp.AC is not None, inp.N is not None and measure_in_loop
    AC = f64(inp.AC) if act_on else np.repeat(IDEAL.coefficients()[:, None], B, axis=1)  # read, never stepped
    NZ = f64(inp.N) if noise_on else np.zeros((1, 1, 6))
    cur_on = inp.C is not None
    CC = f64(inp.C) if cur_on else np.zeros((1, 1, 2))
    env = inp.plant.envelope
    nav = inp.nav
    return [f64(inp.X0), f64(inp.Z0), f64(inp.R), f64(inp.D), f64(inp.P), A, AC, act_on, NZ, noise_on,
            CC, cur_on, int(inp.hold), int(inp.n_ctrl), float(inp.Tc), float(inp.dt), int(inp.m), int(inp.log_every),
            float(inp.error_bound), env is not None, float(env[0]) if env else 0.0, float(env[1]) if env else 0.0,
            bool(inp.keep_trace), inp.metrics is not None,
            float(band), float(inp.duration - ss_window - 1e-9),
            out.code, out.t_end, out.err_stop, out.n_rows, trace, out.last, out.stats, acc,
            nav is not None, f64(nav.NB) if nav is not None else np.zeros((1, 4)),
            f64(nav.ND) if nav is not None else np.zeros((1, 1, 4)),
            np.array(nav.scalars if nav is not None else (0.0,) * 6, dtype=np.float64),
            0, int(inp.n_ctrl) + 1, False, np.zeros((1, 1)), np.zeros((1, 1))]


def _dispatch(loops: dict[str, Any], args: list, B: int, threads: int | None) -> None:
    """Call the serial or the parallel loop (``threads`` numba threads, default all)."""
    import numba

    n_threads = numba.config.NUMBA_NUM_THREADS if threads is None else max(1, min(int(threads),
                                                                                 numba.config.NUMBA_NUM_THREADS))
    try:
        if n_threads > 1 and B > 1:
            previous = numba.get_num_threads()
            numba.set_num_threads(n_threads)
            old_chunk = numba.set_parallel_chunksize(1)  # elements may stop early: hand them out one by one
            try:
                loops["parallel"](*args)
            finally:
                numba.set_parallel_chunksize(old_chunk)
                numba.set_num_threads(previous)
        else:
            loops["serial"](*args)
    except numba.core.errors.NumbaError:
        raise
    except Exception as exc:
        raise KernelRuntimeError(f"{type(exc).__name__}: {exc}") from exc
