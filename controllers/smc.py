"""Sliding-mode trajectory tracking: the kinematic layers (eqs 7, 9, 10) and the
dynamic layer (eqs 16-24) they share.

References
----------
Paper: "Trajectory Tracking Sliding Mode Control of Underactuated AUVs",
section 4 (eqs 10, 16-24), section 5 (gains). Ashrafiuon et al. [6] (eq 7) and
the correction of [26] (eq 9). The equations are implemented exactly as written
out in ``docs/equations.md``: ``M_6 -> M_3``, ``a_26 -> a_23``,
``a_16 -> a_13``, third derivatives of the reference in Gamma (24), ``tau_u``
computed before ``tau_r`` (the nominal ``u_dot`` it produces feeds ``x_e''``),
``sign(s) ~ tanh(gamma s)``, and ``|b| < b_min`` reported as singular.

Every function below is elementwise (floats or arrays of one shape) and pure,
so it serves a batch under numpy and a scalar under ``numba.njit``.

Kinematic layer: the earth-frame velocity asked for, ``w = (p, q)``, and its
first two derivatives. Dynamic layer: surge force ``tau_u`` (N) from eq (22) and
yaw moment ``tau_r`` (N m) from eq (23) making ``(u, v)`` track
``u_d = p cos psi + q sin psi``, ``v_d = -p sin psi + q cos psi``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from bench.control import Controller, Information, Tunable, validate_gains
from bench.registry import controllers

__all__ = [
    "PaperSMC",
    "SMCGains",
    "SlidingModeController",
    "dynamic_surge",
    "dynamic_yaw",
    "kinematic_linear",
    "kinematic_linear_accel",
    "kinematic_saturated",
    "kinematic_saturated_accel",
    "smc_law",
]


# ---------------------------------------------------------------------------
# kinematic layers: (p, q, p', q') then (p'', q'')
# ---------------------------------------------------------------------------
def kinematic_linear(x_e, y_e, x_e1, y_e1, x_d1, y_d1, x_d2, y_d2, k):
    """Eq (9) (eq (7) with ``k = 0``): ``p = x_d' - k x_e``, ``p' = x_d'' - k x_e'``."""
    return x_d1 - k * x_e, y_d1 - k * y_e, x_d2 - k * x_e1, y_d2 - k * y_e1


def kinematic_linear_accel(x_e2, y_e2, x_d3, y_d3, k):
    """Eq (9): ``p'' = x_d''' - k x_e''``."""
    return x_d3 - k * x_e2, y_d3 - k * y_e2


def kinematic_saturated(x_e, y_e, x_e1, y_e1, x_d1, y_d1, x_d2, y_d2, k_x, k_y, l_x, l_y):
    """Eq (10): ``p = x_d' - l_x tanh(k_x x_e / l_x)``, ``p' = x_d'' - Upsilon_1`` (eq 24)."""
    th_x = np.tanh(k_x * x_e / l_x)
    th_y = np.tanh(k_y * y_e / l_y)
    ups_1 = k_x * x_e1 * (1.0 - th_x * th_x)  # Upsilon_1 = k_x x_e' sech^2(z_x)
    ups_2 = k_y * y_e1 * (1.0 - th_y * th_y)
    return x_d1 - l_x * th_x, y_d1 - l_y * th_y, x_d2 - ups_1, y_d2 - ups_2


def kinematic_saturated_accel(x_e, y_e, x_e1, y_e1, x_e2, y_e2, x_d3, y_d3, k_x, k_y, l_x, l_y):
    """Eq (10): ``p'' = x_d''' - Upsilon_1'``,
    ``Upsilon_1' = k_x sech^2(z_x) [x_e'' - 2 (k_x/l_x) tanh(z_x) x_e'^2]``."""
    th_x = np.tanh(k_x * x_e / l_x)
    th_y = np.tanh(k_y * y_e / l_y)
    dups_1 = k_x * (1.0 - th_x * th_x) * (x_e2 - 2.0 * (k_x / l_x) * th_x * x_e1 * x_e1)
    dups_2 = k_y * (1.0 - th_y * th_y) * (y_e2 - 2.0 * (k_y / l_y) * th_y * y_e1 * y_e1)
    return x_d3 - dups_1, y_d3 - dups_2


# ---------------------------------------------------------------------------
# dynamic layer, eqs (16)-(24)
# ---------------------------------------------------------------------------
def dynamic_surge(psi, u, v, r, p, q, p1, q1, I_u, I_v, M_1, M_2, X_u, Y_v, a_13, a_23,
                  lambda_1, lambda_2, lambda_3, k_1, W_1, gamma):
    """Desired velocities, errors, surfaces (16), (17) and ``tau_u`` of eq (22).

    ``I_u``, ``I_v`` are ``integral(e_u)``, ``integral(e_v)`` (m). Returns
    ``(u_d, v_d, e_u, e_v, u_d_dot, v_dot, e_v_dot, S_1, S_2, tau_u, u_dot)``
    where ``v_dot`` and ``u_dot`` are the nominal model's (the latter with this
    ``tau_u``).
    """
    c = np.cos(psi)
    s = np.sin(psi)
    u_d = p * c + q * s
    v_d = -p * s + q * c
    e_u = u - u_d
    e_v = v - v_d
    u_d_dot = p1 * c + q1 * s + r * v_d
    v_d_dot = -p1 * s + q1 * c - r * u_d
    v_dot = M_2 * (Y_v * v + a_13 * u * r)  # nominal sway, eq (2)
    e_v_dot = v_dot - v_d_dot
    S_1 = e_u + lambda_1 * I_u  # eq (16)
    S_2 = e_v_dot + lambda_3 * e_v + lambda_2 * I_v  # eq (17)
    # eq (22): tau_u = tau_u,eq + tau_u,sw, sign ~ tanh(gamma .)
    tau_u = -X_u * u - a_23 * v * r + (u_d_dot - lambda_1 * e_u - k_1 * S_1 - W_1 * np.tanh(gamma * S_1)) / M_1
    u_dot = M_1 * (X_u * u + a_23 * v * r + tau_u)  # nominal surge with this tau_u
    return u_d, v_d, e_u, e_v, u_d_dot, v_dot, e_v_dot, S_1, S_2, tau_u, u_dot


def dynamic_yaw(psi, u, v, r, p1, q1, p2, q2, u_d, u_d_dot, v_dot, u_dot, e_v, e_v_dot, S_2,
                M_2, M_3, Y_v, N_r, a_12, a_13, lambda_2, lambda_3, k_2, W_2, gamma, b_min):
    """``Gamma`` (24), ``b`` and ``tau_r`` of eq (23). Returns ``(Gamma, b, tau_r, singular)``.

    Where ``|b| < b_min`` the law is undefined: ``tau_r`` is NaN and
    ``singular`` is true.
    """
    c = np.cos(psi)
    s = np.sin(psi)
    Gamma = -p2 * s + q2 * c - (p1 * c + q1 * s) * r - u_d_dot * r  # eq (24), third derivatives
    b = M_3 * (M_2 * a_13 * u + u_d)
    singular = np.abs(b) < b_min
    b_safe = np.where(singular, 1.0, b)
    num = -M_2 * (Y_v * v_dot + a_13 * u_dot * r) + Gamma - lambda_3 * e_v_dot - lambda_2 * e_v \
        - k_2 * S_2 - W_2 * np.tanh(gamma * S_2)
    tau_r = -N_r * r - a_12 * u * v + num / b_safe  # eq (23)
    tau_r = np.where(singular, np.nan, tau_r)
    return Gamma, b, tau_r, singular


def smc_law(x, y, psi, u, v, r, I_u, I_v,
            x_d, y_d, x_d1, y_d1, x_d2, y_d2, x_d3, y_d3,
            saturated, M_1, M_2, M_3, X_u, Y_v, N_r, a_12, a_13, a_23,
            k_x, k_y, l_x, l_y, lambda_1, lambda_2, lambda_3, k_1, k_2, W_1, W_2, gamma, b_min):
    """The whole sliding-mode law for one kinematic layer.

    A controller kernel (see :class:`bench.control.Controller`): ``saturated``
    (> 0) selects eq (10) (gains ``k_x, k_y, l_x, l_y``); otherwise the linear
    layer of eq (9) with ``k = k_x`` (eq (7) when ``k_x = 0``).
    Returns ``(tau_u, tau_r, e_u, e_v, u_d, v_d, e_u, e_v, S_1, S_2, b, singular)``:
    the control, ``z_dot = (e_u, e_v)``, then the signals.
    """
    c = np.cos(psi)
    s = np.sin(psi)
    x_e = x - x_d
    y_e = y - y_d
    x_e1 = u * c - v * s - x_d1  # measured velocity, eq (4)
    y_e1 = u * s + v * c - y_d1
    if saturated > 0.0:
        p, q, p1, q1 = kinematic_saturated(x_e, y_e, x_e1, y_e1, x_d1, y_d1, x_d2, y_d2, k_x, k_y, l_x, l_y)
    else:
        p, q, p1, q1 = kinematic_linear(x_e, y_e, x_e1, y_e1, x_d1, y_d1, x_d2, y_d2, k_x)
    u_d, v_d, e_u, e_v, u_d_dot, v_dot, e_v_dot, S_1, S_2, tau_u, u_dot = dynamic_surge(
        psi, u, v, r, p, q, p1, q1, I_u, I_v, M_1, M_2, X_u, Y_v, a_13, a_23,
        lambda_1, lambda_2, lambda_3, k_1, W_1, gamma)
    # x_e'' from the nominal accelerations (tau_u first, then tau_r: no algebraic loop)
    x_e2 = u_dot * c - u * r * s - v_dot * s - v * r * c - x_d2
    y_e2 = u_dot * s + u * r * c + v_dot * c - v * r * s - y_d2
    if saturated > 0.0:
        p2, q2 = kinematic_saturated_accel(x_e, y_e, x_e1, y_e1, x_e2, y_e2, x_d3, y_d3, k_x, k_y, l_x, l_y)
    else:
        p2, q2 = kinematic_linear_accel(x_e2, y_e2, x_d3, y_d3, k_x)
    Gamma, b, tau_r, singular = dynamic_yaw(
        psi, u, v, r, p1, q1, p2, q2, u_d, u_d_dot, v_dot, u_dot, e_v, e_v_dot, S_2,
        M_2, M_3, Y_v, N_r, a_12, a_13, lambda_2, lambda_3, k_2, W_2, gamma, b_min)
    return tau_u, tau_r, e_u, e_v, u_d, v_d, e_u, e_v, S_1, S_2, b, singular


# ---------------------------------------------------------------------------
# controllers
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class SMCGains:
    """Gains of the sliding-mode laws; defaults are the paper's, section 5."""

    l_x: float = 2.0  #: saturation of eq (10) in x (m/s)
    l_y: float = 2.0  #: saturation of eq (10) in y (m/s)
    k_x: float = 0.5  #: position gain of eq (10) in x (1/s); eq (9)'s k
    k_y: float = 0.5  #: position gain of eq (10) in y (1/s)
    lambda_1: float = 2.0  #: surge surface, eq (16) (1/s)
    lambda_2: float = 7.0  #: sway surface integral gain, eq (17) (1/s^2)
    lambda_3: float = 8.0  #: sway surface, eq (17) (1/s)
    k_1: float = 0.0  #: proportional reaching gain, eq (20) (1/s)
    k_2: float = 0.0  #: proportional reaching gain, eq (21) (1/s)
    W_1: float = 0.5  #: switching gain, eq (20) (m/s^2)
    W_2: float = 3.0  #: switching gain, eq (21) (m/s^3)
    gamma: float = 10.0  #: slope of tanh(gamma s) replacing sign(s) (not given by the paper)
    b_min: float = 1e-5  #: |b| below this is singular (m/(s kg m^2)); the paper's law reaches ~0.004 on the circle

    def __post_init__(self) -> None:
        validate_gains(self)


class SlidingModeController(Controller):
    """The dynamic layer (16)-(24) under a kinematic layer chosen by subclasses."""

    saturated: ClassVar[bool] = True
    state_names = ("int_e_u", "int_e_v")
    signal_names = ("u_d", "v_d", "e_u", "e_v", "S_1", "S_2", "b")
    signal_units = {"u_d": "m/s", "v_d": "m/s", "e_u": "m/s", "e_v": "m/s", "S_1": "m/s", "S_2": "m/s^2",
                    "b": "m/(s kg m^2)"}
    Gains = SMCGains

    kernel = staticmethod(smc_law)

    def kinematic_args(self) -> tuple[float, float, float, float, float]:
        """``(saturated, k_x, k_y, l_x, l_y)`` selecting the kinematic layer in :func:`smc_law`.

        The hook subclasses override: eq (10) here (``saturated = 1``, the
        gains' ``k_x, k_y, l_x, l_y``); ``saturated = 0`` selects eq (9) with
        ``k = k_x``, and eq (7) when ``k_x = 0`` as well.
        """
        g = self.gains
        return (1.0 if self.saturated else 0.0, g.k_x, g.k_y, g.l_x, g.l_y)

    def kernel_args(self) -> np.ndarray:
        """``saturated``, the nominal model's coefficients and the gains, in :func:`smc_law` order."""
        g = self.gains
        saturated, k_x, k_y, l_x, l_y = self.kinematic_args()
        return np.array([saturated, *self.model.coefficients(), k_x, k_y, l_x, l_y,
                         g.lambda_1, g.lambda_2, g.lambda_3, g.k_1, g.k_2, g.W_1, g.W_2, g.gamma, g.b_min])

    def singular_message(self, t: float, signals: dict[str, np.ndarray], i: int) -> str:
        b = float(signals["b"][i])
        return f"{self.name}: |b| = {abs(b):.3g} < b_min = {self.gains.b_min:g} at t = {t:.3f} s (eq 23 undefined)"


@controllers.register("smc")
class PaperSMC(SlidingModeController):
    """The paper's sliding-mode law: desired velocities of eq (10), dynamic layer eqs (16)-(24)."""

    name = "smc"
    description = "The paper's SMC: desired velocities eq (10), surfaces (16)-(17), control (22)-(24)"
    equations = "eqs (10), (16)-(24)"
    #: Designs on its nominal model, measures the velocity over ground, knows no current, reads no preview.
    information = Information(model="nominal", velocity="ground", current="unknown", preview=0.0)
    saturated = True
    #: ``bench tune``'s search (docs/tuning.md): each range holds the paper's value and the REMUS scale's
    #: (datasets/gains/smc-remus.toml) with a decade or more to spare. Not tuned: l_x, l_y (Remark 1: set by the
    #: vehicle's velocity limits), b_min (a numerical guard).
    tunable = {
        "k_x": Tunable(0.02, 5.0),  # 1/s: paper 0.5, REMUS 0.25; above 5 the layer outruns a 20 Hz loop
        "k_y": Tunable(0.02, 5.0),  # 1/s: as k_x
        "lambda_1": Tunable(0.03, 20.0),  # 1/s: paper 2, REMUS 0.3
        "lambda_2": Tunable(0.05, 50.0),  # 1/s^2: paper 7, REMUS 0.5
        "lambda_3": Tunable(0.1, 50.0),  # 1/s: paper 8, REMUS 1.4
        "k_1": Tunable(0.0, 5.0, log=False),  # 1/s: linear, the paper's 0 included (REMUS 0.5)
        "k_2": Tunable(0.0, 5.0, log=False),  # 1/s: linear, the paper's 0 included (REMUS 1.0)
        "W_1": Tunable(0.005, 5.0),  # m/s^2: paper 0.5, REMUS 0.05 (a quarter of the thrust margin)
        "W_2": Tunable(0.01, 30.0),  # m/s^3: paper 3, REMUS 0.1 (a third of the fin's reach)
        "gamma": Tunable(0.5, 100.0),  # boundary-layer slope: paper 10, REMUS 5; 100 is nearly sign()
    }
