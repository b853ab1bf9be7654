"""The simulation of a planned ``bench run`` (:func:`run_plan`): one batch per law and run length.

Every controller x case x disturbance of the plan, a compiled law's cells in
one call of :func:`bench.sim.harness.simulate_batch`; a law without a
compiled kernel (the NMPC) shares each batch with one spawned worker process
(:func:`main_is_spawn_safe` says when one may start). :mod:`bench.studies.matrix`
re-exports both names.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from bench import registry
from bench.sim.harness import RunResult, simulate_batch, simulate_part

__all__ = ["OFFLOAD_MIN_SECONDS", "main_is_spawn_safe", "run_plan"]

#: A compute()-only law's batch goes half to a worker process only when its runs add up to this many simulated
#: seconds (s): a spawned worker's start-up (imports, the law's build: about 1.3 s of wall and CPU on 2 cores)
#: is more than it saves on shorter batches (a 0.1 s suite run took 3.0 s of CPU with the worker, 1.7 s without).
#: ``AUV_BENCH_WORKERS=1`` shares every such batch whatever its length, ``AUV_BENCH_WORKERS=0`` none.
OFFLOAD_MIN_SECONDS = 30.0


def run_plan(controllers, cases, disturbances, params, settings, progress: bool = True, *, model=None,
             gains: dict[str, dict[str, float]] | None = None,
             warnings: dict[str, list[str]] | None = None, plant=None) -> list[RunResult]:
    """Every controller x case x disturbance; one batch per controller and case duration.

    Each controller is built on ``model`` (its default when None) with
    ``gains[name]`` as overrides; ``warnings[case id]`` is stored in each run's
    ``config["warnings"]``; ``plant`` (default remus-3dof) is passed to
    :func:`bench.sim.harness.simulate_batch`. ``progress``: a progress bar on
    stderr, shown only when stderr is a terminal.

    A law without a compiled kernel (its ``compute()`` runs in Python: the
    NMPC) keeps one core busy while the other idles; on a machine with more
    than one CPU half of each of its batches runs in a worker process
    (spawned, started first so that its start-up overlaps the compiled laws)
    while this process runs the rest, when its runs add up to
    :data:`OFFLOAD_MIN_SECONDS`. Every element of a batch is independent (its own law state, seeded draws per cell), so the runs are
    those of one batch; the order of the results is the plan's. If the
    worker cannot take the work (a law that does not pickle, a worker that
    dies), this process runs it.
    """
    import os

    from tqdm import tqdm

    _blas_without_scipy_linalg()
    gains = gains or {}
    cells = [(c, d) for c in cases for d in disturbances]
    bar = tqdm(total=len(controllers) * len(cells), unit="run", file=sys.stderr, desc="simulating",
               disable=not (progress and sys.stderr.isatty()))
    from bench.studies.sweep import PipeProgress

    ticker = PipeProgress("simulating", len(controllers) * len(cells), on=progress)  # a pipe: a line a minute

    def tick(n: int) -> None:
        bar.update(n)
        ticker.update(n)

    jobs = []  # (cls, cells of one run length)
    for cls in controllers:
        groups: dict[float, list] = {}
        for c, d in cells:
            groups.setdefault(settings.duration or c.duration, []).append((c, d))
        jobs += [(cls, group) for group in groups.values()]

    def build(cls):
        overrides = gains.get(cls.name, {})
        return cls(model=model, **overrides) if model is not None else cls(**overrides)

    plant_name = getattr(plant, "name", None)
    workers = os.environ.get("AUV_BENCH_WORKERS", "")
    min_seconds = 0.0 if workers == "1" else OFFLOAD_MIN_SECONDS
    offload = (os.cpu_count() or 1) > 1 and workers != "0" \
        and (plant is None or (plant_name is not None and registry.plants.get(plant_name) is plant)) \
        and main_is_spawn_safe()
    remote: dict[int, tuple[int, Any]] = {}  # job index -> (elements run here, future of the rest)
    pool = None
    def shared(cls, group) -> bool:  # a compute()-only law's batch long enough to pay for a worker's start-up
        return getattr(cls, "kernel", None) is None and len(group) > 1 and \
            sum(settings.duration or c.duration for c, _ in group) >= min_seconds

    if offload and any(shared(cls, g) for cls, g in jobs):
        import concurrent.futures as cf

        from bench.logs.atomic import spawn_context

        # Ctrl-C does not reach the worker (the terminal sends it to the whole group): this process stops it
        pool = cf.ProcessPoolExecutor(max_workers=1, mp_context=spawn_context())
    batches: list[list[RunResult] | None] = [None] * len(jobs)
    try:
        if pool is not None:
            for j, (cls, group) in enumerate(jobs):
                if shared(cls, group):
                    k = len(group) // 2
                    rest = group[k:]
                    try:
                        fut = pool.submit(simulate_part, cls, gains.get(cls.name, {}), model,
                                          [c for c, _ in rest], [d for _, d in rest], params, settings, plant_name)
                    except Exception:  # noqa: BLE001  (the pool is gone: run it here)
                        continue
                    remote[j] = (k, fut)
        for j, (cls, group) in enumerate(jobs):  # the compiled laws first, while the worker starts
            if j in remote:
                continue
            batches[j] = simulate_batch(build(cls), [c for c, _ in group], [d for _, d in group], params, settings,
                                        plant=plant)
            tick(len(batches[j]))
        for j, (k, fut) in remote.items():
            cls, group = jobs[j]
            here = simulate_batch(build(cls), [c for c, _ in group[:k]], [d for _, d in group[:k]], params, settings,
                                  plant=plant)
            try:
                there = fut.result()
            except Exception:  # noqa: BLE001  (pickling or the worker failed: the same runs, here)
                rest = group[k:]
                there = simulate_batch(build(cls), [c for c, _ in rest], [d for _, d in rest], params, settings,
                                       plant=plant)
            batches[j] = here + there
            tick(len(batches[j]))
    except BaseException:  # an interrupt among them: the worker's batch is not waited for
        if pool is not None:
            for proc in list((getattr(pool, "_processes", None) or {}).values()):
                proc.terminate()
        raise
    finally:
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
    bar.close()
    results: list[RunResult] = []
    for (cls, group), batch in zip(jobs, batches):
        if warnings is not None:
            for r in batch:
                r.config["warnings"] = list(warnings.get(r.case, []))
        results.extend(batch)
    return results


def _blas_without_scipy_linalg() -> None:
    """Load ``scipy.linalg.cython_blas`` (an extension module that imports nothing) by itself, before numba does.

    numba's first compile or cache load checks for BLAS with ``import scipy.linalg.cython_blas``, which runs
    ``scipy/linalg/__init__.py`` first: all of ``scipy.linalg`` and its array-API layer, 0.1-0.2 s of a
    ``bench run``'s start-up that no law uses (none calls BLAS in its kernel). Registered under its own name
    it is the module numba and scipy (``cimport``) find; ``import scipy.linalg`` later loads the package as
    always, and :class:`_BindCythonBlas` makes the module its attribute, as an import of it would have. Nothing
    happens when ``scipy.linalg`` is already loaded, or when the file is not where a wheel puts it (numba then
    imports it its own way).
    """
    name = "scipy.linalg.cython_blas"
    if name in sys.modules or "scipy.linalg" in sys.modules:
        return
    try:
        import importlib.machinery
        import importlib.util

        import scipy

        folder = Path(scipy.__file__).parent / "linalg"
        for suffix in importlib.machinery.EXTENSION_SUFFIXES:
            if (path := folder / f"cython_blas{suffix}").is_file():
                spec = importlib.util.spec_from_file_location(name, path)
                module = importlib.util.module_from_spec(spec)
                spec.loader.exec_module(module)
                sys.modules[name] = module
                sys.meta_path.insert(0, _BindCythonBlas)
                return
    except Exception:  # noqa: BLE001  (numba's own import stands)
        sys.modules.pop(name, None)


class _BindCythonBlas:
    """A one-shot import finder: when ``scipy.linalg`` is imported after :func:`_blas_without_scipy_linalg`,
    its ``cython_blas`` attribute is the module loaded before it (then the finder leaves ``sys.meta_path``)."""

    @classmethod
    def find_spec(cls, name, path=None, target=None):
        if name != "scipy.linalg":
            return None
        import importlib.util

        if cls in sys.meta_path:
            sys.meta_path.remove(cls)
        spec = importlib.util.find_spec(name)
        if spec is None or not hasattr(spec.loader, "exec_module"):
            return spec
        exec_module = spec.loader.exec_module

        def exec_and_bind(module):
            exec_module(module)
            if "scipy.linalg.cython_blas" in sys.modules:
                module.cython_blas = sys.modules["scipy.linalg.cython_blas"]

        spec.loader.exec_module = exec_and_bind
        return spec


def main_is_spawn_safe() -> bool:
    """Whether a spawned worker may start from this process: its main module is not run again there.

    A spawned process imports the parent's main script (not a package's
    ``__main__``, not a notebook or ``python -c``) and so runs its top-level
    code, unless that code sits under ``if __name__ == "__main__":``. The
    ``bench`` console script and pytest guard theirs; a user's script that
    calls :func:`bench.run_matrix` at its top level may not, and then every
    batch runs in this process (the same runs, one core).
    """
    import ast

    main = sys.modules.get("__main__")
    name = getattr(getattr(main, "__spec__", None), "name", None) or ""
    path = getattr(main, "__file__", None)
    if name.endswith("__main__") or not path:
        return True
    try:
        tree = ast.parse(Path(path).read_text())
    except (OSError, SyntaxError, UnicodeDecodeError, ValueError):
        return False
    tests = (ast.unparse(node.test) for node in tree.body if isinstance(node, ast.If))
    return any("__name__" in test and "__main__" in test for test in tests)

