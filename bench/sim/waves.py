"""Surface waves felt at depth: first-order (Airy) orbital velocity from a seeded JONSWAP spectrum.

A :class:`bench.scenarios.disturbances.Waves` (a disturbance's ``[waves]``
table) is a long-crested sea travelling to ``direction`` with significant
height ``H_s`` (m) and peak period ``T_p`` (s), felt by a vehicle at
``depth`` ``z`` (m below the mean surface). The horizontal water velocity it
adds to the current (earth frame, m/s, along ``direction``) is

    u_w(t, p) = sum_j  w_j a_j exp(-k_j z) cos(k_j (p . e) - w_j t + phi_j),      k_j = w_j^2 / g

(linear deep-water wave theory: Airy; Fossen 2021, section 10.2; ``p`` the
horizontal position, ``e = (cos direction, sin direction)``): the surface
elevation ``sum_j a_j cos(...)`` is the random-phase discretisation of the
JONSWAP spectrum into ``components`` bands of equal width ``dw`` over
``[omega_low, omega_high] w_p`` (``w_p = 2 pi / T_p``), one frequency ``w_j``
drawn uniformly inside each band (so the record does not repeat with period
``2 pi / dw``), ``a_j = sqrt(2 S(w_j) dw)`` and ``phi_j`` uniform in ``[0, 2
pi)``. The spectrum is DNV's form of JONSWAP (DNV-RP-C205, 2010, eq. 3.5.5;
also Fossen's MSS ``waveSpectrum.m``)::

    S(w) = A_g (5/16) H_s^2 w_p^4 w^-5 exp(-5/4 (w_p / w)^4) gamma^exp(-(w - w_p)^2 / (2 s^2 w_p^2))

``A_g = 1 - 0.287 ln gamma`` (its normalisation: ``4 sqrt(m_0) = H_s`` to about
1 %, ``tests/test_ocean_waves.py``), ``s = 0.07`` for ``w <= w_p``, 0.09 above,
``gamma = 3.3`` by default. The velocity's spectrum at depth is ``w^2 exp(-2 k
z) S(w)``; its integral is the variance of ``u_w`` (the oracles of
``tests/test_ocean_waves.py``).

Choices where the issue is silent (docs/ocean.md): the sea is long-crested (no
directional spreading); the water is deep (``tanh(k h) = 1``; the wavelengths of
6-8 s seas are 56-100 m, so water deeper than 50 m); only the horizontal
velocity acts (the plant is horizontal: the vertical orbital velocity and the
pressure field are outside it); the field is evaluated along the mission's
reference path (:func:`bench.sim.currents.current_batch`), so the vehicle meets
the waves at the encounter frequency its mission gives. Seeds: the stream
``h("ocean-waves")`` of :func:`bench.sim.noise.run_seed_sequence`, keyed by
seed, case and disturbance (never the law): every law meets the same sea.
"""

from __future__ import annotations

import math

import numpy as np

from bench.scenarios.disturbances import Waves
from bench.sim.noise import run_seed_sequence

__all__ = ["G", "WAVES_DOMAIN", "jonswap", "velocity_spectrum", "wave_components", "wave_velocity"]

#: Gravitational acceleration (m/s^2).
G = 9.81
#: First spawn key of the waves' stream.
WAVES_DOMAIN = "ocean-waves"


def jonswap(omega, height: float, period: float, gamma: float = 3.3) -> np.ndarray:
    """The JONSWAP spectrum ``S(w)`` (m^2 s/rad) at ``omega`` (rad/s): DNV-RP-C205 eq. 3.5.5 (module docstring)."""
    w = np.asarray(omega, dtype=float)
    wp = 2.0 * math.pi / period
    sigma = np.where(w <= wp, 0.07, 0.09)
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        pm = (5.0 / 16.0) * height ** 2 * wp ** 4 * w ** -5.0 * np.exp(-1.25 * (wp / w) ** 4)
        peak = gamma ** np.exp(-((w - wp) ** 2) / (2.0 * sigma ** 2 * wp ** 2))
        s = (1.0 - 0.287 * math.log(gamma)) * pm * peak
    return np.where(w > 0, s, 0.0)


def velocity_spectrum(omega, waves: Waves) -> np.ndarray:
    """The spectrum of the horizontal orbital velocity at the waves' depth, ``w^2 exp(-2 k z) S(w)`` (m^2/s^2 s/rad)."""
    w = np.asarray(omega, dtype=float)
    return w * w * np.exp(-2.0 * w * w / G * waves.depth) * jonswap(w, waves.height, waves.period, waves.gamma)


def wave_components(waves: Waves, seed: int = 0, case: str = "", disturbance: str = "",
                    replicate: int | None = None) -> np.ndarray:
    """The seeded components, shape ``(components, 4)``: ``(w_j, k_j, U_j, phi_j)`` (rad/s, rad/m, m/s, rad),
    ``U_j = w_j a_j exp(-k_j z)`` the velocity amplitude at the waves' depth."""
    rng = np.random.Generator(np.random.PCG64(run_seed_sequence(WAVES_DOMAIN, seed, case, disturbance, replicate)))
    n = int(waves.components)
    wp = 2.0 * math.pi / waves.period
    lo, hi = waves.omega_low * wp, waves.omega_high * wp
    dw = (hi - lo) / n
    u = rng.random((n, 2))  # (position in the band, phase): drawn together, row j for component j
    w = lo + dw * (np.arange(n) + u[:, 0])
    k = w * w / G
    a = np.sqrt(2.0 * jonswap(w, waves.height, waves.period, waves.gamma) * dw)
    return np.stack([w, k, w * a * np.exp(-k * waves.depth), 2.0 * math.pi * u[:, 1]], axis=1)


def wave_velocity(components: np.ndarray, t, along) -> np.ndarray:
    """``u_w`` (m/s, along the waves' direction) at times ``t`` (s) and positions ``along = p . e`` (m), same shape."""
    t = np.asarray(t, dtype=float)
    along = np.asarray(along, dtype=float)
    w, k, amp, phi = (components[:, j][:, None] for j in range(4))
    phase = k * along.reshape(1, -1) - w * t.reshape(1, -1) + phi
    return (amp * np.cos(phase)).sum(axis=0).reshape(np.broadcast_shapes(t.shape, along.shape))
