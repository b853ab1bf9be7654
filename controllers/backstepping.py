"""Offset-point backstepping tracking, rederived for this plant's unequal surge and sway masses.

References
----------
A. P. Aguiar, J. P. Hespanha, "Trajectory-tracking and path-following of
underactuated autonomous vehicles with parametric modeling uncertainty", IEEE TAC
52(8), 2007 (and Aguiar, Cremean, Hespanha, CDC 2003): track a point offset by a
small constant vector ``delta`` from the vehicle, which removes the
underactuation; the position error converges to a ball whose size scales with
``|delta|``. Their law assumes equal surge and sway mass; this one is *derived*
for eqs (1), (2) of the paper with ``M_1 != M_2`` (``../shared/docs/PEERS.md``
section 2; unpublished, checked in ``tests/test_peers.py`` by the Lyapunov
derivative along the plant's own flow).

Derivation (equation labels (B1)-(B9) are this module's; ``docs/peers.md``
writes them out). With ``R = R(psi)``, ``S(r) = [[0, -r], [r, 0]]``,
``nu = (u, v)``::

    e  = R^T (p - p_d),  w = R^T p_d',  a = R^T p_d'',  j = R^T p_d'''              (B1)
    e' = nu - w - S(r) e                                                             (B2)
    z1 = nu - w + k_e e,   phi = z1 - delta,   delta = (delta_1, 0)                  (B3)
    z1' = h0 + (M_1 tau_u, 0) + r g                                                  (B4)
      h0 = (M_1 X_u u - a_1 + k_e (u - w_1),  M_2 Y_v v - a_2 + k_e (v - w_2))
      g  = (M_1 a_23 v - w_2 + k_e e_2,  M_2 a_13 u + w_1 - k_e e_1)
    (M_1 tau_u, 0) + alpha_r g = -K_phi phi - e - h0                                 (B5)
      alpha_r = (-k_phi2 phi_2 - e_2 - h0_2) / g_2                  virtual yaw rate
      tau_u   = (-k_phi1 phi_1 - e_1 - h0_1 - alpha_r g_1) / M_1
    z2 = r - alpha_r                                                                 (B6)
    tau_r = (alpha_r' - k_z z2 - g^T phi) / M_3 - N_r r - a_12 u v                   (B7)
    V  = |e|^2/2 + |phi|^2/2 + z2^2/2                                                (B8)
    V' = -k_e |e|^2 - phi^T K_phi phi - k_z z2^2 + e^T delta                         (B9)

so ``V' < 0`` outside ``|e| <= |delta| / k_e``: the position error ends in that
ball (on the paper's cases it settles at about ``0.6-0.7 |delta|``).
``alpha_r'`` is computed in closed form from the nominal ``u'`` (with this
``tau_u``), ``v'`` and ``p_d'''``, never from ``r'``: no algebraic loop. The law
is singular where ``g_2 = M_2 a_13 u + w_1 - k_e e_1`` vanishes (``|g_2| <
g_min``). Tracking, ``w_1`` is close to ``u``, so ``g_2`` is close to ``0.524 u -
k_e e_1`` on this plant (``M_2 a_13 = -0.476``): zero when the vehicle reverses,
and when it runs ahead of the reference point along its own axis by ``e_1 =
0.524 u / k_e`` (0.79 m at 1.5 m/s; reached on the suite ``remus``, see
docs/remus.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bench.control import Controller, validate_gains
from bench.registry import controllers

__all__ = ["BacksteppingController", "BacksteppingGains", "backstepping_law"]


def backstepping_law(x, y, psi, u, v, r,
                     x_d, y_d, x_d1, y_d1, x_d2, y_d2, x_d3, y_d3,
                     M_1, M_2, M_3, X_u, Y_v, N_r, a_12, a_13, a_23,
                     k_e, k_phi1, k_phi2, k_z, delta_1, g_min):
    """The backstepping law (B1)-(B7); elementwise (floats or arrays of one shape), no integrator states.

    Returns ``(tau_u, tau_r, u_d, v_d, e_u, e_v, e_1, e_2, alpha_r, z2, g_2, V, singular)``:
    the control, then the signals: ``u_d, v_d = w - k_e e + delta`` (the body
    velocity at which ``phi = 0``), ``e_u, e_v = phi`` (m/s), the body-frame
    position error ``e`` (m), ``alpha_r`` (rad/s), ``z2`` (rad/s), ``g_2`` (m/s)
    and the Lyapunov function ``V`` (B8).
    """
    c = np.cos(psi)
    s = np.sin(psi)
    # (B1): reference and error in the body frame
    w1 = c * x_d1 + s * y_d1
    w2 = -s * x_d1 + c * y_d1
    ac1 = c * x_d2 + s * y_d2
    ac2 = -s * x_d2 + c * y_d2
    j1 = c * x_d3 + s * y_d3
    j2 = -s * x_d3 + c * y_d3
    dx = x - x_d
    dy = y - y_d
    e1 = c * dx + s * dy
    e2 = -s * dx + c * dy
    # (B2) and the derivatives of the rotated reference: d/dt R^T q = -S(r) R^T q + R^T q'
    de1 = u - w1 + r * e2
    de2 = v - w2 - r * e1
    dw1 = r * w2 + ac1
    dw2 = -r * w1 + ac2
    da1 = r * ac2 + j1
    da2 = -r * ac1 + j2
    # (B3), (B4)
    phi1 = u - w1 + k_e * e1 - delta_1
    phi2 = v - w2 + k_e * e2
    h01 = M_1 * X_u * u - ac1 + k_e * (u - w1)
    h02 = M_2 * Y_v * v - ac2 + k_e * (v - w2)
    g1 = M_1 * a_23 * v - w2 + k_e * e2
    g2 = M_2 * a_13 * u + w1 - k_e * e1
    singular = np.abs(g2) < g_min
    g2s = np.where(singular, 1.0, g2)
    # (B5): the virtual yaw rate, then tau_u
    N2 = -k_phi2 * phi2 - e2 - h02
    alpha_r = N2 / g2s
    tau_u = (-k_phi1 * phi1 - e1 - h01 - alpha_r * g1) / M_1
    # nominal accelerations with this tau_u (eq 2): what alpha_r' needs
    du = M_1 * (X_u * u + a_23 * v * r + tau_u)
    dv = M_2 * (Y_v * v + a_13 * u * r)
    dphi2 = dv - dw2 + k_e * de2
    dh02 = M_2 * Y_v * dv - da2 + k_e * (dv - dw2)
    dg2 = M_2 * a_13 * du + dw1 - k_e * de1
    dN2 = -k_phi2 * dphi2 - de2 - dh02
    dalpha_r = (dN2 - alpha_r * dg2) / g2s
    # (B6), (B7)
    z2 = r - alpha_r
    tau_r = (dalpha_r - k_z * z2 - (g1 * phi1 + g2 * phi2)) / M_3 - N_r * r - a_12 * u * v
    tau_r = np.where(singular, np.nan, tau_r)  # undefined; tau_u (with a placeholder g_2) stays finite
    V = 0.5 * (e1 * e1 + e2 * e2 + phi1 * phi1 + phi2 * phi2 + z2 * z2)  # (B8)
    u_d = u - phi1
    v_d = v - phi2
    return tau_u, tau_r, u_d, v_d, phi1, phi2, e1, e2, alpha_r, z2, g2, V, singular


@dataclass(frozen=True)
class _Magnitudes:
    k_e: float
    k_phi1: float
    k_phi2: float
    k_z: float
    g_min: float


@dataclass(frozen=True)
class BacksteppingGains:
    """Gains of (B3)-(B7); the defaults are PEERS.md section 2's (k_e = 1, K_phi = 2 I, k_z = 5).

    ``delta_1`` sets the residual error (a ball of radius ``|delta_1| / k_e``,
    (B9)); it must be negative (the offset point behind the vehicle keeps
    ``g_2`` away from zero when going forward) or zero, which this plant's
    unequal masses allow (``g_2 = (1 + M_2 a_13) u > 0`` at the reference).
    """

    k_e: float = 1.0  #: position error gain (1/s), (B3)
    k_phi1: float = 2.0  #: surge velocity error gain (1/s), (B5)
    k_phi2: float = 2.0  #: sway velocity error gain (1/s), (B5)
    k_z: float = 5.0  #: yaw-rate error gain (1/s), (B7)
    delta_1: float = -0.05  #: offset of the tracked point along the body x axis (m), (B3); <= 0
    g_min: float = 1e-3  #: |g_2| below this is singular (m/s), (B5)

    def __post_init__(self) -> None:
        import math

        d = self.delta_1
        if isinstance(d, bool) or not isinstance(d, (int, float)) or not math.isfinite(d) or d > 0:
            raise ValueError(f"gain 'delta_1': found {d!r}, expected a finite number <= 0")
        validate_gains(_Magnitudes(self.k_e, self.k_phi1, self.k_phi2, self.k_z, self.g_min))
        for name in ("k_e", "g_min"):
            if getattr(self, name) <= 0:
                raise ValueError(f"gain '{name}': found {getattr(self, name)!r}, expected a finite positive number")


@controllers.register("backstepping")
class BacksteppingController(Controller):
    """Offset-point backstepping (Aguiar & Hespanha structure), derived for unequal surge and sway masses."""

    name = "backstepping"
    description = "Offset-point backstepping (Aguiar & Hespanha 2007 structure), derived for M_1 != M_2"
    equations = "(B1)-(B9) of docs/peers.md (Aguiar & Hespanha 2007 structure; derived for eqs (1), (2))"
    state_names = ()
    signal_names = ("u_d", "v_d", "e_u", "e_v", "e_1", "e_2", "alpha_r", "z2", "g_2", "V")
    signal_units = {"u_d": "m/s", "v_d": "m/s", "e_u": "m/s", "e_v": "m/s", "e_1": "m", "e_2": "m",
                    "alpha_r": "rad/s", "z2": "rad/s", "g_2": "m/s", "V": "m^2/s^2 (mixed: see (B8))"}
    Gains = BacksteppingGains

    kernel = staticmethod(backstepping_law)

    def kernel_args(self) -> np.ndarray:
        """The nominal model's coefficients and the gains, in :func:`backstepping_law` order."""
        g = self.gains
        return np.array([*self.model.coefficients(), g.k_e, g.k_phi1, g.k_phi2, g.k_z, g.delta_1, g.g_min])

    def singular_message(self, t: float, signals: dict[str, np.ndarray], i: int) -> str:
        g2 = float(signals["g_2"][i])
        return (f"{self.name}: |g_2| = {abs(g2):.3g} < g_min = {self.gains.g_min:g} m/s at t = {t:.3f} s "
                "((B5) undefined)")
