"""A linearised LQR baseline: tracking-error dynamics in the reference's path frame,
linearised about the reference's trim motion, designed with python-control.

References
----------
Paper: "Trajectory Tracking Sliding Mode Control of Underactuated AUVs",
section 1 (linearisation about an operating forward speed as the usual
alternative to SMC), eqs (1), (2) (the plant). Issue 3 of this project (the
baselines). A. E. Bryson and Y.-C. Ho, *Applied Optimal Control*, 1975,
section 5.4 (choice of the weights: ``Q_ii = 1 / (max acceptable x_i)^2``,
``R_jj = 1 / (max acceptable u_j)^2``). python-control 0.10: ``control.nlsys``,
``control.find_operating_point``, ``control.linearize``, ``control.lqr``.

Error coordinates
-----------------
Our references are lines and circles: the reference moves at a constant speed
``V`` (m/s) with a constant turn rate ``omega`` (rad/s) along its path angle
``chi_d = atan2(y_d', x_d')``. In the frame that moves and turns with it
(the *path frame*) the tracking-error dynamics are time invariant::

    e_s   =  cos(chi_d) x_e + sin(chi_d) y_e            along-track error (m)
    e_n   = -sin(chi_d) x_e + cos(chi_d) y_e            cross-track error (m, starboard positive in NED)
    theta = psi - chi_d                                  heading relative to the path (rad)

    e_s'   = u cos(theta) - v sin(theta) - V + omega e_n      eq (1) turned by -chi_d
    e_n'   = u sin(theta) + v cos(theta)     - omega e_s
    theta' = r - omega
    u', v', r'                                                eq (2), sway unactuated

(:func:`error_dynamics`, built on the plant's python-control system
:func:`bench.plants.remus.as_iosys`: its update function evaluated at ``psi = theta``,
so the velocities are the plant's own and there is one plant definition).

Trim
----
The *trim* is the equilibrium of these dynamics on the reference,
``e_s = e_n = 0``: the constant surge ``u_0``, sway ``v_0``, yaw rate
``r_0 = omega``, relative heading ``theta_0`` and inputs ``tau_u0, tau_r0`` at
which the underactuated vehicle moves with the reference. It is solved
numerically from the plant with :func:`control.find_operating_point` (states
``e_s, e_n`` fixed at 0, the other four states and both inputs free), never by
hand. On a line ``v_0 = 0``; on a turn the sway equation forces
``v_0 = -a_13 u_0 r_0 / Y_v != 0``: the vehicle crabs, with its nose turned
inwards by the crab angle ``atan2(v_0, u_0)``, so the desired heading is
``psi_d = chi_d + theta_0 = chi_d - atan2(v_0, u_0)``.

Law
---
Error vector ``e = (e_s, e_n, e_psi, e_u, e_v, e_r)`` with
``e_psi = wrap(psi - psi_d)`` in (-pi, pi] (``arctan2(sin, cos)``),
``e_u = u - u_0``, ``e_v = v - v_0``, ``e_r = r - r_0``::

    (tau_u, tau_r) = (tau_u0, tau_r0) - K e

``K`` (2 x 6) is :func:`control.lqr` on :func:`control.linearize` of
:func:`error_dynamics` at the trim. The trim and ``K`` are constant per
reference; :meth:`LQRController.design` computes them once per distinct
``(V, omega)`` (cached) and hands them to the elementwise kernel
:func:`lqr_law` as per-element arguments. The desired surge and sway
(signals ``u_d``, ``v_d``) are the trim's ``u_0``, ``v_0``.

Weights (Bryson's rule, :class:`LQRGains`): ``Q = diag(1 / e_max^2)``,
``R = diag(1 / tau_max^2)``, with the largest errors and inputs we accept:

=============  =========  =======================================================
quantity       maximum    why
=============  =========  =======================================================
``e_s``        1 m        along-track lag; weighted less than the path error
``e_n``        0.5 m      cross-track error: the path error proper
``e_psi``      0.5 rad    ~30 deg, beyond which the linearisation is poor
``e_u``        0.5 m/s    half the reference speed
``e_v``        0.5 m/s    sway is unactuated; only its deviation from trim
``e_r``        0.5 rad/s  half the circle's turn rate
``tau_u``      40 N       the order of the largest trim force (36 N, circle)
``tau_r``      20 N m     ~3 times the circle's trim moment (6.7 N m)
=============  =========  =======================================================

Closed-loop poles of the linearisation (1/s): slowest -0.51 (and
-0.57 +- 0.61j / 0.67j) on the two lines, -0.66 +- 1.12j on the circle, so
an initial error decays by ``exp(-0.5 * 20) ~ 5e-5`` before the last 10 s of a
30 s run. The weights are not critical: halving or doubling any of
``e_n_max``, ``e_psi_max``, ``e_v_max``, ``e_r_max``, ``tau_u_max``,
``tau_r_max`` keeps every case tracked to < 1 cm over the last 10 s
(measured). The one that matters is the ratio ``e_s_max / e_u_max``, which
sets the along-track bandwidth: doubling it (``e_s_max = 2`` or
``e_u_max = 0.25``) moves the slowest pole to -0.25 and leaves ~5 cm on the
offset line after 20 s; 8 times it leaves 0.5 m. Without disturbance the
initial errors are far beyond these maxima (the circle starts 115 deg off the
desired heading, the offset line 5 m behind), so the peak inputs exceed
``tau_max`` (~300 N, ~210 N m); the plant has no actuator limits.

No integral action. It was tried here (integrators of ``e_s``, ``e_n`` through
``control.lqr(..., integral_action=...)``, also with tanh-limited integration
against windup). Integral weights strong enough to remove a constant
disturbance's offset (eq 37) within a 30 s run (maxima of 2 m s) wind up on
the offset line's 5 m initial lag, push the surge to 3-4 m/s, where the
lateral loop designed at 1 m/s (whose Munk moment ``a_12 u v`` grows with
``u``) loses the heading, and the run drifts off by tens of metres; weaker
ones (3-10 m s) do not converge within 30 s. The LQR is therefore a pure
state feedback; its bounded steady offset under the constant disturbance
(~0.2 m) is a documented property of this baseline. The law with integral
action and anti-windup is ``lqi`` (:mod:`bench.controllers.lqi`).

Information: the design model, or the plant (``lqr-plant``)
-----------------------------------------------------------
``lqr`` declares ``information.model = "nominal"``: it designs on the
suite's design model, the ``model`` it is built with (on the paper suite the
paper's Table 1, which is also the plant; on the suite ``remus`` the
identified ``remus-3dof:prestero-identified``), like every model-based law.
Its earlier design on the true plant stays available only as a declared
variant, ``lqr-plant`` (:class:`LQRPlantController`, ``model = "plant"``,
same gains), told the plant by :meth:`LQRController.prepare`. It designs on
the batch's true parameter set when every element shares one (else the
plant's default set, the published model; never a sweep's per-element
draws). On the paper's 3-DOF form that set replaces the model in the design
above (on the paper suite: the same designs as ``lqr``'s, bit for bit). On a
plant of another form (``remus-prestero``) :func:`plant_error_dynamics` is
the same path-frame error system built on the plant's own kernel *through
its allocation* (the law's command ``(tau_u, tau_r)`` -> thrust and rudder
angle -> the plant), trimmed and linearised with python-control as above
(:func:`design_lqr_on_plant`), with Bryson's input maxima lowered to what
the run's actuators can exert at the trim (on remus-prestero 10 N and
``|N_uudr| u_0^2 15 deg`` = 3.6 N m at 1.5 m/s). These designs are cached
on disk as the paper-form ones are (:func:`cached_design_on_plant`: keyed by
the plant's kernels' source, its parameter set, its inputs, the actuator
limits, the gains, ``V`` and ``omega``), so a warm run on the plant imports
python-control no more than one on the paper's.

Gain scheduling
---------------
A reference whose speed or turn rate is not constant (a survey's smooth turns,
a Lissajous figure eight) has no single trim. Its design is a schedule on the
reference's signed curvature ``kappa = (x_d' y_d'' - y_d' x_d'') / V^3``
(:func:`reference_schedule`): the reference is sampled at 2 Hz over its pieces
(or 600 s); :data:`SCHEDULE_POINTS` designs at its mean speed ``V_bar`` and
turn rates ``kappa_j V_bar`` on a uniform curvature grid spanning it
(:class:`ScheduledDesign`). The kernel (:func:`lqr_law` with ``1 + 19 n``
arguments) interpolates trim and ``K`` linearly in the instantaneous curvature
(clamped to the grid) and scales the trim with the reference's instantaneous
speed ``V``: ``u_0, v_0`` by ``V / V_bar``, ``tau_u0, tau_r0`` by ``(V /
V_bar)^2``, ``r_0 = kappa V``. A batch that mixes both forms gives its
constant designs as schedules of equal points (the interpolation returns them
to rounding). Lines and circles keep the single design of above.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields, replace
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from bench.control import Controller, Information, Tunable
from bench.registry import controllers
from bench.scenarios import reference_kernel
from bench.plants.remus import PAPER, RemusParams, as_iosys, iosys_updfcn

if TYPE_CHECKING:
    import control

__all__ = [
    "ERROR_NAMES",
    "LQRController",
    "LQRPlantController",
    "LQRDesign",
    "LQRGains",
    "cache_design",
    "cached_design",
    "cached_design_on_plant",
    "design_cache_key",
    "design_lqr",
    "error_dynamics",
    "error_system",
    "find_trim",
    "lqr_fixed",
    "lqr_law",
    "plant_error_dynamics",
    "plant_error_system",
    "reference_motion",
    "reference_schedule",
    "ScheduledDesign",
    "design_lqr_on_plant",
]

#: The LQR's state, in the order of the columns of K.
ERROR_NAMES = ("e_s", "e_n", "e_psi", "e_u", "e_v", "e_r")
#: Arguments of :func:`lqr_law` after the reference: 6 trim values, then the 12 entries of K.
N_KERNEL_ARGS = 18


# ---------------------------------------------------------------------------
# the pure law
# ---------------------------------------------------------------------------
def lqr_fixed(x, y, psi, u, v, r,
              x_d, y_d, x_d1, y_d1, x_d2, y_d2, x_d3, y_d3,
              u_0, v_0, r_0, theta_0, tau_u0, tau_r0,
              K_us, K_un, K_upsi, K_uu, K_uv, K_ur,
              K_rs, K_rn, K_rpsi, K_ru, K_rv, K_rr):
    """The LQR tracking law about one trim, elementwise (floats or arrays of one shape).

    A controller kernel (see :class:`bench.control.Controller`) without
    integrator states. The reference sample gives the path angle
    ``chi_d = atan2(y_d', x_d')``; the arguments after it are the trim
    (``u_0, v_0`` m/s, ``r_0`` rad/s, ``theta_0`` rad, ``tau_u0`` N, ``tau_r0``
    N m) and the two rows of ``K`` (columns in the order of :data:`ERROR_NAMES`).
    Returns ``(tau_u, tau_r, u_d, v_d, e_u, e_v, e_s, e_n, e_psi, e_r,
    singular)``: the control, the signals, and ``singular`` (always false: the
    law is defined everywhere).
    """
    chi = np.arctan2(y_d1, x_d1)  # path angle of the reference (rad)
    c = np.cos(chi)
    s = np.sin(chi)
    x_e = x - x_d
    y_e = y - y_d
    e_s = c * x_e + s * y_e  # along-track (m)
    e_n = -s * x_e + c * y_e  # cross-track (m), starboard of the path positive (NED: x north, y east)
    a = psi - chi - theta_0  # psi - psi_d
    e_psi = np.arctan2(np.sin(a), np.cos(a))  # wrapped to (-pi, pi]
    e_u = u - u_0
    e_v = v - v_0
    e_r = r - r_0
    tau_u = tau_u0 - (K_us * e_s + K_un * e_n + K_upsi * e_psi + K_uu * e_u + K_uv * e_v + K_ur * e_r)
    tau_r = tau_r0 - (K_rs * e_s + K_rn * e_n + K_rpsi * e_psi + K_ru * e_u + K_rv * e_v + K_rr * e_r)
    zero = 0.0 * x
    u_d = u_0 + zero  # desired surge and sway: the trim, (B,) like the state
    v_d = v_0 + zero
    singular = zero > 1.0
    return tau_u, tau_r, u_d, v_d, e_u, e_v, e_s, e_n, e_psi, e_r, singular


def lqr_law(x, y, psi, u, v, r, x_d, y_d, x_d1, y_d1, x_d2, y_d2, x_d3, y_d3, *a):
    """The LQR law (:class:`bench.control.Controller` kernel): about one trim, or gain-scheduled.

    ``a`` of 18 numbers: one design (:func:`lqr_fixed`'s trim and ``K``), the
    law for lines and circles. ``a`` of ``1 + 19 n`` numbers (``n >= 2``): a
    schedule on the reference's signed curvature ``kappa = (x_d' y_d'' - y_d'
    x_d'') / V^3`` (module docstring, "Gain scheduling"): the mean speed
    ``V_bar`` (m/s), a uniform grid ``kappa_0 < .. < kappa_{n-1}`` (1/m), then
    one design of 18 numbers per grid point, designed at ``(V_bar, kappa_j
    V_bar)``. The trim and ``K`` are interpolated linearly in ``kappa``
    (clamped to the grid); the trim's speeds scale with the reference's speed
    ``V``: ``u_0, v_0`` by ``V / V_bar``, ``tau_u0, tau_r0`` by ``(V / V_bar)^2``
    (quadratic drag and fin moment), and ``r_0 = kappa V``.
    """
    if len(a) == 18:
        return lqr_fixed(x, y, psi, u, v, r, x_d, y_d, x_d1, y_d1, x_d2, y_d2, x_d3, y_d3,
                         a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8], a[9], a[10], a[11],
                         a[12], a[13], a[14], a[15], a[16], a[17])
    n = (len(a) - 1) // 19
    V_bar = a[0]
    V = np.sqrt(x_d1 * x_d1 + y_d1 * y_d1)
    kappa = (x_d1 * y_d2 - y_d1 * x_d2) / (V * V * V)
    k_lo = a[1]
    step = a[2] - a[1]
    kc = np.minimum(np.maximum(kappa, k_lo), a[n])  # clamped to the grid
    s0 = 0.0 * x; s1 = 0.0 * x; s2 = 0.0 * x; s3 = 0.0 * x; s4 = 0.0 * x; s5 = 0.0 * x  # noqa: E702
    s6 = 0.0 * x; s7 = 0.0 * x; s8 = 0.0 * x; s9 = 0.0 * x; s10 = 0.0 * x; s11 = 0.0 * x  # noqa: E702
    s12 = 0.0 * x; s13 = 0.0 * x; s14 = 0.0 * x; s15 = 0.0 * x; s16 = 0.0 * x; s17 = 0.0 * x  # noqa: E702
    for j in range(n):
        h = np.maximum(0.0, 1.0 - np.abs(kc - (k_lo + j * step)) / step)  # the hat of grid point j
        b = 1 + n + 18 * j
        s0 = s0 + h * a[b]; s1 = s1 + h * a[b + 1]; s2 = s2 + h * a[b + 2]  # noqa: E702
        s3 = s3 + h * a[b + 3]; s4 = s4 + h * a[b + 4]; s5 = s5 + h * a[b + 5]  # noqa: E702
        s6 = s6 + h * a[b + 6]; s7 = s7 + h * a[b + 7]; s8 = s8 + h * a[b + 8]  # noqa: E702
        s9 = s9 + h * a[b + 9]; s10 = s10 + h * a[b + 10]; s11 = s11 + h * a[b + 11]  # noqa: E702
        s12 = s12 + h * a[b + 12]; s13 = s13 + h * a[b + 13]; s14 = s14 + h * a[b + 14]  # noqa: E702
        s15 = s15 + h * a[b + 15]; s16 = s16 + h * a[b + 16]; s17 = s17 + h * a[b + 17]  # noqa: E702
    g = V / V_bar
    return lqr_fixed(x, y, psi, u, v, r, x_d, y_d, x_d1, y_d1, x_d2, y_d2, x_d3, y_d3,
                     s0 * g, s1 * g, kappa * V, s3, s4 * g * g, s5 * g * g, s6, s7, s8, s9, s10, s11,
                     s12, s13, s14, s15, s16, s17)


# ---------------------------------------------------------------------------
# design: error dynamics, trim, linearisation, LQR
# ---------------------------------------------------------------------------
def error_dynamics(t, xi, tau, params: dict[str, Any]) -> np.ndarray:
    """Path-frame tracking-error dynamics, ``updfcn(t, x, u, params)`` of :func:`control.nlsys`.

    ``xi = (e_s, e_n, theta, u, v, r)`` (m, m, rad, m/s, m/s, rad/s) with
    ``theta = psi - chi_d``; ``tau = (tau_u, tau_r)`` (N, N m); ``params``
    holds ``speed`` ``V`` (m/s), ``turn_rate`` ``omega`` (rad/s) and the
    plant's parameters, the ``params`` of :func:`bench.plants.remus.as_iosys`
    (one flat dict, as python-control passes to interconnected systems).
    """
    e_s, e_n, theta, u, v, r = xi
    V, omega = params["speed"], params["turn_rate"]
    # The plant's own iosys dynamics at psi = theta, undisturbed (d_1 = d_2 = 0): its
    # (x_dot, y_dot) is the velocity in the path frame. The position (x, y) does not enter.
    x_dot, y_dot, psi_dot, u_dot, v_dot, r_dot = iosys_updfcn(t, (0.0, 0.0, theta, u, v, r),
                                                              (tau[0], tau[1], 0.0, 0.0), params)
    return np.array([
        x_dot - V + omega * e_n,  # e_s'
        y_dot - omega * e_s,  # e_n'
        psi_dot - omega,  # theta'
        u_dot,
        v_dot,
        r_dot,
    ])


def error_system(speed: float, turn_rate: float, model: RemusParams = PAPER) -> control.NonlinearIOSystem:
    """:func:`error_dynamics` as a :func:`control.nlsys`, for a reference at ``speed`` (m/s), ``turn_rate`` (rad/s).

    Built on the plant's system :func:`bench.plants.remus.as_iosys` (``model``):
    its update function and its parameters, plus the reference's motion.
    """
    import control  # here, not at module import: python-control (and scipy.signal) take ~1 s to import

    plant = as_iosys(model)
    return control.nlsys(
        error_dynamics, None,
        states=["e_s", "e_n", "theta", "u", "v", "r"], inputs=["tau_u", "tau_r"], outputs=0,
        params={"speed": float(speed), "turn_rate": float(turn_rate)} | plant.params,
        name="remus_path_error",
    )


def plant_error_dynamics(t, xi, tau, params: dict[str, Any]) -> np.ndarray:
    """:func:`error_dynamics` on any plant of :mod:`bench.plants.base` driven through its allocation.

    ``params`` holds ``speed``, ``turn_rate``, ``plant`` (a
    :class:`bench.plants.base.Plant`) and ``coefficients`` (its parameter set's).
    The input is the law's command ``tau = (tau_u, tau_r)`` (N, N m), turned
    into the plant's inputs by ``plant.allocate`` at the surge speed (the
    composite the law actually drives), in still water.
    """
    e_s, e_n, theta, u, v, r = xi
    V, omega, plant, P = params["speed"], params["turn_rate"], params["plant"], params["coefficients"]
    a_1, a_2 = (tau[0], tau[1]) if plant.allocate is None else plant.allocate(tau[0], tau[1], u, *P)
    if plant.still_water is not None:
        f = plant.still_water(theta, u, v, r, a_1, a_2, 0.0, 0.0, *P)
    else:
        f = plant.kernel(theta, u, v, r, a_1, a_2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, *P)
    x_dot, y_dot, psi_dot, u_dot, v_dot, r_dot = (float(q) for q in f)
    return np.array([x_dot - V + omega * e_n, y_dot - omega * e_s, psi_dot - omega, u_dot, v_dot, r_dot])


def plant_error_system(plant, params, speed: float, turn_rate: float) -> control.NonlinearIOSystem:
    """:func:`plant_error_dynamics` as a :func:`control.nlsys` for ``plant`` with parameter set ``params``."""
    import control

    return control.nlsys(
        plant_error_dynamics, None,
        states=["e_s", "e_n", "theta", "u", "v", "r"], inputs=["tau_u", "tau_r"], outputs=0,
        params={"speed": float(speed), "turn_rate": float(turn_rate), "plant": plant,
                "coefficients": tuple(params.coefficients())},
        name=f"{plant.name}_path_error",
    )


def _dynamics(params: dict[str, Any]):
    return plant_error_dynamics if "plant" in params else error_dynamics


def find_trim(sys: control.NonlinearIOSystem) -> tuple[np.ndarray, np.ndarray]:
    """Trim of :func:`error_system`: its equilibrium with ``e_s = e_n = 0``.

    Solved by :func:`control.find_operating_point` (states ``e_s, e_n`` fixed,
    the other four states and both inputs free) from the guess "surge at the
    reference's speed, heading along the path, yaw rate = turn rate, no
    input". Returns ``(states, inputs)``: ``(0, 0, theta_0, u_0, v_0, r_0)``
    and ``(tau_u0, tau_r0)``. Raises ``RuntimeError`` if no forward-moving trim
    is found.
    """
    import control

    V, omega = sys.params["speed"], sys.params["turn_rate"]
    guess = [0.0, 0.0, 0.0, V, 0.0, omega]
    op = control.find_operating_point(sys, guess, [0.0, 0.0], ix=[0, 1], return_result=True,
                                      root_kwargs={"options": {"xtol": 1e-13}})
    states, inputs, result = op.states, op.inputs, op.result
    residual = float(np.max(np.abs(_dynamics(sys.params)(0.0, states, inputs, sys.params))))
    # (a solver that stalls at a residual below 1e-12 has found the trim: a plant through a propeller map's
    # exact inverse, issue 21, carries rounding that keeps it from meeting xtol)
    if not (result.success or residual < 1e-12) or not residual < 1e-10 or not states[3] > 0:
        raise RuntimeError(
            f"lqr: no forward trim for speed {V:g} m/s, turn rate {omega:g} rad/s "
            f"(solver: {result.message}; residual {residual:.3g}; u_0 = {states[3]:.3g} m/s)")
    return states, inputs


@dataclass(frozen=True)
class LQRGains:
    """Bryson's-rule maxima defining ``Q = diag(1/e_max^2)`` and ``R = diag(1/tau_max^2)``.

    See the module docstring for why each value.
    """

    e_s_max: float = 1.0  #: along-track error (m)
    e_n_max: float = 0.5  #: cross-track error (m)
    e_psi_max: float = 0.5  #: heading error (rad)
    e_u_max: float = 0.5  #: surge error (m/s)
    e_v_max: float = 0.5  #: sway error (m/s)
    e_r_max: float = 0.5  #: yaw-rate error (rad/s)
    tau_u_max: float = 40.0  #: surge force (N)
    tau_r_max: float = 20.0  #: yaw moment (N m)

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
                raise ValueError(f"gain '{f.name}': found {value!r}, expected a finite positive number")

    @property
    def Q(self) -> np.ndarray:
        """(6, 6) state weight (1/unit^2), order of :data:`ERROR_NAMES`."""
        m = np.array([self.e_s_max, self.e_n_max, self.e_psi_max, self.e_u_max, self.e_v_max, self.e_r_max])
        return np.diag(1.0 / m**2)

    @property
    def R(self) -> np.ndarray:
        """(2, 2) input weight (1/N^2, 1/(N m)^2)."""
        return np.diag(1.0 / np.array([self.tau_u_max, self.tau_r_max]) ** 2)


#: The fields of :class:`LQRGains` behind ``Q = diag(Q_diag)`` and ``R = diag(R_diag)``, in diagonal order.
_Q_FIELDS = ("e_s_max", "e_n_max", "e_psi_max", "e_u_max", "e_v_max", "e_r_max")
_R_FIELDS = ("tau_u_max", "tau_r_max")


@dataclass(frozen=True)
class LQRDesign:
    """The design about one reference motion: trim, linearisation, weights, gain."""

    speed: float  #: reference speed V (m/s)
    turn_rate: float  #: reference turn rate omega (rad/s)
    trim_states: np.ndarray  #: (6,) (e_s, e_n, theta_0, u_0, v_0, r_0) (m, m, rad, m/s, m/s, rad/s)
    trim_inputs: np.ndarray  #: (2,) (tau_u0, tau_r0) (N, N m)
    A: np.ndarray  #: (6, 6) linearised error dynamics at the trim
    B: np.ndarray  #: (6, 2)
    Q: np.ndarray  #: (6, 6) state weight
    R: np.ndarray  #: (2, 2) input weight
    K: np.ndarray  #: (2, 6) gain: tau = tau_0 - K e
    poles: np.ndarray  #: (6,) closed-loop eigenvalues of A - B K (1/s)

    @property
    def trim(self) -> dict[str, float]:
        """The trim by name (m/s, rad/s, rad, N, N m); ``crab_angle = atan2(v_0, u_0) = -theta_0``."""
        _, _, theta_0, u_0, v_0, r_0 = (float(v) for v in self.trim_states)
        return {"u_0": u_0, "v_0": v_0, "r_0": r_0, "theta_0": theta_0, "crab_angle": math.atan2(v_0, u_0),
                "tau_u0": float(self.trim_inputs[0]), "tau_r0": float(self.trim_inputs[1])}

    def kernel_args(self) -> np.ndarray:
        """``(u_0, v_0, r_0, theta_0, tau_u0, tau_r0, *K[0], *K[1])``, the arguments of :func:`lqr_law`."""
        t = self.trim
        return np.array([t["u_0"], t["v_0"], t["r_0"], t["theta_0"], t["tau_u0"], t["tau_r0"],
                         *self.K[0], *self.K[1]])

    def as_dict(self) -> dict[str, Any]:
        """Plain floats and lists, for the run's logged configuration."""
        return {
            "speed": self.speed,
            "turn_rate": self.turn_rate,
            "trim": self.trim,
            "Q_diag": np.diag(self.Q).tolist(),
            "R_diag": np.diag(self.R).tolist(),
            "K": self.K.tolist(),
            "K_columns": list(ERROR_NAMES),
            "closed_loop_poles_real": self.poles.real.tolist(),
            "closed_loop_poles_imag": self.poles.imag.tolist(),
        }


def design_lqr(speed: float, turn_rate: float, model: RemusParams = PAPER, gains: LQRGains = LQRGains()) -> LQRDesign:
    """Trim, linearisation and LQR gain for a reference moving at ``speed`` (m/s), turning at ``turn_rate`` (rad/s)."""
    import control

    sys = error_system(speed, turn_rate, model)
    xeq, ueq = find_trim(sys)
    lin = control.linearize(sys, xeq, ueq)
    K, _, poles = control.lqr(lin, gains.Q, gains.R)
    return LQRDesign(float(speed), float(turn_rate), np.asarray(xeq), np.asarray(ueq),
                     np.asarray(lin.A), np.asarray(lin.B), gains.Q, gains.R, np.asarray(K), np.asarray(poles))


# ---------------------------------------------------------------------------
# the design cache (on disk, in the cache root the compiled loops use)
# ---------------------------------------------------------------------------
def design_cache_key(speed: float, turn_rate: float, model: Any, gains: LQRGains, plant: Any = None,
                     actuators: Any = None) -> str:
    """What a design depends on: this module's and the plant's source, python-control's version, model, gains,
    ``V`` and ``omega``; for a design on a plant (:func:`design_lqr_on_plant`) also the plant's name and inputs
    and the actuator limits that lower Bryson's maxima (``model`` is then the plant's parameter set)."""
    import hashlib
    import inspect
    from importlib import metadata
    from pathlib import Path

    import bench.plants.remus

    h = hashlib.sha256()
    sources = [__file__, bench.plants.remus.__file__]
    if plant is not None:  # the plant's own kernels (their module's source) decide its trim and linearisation
        for fn in (plant.kernel, plant.allocate, plant.forces):
            if fn is not None:
                src = inspect.getsourcefile(getattr(fn, "py_func", fn))
                if src and src not in sources:
                    sources.append(src)
    for path in sources:
        h.update(Path(path).read_bytes())
    try:
        version = metadata.version("control")
    except metadata.PackageNotFoundError:  # pragma: no cover - a dependency
        version = "?"
    h.update(repr((version, tuple(model.coefficients()), asdict(gains), float(speed), float(turn_rate))).encode())
    if plant is not None:  # (absent for the paper-form designs: their keys are those of before)
        limits = None if actuators is None else (actuators.tau_u_max, actuators.tau_r_max)
        h.update(repr(("plant", plant.name, plant.input_names, plant.input_units, limits)).encode())
    return h.hexdigest()[:24]


def _design_to_json(design: LQRDesign) -> dict[str, Any]:
    return {"speed": design.speed, "turn_rate": design.turn_rate, "trim_states": design.trim_states.tolist(),
            "trim_inputs": design.trim_inputs.tolist(), "A": design.A.tolist(), "B": design.B.tolist(),
            "Q": design.Q.tolist(), "R": design.R.tolist(), "K": design.K.tolist(),
            "poles_real": np.real(design.poles).tolist(), "poles_imag": np.imag(design.poles).tolist()}


def _design_from_json(d: dict[str, Any]) -> LQRDesign:
    return LQRDesign(float(d["speed"]), float(d["turn_rate"]), np.array(d["trim_states"]),
                     np.array(d["trim_inputs"]), np.array(d["A"]), np.array(d["B"]), np.array(d["Q"]),
                     np.array(d["R"]), np.array(d["K"]), np.array(d["poles_real"]) + 1j * np.array(d["poles_imag"]))


def cache_design(key: str, make) -> LQRDesign:
    """The design stored under ``<cache>/lqr/<key>.json``, else ``make()`` written there atomically.

    ``key`` names everything the design depends on (:func:`design_cache_key`); any :class:`LQRDesign`
    round-trips (``lqi``'s augmented ones too: the arrays are stored with their shapes). A damaged file is a miss.
    """
    import json
    import os

    from bench.control import cache_dir

    path = cache_dir() / "lqr" / f"{key}.json"
    try:
        return _design_from_json(json.loads(path.read_text()))
    except (OSError, ValueError, KeyError, TypeError):
        pass
    design = make()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps(_design_to_json(design)))
        os.replace(tmp, path)
    except OSError:  # a read-only cache: designed, not stored
        pass
    return design


def cached_design(speed: float, turn_rate: float, model: RemusParams = PAPER,
                  gains: LQRGains = LQRGains()) -> LQRDesign:
    """:func:`design_lqr`, cached on disk under ``<cache>/lqr/<key>.json`` (:func:`design_cache_key`).

    A hit reads the trim, linearisation, weights, gain and poles back without
    importing python-control (~1.2 s); a miss designs and writes the file
    atomically. A damaged file is a miss.
    """
    return cache_design(design_cache_key(speed, turn_rate, model, gains),
                        lambda: design_lqr(speed, turn_rate, model=model, gains=gains))


def cached_design_on_plant(plant, params, speed: float, turn_rate: float, gains: LQRGains = LQRGains(),
                           actuators: Any = None) -> LQRDesign:
    """:func:`design_lqr_on_plant`, cached on disk like :func:`cached_design`, keyed by everything it depends on
    (:func:`design_cache_key` with the plant, its parameter set and the actuator limits)."""
    return cache_design(design_cache_key(speed, turn_rate, params, gains, plant, actuators),
                        lambda: design_lqr_on_plant(plant, params, speed, turn_rate, gains, actuators))


def design_lqr_on_plant(plant, params, speed: float, turn_rate: float, gains: LQRGains = LQRGains(),
                        actuators: Any = None) -> LQRDesign:
    """:func:`design_lqr` on any plant (:func:`plant_error_system`), about the trim at ``speed``, ``turn_rate``.

    Bryson's input maxima are the gains' ``tau_u_max``, ``tau_r_max``, each
    lowered to what the ``actuators`` (limits in the plant's input units) can
    exert at the trim: ``forces()`` of the plant at the trim speed with the
    input at its limit (on remus-prestero: 10 N of thrust and
    ``|N_uudr| u_0^2 15 deg`` = 3.6 N m at 1.5 m/s).
    """
    import control

    sys = plant_error_system(plant, params, speed, turn_rate)
    xeq, ueq = find_trim(sys)
    g = gains
    if actuators is not None and plant.forces is not None:
        P = tuple(params.coefficients())
        u0 = float(xeq[3])
        fu = abs(float(plant.forces(u0, 0.0, 0.0, actuators.tau_u_max, 0.0, *P)[0])) \
            if math.isfinite(actuators.tau_u_max) else math.inf
        fr = abs(float(plant.forces(u0, 0.0, 0.0, 0.0, actuators.tau_r_max, *P)[1])) \
            if math.isfinite(actuators.tau_r_max) else math.inf
        g = replace(gains, tau_u_max=min(gains.tau_u_max, fu), tau_r_max=min(gains.tau_r_max, fr))
    lin = control.linearize(sys, xeq, ueq)
    K, _, poles = control.lqr(lin, g.Q, g.R)
    return LQRDesign(float(speed), float(turn_rate), np.asarray(xeq), np.asarray(ueq),
                     np.asarray(lin.A), np.asarray(lin.B), g.Q, g.R, np.asarray(K), np.asarray(poles))


#: Grid points of a gain schedule (module docstring, "Gain scheduling").
SCHEDULE_POINTS = 7


def reference_schedule(coefficients: np.ndarray, rate: float = 2.0) -> tuple[float, np.ndarray]:
    """``(V_bar, kappa grid)`` of a reference whose speed or curvature varies: its mean speed (m/s) and
    :data:`SCHEDULE_POINTS` curvatures (1/m) spanning it, sampled at ``rate`` Hz over its pieces (or 600 s)."""
    c = np.asarray(coefficients, dtype=float)
    ends = [c[10 + 18 * j + 1] for j in range((len(c) - 10) // 18)]
    finite = [e for e in ends if math.isfinite(e)]
    horizon = max(finite) + 10.0 if finite else 600.0
    t = np.linspace(0.0, horizon, int(horizon * rate) + 1)
    _, _, x1, y1, x2, y2, _, _ = (np.broadcast_to(q, t.shape) for q in reference_kernel(t, *c))
    speed = np.hypot(x1, y1)
    if not np.all(speed > 1e-9):
        raise ValueError(f"lqr: reference: found speed {speed.min():g} m/s, expected a moving reference (speed > 0)")
    kappa = (x1 * y2 - y1 * x2) / speed**3
    lo, hi = float(kappa.min()), float(kappa.max())
    if hi - lo < 1e-6:
        lo, hi = lo - 1e-3, hi + 1e-3
    return float(speed.mean()), np.linspace(lo, hi, SCHEDULE_POINTS)


def reference_motion(coefficients: np.ndarray, horizon: float = 20.0) -> tuple[float, float]:
    """``(V, omega)``: speed (m/s) and turn rate (rad/s) of one reference, coefficients shape (10,).

    Sampled on ``[0, horizon]`` s. Raises ``ValueError`` unless both are
    constant (a line or a circle) and ``V > 0`` (a path frame needs a moving
    reference).
    """
    coefficients = np.asarray(coefficients, dtype=float)
    t = np.linspace(0.0, horizon, 41)
    _, _, x1, y1, x2, y2, _, _ = (np.broadcast_to(c, t.shape) for c in reference_kernel(t, *coefficients))
    speed = np.hypot(x1, y1)
    if not np.all(speed > 1e-9):
        raise ValueError(f"lqr: reference {coefficients.tolist()}: found speed {speed.min():g} m/s, "
                         "expected a moving reference (speed > 0)")
    turn = (x1 * y2 - y1 * x2) / speed**2
    V, omega = float(speed[0]), float(turn[0])
    if np.ptp(speed) > 1e-9 * max(1.0, V) or np.ptp(turn) > 1e-9 * max(1.0, abs(omega)):
        raise ValueError(
            f"lqr: reference {coefficients.tolist()}: speed in [{speed.min():g}, {speed.max():g}] m/s, "
            f"turn rate in [{turn.min():g}, {turn.max():g}] rad/s; expected both constant (a line or a circle)")
    return V, omega


# ---------------------------------------------------------------------------
# controller
# ---------------------------------------------------------------------------
@controllers.register("lqr")
class LQRController(Controller):
    """Linearised LQR on the path-frame tracking errors about the reference's trim motion (python-control)."""

    name = "lqr"
    description = "LQR on the path-frame tracking errors, linearised about the reference's trim (python-control)"
    equations = "eqs (1), (2) in path-frame error coordinates, linearised about the trim; LQR, Bryson weights"
    state_names = ()
    signal_names = ("u_d", "v_d", "e_u", "e_v", "e_s", "e_n", "e_psi", "e_r")
    signal_units = {"u_d": "m/s", "v_d": "m/s", "e_u": "m/s", "e_v": "m/s", "e_s": "m", "e_n": "m",
                    "e_psi": "rad", "e_r": "rad/s"}
    Gains = LQRGains
    #: ``bench tune``'s search (docs/tuning.md): the six Bryson maxima of Q, log scale. Not tuned: tau_u_max,
    #: tau_r_max: K depends on Q relative to R only (scaling both leaves it unchanged), so R stays at the
    #: actuators' reach (the suite's gains file) and Q alone spans every design. Ranges hold the defaults and
    #: the LQI's doubled position maxima.
    tunable = {
        "e_s_max": Tunable(0.05, 20.0),  # m: default 1
        "e_n_max": Tunable(0.02, 10.0),  # m: default 0.5
        "e_psi_max": Tunable(0.02, 3.0),  # rad: default 0.5; above ~pi the weight means nothing
        "e_u_max": Tunable(0.02, 5.0),  # m/s: default 0.5
        "e_v_max": Tunable(0.02, 5.0),  # m/s: default 0.5
        "e_r_max": Tunable(0.02, 5.0),  # rad/s: default 0.5
    }

    kernel = staticmethod(lqr_law)
    #: Kernel arguments of one design (:meth:`LQRDesign.kernel_args`); the fields behind ``Q_diag``, ``R_diag``.
    n_kernel_args: ClassVar[int] = N_KERNEL_ARGS
    q_fields: ClassVar[tuple[str, ...]] = _Q_FIELDS
    r_fields: ClassVar[tuple[str, ...]] = _R_FIELDS
    #: The LQR designs on the suite's design model (:attr:`model`), like every model-based law; the variant that
    #: designs on the true plant is ``lqr-plant`` (:class:`LQRPlantController`).
    information = Information(model="nominal", velocity="ground", current="unknown", preview=0.0)

    def __init__(self, model: RemusParams = PAPER, gains: LQRGains | None = None, **overrides: float):
        super().__init__(model, gains, **overrides)
        # Derived data, not run state: designs are a pure function of (model or plant, gains, reference).
        self._designs: dict[tuple, Any] = {}  # cache: (V, omega) or a plant/schedule key -> design
        self._element_designs: list[tuple] = []  # per batch element of the last design()
        self._args: np.ndarray | None = None
        self._plant = None  # (plant, its true parameter set, actuators) when designing on a plant of another form
        self._design_model = model  # the parameter set designs are made on: the model, or the true 3-DOF plant's
        self._designed_on: dict[str, str] | None = None  # what a law that designs on the plant designed on

    def prepare(self, context) -> None:
        """Where the designs come from: :attr:`model` (``information.model == "nominal"``), or, for a law that
        declares ``"plant"`` (``lqr-plant``), the run's plant (module docstring, "Information")."""
        self._plant, self._design_model, self._designed_on = None, self.model, None
        plant = getattr(context, "plant", None)
        if self.information.model != "plant" or plant is None:
            return
        params = tuple(getattr(context, "params", ()) or ())
        shared = bool(params) and all(tuple(p.coefficients()) == tuple(params[0].coefficients()) for p in params)
        true = params[0] if shared else plant.params()  # the batch's one true set, else the published one
        self._designed_on = {"plant": plant.name, "params": true.name}
        if plant.name == "remus-3dof":  # the paper's form: designed as on a model, on the true coefficients
            self._design_model = true
        else:
            self._plant = (plant, true, context.settings.actuators)

    def _source(self) -> tuple:
        """What the designs are made on, as a key: the model's coefficients, or the plant, its set, its actuators."""
        if self._plant is None:
            return (tuple(self._design_model.coefficients()),)
        plant, params, act = self._plant
        return (plant.name, params.name, act)

    def design_at(self, V: float, omega: float):
        """The design about the trim at speed ``V`` (m/s), turn rate ``omega`` (rad/s), cached on disk
        (python-control imported only on a miss): on :attr:`model`, or on the plant :meth:`prepare` chose."""
        if self._plant is None:
            return cached_design(V, omega, model=self._design_model, gains=self.gains)
        plant, params, act = self._plant
        return cached_design_on_plant(plant, params, V, omega, self.gains, act)

    def _fixed(self, V: float, omega: float):
        key = (*self._source(), V, omega)
        if key not in self._designs:
            self._designs[key] = self.design_at(V, omega)
        return key

    def _scheduled(self, col: np.ndarray):
        V_bar, grid = reference_schedule(col)
        key = ("schedule", *self._source(), V_bar, tuple(grid.tolist()))
        if key not in self._designs:
            self._designs[key] = ScheduledDesign(V_bar, grid, [self.design_at(V_bar, kappa * V_bar) for kappa in grid])
        return key

    def design(self, references: np.ndarray) -> None:
        """Trim and gain for each distinct reference of the batch, ``references`` (n_ref, B).

        Lines and circles (constant speed and turn rate): one design; any other
        reference: a gain schedule on its curvature (module docstring).
        """
        references = np.asarray(references, dtype=float)
        if references.ndim != 2 or references.shape[0] < 10:
            raise ValueError(f"references: found shape {references.shape}, expected (10 + 18 n, B)")
        keys: list[tuple] = []
        memo: dict[tuple, tuple] = {}
        for col in references.T:
            ref_key = tuple(col.tolist())
            if ref_key not in memo:
                try:
                    memo[ref_key] = self._fixed(*reference_motion(col))
                except ValueError as exc:
                    if "expected both constant" not in str(exc):
                        raise
                    memo[ref_key] = self._scheduled(col)
            keys.append(memo[ref_key])
        self._element_designs = keys
        if not keys:
            self._args = np.zeros((self.n_kernel_args, 0))
            return
        scheduled = any(isinstance(self._designs[k], ScheduledDesign) for k in keys)
        columns = [self._designs[k].kernel_args() if not scheduled else _as_schedule(self._designs[k]).kernel_args()
                   for k in keys]
        self._args = np.stack(columns, axis=1)

    @classmethod
    def gains_from_table(cls, table: Mapping[str, Any]) -> dict[str, Any]:
        """``Q_diag``, ``R_diag`` (as the logged configuration lists them) mapped back to the Bryson maxima.

        ``Q_diag = [q_s, q_n, q_psi, q_u, q_v, q_r]`` sets ``e_*_max = 1 / sqrt(q_*)``
        and ``R_diag = [r_u, r_r]`` sets ``tau_*_max = 1 / sqrt(r_*)`` (``Q = diag(1/e_max^2)``,
        ``R = diag(1/tau_max^2)``, equal to the given values to rounding); either
        replaces the maxima it derives from, which may then not be given too.
        """
        out = dict(table)
        for key, names in (("Q_diag", cls.q_fields), ("R_diag", cls.r_fields)):
            if key not in out:
                continue
            diag = out.pop(key)
            ok = isinstance(diag, (list, tuple)) and len(diag) == len(names) and all(
                not isinstance(q, bool) and isinstance(q, (int, float)) and math.isfinite(q) and q > 0 for q in diag)
            if not ok:
                raise ValueError(f"gain '{key}': found {diag!r}, expected a list of {len(names)} finite positive "
                                 f"numbers (the diagonal for {', '.join(names)})")
            clash = [n for n in names if n in out]
            if clash:
                raise ValueError(f"gain '{key}': given with '{clash[0]}', which it sets; give one or the other")
            out.update({n: 1.0 / math.sqrt(float(q)) for n, q in zip(names, diag)})
        return out

    def designs(self) -> list[Any]:
        """The design of each element of the batch last passed to :meth:`design`."""
        return [self._designs[k] for k in self._element_designs]

    def kernel_args(self) -> np.ndarray:
        """(18, B) (one trim and K per element) or (1 + 19 n, B) (schedules), in :func:`lqr_law` order."""
        if self._args is None:
            raise RuntimeError("lqr: design(references) must be called before compute()")
        return self._args

    def config(self) -> dict[str, Any]:
        """The Bryson maxima with Q, R; per distinct reference the trim, K and closed-loop poles."""
        out = super().config()
        out["gains"] = asdict(self.gains) | {"Q_diag": np.diag(self.gains.Q).tolist(),
                                             "R_diag": np.diag(self.gains.R).tolist()}
        distinct = list(dict.fromkeys(self._element_designs))
        out["designs"] = [self._designs[k].as_dict() for k in distinct]
        out["design_of_element"] = [distinct.index(k) for k in self._element_designs]
        if self._designed_on is not None:
            out["designed_on"] = dict(self._designed_on)
        return out


@controllers.register("lqr-plant")
class LQRPlantController(LQRController):
    """:class:`LQRController` designed on the true plant it runs on: a declared variant (``model = "plant"``)."""

    name = "lqr-plant"
    description = "LQR designed on the true plant (its structure and coefficients), a declared variant of lqr"
    information = Information(model="plant", velocity="ground", current="unknown", preview=0.0)


@dataclass(frozen=True)
class ScheduledDesign:
    """A gain schedule on the reference's curvature: designs at ``(V_bar, kappa_j V_bar)`` on a uniform grid."""

    speed: float  #: the reference's mean speed V_bar (m/s)
    grid: np.ndarray  #: (n,) curvatures kappa_j (1/m), uniform, increasing
    designs: list  #: n LQRDesigns

    def kernel_args(self) -> np.ndarray:
        """``(V_bar, kappa_0 .. kappa_{n-1}, design_0 (18), ..)``, the scheduled form of :func:`lqr_law`."""
        return np.concatenate([[self.speed], self.grid, *[d.kernel_args() for d in self.designs]])

    def as_dict(self) -> dict[str, Any]:
        return {"schedule": "curvature", "speed": self.speed, "curvature_grid": self.grid.tolist(),
                "designs": [d.as_dict() for d in self.designs]}


def _as_schedule(design) -> ScheduledDesign:
    """A single design as a schedule with :data:`SCHEDULE_POINTS` equal points (for a batch that mixes the
    two forms; the interpolation then returns the design itself, to rounding)."""
    if isinstance(design, ScheduledDesign):
        return design
    kappa = design.turn_rate / design.speed
    return ScheduledDesign(design.speed, kappa + np.linspace(-1e-3, 1e-3, SCHEDULE_POINTS),
                           [design] * SCHEDULE_POINTS)
