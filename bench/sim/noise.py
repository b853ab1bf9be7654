"""Measurement noise: Gaussian noise on the state the controller sees.

The standard deviations are data, :class:`bench.scenarios.operation.Noise`;
this module draws the seeded noise and applies it.

The plant is integrated on the true state; the controller is sampled, every
control period, on a *measurement* ``y = x + n``, ``n ~ N(0, diag(std^2))``
with one standard deviation per state (:class:`Noise`): ``x, y`` (m), ``psi``
(rad), ``u, v`` (m/s), ``r`` (rad/s). One draw per control sample ``k``
(``t_k = k T_c``), independent across samples and states (white on the
control grid). Sampled control at 10-50 Hz is the scenario's
``control_period`` (:class:`bench.scenarios.SimSettings`).

Seeds and common random numbers
-------------------------------
The draws of a run come from ``numpy.random.SeedSequence(seed,
spawn_key=(h("measurement-noise"), h(case), h(disturbance)[, replicate]))``
(``h``: a stable 63-bit hash of the name, the same as :mod:`bench.studies.sweep`'s; the
first key separates this stream from a sweep's parameter draws), driving a
``PCG64`` generator. The key holds the seed, the case and the disturbance and
**not** the controller: every controller meets exactly the same noise (common
random numbers), so a difference between two laws is never a difference of
luck. The standard normals do not depend on the standard deviations either
(``n = std * z``), so two noise levels see the same realisation, scaled.
Row ``k`` is always control sample ``k`` (the generator fills rows in order),
so a shorter run sees the first rows of a longer one.

Semantics in the harness (:mod:`bench.sim.engine`, both loops)
----------------------------------------------------------
Before the loop, per batch element ``i``:
``N[i] = draw_noise(noise, n_ctrl + 1, settings.seed, case.id, disturbance.id)``
(shape ``(n_ctrl + 1, 6)``; for a batch, :func:`draw_noise_batch`, shape
``(B, n_ctrl + 1, 6)``, 8 bytes x 6 x samples per run: 29 KB for 30 s at 20 Hz,
1.4 MB at 1 kHz), only when some standard deviation is positive (no array, no
cost, otherwise). At control step ``k`` the controller (and only the
controller) gets ``measure(x, y, psi, u, v, r, *N[i, k])``; the reference, the
disturbance, the end-of-run rules (position error, non-finite state), the
metrics and the logged states use the true state. The controller's integrators
advance on what it computed from the measurement, and its logged signals are
what it computed from it. Nothing extra is logged: the measurement of logged
row ``k`` is the true row plus ``N[i, k]``, reproducible from the logged seed,
case and disturbance.

The water track
---------------
A law that declares ``velocity = "water"`` (:class:`bench.control.Information`)
measures the velocity through the water in the slots of ``u, v``: at control
sample ``k`` it gets ``measure(x, y, psi, u_r, v_r, r, *N[i, k])`` with
``(u_r, v_r) = water_velocity(psi, u, v, c_x(t_k), c_y(t_k))`` (the true heading
and the earth-frame current of the plant at ``t_k``), and ``N`` drawn from the
same standard normals with the water track's standard deviations in the
columns of ``u, v`` (``[noise]`` keys ``std_u_water``, ``std_v_water``, m/s,
default ``std_u``, ``std_v``). Every other law gets the velocity over ground
exactly as before. ``simulate_batch(..., noise_replicates=...)`` adds a
replicate index to the key (repeated draws of one cell; logged as
``config["noise_replicate"]``).

:func:`measure` is elementwise and compiles under ``numba.njit``.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence

import numpy as np

from bench.scenarios.operation import Noise
from bench.plants.base import current_in_body

__all__ = [
    "NOISE_DOMAIN",
    "draw_noise",
    "draw_noise_batch",
    "measure",
    "noise_seed_sequence",
    "run_seed_sequence",
    "stable_key",
    "standard_draws",
    "water_velocity",
]

#: First spawn key of the noise stream (keeps it apart from other seeded draws).
NOISE_DOMAIN = "measurement-noise"


def stable_key(name: str) -> int:
    """A stable 63-bit integer for a name (Python's ``hash()`` is salted per process)."""
    return int.from_bytes(hashlib.sha256(name.encode()).digest()[:8], "little") >> 1


def run_seed_sequence(domain: str, seed: int, case: str, disturbance: str,
                      replicate: int | None = None) -> np.random.SeedSequence:
    """The seed sequence of one run's draws of one kind (``domain``): keyed by seed, case, disturbance (and
    replicate), never the controller, so every law meets the same draws (common random numbers)."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed: found {seed!r}, expected a non-negative integer")
    key = (stable_key(domain), stable_key(case), stable_key(disturbance))
    if replicate is not None:
        key = key + (int(replicate),)
    return np.random.SeedSequence(int(seed), spawn_key=key)


def noise_seed_sequence(seed: int, case: str, disturbance: str, replicate: int | None = None) -> np.random.SeedSequence:
    """The seed sequence of one run's noise (:func:`run_seed_sequence` of :data:`NOISE_DOMAIN`)."""
    return run_seed_sequence(NOISE_DOMAIN, seed, case, disturbance, replicate)


def standard_draws(n_samples: int, seed: int, case: str, disturbance: str, replicate: int | None = None) -> np.ndarray:
    """Standard normal draws, shape ``(n_samples, 6)``: row ``k`` for control sample ``k``."""
    rng = np.random.Generator(np.random.PCG64(noise_seed_sequence(seed, case, disturbance, replicate)))
    return rng.standard_normal((int(n_samples), 6))


def draw_noise(noise: Noise, n_samples: int, seed: int, case: str, disturbance: str,
               replicate: int | None = None, velocity: str = "ground") -> np.ndarray:
    """Noise of one run, shape ``(n_samples, 6)``, columns ``(x, y, psi, u, v, r)`` in SI units.

    ``velocity="water"``: for a law that measures the velocity through the water, the water track's standard
    deviations in the columns of ``u, v`` (:meth:`Noise.stds`), on the same standard normals.
    """
    return standard_draws(n_samples, seed, case, disturbance, replicate) * noise.stds(velocity)


def draw_noise_batch(noise: Noise, n_samples: int, seed: int, cases: Sequence[str], disturbances: Sequence[str],
                     replicates: Sequence[int | None] | None = None, velocity: str = "ground") -> np.ndarray:
    """Noise of a batch, shape ``(B, n_samples, 6)``, C-contiguous; element ``i`` equals it drawn alone."""
    reps = [None] * len(cases) if replicates is None else list(replicates)
    if not (len(cases) == len(disturbances) == len(reps)):
        raise ValueError(f"cases, disturbances, replicates: found {len(cases)}, {len(disturbances)}, {len(reps)} "
                         "elements, expected the same number")
    out = np.empty((len(cases), int(n_samples), 6))
    for i, (c, d, r) in enumerate(zip(cases, disturbances, reps)):
        out[i] = draw_noise(noise, n_samples, seed, c, d, r, velocity)
    return out


def water_velocity(psi, u, v, c_x, c_y):
    """The velocity through the water in the body frame, ``(u, v) - R(psi)^T (c_x, c_y)`` (m/s; elementwise).

    ``(u, v)`` the velocity over ground (body frame), ``(c_x, c_y)`` the earth-frame current, ``psi`` the
    heading (rad): what a DVL's water track measures (before its noise), given to a law that declares
    ``velocity = "water"`` (:class:`bench.control.Information`) in the slots of ``u, v``.
    """
    u_c, v_c, _, _ = current_in_body(np.cos(psi), np.sin(psi), 0.0, c_x, c_y, 0.0, 0.0)
    return u - u_c, v - v_c


def measure(x, y, psi, u, v, r, n_x, n_y, n_psi, n_u, n_v, n_r):
    """The measurement the controller sees: ``(x + n_x, ..., r + n_r)`` (elementwise)."""
    return x + n_x, y + n_y, psi + n_psi, u + n_u, v + n_v, r + n_r
