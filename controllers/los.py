"""Line-of-sight guidance with a speed law and model-free autopilots: what most AUVs fly.

References
----------
T. I. Fossen, *Handbook of Marine Craft Hydrodynamics and Motion Control*, 2nd ed.,
Wiley, 2021: ch. 12 (LOS steering in a path-tangential frame, the look-ahead
distance ``Delta``, course over ground and the crab angle ``beta = atan2(v, u)``,
reference models for the commanded heading) and ch. 15 (PID autopilots by pole
placement, ``K_p = m omega_n^2``, ``K_d = 2 zeta omega_n m``, ``K_i = omega_n
K_p / 10``, with yaw-rate feedback and saturation). The MSS toolbox's
``GNC/ALOSpsi.m`` and ``GNC/refModel.m`` and PythonVehicleSimulator's
``lib/control.py`` (``PIDpolePlacement``) and ``lib/guidance.py``
(``refModel3``) implement the same (MIT licence; read, not copied).
T. I. Fossen, "An adaptive line-of-sight (ALOS) guidance law for path following of
aircraft and marine craft", IEEE TCST 31(6), 2023: ``beta_hat' = gamma_h Delta
y_e / sqrt(Delta^2 + y_e^2)`` absorbs what the command misses at rest in the
path frame (the crab angle, a heading bias), for constant drift.
E. Borhaug, A. Pavlov, K. Y. Pettersen, "Integral LOS control for path following of
underactuated marine surface vessels in the presence of constant ocean currents",
IEEE CDC 2008 (the integral alternative to ALOS; not used here).
K. J. Astrom, T. Hagglund, *Advanced PID Control*, ISA, 2006 (integrator windup;
conditional integration, also called clamping).
``../shared/docs/PEERS.md`` section 1 (the speed law that turns path following
into tracking; errors in the frame of the reference *point*, not the closest point;
no model term on the velocity over ground).

The equation labels (L1)-(L11) below are this module's (``docs/peers.md`` writes
them out); the sources above give each law, not these numbers.

The law, per control sample (``ssa`` the smallest signed angle: the circle's path
angle grows without bound)::

    gamma_p = atan2(y_d', x_d'),  U_p = |p_d'|                                   (L1)
      gamma_p'  = (x_d' y_d'' - y_d' x_d'') / U_p^2
      gamma_p'' = (x_d' y_d''' - y_d' x_d''') / U_p^2 - 2 gamma_p' (x_d' x_d'' + y_d' y_d'') / U_p^2
    (x_e, y_e) = R(gamma_p)^T (p - p_d)      along-, cross-track error (m)        (L2)
    chi_r = gamma_p - atan(y_e / Delta) - beta_hat     LOS course command (ALOS)  (L3)
    beta_hat' = gamma_h Delta y_e / sqrt(Delta^2 + y_e^2)                         (L4) ALOS
    s_d = max(U_p - U_a tanh(k_U x_e / U_a), 0)    along-track speed asked for    (L5)
    U_d = s_d sqrt(Delta^2 + y_e^2) / Delta,  u_d = min(sqrt(max(U_d^2 - v^2, 0)), U_max)   (L6)
    reference model, a second-order filter of chi_r about the path angle:         (L7)
      chi_d = gamma_p + z_chi,  r_d = gamma_p' + z_r,
      z_chi' = z_r,  z_r' = omega_d^2 ssa(chi_r - chi_d) - 2 zeta_d omega_d z_r,
      a_d = gamma_p'' + z_r'
    beta_m = c_crab atan2(v, max(u, u_crab_min)),  psi_d = chi_d - beta_m,        (L8)
      e_psi = ssa(psi - psi_d)      (c_crab = 1: the course over ground psi + beta_m is steered)
    tau_r* = I_r (a_d - K_d (r - r_d) - K_p e_psi - K_i int(e_psi)),               (L9) heading PID
      K_p = omega_psi^2, K_d = 2 zeta_psi omega_psi, K_i = k_i_psi;  tau_r = sat(tau_r*, tau_r_max)
    tau_u* = m_u (U_p' - k_u e_u - k_ui int(e_u)),  e_u = u - u_d,                  (L10) surge PI
      U_p' = (x_d' x_d'' + y_d' y_d'') / U_p;  tau_u = sat(tau_u*, tau_u_max)
    d/dt int(e) = e  where |tau*| <= tau_max or e tau* > 0,  else 0               (L11) anti-windup

(L3)-(L6) are ALOS guidance (Fossen 2023) in the frame of the reference point
with the speed law of PEERS.md: the along-track speed asked for makes ``x_e``
decay, saturated (``U_a``) so that a vehicle far behind catches up at a bounded
speed, and ``u_d`` capped (``U_max``). (L7) is the reference model (Fossen 2021
ch. 12 and 15: ``chi_d'' + 2 zeta_d omega_d chi_d' + omega_d^2 chi_d =
omega_d^2 chi_r``) written about the path angle, with the path's own rate and
acceleration as feed-forward: its states ``z_chi, z_r`` are the law's
integrators (the harness advances them), they start at zero (the command starts
along the path, whatever the vehicle's heading), their steady state is ``chi_d =
chi_r`` exactly, on a line and on a turn of constant rate alike (a plain
second-order filter lags a turn of rate ``gamma_p'`` by ``2 zeta_d gamma_p' /
omega_d``), and ``ssa`` keeps the filter on the small angle ``chi_r - gamma_p``
even where ``gamma_p`` grows without bound. (L8) with ``c_crab = 1`` steers the
course over ground: the crab angle, measured from the velocity over ground, is
the heading offset a current or a turn needs, taken at once; ALOS's ``beta_hat``
only absorbs what remains (``c_crab = 0``: a pure heading autopilot, ALOS alone
absorbs the crab angle, slowly). (L9) is a PID with yaw-rate feedback and the
reference model's acceleration as feed-forward, scaled by one inertia-like number
``I_r`` (kg m^2); (L10) a PI on the surge speed scaled by one mass-like number
``m_u`` (kg), with the reference's own along-path acceleration as feed-forward.
**Neither autopilot has a model term on the velocity**: no damping, no Munk
moment, no Coriolis term: the integrators carry the drag and every moment the
vehicle's hydrodynamics exert (and a constant disturbance, eq 37). (L11):
conditional integration (Astrom and Hagglund 2006): an integrator
stops while its command is beyond the actuator's reach (``tau_r_max``,
``tau_u_max``: at REMUS scale the rudder's moment at cruise and the propeller's
thrust) unless its error drives the command back within it; the commands are
clipped to that reach, so the integrators never wind up behind a saturated
actuator.

``r_d``, ``a_d`` and ``U_p'`` use no measured acceleration (no algebraic loop).
The law is singular (status ``singular``) where the reference stops, ``U_p <
speed_min``: the path angle is undefined there.

Information contract: ``model = "none"`` (two scale numbers ``I_r``, ``m_u``,
no coefficient of the nominal model: its output does not change with it),
``velocity = "ground"`` (the crab angle and ``u_d`` are over ground),
``current = "unknown"`` (the course over ground and ALOS absorb it).

Gains: :class:`LOSGains` holds the paper's scale (1 m circle at 1 m/s, ideal
actuators; ``datasets/gains/los-paper.toml`` holds the same values and the
reason for each). At REMUS scale (paths of tens to
hundreds of metres at 1.5 m/s, Prestero's unstable yaw, a 15 deg rudder):
``datasets/gains/los-remus.toml`` (with its reasons). Each suite names its file.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bench.control import Controller, Information, Tunable, validate_gains
from bench.registry import controllers

__all__ = ["LOSController", "LOSGains", "los_law"]


def _ssa(a):
    """Smallest signed angle of ``a`` (rad), in ``[-pi, pi)``."""
    return a - 2.0 * np.pi * np.floor((a + np.pi) / (2.0 * np.pi))


def los_law(x, y, psi, u, v, r, beta_hat, I_u, I_psi, z_chi, z_r,
            x_d, y_d, x_d1, y_d1, x_d2, y_d2, x_d3, y_d3,
            Delta, gamma_h, k_U, U_a, U_max, crab_feedforward, u_crab_min, omega_d, zeta_d,
            I_r, omega_psi, zeta_psi, k_i_psi, tau_r_max, m_u, k_u, k_ui, tau_u_max, speed_min):
    """ALOS guidance, speed law, reference model and model-free autopilots, (L1)-(L11); elementwise.

    A controller kernel (see :class:`bench.control.Controller`): integrator
    states ``beta_hat`` (rad), ``I_u`` (m), ``I_psi`` (rad s), ``z_chi`` (rad),
    ``z_r`` (rad/s). Returns ``(tau_u, tau_r, beta_hat', I_u', I_psi', z_chi',
    z_r', u_d, e_u, psi_d, e_psi, r_d, e_s, e_n, beta_hat, crab, singular)``:
    the control, ``z_dot``, the signals, and ``singular`` where the reference
    speed is below ``speed_min``.
    """
    speed2 = x_d1 * x_d1 + y_d1 * y_d1
    singular = speed2 < speed_min * speed_min
    speed2_safe = np.where(singular, 1.0, speed2)
    U_safe = np.sqrt(speed2_safe)
    U_p = np.sqrt(speed2)
    gam = np.arctan2(y_d1, x_d1)  # (L1) path angle of the reference
    cg = x_d1 / U_safe  # cos(gamma_p), sin(gamma_p) without evaluating them
    sg = y_d1 / U_safe
    dot12 = x_d1 * x_d2 + y_d1 * y_d2
    gam1 = (x_d1 * y_d2 - y_d1 * x_d2) / speed2_safe  # (L1) its rate (rad/s)
    gam2 = (x_d1 * y_d3 - y_d1 * x_d3) / speed2_safe - 2.0 * gam1 * dot12 / speed2_safe  # (rad/s^2)
    U_p1 = dot12 / U_safe  # along-path acceleration of the reference (m/s^2), (L10)
    dx = x - x_d
    dy = y - y_d
    e_s = cg * dx + sg * dy  # (L2) along-track error x_e (m)
    e_n = -sg * dx + cg * dy  # (L2) cross-track error y_e (m)
    D2 = Delta * Delta + e_n * e_n
    beta_dot = gamma_h * Delta * e_n / np.sqrt(D2)  # (L4)
    delta_r = -np.arctan(e_n / Delta) - beta_hat  # (L3) chi_r - gamma_p
    # (L7) reference model about the path angle: chi_d - gamma_p = z_chi
    zr_dot = omega_d * omega_d * _ssa(delta_r - z_chi) - 2.0 * zeta_d * omega_d * z_r
    chi_d = gam + z_chi
    r_d = gam1 + z_r
    a_d = gam2 + zr_dot
    crab = crab_feedforward * np.arctan2(v, np.maximum(u, u_crab_min))  # (L8) measured crab angle (rad)
    psi_d = chi_d - crab
    e_psi = _ssa(psi - psi_d)
    # (L9) heading PID, rate feedback, reference acceleration feed-forward, one inertia-like scale
    K_p = omega_psi * omega_psi
    K_d = 2.0 * zeta_psi * omega_psi
    tau_r_raw = I_r * (a_d - K_d * (r - r_d) - K_p * e_psi - k_i_psi * I_psi)
    tau_r = np.minimum(np.maximum(tau_r_raw, -tau_r_max), tau_r_max)
    I_psi_dot = np.where((np.abs(tau_r_raw) <= tau_r_max) | (e_psi * tau_r_raw > 0.0), e_psi, 0.0)  # (L11)
    # (L5)-(L6) speed law, (L10) surge PI
    s_d = np.maximum(U_p - U_a * np.tanh(k_U * e_s / U_a), 0.0)
    U_d = s_d * np.sqrt(D2) / Delta
    u_d = np.minimum(np.sqrt(np.maximum(U_d * U_d - v * v, 0.0)), U_max)
    e_u = u - u_d
    tau_u_raw = m_u * (U_p1 - k_u * e_u - k_ui * I_u)
    tau_u = np.minimum(np.maximum(tau_u_raw, -tau_u_max), tau_u_max)
    I_u_dot = np.where((np.abs(tau_u_raw) <= tau_u_max) | (e_u * tau_u_raw > 0.0), e_u, 0.0)  # (L11)
    tau_r = np.where(singular, np.nan, tau_r)  # the heading is undefined; the surge loop is not
    return (tau_u, tau_r, beta_dot, I_u_dot, I_psi_dot, z_r, zr_dot,
            u_d, e_u, psi_d, e_psi, r_d, e_s, e_n, beta_hat, crab, singular)


@dataclass(frozen=True)
class LOSGains:
    """Gains of the LOS law at the paper's scale (1 m circle, 1 m/s, ideal actuators); (L1)-(L11).

    Equal to ``datasets/gains/los-paper.toml``, which gives the reason for each
    value; ``datasets/gains/los-remus.toml`` holds the REMUS scale.
    """

    Delta: float = 1.0  #: look-ahead distance (m), (L3)
    gamma_h: float = 0.5  #: ALOS adaptation gain (rad/(m s)), (L4)
    k_U: float = 1.0  #: along-track position gain (1/s), (L5)
    U_a: float = 1.0  #: largest along-track speed correction (m/s), (L5)
    U_max: float = 4.0  #: largest surge speed asked for (m/s), (L6)
    crab_feedforward: float = 1.0  #: c_crab: 1 steers the course over ground, 0 the heading (1), (L8)
    u_crab_min: float = 0.2  #: surge floor in the measured crab angle atan2(v, max(u, u_crab_min)) (m/s), (L8)
    omega_d: float = 4.0  #: reference model natural frequency (rad/s), (L7)
    zeta_d: float = 1.0  #: reference model damping ratio (1), (L7)
    I_r: float = 38.95  #: yaw inertia scale of the heading PID (kg m^2), (L9)
    omega_psi: float = 12.0  #: heading loop natural frequency (rad/s), (L9)
    zeta_psi: float = 1.0  #: heading loop damping ratio (1), (L9)
    k_i_psi: float = 172.8  #: heading integral gain (1/s^3): omega_psi^3 / 10, (L9)
    tau_r_max: float = 1000.0  #: yaw moment reach (N m), (L9), (L11)
    m_u: float = 31.41  #: surge mass scale of the speed PI (kg), (L10)
    k_u: float = 5.0  #: surge proportional gain (1/s), (L10)
    k_ui: float = 4.0  #: surge integral gain (1/s^2), (L10)
    tau_u_max: float = 1000.0  #: surge force reach (N), (L10), (L11)
    speed_min: float = 1e-6  #: reference speed below which the path angle is undefined (m/s)

    def __post_init__(self) -> None:
        validate_gains(self)
        for name in ("Delta", "U_a", "U_max", "omega_d", "zeta_d", "I_r", "omega_psi", "tau_r_max", "m_u",
                     "tau_u_max", "speed_min"):
            if getattr(self, name) <= 0:
                raise ValueError(f"gain '{name}': found {getattr(self, name)!r}, expected a finite positive number")
        if self.crab_feedforward not in (0.0, 1.0):
            raise ValueError(f"gain 'crab_feedforward': found {self.crab_feedforward!r}, expected 0 or 1")


@controllers.register("los")
class LOSController(Controller):
    """ALOS guidance in the reference point's path frame, an along-track speed law, model-free PI and PID autopilots."""

    name = "los"
    description = ("Adaptive LOS guidance (Fossen 2023) + along-track speed law + reference model + model-free "
                   "course PID and speed PI with anti-windup")
    equations = ("(L1)-(L11) of docs/peers.md: ALOS (Fossen 2023) in the reference point's path frame (Fossen 2021 "
                 "ch. 12), speed law (PEERS.md s. 1), reference model and PID/PI autopilots with conditional "
                 "integration (Fossen 2021 ch. 12, 15), no model term")
    information = Information(model="none", velocity="ground", current="unknown", preview=0.0)
    state_names = ("beta_hat", "int_e_u", "int_e_psi", "z_chi", "z_r")
    signal_names = ("u_d", "e_u", "psi_d", "e_psi", "r_d", "e_s", "e_n", "beta_hat", "crab")
    signal_units = {"u_d": "m/s", "e_u": "m/s", "psi_d": "rad", "e_psi": "rad", "r_d": "rad/s", "e_s": "m",
                    "e_n": "m", "beta_hat": "rad", "crab": "rad"}
    Gains = LOSGains
    #: ``bench tune``'s search (docs/tuning.md): each range holds the paper scale's value and the REMUS scale's
    #: (datasets/gains/los-paper.toml, los-remus.toml). Not tuned: U_a, U_max, tau_r_max, tau_u_max (the
    #: vehicle's speed and actuator limits, not gains), I_r, m_u (inertia scales that multiply the loop gains
    #: already searched), crab_feedforward (a 0/1 switch), u_crab_min, speed_min (numerical guards).
    tunable = {
        "Delta": Tunable(0.2, 50.0),  # m: look-ahead, paper 1, REMUS 10 (a few vehicle lengths)
        "gamma_h": Tunable(1e-4, 5.0),  # rad/(m s): ALOS adaptation, paper 0.5, REMUS 0.004
        "k_U": Tunable(0.02, 5.0),  # 1/s: along-track gain, paper 1, REMUS 0.2
        "omega_d": Tunable(0.1, 20.0),  # rad/s: reference model, paper 4, REMUS 0.5
        "zeta_d": Tunable(0.4, 2.0, log=False),  # 1: damping, 1 in both; under 0.4 the reference overshoots
        "omega_psi": Tunable(0.3, 30.0),  # rad/s: heading loop, paper 12, REMUS 1.5
        "zeta_psi": Tunable(0.4, 2.0, log=False),  # 1: as zeta_d
        "k_i_psi": Tunable(0.01, 1000.0),  # 1/s^3: paper 172.8, REMUS 0.3375 (omega_psi^3 / 10 in both)
        "k_u": Tunable(0.1, 20.0),  # 1/s: speed PI, paper 5, REMUS 1
        "k_ui": Tunable(0.01, 20.0),  # 1/s^2: paper 4, REMUS 0.3
    }

    kernel = staticmethod(los_law)

    def kernel_args(self) -> np.ndarray:
        """The gains, in :func:`los_law` order (no coefficient of the nominal model: ``model = "none"``)."""
        g = self.gains
        return np.array([g.Delta, g.gamma_h, g.k_U, g.U_a, g.U_max, g.crab_feedforward, g.u_crab_min, g.omega_d,
                         g.zeta_d, g.I_r, g.omega_psi, g.zeta_psi, g.k_i_psi, g.tau_r_max, g.m_u, g.k_u, g.k_ui,
                         g.tau_u_max, g.speed_min])

    def singular_message(self, t: float, signals: dict[str, np.ndarray], i: int) -> str:
        return (f"{self.name}: reference speed below speed_min = {self.gains.speed_min:g} m/s at t = {t:.3f} s "
                "(path angle undefined, (L1))")
