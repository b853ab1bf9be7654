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
to rounding). Lines and circles keep the single design of above: a reference
is one when its speed and turn rate are constant over its whole length
(:func:`reference_motion`: up to the last piece's end + 10 s, so a mission
whose first leg is straight for 40 s and then turns is scheduled).

Modules: this one holds the law (:func:`lqr_fixed`, :func:`lqr_law`) and the controllers; the design
(error dynamics, trim, gains, :class:`LQRDesign`, its disk cache, the schedules) is
:mod:`bench.controllers.lqr_design`, re-exported here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict
from typing import Any, ClassVar

import numpy as np

from bench.control import Controller, Information, Tunable
from bench.registry import controllers
# the design's names (error dynamics, trim, gains, design, cache, schedules), re-exported: importers keep
# `from bench.controllers.lqr import ...`
from bench.controllers.lqr_design import (_Q_FIELDS, _R_FIELDS, ERROR_NAMES, SCHEDULE_POINTS, LQRDesign,  # noqa: F401
                                          LQRGains, ScheduledDesign, _as_schedule, cache_design, cached_design,
                                          cached_design_on_plant, design_cache_key, design_lqr, design_lqr_on_plant,
                                          error_dynamics, error_system, find_trim, plant_error_dynamics,
                                          plant_error_system, reference_motion, reference_schedule)
from bench.plants.remus import PAPER, RemusParams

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
