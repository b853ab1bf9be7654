"""Offset-point backstepping tracking (Aguiar & Hespanha), rederived for this plant's unequal surge and sway masses.

References
----------
A. P. Aguiar, J. P. Hespanha, "Trajectory-tracking and path-following of
underactuated autonomous vehicles with parametric modeling uncertainty", IEEE TAC
52(8), 2007 (and Aguiar, Cremean, Hespanha, CDC 2003): track a point offset by a
small constant vector ``delta`` from the vehicle, which removes the
underactuation; the position error converges to a ball whose size scales with
``|delta|``. Their law assumes equal surge and sway mass and leaves the
skew-symmetric coupling ``r S z`` of the error dynamics uncancelled: it drops out
of the Lyapunov derivative by itself. This one is *derived* for eqs (1), (2) of
the paper with ``M_1 != M_2`` in the same form (``../shared/docs/PEERS.md``
section 2; unpublished, checked in ``tests/test_backstepping.py`` by the
Lyapunov derivative along the plant's own flow). Two standard design freedoms
are exposed as gains whose defaults leave PEERS.md's law as it is: the weight
``c_e`` of the position error in the Lyapunov function (default 1) and integral
action ``k_i`` on the position error (default 0).

Derivation (equation labels (B1)-(B10) are this module's; ``docs/peers.md``
writes them out). With ``R = R(psi)``, ``S(r) = [[0, -r], [r, 0]]``,
``nu = (u, v)`` and ``J q = (q_2, -q_1)`` (a quarter turn: ``q^T J q = 0``)::

    e  = R^T (p - p_d),  w = R^T p_d',  a = R^T p_d'',  j = R^T p_d'''              (B1)
      e_I = R^T xi,  xi' = p - p_d     (the integral, in the earth frame: state xi, m s)
    e' = nu - w - S(r) e,   e_I' = e - S(r) e_I                                      (B2)
    z1 = nu - w + k_e e + k_i e_I,   phi = z1 - delta,   delta = (delta_1, 0)        (B3)
    z1' = h0 + (M_1 tau_u, 0) + r g,   g = J phi + b                                 (B4)
      h0 = (M_1 X_u u - a_1 + k_e (u - w_1) + k_i e_1,  M_2 Y_v v - a_2 + k_e (v - w_2) + k_i e_2)
      g  = (M_1 a_23 v - w_2 + k_e e_2 + k_i e_I2,  M_2 a_13 u + w_1 - k_e e_1 - k_i e_I1)
      b  = g - J phi = ((M_1 a_23 - 1) v,  (1 + M_2 a_13) u - delta_1)
    (M_1 tau_u, 0) + alpha_r b = -K_phi phi - c_e e - h0                             (B5)
      alpha_r = N_2 / b_2,  N_2 = -k_phi2 phi_2 - c_e e_2 - h0_2     virtual yaw rate
      tau_u   = (-k_phi1 phi_1 - c_e e_1 - h0_1 - alpha_r b_1) / M_1
    z2 = r - alpha_r,   so  phi' = -K_phi phi - c_e e + r J phi + z2 b                (B6)
    tau_r = (alpha_r' - k_z z2 - b^T phi) / M_3 - N_r r - a_12 u v                   (B7)
    V  = c_e (|e|^2 + k_i |e_I|^2) / 2 + |phi|^2/2 + z2^2/2                          (B8)
    V' = c_e (-k_e |e|^2 + e^T delta) - phi^T K_phi phi - k_z z2^2                   (B9)

Only the part ``r b`` of ``r g`` is cancelled (B5): the rest, ``r J phi``, is
the skew-symmetric term Aguiar and Hespanha leave alone, and ``phi^T r J phi =
0`` removes it from ``V'``. (B9) follows from ``e^T S(r) e = e_I^T S(r) e_I =
0``, ``e^T (nu - w) = e^T (phi + delta) - k_e |e|^2 - k_i e^T e_I`` (the last
term against ``k_i e_I^T e_I'``), and the cross terms ``-c_e phi^T e`` (B5)
against ``+c_e e^T phi`` and ``+z2 b^T phi`` (B6) against ``-z2 b^T phi`` (B7).
The integral's rotation ``-k_i S(r) e_I = r k_i J e_I`` is part of ``r J phi``:
``b``, hence the divisor, does not depend on it (an integral in the body frame
would put ``k_i e_I1`` into ``b_2``). With equal masses (``M_1 a_23 = 1``,
``M_2 a_13 = -1``) ``b = (0, -delta_1)``: Aguiar and Hespanha's law. ``V' < 0``
outside ``|e| <= |delta_1| / k_e``: the position error ends in that ball. On a
line, steady (``r = 0``, ``nu = w``), (B2)-(B6) give ``e = (delta_1 / (k_e +
c_e / k_phi1), 0)`` without the integral (0.033 m for the defaults: 0.67
``|delta_1|``) and ``e = 0`` with it (``xi' = 0``). ``alpha_r'`` is computed
in closed form, ``alpha_r' = (N_2' - alpha_r b_2') / b_2`` with ``b_2' = (1 +
M_2 a_13) u'``, from the nominal ``u'`` (with this ``tau_u``), ``v'``,
``e_I'`` and ``p_d'''``, never from ``r'``: no algebraic loop.

Singular set: the only divisor is ``b_2`` (B5), zero at one surge speed,

    b_2 = (1 + M_2 a_13) u - delta_1 = 0   <=>   u = u_sing = delta_1 / (1 + M_2 a_13)    (B10)

whatever the position, heading and integral errors. ``1 + M_2 a_13 = 1 - (m -
X_udot) / (m - Y_vdot)`` is 0.524 for the paper's and Prestero's masses (0.485
for the identified ``prestero-identified``), so with ``delta_1 < 0`` the divisor
is ``0.524 u + |delta_1| > 0`` in forward flight and at rest, and vanishes only
when the vehicle reverses at ``u = -1.91 |delta_1|`` (-0.095 m/s for the
paper-scale ``delta_1 = -0.05`` m). The law reports ``singular`` where ``|b_2|
< b_min``, the message giving ``u`` and ``u_sing``. (The earlier form cancelled
all of ``r g`` and divided by ``g_2 = M_2 a_13 u + w_1 - k_e e_1``, which also
vanishes in forward flight when the vehicle runs ``0.524 u / k_e`` ahead of its
reference point: a pole of that derivation, not of the law.) With ``c_e = 1``
the linearised position loop ``s^2 + (k_phi + k_e) s + k_phi k_e + c_e`` is
never slower than 1 rad/s; at REMUS scale that saturates the rudder, and
``datasets/gains/backstepping-remus.toml`` places it at 0.4 rad/s with ``c_e``.

Information: the nominal model (``model = "nominal"``), the velocity over
ground as measured (``velocity = "ground"``), no current (``current =
"unknown"``; the integral, when on, is an integral of the position error, not a
current estimate), the reference and its first three derivatives at the present
time only (``preview = 0``). The model's terms (``h0``, ``b``, ``a_12 u v``)
are evaluated on that velocity: in a current they are the model's, not the
water's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from bench.control import Controller, Information, Tunable, validate_gains
from bench.registry import controllers

__all__ = ["BacksteppingController", "BacksteppingGains", "backstepping_law", "reversing_speed"]


def backstepping_law(x, y, psi, u, v, r, xi_x, xi_y,
                     x_d, y_d, x_d1, y_d1, x_d2, y_d2, x_d3, y_d3,
                     M_1, M_2, M_3, X_u, Y_v, N_r, a_12, a_13, a_23,
                     k_e, c_e, k_phi1, k_phi2, k_z, delta_1, k_i, b_min):
    """The backstepping law (B1)-(B7); elementwise (floats or arrays of one shape).

    Integrator states ``xi_x, xi_y``: the earth-frame integral of ``p - p_d``
    (m s), (B1); they act only through ``k_i``. Returns ``(tau_u, tau_r, xi_x',
    xi_y', u_d, v_d, e_u, e_v, e_1, e_2, alpha_r, z2, b_2, V, singular)``: the
    control (N, N m), ``z_dot = p - p_d`` (m), then the signals: ``u_d, v_d = w -
    k_e e - k_i e_I + delta`` (the body velocity at which ``phi = 0``, m/s),
    ``e_u, e_v = phi`` (m/s), the body-frame position error ``e`` (m),
    ``alpha_r`` (rad/s), ``z2`` (rad/s), the divisor ``b_2`` (m/s, (B10)) and
    the Lyapunov function ``V`` (B8); ``singular`` where ``|b_2| < b_min``.
    """
    c = np.cos(psi)
    s = np.sin(psi)
    # (B1): reference, error and its integral in the body frame
    w1 = c * x_d1 + s * y_d1
    w2 = -s * x_d1 + c * y_d1
    ac1 = c * x_d2 + s * y_d2
    ac2 = -s * x_d2 + c * y_d2
    j2 = -s * x_d3 + c * y_d3
    dx = x - x_d
    dy = y - y_d
    e1 = c * dx + s * dy
    e2 = -s * dx + c * dy
    eI1 = c * xi_x + s * xi_y  # e_I = R^T xi (m s)
    eI2 = -s * xi_x + c * xi_y
    # (B2) and the derivatives of the rotated reference: d/dt R^T q = -S(r) R^T q + R^T q'
    de1 = u - w1 + r * e2
    de2 = v - w2 - r * e1
    deI2 = e2 - r * eI1
    dw2 = -r * w1 + ac2
    da2 = -r * ac1 + j2
    # (B3), (B4): only b, the part of g that is not the quarter turn J phi, is cancelled
    phi1 = u - w1 + k_e * e1 + k_i * eI1 - delta_1
    phi2 = v - w2 + k_e * e2 + k_i * eI2
    h01 = M_1 * X_u * u - ac1 + k_e * (u - w1) + k_i * e1
    h02 = M_2 * Y_v * v - ac2 + k_e * (v - w2) + k_i * e2
    b1 = (M_1 * a_23 - 1.0) * v
    c2 = 1.0 + M_2 * a_13
    b2 = c2 * u - delta_1
    singular = np.abs(b2) < b_min
    b2s = np.where(singular, 1.0, b2)
    # (B5): the virtual yaw rate, then tau_u
    N2 = -k_phi2 * phi2 - c_e * e2 - h02
    alpha_r = N2 / b2s
    tau_u = (-k_phi1 * phi1 - c_e * e1 - h01 - alpha_r * b1) / M_1
    # nominal accelerations with this tau_u (eq 2): what alpha_r' needs (never r')
    du = M_1 * (X_u * u + a_23 * v * r + tau_u)
    dv = M_2 * (Y_v * v + a_13 * u * r)
    dphi2 = dv - dw2 + k_e * de2 + k_i * deI2
    dh02 = M_2 * Y_v * dv - da2 + k_e * (dv - dw2) + k_i * de2
    dN2 = -k_phi2 * dphi2 - c_e * de2 - dh02
    dalpha_r = (dN2 - alpha_r * c2 * du) / b2s
    # (B6), (B7)
    z2 = r - alpha_r
    tau_r = (dalpha_r - k_z * z2 - (b1 * phi1 + b2 * phi2)) / M_3 - N_r * r - a_12 * u * v
    tau_r = np.where(singular, np.nan, tau_r)  # undefined; tau_u (with a placeholder b_2) stays finite
    V = 0.5 * (c_e * (e1 * e1 + e2 * e2 + k_i * (eI1 * eI1 + eI2 * eI2))  # (B8)
               + phi1 * phi1 + phi2 * phi2 + z2 * z2)
    u_d = u - phi1
    v_d = v - phi2
    return tau_u, tau_r, dx, dy, u_d, v_d, phi1, phi2, e1, e2, alpha_r, z2, b2, V, singular


def reversing_speed(model, delta_1: float) -> float:
    """The surge speed (m/s) at which ``b_2`` of (B10) vanishes: ``delta_1 / (1 + M_2 a_13)``; -inf if never."""
    c2 = 1.0 + model.M_2 * model.a_13
    return delta_1 / c2 if c2 != 0.0 else -np.inf


@dataclass(frozen=True)
class _Magnitudes:
    k_e: float
    c_e: float
    k_phi1: float
    k_phi2: float
    k_z: float
    k_i: float
    b_min: float


@dataclass(frozen=True)
class BacksteppingGains:
    """Gains of (B3)-(B7) at the paper's scale; the defaults are PEERS.md section 2's (k_e = 1, K_phi = 2 I, k_z = 5).

    ``delta_1`` sets the residual error (a ball of radius ``|delta_1| / k_e``,
    (B9)) and the distance to the singular set (``b_2 = 0.524 u + |delta_1|``,
    (B10)): it must be negative (the offset point ahead of the vehicle's centre
    would put the singular speed in forward flight, and ``delta_1 = 0`` at
    rest). ``c_e = 1`` and ``k_i = 0`` are PEERS.md's law in Aguiar and
    Hespanha's form. REMUS scale (``c_e`` and ``k_i`` used):
    ``datasets/gains/backstepping-remus.toml``.
    """

    k_e: float = 1.0  #: position error gain (1/s), (B3)
    c_e: float = 1.0  #: weight of the position error in V (1/s^2), (B8); 1: PEERS.md's law
    k_phi1: float = 2.0  #: surge velocity error gain (1/s), (B5)
    k_phi2: float = 2.0  #: sway velocity error gain (1/s), (B5)
    k_z: float = 5.0  #: yaw-rate error gain (1/s), (B7)
    delta_1: float = -0.05  #: offset of the tracked point along the body x axis (m), (B3); < 0
    k_i: float = 0.0  #: integral gain on the position error (1/s^2), (B3); 0: Aguiar and Hespanha's law
    b_min: float = 1e-3  #: |b_2| below this is singular (m/s), (B10)

    def __post_init__(self) -> None:
        import math

        d = self.delta_1
        if isinstance(d, bool) or not isinstance(d, (int, float)) or not math.isfinite(d) or d >= 0:
            raise ValueError(f"gain 'delta_1': found {d!r}, expected a finite negative number")
        validate_gains(_Magnitudes(self.k_e, self.c_e, self.k_phi1, self.k_phi2, self.k_z, self.k_i, self.b_min))
        for name in ("k_e", "c_e", "b_min"):
            if getattr(self, name) <= 0:
                raise ValueError(f"gain '{name}': found {getattr(self, name)!r}, expected a finite positive number")


@controllers.register("backstepping")
class BacksteppingController(Controller):
    """Offset-point backstepping in Aguiar & Hespanha's form (skew term uncancelled), derived for M_1 != M_2."""

    name = "backstepping"
    description = ("Offset-point backstepping (Aguiar & Hespanha 2007), skew-symmetric term uncancelled, "
                   "derived for M_1 != M_2")
    equations = ("(B1)-(B10) of docs/peers.md (Aguiar & Hespanha 2007 form; derived for eqs (1), (2)); "
                 "singular only when reversing (B10)")
    information: ClassVar[Information] = Information(model="nominal", velocity="ground", current="unknown", preview=0.0)
    state_names = ("xi_x", "xi_y")
    signal_names = ("u_d", "v_d", "e_u", "e_v", "e_1", "e_2", "alpha_r", "z2", "b_2", "V")
    signal_units = {"u_d": "m/s", "v_d": "m/s", "e_u": "m/s", "e_v": "m/s", "e_1": "m", "e_2": "m",
                    "alpha_r": "rad/s", "z2": "rad/s", "b_2": "m/s", "V": "m^2/s^2 (mixed: see (B8))"}
    Gains = BacksteppingGains
    #: ``bench tune``'s search (docs/tuning.md): each range holds PEERS.md's value and the REMUS scale's
    #: (datasets/gains/backstepping-remus.toml). Not tuned: b_min (a numerical guard).
    tunable = {
        "k_e": Tunable(0.05, 10.0),  # 1/s: default 1, REMUS 0.4
        "c_e": Tunable(0.005, 10.0),  # 1/s^2: default 1, REMUS 0.08
        "k_phi1": Tunable(0.1, 20.0),  # 1/s: default 2, REMUS 0.8
        "k_phi2": Tunable(0.1, 20.0),  # 1/s: as k_phi1
        "k_z": Tunable(0.2, 50.0),  # 1/s: default 5, REMUS 1.5
        "delta_1": Tunable(-1.0, -0.01, log=False),  # m: must stay < 0 (B10); default -0.05, REMUS -0.2
        "k_i": Tunable(0.0, 1.0, log=False),  # 1/s^2: linear, 0 (Aguiar and Hespanha) included; REMUS 0.08
    }

    kernel = staticmethod(backstepping_law)

    def kernel_args(self) -> np.ndarray:
        """The nominal model's coefficients and the gains, in :func:`backstepping_law` order."""
        g = self.gains
        return np.array([*self.model.coefficients(),
                         g.k_e, g.c_e, g.k_phi1, g.k_phi2, g.k_z, g.delta_1, g.k_i, g.b_min])

    def singular_message(self, t: float, signals: dict[str, np.ndarray], i: int) -> str:
        b2 = float(signals["b_2"][i])
        c2 = 1.0 + self.model.M_2 * self.model.a_13
        u = (b2 + self.gains.delta_1) / c2 if c2 != 0.0 else float("nan")
        u_sing = reversing_speed(self.model, self.gains.delta_1)
        return (f"{self.name}: |b_2| = {abs(b2):.3g} < b_min = {self.gains.b_min:g} m/s at t = {t:.3f} s: "
                f"the vehicle reverses (u = {u:.3g} m/s, b_2 = 0 at u = {u_sing:.3g} m/s, (B10)); (B5) undefined")
