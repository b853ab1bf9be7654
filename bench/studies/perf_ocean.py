"""``bench perf``'s row of the compiled loop on the suite ``ocean`` (issue 21: navigation, waves, the propeller
map and the envelope on), one of :data:`bench.studies.perf_engine.EXTRA_ROW_MODULES`.

The measurement is :func:`bench.sim.ocean_perf.ocean_engine_rate` (B runs of the ocean missions on one
thread, metrics only); the row reports it as the engine rows do, wall and CPU scaled to 30 s runs at 1 ms
steps, so its run-steps per second sit beside theirs (target: at least 3 M per core, issue 21 section 5).
"""

from __future__ import annotations

from bench.studies.perf_measure import STEPS_PER_RUN, Row

__all__ = ["rows"]


def rows(repeat: int, quick: bool, log) -> list[Row]:
    """One row: B = 1000 runs (300 with ``quick``) of 30 s (1 s), one thread."""
    from bench.sim.ocean_perf import ocean_engine_rate

    B, duration = (300, 1.0) if quick else (1000, 30.0)
    r = ocean_engine_rate(B=B, threads=1, duration=duration, repeat=repeat)
    scale = r["runs"] * STEPS_PER_RUN / max(r["run_steps"], 1)  # the steps the runs took, as 30 s runs at 1 ms
    stopped = {k: v for k, v in r["statuses"].items() if k != "ok"}
    note = (f"measured on {duration:g} s runs, scaled to 30 s" if duration != 30.0 else "") + (
        "; stopped early: " + ", ".join(f"{v} {k}" for k, v in sorted(stopped.items())) if stopped else "")
    log(f"  ocean row: {r['steps_per_s'] / 1e6:.2f} M run-steps/s wall, {r['cpu_steps_per_s'] / 1e6:.2f} M per "
        "CPU-second")
    return [Row(r["label"], r["wall"] * scale, r["runs"], note=note.lstrip("; "), cpu=r["cpu"] * scale,
                others=float("nan"))]  # the other load is not metered here
