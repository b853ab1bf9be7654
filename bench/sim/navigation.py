"""The navigation layer: what the laws see of the vehicle's position, heading and yaw rate (issue 21).

A :class:`bench.scenarios.operation.Navigation` (a ``[noise.navigation]``
table) puts a navigation system between the plant and every law, the same for
each (docs/ocean.md gives each figure's source). At each control sample ``k``
(``t_k = k T_c``), in both loops of :mod:`bench.sim.engine`:

* sensors: the AHRS heading ``psi_m = psi + b_psi + n_psi``, the gyro ``r_m = r
  + b_r + n_r`` (``b_psi``, ``b_r``: per-run biases, drawn once; ``n``: the white
  noise of ``[noise]``, :mod:`bench.sim.noise`), the DVL's bottom track ``(u_m,
  v_m) = (u + n_u, v + n_v)`` (body frame, over ground). A law that declares
  ``velocity = "water"`` still gets its water track in the slots of ``u, v``;
  the dead reckoning always uses the bottom track.
* dead reckoning: the estimate ``p`` (m, earth frame) advances by forward Euler
  on the previous sample's sensors, :func:`dead_reckon`: ``p_k = p_{k-1} + T_c
  R(psi_m) (u_m, v_m)``; it starts at the true position plus a seeded error
  (``initial_std`` per axis).
* the filter: a linear Kalman filter on the position with an isotropic
  covariance ``s I`` (m^2): the prediction adds ``process_noise T_c``; an
  acoustic fix arrives every ``fix_period`` s (rounded to control samples),
  ``fix_delay`` s old (rounded likewise): it measures the true position of
  then plus a seeded error (``fix_std`` per axis; with probability
  ``outlier_share`` plus an outlier's ``outlier_std``). The innovation is taken
  against the estimate *of then* (a ring buffer of the last ``delay + 1``
  samples), gated (:func:`fix_update`: rejected beyond ``gate`` standard
  deviations of the innovation), and the correction ``K nu`` (``K = s / (s +
  fix_std^2)``) is added to the estimate of now and to the buffered ones (the
  dead reckoning is a sum of increments: a correction at the fix's time
  carries unchanged to now). A short documented filter, not filterpy: it must
  run inside the compiled loop, elementwise, with no Python objects.
* the law sees ``(x_nav, y_nav, psi_m, u_m, v_m, r_m)``; the plant, the
  end-of-run rules and every metric use the truth. Traces log ``x_nav, y_nav,
  psi_nav`` (= ``psi_m``) and ``nav_error = |p - p_true|`` (m).

Seeds: the stream ``h("navigation")`` of :func:`bench.sim.noise.run_seed_sequence`,
keyed by seed, case, disturbance and replicate (never the law): every law
meets the same biases and fixes. The standard normals do not depend on the
standard deviations (rows: per-run draws first, then one row per sample).
The compute-only laws (no elementwise kernel) run in the hybrid loop, whose
segments carry this state from one law call to the next (:mod:`bench.sim.loop_template`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from bench.scenarios.operation import Navigation
from bench.sim.noise import run_seed_sequence

__all__ = ["NAV_COLUMNS", "NAV_DOMAIN", "NAV_UNITS", "NavBatch", "dead_reckon", "fix_update", "navigation_batch"]

#: First spawn key of the navigation's stream.
NAV_DOMAIN = "navigation"
#: Trace columns of a batch with navigation (after the plant's, before the law's signals).
NAV_COLUMNS = ("x_nav", "y_nav", "psi_nav", "nav_error")
NAV_UNITS = {"x_nav": "m", "y_nav": "m", "psi_nav": "rad", "nav_error": "m"}


class NavBatch:
    """A batch's navigation: per-run draws ``NB`` (B, 4): ``b_psi`` (rad), ``b_r`` (rad/s), the initial position
    error ``e_x, e_y`` (m); per-sample draws ``ND`` (B, n_samples, 4): the fix error ``(x, y)`` (m, outliers
    included) and two spares (zero); the scalars ``NS`` (:attr:`scalars`)."""

    def __init__(self, nav: Navigation, NB: np.ndarray, ND: np.ndarray, control_period: float):
        self.nav, self.NB, self.ND = nav, NB, ND
        Tc = float(control_period)
        self.fix_every = int(round(nav.fix_period / Tc)) if nav.fix_period > 0 else 0
        self.delay = int(round(nav.fix_delay / Tc))
        s0 = nav.initial_std ** 2
        #: ``(fix_every, delay, R = fix_std^2, gate^2, q T_c, s_0)``: the loop's scalar arguments
        self.scalars = (float(self.fix_every), float(self.delay), nav.fix_std ** 2, nav.gate ** 2,
                        nav.process_noise * Tc, s0)


def navigation_batch(nav: Navigation | None, n_samples: int, control_period: float, seed: int,
                     cases: Sequence[str], disturbances: Sequence[str],
                     replicates: Sequence[int | None] | None = None) -> NavBatch | None:
    """The seeded draws of a batch, or None without navigation."""
    if nav is None:
        return None
    reps = [None] * len(cases) if replicates is None else list(replicates)
    n = int(n_samples)
    NB = np.zeros((len(cases), 4))
    ND = np.zeros((len(cases), n, 4))
    for i, (c, d, r) in enumerate(zip(cases, disturbances, reps)):
        rng = np.random.Generator(np.random.PCG64(run_seed_sequence(NAV_DOMAIN, seed, c, d, r)))
        z = rng.standard_normal(4)
        NB[i] = z * (nav.heading_bias_std, nav.gyro_bias_std, nav.initial_std, nav.initial_std)
        w = rng.standard_normal((n, 4))
        u = rng.random(n)
        outlier = (u < nav.outlier_share)[:, None]
        ND[i, :, 0:2] = nav.fix_std * w[:, 0:2] + outlier * nav.outlier_std * w[:, 2:4]
    return NavBatch(nav, np.ascontiguousarray(NB), np.ascontiguousarray(ND), control_period)


def dead_reckon(px, py, psi_m, u_m, v_m, Tc):
    """One forward-Euler step of the dead reckoning: ``p + T_c R(psi_m) (u_m, v_m)`` (m; elementwise)."""
    c = np.cos(psi_m)
    s = np.sin(psi_m)
    return px + Tc * (c * u_m - s * v_m), py + Tc * (s * u_m + c * v_m)


def fix_update(s, nu_x, nu_y, R, gate2):
    """The filter's update on a fix of innovation ``(nu_x, nu_y)`` (m) with prior variance ``s`` (m^2):
    ``(dx, dy, s_new)``, the correction ``K nu`` and ``(1 - K) s`` with ``K = s / (s + R)``; none (zero, ``s``)
    when ``|nu|^2 > gate2 (s + R)`` (an outlier; elementwise)."""
    S = s + R
    ok = nu_x * nu_x + nu_y * nu_y <= gate2 * S
    K = np.where(ok, s / np.where(S > 0.0, S, 1.0), 0.0)
    return K * nu_x, K * nu_y, (1.0 - K) * s

