"""Ocean currents: the earth-frame water velocity of each run at the control samples, seeded.

A :class:`bench.scenarios.disturbances.Current` (a disturbance's
``[current]`` table) is turned into the array the engine reads,
``C[i, k] = (c_x, c_y)`` (m/s) at ``t_k = k T_c``, ``k = 0 .. n_ctrl + 1``,
linear in between (:mod:`bench.sim.engine`): ``V_k (cos direction, sin
direction)`` with

* ``V_k = speed`` for a constant current;
* ``V_k = speed + w_k`` for a varying one, ``w`` the first-order Gauss-Markov
  process ``w' = -w / T + sqrt(2 / T) gm_std xi`` (``T = gm_time``, ``xi``
  white), sampled *exactly* on the control grid: ``w_0 ~ N(0, gm_std^2)`` (the
  stationary law), ``w_{k+1} = a w_k + gm_std sqrt(1 - a^2) n_k``, ``a =
  exp(-T_c / T)``, ``n_k`` standard normal. (``V`` may go negative when
  ``gm_std`` is comparable to ``speed``: the flow reverses.)

Seeds and common random numbers, as :mod:`bench.sim.noise`: the normals of a
run come from ``numpy.random.SeedSequence(seed, spawn_key=(h("ocean-current"),
h(case), h(disturbance)[, replicate]))`` driving a ``PCG64`` generator; the
key never holds the controller, so every controller meets the same current;
the first key keeps this stream apart from the measurement noise's. The
normals do not depend on ``gm_std`` or ``gm_time`` (two settings see the same
realisation, rescaled), and row ``k`` is always sample ``k`` (a shorter run sees
the first samples of a longer one).

:func:`current_batch` is what :func:`bench.sim.harness.simulate_batch` calls
when a disturbance of the batch has a current (and no explicit ``currents=``
is given); a batch without one gets ``None``, and the engine then computes
nothing for currents.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from bench.scenarios.disturbances import Current, Disturbance
from bench.sim.noise import run_seed_sequence

__all__ = ["CURRENT_DOMAIN", "current_batch", "current_samples", "current_seed_sequence"]

#: First spawn key of the current's stream (apart from the measurement noise's).
CURRENT_DOMAIN = "ocean-current"


def current_seed_sequence(seed: int, case: str, disturbance: str, replicate: int | None = None):
    """The seed sequence of one run's current (:func:`bench.sim.noise.run_seed_sequence` of :data:`CURRENT_DOMAIN`)."""
    return run_seed_sequence(CURRENT_DOMAIN, seed, case, disturbance, replicate)


def current_samples(current: Current, n_samples: int, control_period: float, seed: int = 0, case: str = "",
                    disturbance: str = "", replicate: int | None = None) -> np.ndarray:
    """The current of one run, shape ``(n_samples, 2)``: ``(c_x, c_y)`` (m/s) at ``t_k = k T_c``."""
    n = int(n_samples)
    speed = np.full(n, float(current.speed))
    if current.varying:
        rng = np.random.Generator(np.random.PCG64(current_seed_sequence(seed, case, disturbance, replicate)))
        z = rng.standard_normal(n)
        a = math.exp(-control_period / current.gm_time)
        b = math.sqrt(1.0 - a * a)
        w = np.empty(n)
        w[0] = current.gm_std * z[0]
        for k in range(1, n):
            w[k] = a * w[k - 1] + current.gm_std * b * z[k]
        speed = speed + w
    return np.stack([speed * math.cos(current.direction), speed * math.sin(current.direction)], axis=1)


def current_batch(disturbances: Sequence[Disturbance], cases: Sequence[str], n_ctrl: int, control_period: float,
                  seed: int = 0, replicates: Sequence[int | None] | None = None) -> np.ndarray | None:
    """``(B, n_ctrl + 2, 2)`` for a batch, or ``None`` when no disturbance of it has a current."""
    if all(d.current is None for d in disturbances):
        return None
    reps = [None] * len(disturbances) if replicates is None else list(replicates)
    out = np.zeros((len(disturbances), int(n_ctrl) + 2, 2))
    for i, (d, c, r) in enumerate(zip(disturbances, cases, reps)):
        if d.current is not None:
            out[i] = current_samples(d.current, n_ctrl + 2, control_period, seed, c, d.id, r)
    return np.ascontiguousarray(out)
