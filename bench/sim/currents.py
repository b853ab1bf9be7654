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

A smooth ocean that varies in space (issue 21, docs/ocean.md)
-------------------------------------------------------------
A current with any of the fields ``gm2_std``, ``turn_rate``, ``gradient`` is
``V(t, p) (cos theta(t), sin theta(t))`` with

* ``theta(t) = direction + turn_rate t`` (a slowly turning direction);
* ``V(t, p) = speed [+ w(t)] + s(t) + gradient (p . g)``, ``g = (cos
  gradient_direction, sin gradient_direction)``, ``p`` the position (m): a
  linear gradient of the speed across the area (a shear when ``g`` is across
  the flow);
* ``s(t)`` a second-order Gauss-Markov process ``s'' + 2 zeta w_n s' + w_n^2 s
  = white``, stationary standard deviation ``gm2_std``, in its spectral
  representation (:func:`smooth_components`): ``s(t) = sum_j A_j cos(w_j t +
  phi_j)`` over ``gm2_components`` bands of equal width on ``[0, 10 w_n]``,
  one frequency drawn inside each band, ``A_j^2 / 2`` the spectrum's share of
  the band, rescaled so ``sum A_j^2 / 2 = gm2_std^2`` exactly. Analytic in
  ``t``: the value at a time does not depend on the control period (a 10 Hz
  run's samples are every other sample of a 20 Hz run's), and it is smooth (its
  RMS rate is ``gm2_std w_n`` for the continuous process, ``tests/test_ocean_currents.py``).

A ``[waves]`` table adds the orbital velocity of :mod:`bench.sim.waves` along
the waves' direction. The spatial terms are evaluated on the mission's
reference path ``p_d(t_k)`` (:func:`current_batch`'s ``references``), known
before the run, so the current stays one array the loops interpolate (and the
compiled loop keeps its speed); the field the vehicle meets is then off by the
gradient times its tracking error (``tidal``: 2 mm/s per metre off the path).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from bench.scenarios.disturbances import Current, Disturbance, Waves
from bench.scenarios.references import reference_kernel
from bench.sim.noise import run_seed_sequence
from bench.sim.waves import wave_components, wave_velocity

__all__ = ["CURRENT_DOMAIN", "SMOOTH_DOMAIN", "current_batch", "current_samples", "current_seed_sequence",
           "reference_path", "smooth_components"]

#: First spawn key of the current's stream (apart from the measurement noise's).
CURRENT_DOMAIN = "ocean-current"
#: First spawn key of the smooth (second-order) fluctuation's stream.
SMOOTH_DOMAIN = "ocean-current-smooth"


def current_seed_sequence(seed: int, case: str, disturbance: str, replicate: int | None = None):
    """The seed sequence of one run's current (:func:`bench.sim.noise.run_seed_sequence` of :data:`CURRENT_DOMAIN`)."""
    return run_seed_sequence(CURRENT_DOMAIN, seed, case, disturbance, replicate)


def smooth_components(current: Current, seed: int = 0, case: str = "", disturbance: str = "",
                      replicate: int | None = None) -> np.ndarray:
    """The smooth fluctuation's components, shape ``(gm2_components, 3)``: ``(w_j, A_j, phi_j)`` (rad/s, m/s, rad).

    The one-sided spectrum of ``s'' + 2 zeta w_n s' + w_n^2 s = white`` is proportional to
    ``1 / ((w_n^2 - w^2)^2 + (2 zeta w_n w)^2)``; the amplitudes are its band integrals (midpoint rule at the drawn
    frequency), rescaled to the variance ``gm2_std^2``.
    """
    rng = np.random.Generator(np.random.PCG64(run_seed_sequence(SMOOTH_DOMAIN, seed, case, disturbance, replicate)))
    n = int(current.gm2_components)
    wn, zeta = float(current.gm2_omega), float(current.gm2_zeta)
    dw = 10.0 * wn / n
    u = rng.random((n, 2))
    w = dw * (np.arange(n) + u[:, 0])
    psd = 1.0 / ((wn * wn - w * w) ** 2 + (2.0 * zeta * wn * w) ** 2)
    var = psd * dw
    amp = np.sqrt(2.0 * var * current.gm2_std ** 2 / var.sum())
    return np.stack([w, amp, 2.0 * math.pi * u[:, 1]], axis=1)


def current_samples(current: Current | None, n_samples: int, control_period: float, seed: int = 0, case: str = "",
                    disturbance: str = "", replicate: int | None = None, path: np.ndarray | None = None,
                    waves: Waves | None = None) -> np.ndarray:
    """The current of one run, shape ``(n_samples, 2)``: ``(c_x, c_y)`` (m/s) at ``t_k = k T_c``.

    ``path``: ``(n_samples, 2)`` the positions (m) where the spatial terms (gradient, waves) are evaluated (the
    mission's reference path; default the origin). ``waves``: a seaway whose orbital velocity is added.
    """
    n = int(n_samples)
    out = np.zeros((n, 2))
    if current is not None:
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
        if not current.smooth:  # (the currents of before issue 21, operation for operation)
            out += np.stack([speed * math.cos(current.direction), speed * math.sin(current.direction)], axis=1)
        else:
            t = np.arange(n) * float(control_period)
            p = np.zeros((n, 2)) if path is None else np.asarray(path, dtype=float)
            if current.gm2_std > 0:
                wj, aj, pj = smooth_components(current, seed, case, disturbance, replicate).T
                speed = speed + (aj[:, None] * np.cos(wj[:, None] * t[None, :] + pj[:, None])).sum(axis=0)
            if current.gradient != 0:
                g = current.gradient_direction
                speed = speed + current.gradient * (p[:, 0] * math.cos(g) + p[:, 1] * math.sin(g))
            theta = current.direction + current.turn_rate * t
            out += np.stack([speed * np.cos(theta), speed * np.sin(theta)], axis=1)
    if waves is not None:
        t = np.arange(n) * float(control_period)
        p = np.zeros((n, 2)) if path is None else np.asarray(path, dtype=float)
        e = (math.cos(waves.direction), math.sin(waves.direction))
        u_w = wave_velocity(wave_components(waves, seed, case, disturbance, replicate), t, p[:, 0] * e[0] + p[:, 1] * e[1])
        out += np.stack([u_w * e[0], u_w * e[1]], axis=1)
    return out


def reference_path(R: np.ndarray, n_samples: int, control_period: float) -> np.ndarray:
    """The reference positions ``(x_d, y_d)`` (m) of a batch at ``t_k = k T_c``: shape ``(B, n_samples, 2)``."""
    t = np.arange(int(n_samples)) * float(control_period)
    R = np.asarray(R, dtype=float)
    out = np.empty((R.shape[1], len(t), 2))
    for i in range(R.shape[1]):
        ref = reference_kernel(t, *R[:, i])
        out[i, :, 0] = np.broadcast_to(ref[0], t.shape)
        out[i, :, 1] = np.broadcast_to(ref[1], t.shape)
    return out


def current_batch(disturbances: Sequence[Disturbance], cases: Sequence[str], n_ctrl: int, control_period: float,
                  seed: int = 0, replicates: Sequence[int | None] | None = None,
                  references: np.ndarray | None = None) -> np.ndarray | None:
    """``(B, n_ctrl + 2, 2)`` for a batch, or ``None`` when no disturbance of it has a current or waves.

    ``references``: the batch's reference coefficients ``(n_ref, B)``; the spatial terms are evaluated on their
    path (default: at the origin).
    """
    if all(d.current is None and d.waves is None for d in disturbances):
        return None
    reps = [None] * len(disturbances) if replicates is None else list(replicates)
    n = int(n_ctrl) + 2
    spatial = any(d.waves is not None or (d.current is not None and d.current.gradient != 0) for d in disturbances)
    paths = reference_path(references, n, control_period) if (spatial and references is not None) else None
    out = np.zeros((len(disturbances), n, 2))
    for i, (d, c, r) in enumerate(zip(disturbances, cases, reps)):
        if d.current is not None or d.waves is not None:
            out[i] = current_samples(d.current, n, control_period, seed, c, d.id, r,
                                     None if paths is None else paths[i], d.waves)
    return np.ascontiguousarray(out)
