"""LQI: the LQR of :mod:`bench.controllers.lqr` with integral action on the path-frame position errors.

References
----------
The error system, trim, linearisation, gain schedule and design cache are
:mod:`bench.controllers.lqr`'s (imported, not copied): path-frame errors of eqs (1),
(2) about the reference's trim. Integral action: B. D. O. Anderson and J. B.
Moore, *Optimal Control: Linear Quadratic Methods*, 1990, section 10.1 (the
LQR on the plant augmented with the integrals of the regulated outputs);
python-control 0.10 ``control.lqr(sys, Q, R, integral_action=C)``. Weights:
Bryson and Ho, *Applied Optimal Control*, 1975, section 5.4. Anti-windup by
conditional integration and clamping: K. J. Astrom and T. Hagglund, *Advanced
PID Control*, 2006, section 3.5; A. Visioli, *Practical PID Control*, 2006,
ch. 3.

Law
---
Integrator states ``z = (z_s, z_n)`` (m s), the integrals of the along-track
and cross-track errors ``e_s``, ``e_n`` of :func:`bench.controllers.lqr.lqr_fixed`.
About the trim ``(u_0, v_0, r_0, theta_0, tau_u0, tau_r0)`` of the
reference's motion, with ``e = (e_s, e_n, e_psi, e_u, e_v, e_r)``::

    (tau_u, tau_r) = (tau_u0, tau_r0) - K_x e - K_z z                  (LQI 1)
    z' = g(e, z) (e_s, e_n)                                            (LQI 2)

``[K_x K_z]`` (2 x 8) is :func:`control.lqr` on the linearised error system
``(A, B)`` of :func:`bench.controllers.lqr.error_system` augmented with ``z' = C e``,
``C = [I_2 0]`` (``integral_action=C``), with ``Q = diag(1/e_max^2, 1/z_max^2)``
and ``R = diag(1/tau_max^2)`` (Bryson). At an equilibrium of the closed loop
under a constant disturbance (eq 37) ``z' = 0`` forces ``e_s = e_n = 0``: the
integral removes the offset that ``lqr`` leaves (0.15-0.21 m on the paper
suite); ``K_z z`` supplies the force and moment that cancel the disturbance.

Anti-windup (LQI 2): the integration rate is throttled far from the path
and each integral is clamped::

    g(e, z) = w(e) c_s(z_s, e_s) (on z_s; c_n likewise on z_n)
    w(e) = 1 / (1 + (e_s^2 + e_n^2) / e_int^2)
    c_i = 0 where |z_i| >= z_lim and z_i e_i > 0, else 1

* ``w`` is conditional integration made smooth, the rate limit of integral
  LOS (Borhaug, Pavlov and Pettersen, IEEE CDC 2008: ``y_int' = Delta y_e /
  (Delta^2 + y_e^2)``, here on both position errors): ``z`` integrates at the
  full rate inside ``e_int`` and ever slower beyond it, so the offset line's 5
  m initial lag or a survey's turn onto a leg winds the integrals up little
  (at 5 m with ``e_int = 0.3`` m the rate is 1/280 of the error), yet a large
  steady offset (a cross-current's ~3 m on REMUS) is still integrated away. A
  hard band (``z' = 0`` outside ``e_int``) was tried: it never starts where
  the state feedback alone leaves more than ``e_int`` (3.2 m left on transit
  in ``current-0.3``);
* ``c_i`` is clamping (Astrom and Hagglund 2006, section 3.5): the integral
  may always move back towards 0. The plant's actuators are not the law's to
  read (the harness saturates after it), so there is no back-calculation.

At the trim (``e = 0``, ``|z| < z_lim``) ``g = 1`` with zero slope, so the
closed loop's linearisation is the LQI design's (``A_aug - B_aug K``,
Hurwitz; tests/test_lqi.py linearises the loop closed by the kernel).

Weights (:class:`LQIGains`): the LQR's Bryson maxima except the two position
errors, and the integrals':

=============  =========  =======================================================
quantity       default    why
=============  =========  =======================================================
``e_s_max``    2 m        twice lqr's: the integrals add position stiffness, and
``e_n_max``    1 m        the offset line's approach from 5 m weaves (heading
                          +-1.2 rad) the stiffer the position feedback
``z_s_max``    1.5 m s    integral of the along-track error
``z_n_max``    1.5 m s    integral of the cross-track error; slowest closed-loop
                          pole -0.42 (lines), -0.25 (circle): ~20 s to settle
``e_int``      0.3 m      about 1.5 times lqr's steady offset under eq 37
``z_lim``      3 m s      clamp: 6 times the integral that holds eq 37 (0.24 and
                          0.44 m s on the lines, 0.50 on the circle)
=============  =========  =======================================================

Measured on the paper suite (steady-state RMS over the last 10 s): eq 37
leaves 0.18 mm on the line, 3.6 mm on the offset line, 1.7 mm on the circle
(``lqr``: 0.21, 0.21, 0.15 m). The price of the integral within 30 s runs:
undisturbed 0.09 mm, 1.8 mm, 1.3 mm (``lqr``: < 0.3 mm), under eq 38 (the
sinusoid at 1 rad/s) 0.08, 0.07, 0.14 m (``lqr``: 0.08, 0.07, 0.10 m).
Sensitivity (eq 37, all three cases): ``z_s_max = z_n_max`` of 1-2 m s leave
at most 4.9 mm; 3 m s is too slow for 30 s runs (22 mm on the offset line, 15
mm on the circle); 0.5 m s loses the offset line (the stiffer ``K_x`` drives
the 5 m initial lag at up to 5 m/s of surge, where the heading is lost: 34 m
off). lqr's own position maxima (1 m, 0.5 m) with the default integrals
leave 5.6 mm on the offset line. REMUS-scale gains:
``datasets/gains/lqi-remus.toml``.

Gain schedule: as the LQR's (:func:`bench.controllers.lqr.reference_schedule`):
``K_x`` and the trim through :func:`bench.controllers.lqr.lqr_law`, ``K_z``
interpolated by the same hats in the reference's curvature.

Information: ``model = "nominal"`` (the suite's design model), velocity over
ground, current unknown, no preview.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, ClassVar

import numpy as np

from bench.control import Information, Tunable
from bench.registry import controllers
from bench.controllers.lqr import (
    _Q_FIELDS,
    ERROR_NAMES,
    SCHEDULE_POINTS,
    LQRController,
    LQRDesign,
    LQRGains,
    ScheduledDesign,
    cache_design,
    design_cache_key,
    error_system,
    find_trim,
    lqr_law,
)
from bench.plants.remus import PAPER, RemusParams

__all__ = ["INTEGRAL_NAMES", "LQIController", "LQIDesign", "LQIGains", "cached_lqi_design", "design_lqi",
           "lqi_cache_key", "lqi_law"]

#: The integrator states, the columns of ``K_z``.
INTEGRAL_NAMES = ("z_s", "z_n")
#: Arguments of :func:`lqi_law` before :func:`bench.controllers.lqr.lqr_law`'s: ``e_int``, ``z_lim`` and the
#: integral gains ``K_z`` at each of :data:`bench.controllers.lqr.SCHEDULE_POINTS` grid points (4 each).
N_PREFIX = 2 + 4 * SCHEDULE_POINTS
if N_PREFIX != 30:  # pragma: no cover - the literal slice in lqi_law (numba slices tuples by constants)
    raise ImportError(f"lqi: N_PREFIX is {N_PREFIX}, expected 30 (update lqi_law's a[30:])")


# ---------------------------------------------------------------------------
# the pure law
# ---------------------------------------------------------------------------
def lqi_law(x, y, psi, u, v, r, z_s, z_n, x_d, y_d, x_d1, y_d1, x_d2, y_d2, x_d3, y_d3, *a):
    """The LQI law (LQI 1), (LQI 2), elementwise (:class:`bench.control.Controller` kernel).

    ``a`` = ``(e_int, z_lim, K_z at each grid point (k_us, k_un, k_rs, k_rn) x 7, *b)``: the band (m),
    the clamp (m s), the integral gains (N/(m s), N m/(m s)), then ``b``, the arguments of
    :func:`bench.controllers.lqr.lqr_law` (one design of 18 numbers: only the first ``K_z`` is read; or a
    schedule of ``1 + 19 n``, ``n = 7``: ``K_z`` is interpolated on its curvature grid as the trim and ``K_x``
    are). Returns ``(tau_u, tau_r, z_s', z_n', u_d, v_d, e_u, e_v, e_s, e_n, e_psi, e_r, singular)``.
    """
    tau_u, tau_r, u_d, v_d, e_u, e_v, e_s, e_n, e_psi, e_r, singular = lqr_law(
        x, y, psi, u, v, r, x_d, y_d, x_d1, y_d1, x_d2, y_d2, x_d3, y_d3, *a[30:])
    if len(a) == 30 + 18:
        k_us = a[2] + 0.0 * x; k_un = a[3] + 0.0 * x; k_rs = a[4] + 0.0 * x; k_rn = a[5] + 0.0 * x  # noqa: E702
    else:  # the hats of lqr_law's schedule, on the grid a[31 .. 37]
        V = np.sqrt(x_d1 * x_d1 + y_d1 * y_d1)
        kappa = (x_d1 * y_d2 - y_d1 * x_d2) / (V * V * V)
        k_lo = a[31]
        step = a[32] - a[31]
        kc = np.minimum(np.maximum(kappa, k_lo), a[30 + 7])
        k_us = 0.0 * x; k_un = 0.0 * x; k_rs = 0.0 * x; k_rn = 0.0 * x  # noqa: E702
        for j in range(7):
            h = np.maximum(0.0, 1.0 - np.abs(kc - (k_lo + j * step)) / step)
            b = 2 + 4 * j
            k_us = k_us + h * a[b]; k_un = k_un + h * a[b + 1]  # noqa: E702
            k_rs = k_rs + h * a[b + 2]; k_rn = k_rn + h * a[b + 3]  # noqa: E702
    tau_u = tau_u - (k_us * z_s + k_un * z_n)  # (LQI 1)
    tau_r = tau_r - (k_rs * z_s + k_rn * z_n)
    e_int, z_lim = a[0], a[1]
    w = 1.0 / (1.0 + (e_s * e_s + e_n * e_n) / (e_int * e_int))  # integration rate: ~1 inside e_int, ~0 far out
    g_s = np.where(np.abs(z_s) >= z_lim, np.where(z_s * e_s > 0.0, 0.0, 1.0), 1.0)  # clamping
    g_n = np.where(np.abs(z_n) >= z_lim, np.where(z_n * e_n > 0.0, 0.0, 1.0), 1.0)
    z_s_dot = w * g_s * e_s  # (LQI 2)
    z_n_dot = w * g_n * e_n
    return tau_u, tau_r, z_s_dot, z_n_dot, u_d, v_d, e_u, e_v, e_s, e_n, e_psi, e_r, singular


# ---------------------------------------------------------------------------
# design
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class LQIGains(LQRGains):
    """The LQR's Bryson maxima, the integrals' (``Q`` is 8 x 8) and the anti-windup (module docstring)."""

    e_s_max: float = 2.0  #: along-track error (m): twice lqr's (the integral adds position stiffness)
    e_n_max: float = 1.0  #: cross-track error (m): twice lqr's
    z_s_max: float = 1.5  #: integral of the along-track error (m s)
    z_n_max: float = 1.5  #: integral of the cross-track error (m s)
    e_int: float = 0.3  #: integration band on the position error (m)
    z_lim: float = 3.0  #: clamp of each integral (m s)

    @property
    def Q(self) -> np.ndarray:
        """(8, 8) weight of ``(e, z)`` (1/unit^2), order of :data:`bench.controllers.lqr.ERROR_NAMES`, ``z_s, z_n``."""
        m = np.array([getattr(self, f) for f in _Q_FIELDS] + [self.z_s_max, self.z_n_max])
        return np.diag(1.0 / m**2)


@dataclass(frozen=True)
class LQIDesign(LQRDesign):
    """An :class:`bench.controllers.lqr.LQRDesign` whose ``K`` (2 x 8) and ``poles`` (8) are the augmented system's."""

    @property
    def K_z(self) -> np.ndarray:
        """(2, 2) integral gain: rows tau_u (N/(m s)), tau_r (N m/(m s)); columns z_s, z_n."""
        return self.K[:, 6:]

    def kernel_args(self) -> np.ndarray:
        """The 18 arguments of :func:`bench.controllers.lqr.lqr_law` (the trim and ``K_x``)."""
        t = self.trim
        return np.array([t["u_0"], t["v_0"], t["r_0"], t["theta_0"], t["tau_u0"], t["tau_r0"],
                         *self.K[0, :6], *self.K[1, :6]])

    def as_dict(self) -> dict[str, Any]:
        return super().as_dict() | {"K_columns": [*ERROR_NAMES, *INTEGRAL_NAMES]}


def design_lqi(speed: float, turn_rate: float, model: RemusParams = PAPER, gains: LQIGains = LQIGains()) -> LQIDesign:
    """The LQI design about the trim at ``speed`` (m/s), ``turn_rate`` (rad/s): :func:`control.lqr` with
    ``integral_action`` on ``e_s``, ``e_n`` of the linearised :func:`bench.controllers.lqr.error_system`."""
    import control

    sys = error_system(speed, turn_rate, model)
    xeq, ueq = find_trim(sys)
    lin = control.linearize(sys, xeq, ueq)
    C = np.eye(2, 6)  # z' = (e_s, e_n)
    K, _, poles = control.lqr(lin, gains.Q, gains.R, integral_action=C)
    return LQIDesign(float(speed), float(turn_rate), np.asarray(xeq), np.asarray(ueq), np.asarray(lin.A),
                     np.asarray(lin.B), gains.Q, gains.R, np.asarray(K), np.asarray(poles))


def lqi_cache_key(speed: float, turn_rate: float, model: Any, gains: LQIGains) -> str:
    """:func:`bench.controllers.lqr.design_cache_key` (its sources, model, gains, ``V``, ``omega``) and this module's
    source: an LQI design's key, never an LQR design's."""
    import hashlib
    from pathlib import Path

    h = hashlib.sha256(design_cache_key(speed, turn_rate, model, gains).encode())
    h.update(b"lqi\0" + Path(__file__).read_bytes())
    return "lqi-" + h.hexdigest()[:24]


def cached_lqi_design(speed: float, turn_rate: float, model: RemusParams = PAPER,
                      gains: LQIGains = LQIGains()) -> LQIDesign:
    """:func:`design_lqi`, cached on disk as the LQR's designs are (:func:`bench.controllers.lqr.cache_design`)."""
    d = cache_design(lqi_cache_key(speed, turn_rate, model, gains),
                     lambda: design_lqi(speed, turn_rate, model=model, gains=gains))
    return d if isinstance(d, LQIDesign) else LQIDesign(**{f.name: getattr(d, f.name) for f in fields(d)})


# ---------------------------------------------------------------------------
# controller
# ---------------------------------------------------------------------------
@controllers.register("lqi")
class LQIController(LQRController):
    """LQR with integral action on the path-frame position errors and anti-windup (python-control)."""

    name = "lqi"
    description = "LQR with integral action on the path-frame along- and cross-track errors, anti-windup"
    equations = "eqs (1), (2) in path-frame errors, linearised about the trim; LQI (LQI 1)-(LQI 2), Bryson weights"
    state_names = INTEGRAL_NAMES
    Gains = LQIGains
    #: ``bench tune``'s search: the LQR's Q maxima (:attr:`bench.controllers.lqr.LQRController.tunable`, R fixed at the
    #: actuators' reach), the integrals' maxima and the anti-windup's band and clamp (REMUS: 3 m and 50 m s,
    #: datasets/gains/lqi-remus.toml), log scale.
    tunable = {
        **LQRController.tunable,
        "z_s_max": Tunable(0.1, 50.0),  # m s: default 1.5
        "z_n_max": Tunable(0.1, 50.0),  # m s: default 1.5
        "e_int": Tunable(0.05, 20.0),  # m: integration band, default 0.3, REMUS 3
        "z_lim": Tunable(0.5, 200.0),  # m s: integral clamp, default 3, REMUS 50
    }
    kernel = staticmethod(lqi_law)
    n_kernel_args: ClassVar[int] = N_PREFIX + 18
    q_fields: ClassVar[tuple[str, ...]] = (*_Q_FIELDS, "z_s_max", "z_n_max")
    information = Information(model="nominal", velocity="ground", current="unknown", preview=0.0)

    def design_at(self, V: float, omega: float) -> LQIDesign:
        """The LQI design about the trim at ``(V, omega)`` on the design model (cached on disk)."""
        return cached_lqi_design(V, omega, model=self._design_model, gains=self.gains)

    def design(self, references: np.ndarray) -> None:
        """The LQR's designs (:meth:`bench.controllers.lqr.LQRController.design`), then the anti-windup and ``K_z``
        rows before them (per element: its design's ``K_z`` at each grid point)."""
        super().design(references)
        inner = super().kernel_args()
        if not self._element_designs:
            self._args = np.zeros((self.n_kernel_args, 0))
            return
        prefix = []
        for k in self._element_designs:
            d = self._designs[k]
            points = d.designs if isinstance(d, ScheduledDesign) else [d] * SCHEDULE_POINTS
            prefix.append([self.gains.e_int, self.gains.z_lim, *np.concatenate([p.K_z.ravel() for p in points])])
        self._args = np.concatenate([np.array(prefix).T, inner], axis=0)

    def reset(self, batch: int) -> np.ndarray:
        """The integrals start at 0 (m s)."""
        return np.zeros((2, batch))

