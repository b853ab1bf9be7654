"""System identification of a design model: the paper's 3-DOF structure fitted to manoeuvres of a plant.

Issue 17, section 2: practitioners identify a model of their vehicle; they do
not get the true one. This study flies standard manoeuvres on a registered
plant through the harness (:func:`bench.sim.harness.simulate`, the loop every
run of the benchmark uses, with the clock case and straight-flight speed of
:mod:`bench.studies.manoeuvre`), and fits, by one joint weighted linear least
squares, the structure of the paper's eq (2) (:func:`bench.plants.remus.remus_rhs`)
in the masses ``m11 = m - X_udot``, ``m22 = m - Y_vdot``, ``m33 = I_z - N_rdot``::

    m11 u' - m22 v r - X_u u        = tau_u     (surge, N)
    m22 v' + m11 u r - Y_v v        = 0         (sway, N)
    m33 r' - N_r r - (m11 - m22) u v = tau_r     (yaw, N m)

linear in ``theta = (m11, m22, m33, X_u, Y_v, N_r)``; ``m`` and ``I_z`` are the
vehicle's, known (the plant's set's ``m`` and ``I_z`` or ``I_zz``; :data:`VEHICLE`
when it has none), so ``X_udot = m - m11`` etc.

Inputs. The excitation law (:class:`IdentLaw`) commands what every law of the
benchmark commands, ``(tau_u, tau_r)`` (N, N m), at the suite's 20 Hz
(``sample_period`` = 0.05 s), through the plant's own allocation (on
``remus-prestero``: ``delta_r = tau_r / (N_uudr u|u|)``) and the actuators of
the plant's preset (``datasets/actuators/<plant>.toml`` when there is one: on
``remus-prestero`` the suite ``remus``'s, 10 N, 15 deg, 30 deg/s, lags 1 s and
0.1 s). The regression's inputs are the logged *commands* ``tau_u_cmd,
tau_r_cmd``: the design model must map what a law commands to the motion, lags,
limits, fin side force and all.

Manoeuvres (:data:`MANOEUVRES`; speeds in m/s, each speed's trim thrust found
from the plant's kernel): the fit uses speed steps 1.0-1.5-2.0-1.5-1.0 m/s
with the heading held, turning circles to port and starboard at +-2 N m open
loop, and a 20 deg zig-zag at 1.5 m/s (a PD on the heading error tracking a
square wave: Prestero's REMUS is directionally unstable at cruise, its yaw
diverges open loop); held out (never fitted): a 30 deg zig-zag at 1.2 m/s,
a starboard turn at 1 N m with a speed step 1.2 -> 1.8 m/s, and a circle
at 0.1 rad/s held by a proportional yaw-rate loop (the loiter's turn rate).

Derivatives. The log is fine (200 Hz; the plant's RK4 step 1 ms) and the
command is constant over each of the law's 0.05 s samples, so each sample
interval ``[t_k, t_k + T_s]`` gives one equation per degree of freedom in its
integral form: the left side's derivative is the exact difference
``(u(t_k + T_s) - u(t_k)) / T_s`` and every other term is the interval's mean
by Simpson's rule over the 10 log steps inside it (the interval-averaged
equation, no numerical differentiation, no filter; on a plant of this
structure it is exact to the quadrature's error: 1e-13 relative, measured). The state is the
*true* one (the logged state, not the law's noisy measurement; there is no
noise in these manoeuvres): measurement noise on the regressors would bias
least squares towards zero (errors in variables), and a practitioner would fit
on a smoothed navigation solution; what is left is the structure's mismatch.

Fit. :func:`scipy.optimize.lsq_linear` on the stacked rows, the columns scaled
to unit norm, the bounds the structure requires (added masses non-positive:
``m11 >= m``, ``m22 >= m``, ``m33 >= I_z``; dampings negative). Each
equation's rows are weighted by ``1 / (m_ii RMS(a_i))`` with ``a_i`` its
measured acceleration and ``m_ii`` the previous iterate (rigid-body masses
first; three passes): every equation counts by its residual as a fraction of
its own signal. Residuals are reported per equation (RMS in m/s^2, m/s^2,
rad/s^2, and as a fraction of the RMS of the measured acceleration) on the fit
and the held-out data, with a simulation error: the identified model driven
by the logged commands from the logged state, over 10 s windows
(:func:`simulation_error`, RK4 of :func:`bench.sim.engine.rk4_step`).

The structure holds no input gain: the moment a law's command makes through
the fin is reported as a diagnostic (:attr:`Identified.diagnostics`).
"""

from __future__ import annotations

import math
import os
import shlex
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bench import registry
from bench.control import Controller
from bench.errors import InputError
from bench.scenarios.disturbances import Disturbance
from bench.scenarios.operation import Actuators, actuator_presets, load_actuators
from bench.scenarios.references import Case, LineReference
from bench.scenarios.settings import SimSettings
from bench.scenarios.tables import data_dir
from bench.sim.engine import rk4_step
from bench.sim.harness import simulate
from bench.studies.manoeuvre import straight_speed

__all__ = ["EQUATIONS", "IdentLaw", "Identified", "MANOEUVRES", "Manoeuvre", "VEHICLE", "fit", "fly",
           "identify", "identify_command", "identify_law", "interval_samples", "residuals", "simulation_error",
           "params_from_theta", "theta_of", "to_toml", "trim_thrust"]

#: The vehicle's rigid-body mass (kg) and yaw inertia (kg m^2): known, not fitted (Prestero 2001, Table 4.1).
VEHICLE = {"m": 30.48, "I_z": 3.45}
EQUATIONS = ("surge", "sway", "yaw")
ACCEL_UNITS = {"surge": "m/s^2", "sway": "m/s^2", "yaw": "rad/s^2"}
THETA = ("m11", "m22", "m33", "X_u", "Y_v", "N_r")
T_S = 0.05  #: s: the excitation law's sample period (the suite remus's 20 Hz)
SUB = 10  #: log steps per sample interval (Simpson's rule needs an even number)
DT = 0.001  #: s: the plant's RK4 step (the suite remus's)
#: PD heading hold: tau_r = -KP e - KD r (N m/rad, N m s/rad); stabilises Prestero's REMUS at 1-2 m/s
KP, KD = 4.0, 4.0
#: yaw-rate hold: tau_r = -KR (r - r_ref) (N m s/rad)
KR = 15.0
WINDOW = 10.0  #: s: the simulation-error windows


# ---------------------------------------------------------------------------
# the excitation law and the manoeuvres
# ---------------------------------------------------------------------------
def identify_law(x, y, psi, u, v, r, x_d, y_d, x_d1, y_d1, x_d2, y_d2, x_d3, y_d3,
                 T0, T1, T2, T3, T4, s1, s2, s3, s4, mode, tau_r0, amp, half, kp, kd, kr):
    """The manoeuvre's command ``(tau_u, tau_r)`` (N, N m), elementwise; ``x_d`` is the clock (s).

    ``tau_u``: the thrust ``T0`` stepping to ``T1 .. T4`` at ``s1 .. s4`` (s).
    ``mode`` 1: ``tau_r = tau_r0`` open loop (N m); ``mode`` 2: ``tau_r = -kr (r
    - tau_r0)``, a yaw-rate hold at ``tau_r0`` rad/s; ``mode`` 0: ``tau_r = -kp e
    - kd r``, ``e`` the wrapped heading error to ``psi_ref = amp sgn(sin(pi t /
    half))`` (rad; a square wave of half period ``half`` s, a closed-loop
    zig-zag; ``amp = 0``: hold north). Returns ``(tau_u, tau_r, psi_ref, singular)``.
    """
    t = x_d
    tau_u = T0 + (t >= s1) * (T1 - T0) + (t >= s2) * (T2 - T1) + (t >= s3) * (T3 - T2) + (t >= s4) * (T4 - T3)
    psi_ref = amp * np.where(np.sin(np.pi * t / half) >= 0.0, 1.0, -1.0)
    e = np.arctan2(np.sin(psi - psi_ref), np.cos(psi - psi_ref))
    hold = np.where(mode == 2.0, -kr * (r - tau_r0), -kp * e - kd * r)
    tau_r = np.where(mode == 1.0, tau_r0, hold)
    zero = 0.0 * x
    return tau_u + zero, tau_r + zero, psi_ref + zero, zero > 1.0


class IdentLaw(Controller):
    """The excitation of one manoeuvre (not a tracking law; never registered)."""

    name = "identify"
    description = "speed steps, open-loop turns, closed-loop zig-zags for system identification"
    equations = "bench.studies.identify"
    signal_names = ("psi_ref",)
    signal_units = {"psi_ref": "rad"}
    sample_period = T_S
    kernel = staticmethod(identify_law)

    def __init__(self, args: np.ndarray):
        super().__init__()
        self.args = np.asarray(args, dtype=float)

    def kernel_args(self) -> np.ndarray:
        return self.args

    def config(self) -> dict[str, Any]:
        return {"name": self.name, "class": f"{type(self).__module__}.IdentLaw", "equations": self.equations,
                "gains": {}, "model": {}, "args": self.args.tolist()}


@dataclass(frozen=True)
class Manoeuvre:
    """One manoeuvre: speeds ``(t, U)`` (s, m/s; at most 5, the first at 0), and the yaw command.

    ``tau_r`` (N m): an open-loop turn; ``r_ref`` (rad/s): a turn at that rate
    (yaw-rate hold); neither: the PD heading hold on a square wave of ``amp``
    deg, half period ``half`` s (``amp`` = 0: hold north).
    """

    name: str
    role: str  #: "fit" or "held-out"
    duration: float  #: s
    speeds: tuple[tuple[float, float], ...]
    tau_r: float | None = None
    r_ref: float | None = None
    amp: float = 0.0
    half: float = 1e9


MANOEUVRES = (
    Manoeuvre("speed-steps", "fit", 125.0, ((0, 1.0), (25, 1.5), (50, 2.0), (75, 1.5), (100, 1.0))),
    Manoeuvre("turn-port", "fit", 60.0, ((0, 1.5),), tau_r=-2.0),
    Manoeuvre("turn-starboard", "fit", 60.0, ((0, 1.5),), tau_r=2.0),
    Manoeuvre("zigzag-20", "fit", 80.0, ((0, 1.5),), amp=20.0, half=10.0),
    Manoeuvre("zigzag-30-slow", "held-out", 90.0, ((0, 1.2),), amp=30.0, half=15.0),
    Manoeuvre("turn-speed-step", "held-out", 60.0, ((0, 1.2), (30, 1.8)), tau_r=1.0),
    Manoeuvre("circle-0.1", "held-out", 60.0, ((0, 1.5),), r_ref=0.1),
)


def _plant_and_actuators(plant_name: str, actuators: str | None):
    plant = registry.plants.get(plant_name)
    presets = actuator_presets()
    name = plant_name if actuators is None and plant_name in presets else actuators
    if name in (None, "none"):
        return plant, Actuators(), "none"
    if name not in presets:
        raise InputError(f"option '--actuators': found {name!r}, expected 'none' or one of: {', '.join(presets)}")
    return plant, load_actuators(data_dir() / "actuators" / f"{name}.toml"), name


def trim_thrust(plant, params, U: float) -> float:
    """The surge force (N) that holds straight flight at ``U`` (m/s): ``u' = 0`` with ``v = r = 0``
    (``u'`` is affine in the thrust on both plants of the benchmark)."""
    P = params.coefficients()
    kern = plant.still_water or (lambda *a: plant.kernel(*a[:8], 0.0, 0.0, 0.0, 0.0, *a[8:]))
    f0 = float(kern(0.0, U, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, *P)[3])
    f1 = float(kern(0.0, U, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, *P)[3])
    return -f0 / (f1 - f0)


def fly(plant_name: str, params_name: str | None, man: Manoeuvre, actuators: str | None = None,
        scale: float = 1.0) -> dict[str, np.ndarray]:
    """Fly one manoeuvre (times scaled by ``scale``) through the harness; its 200 Hz trace (SI units)."""
    plant, act, _ = _plant_and_actuators(plant_name, actuators)
    params = plant.params(params_name)
    thrusts = [trim_thrust(plant, params, U) for _, U in man.speeds]
    thrusts += [thrusts[-1]] * (5 - len(thrusts))
    times = [scale * t for t, _ in man.speeds[1:]]
    times += [math.inf] * (4 - len(times))
    if man.r_ref is not None:
        yaw = (2.0, man.r_ref, 0.0, 1e9)
    elif man.tau_r is not None:
        yaw = (1.0, man.tau_r, 0.0, 1e9)
    else:
        yaw = (0.0, 0.0, math.radians(man.amp), scale * man.half)
    law = IdentLaw(np.array([*thrusts, *times, *yaw, KP, KD, KR]))
    duration = round(scale * man.duration / T_S) * T_S
    U0 = straight_speed(plant, params, thrusts[0])
    settings = SimSettings(dt=DT, control_period=T_S / SUB, log_rate=SUB / T_S, duration=duration,
                           error_bound=1e9, actuators=act)
    case = Case(id=f"identify-{man.name}", title="identification clock", duration=duration,
                initial_state=(0.0, 0.0, 0.0, U0, 0.0, 0.0), reference=LineReference(vx=1.0))
    run = simulate(law, case, Disturbance(id="none"), params, settings, plant=plant)
    if run.status != "ok":
        raise RuntimeError(f"identify: manoeuvre {man.name} on {plant_name}: run {run.status}: {run.message}")
    return run.trace


# ---------------------------------------------------------------------------
# the regression
# ---------------------------------------------------------------------------
def interval_samples(trace: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """One sample per law sample interval ``[t_k, t_k + T_s]`` (module docstring, "Derivatives").

    ``du, dv, dr``: the exact differences over the interval divided by ``T_s``
    (m/s^2, m/s^2, rad/s^2); ``u, v, r, vr, ur, uv``: the interval means by
    Simpson's rule; ``tau_u, tau_r``: the command held over it (N, N m);
    ``tau_r_applied``, ``tau_v``: the means of the moment and side force the
    applied inputs exert (N m, N; diagnostics).
    """
    n = (len(trace["t"]) - 1) // SUB
    w = np.ones(SUB + 1)
    w[1:-1:2], w[2:-1:2] = 4.0, 2.0
    w /= w.sum()
    idx = np.arange(n)[:, None] * SUB + np.arange(SUB + 1)[None, :]

    def mean(col: np.ndarray) -> np.ndarray:
        return col[idx] @ w

    u, v, r = trace["u"], trace["v"], trace["r"]
    a, b = idx[:, 0], idx[:, -1]
    out = {"du": (u[b] - u[a]) / T_S, "dv": (v[b] - v[a]) / T_S, "dr": (r[b] - r[a]) / T_S,
           "u": mean(u), "v": mean(v), "r": mean(r), "vr": mean(v * r), "ur": mean(u * r), "uv": mean(u * v),
           "tau_u": trace["tau_u_cmd"][a], "tau_r": trace["tau_r_cmd"][a],
           "tau_r_applied": mean(trace["tau_r"]), "tau_v": mean(trace["tau_v"]) if "tau_v" in trace else 0.0 * a}
    c = out["tau_r"]
    held = np.r_[0, np.cumsum(np.diff(c) != 0)]  # the command's segment number
    start = np.r_[0, np.flatnonzero(np.diff(held)) + 1]
    out["settled"] = (np.arange(n) - start[held]) * T_S >= 1.0  # the command unchanged for 1 s or more
    return out


def _rows(s: dict[str, np.ndarray]) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Per equation: the regressor matrix (n, 6) over :data:`THETA` and the right-hand side (n,)."""
    z = np.zeros_like(s["u"])
    A = [np.column_stack([s["du"], -s["vr"], z, -s["u"], z, z]),
         np.column_stack([s["ur"], s["dv"], z, z, -s["v"], z]),
         np.column_stack([-s["uv"], s["uv"], s["dr"], z, z, -s["r"]])]
    return A, [s["tau_u"], z, s["tau_r"]]


def _concat(samples: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    return {k: np.concatenate([s[k] for s in samples]) for k in samples[0]}


def fit(samples: dict[str, np.ndarray], passes: int = 3, vehicle: dict[str, float] = VEHICLE) -> np.ndarray:
    """``theta = (m11, m22, m33, X_u, Y_v, N_r)`` (kg, kg, kg m^2, kg/s, kg/s, kg m^2/s) by bounded weighted
    linear least squares (module docstring, "Fit")."""
    from scipy.optimize import lsq_linear

    A, b = _rows(samples)
    m, I_z = vehicle["m"], vehicle["I_z"]
    lo = np.array([m, m, I_z, -np.inf, -np.inf, -np.inf])
    hi = np.array([np.inf, np.inf, np.inf, -1e-9, -1e-9, -1e-9])
    masses = np.array([m, m, I_z])
    acc = [samples["du"], samples["dv"], samples["dr"]]
    theta = None
    for _ in range(passes):
        wts = [1.0 / (masses[i] * max(np.sqrt(np.mean(acc[i] ** 2)), 1e-12)) for i in range(3)]
        M = np.vstack([wts[i] * A[i] for i in range(3)])
        y = np.concatenate([wts[i] * b[i] for i in range(3)])
        scale = np.linalg.norm(M, axis=0)
        scale[scale == 0] = 1.0
        res = lsq_linear(M / scale, y, bounds=(lo * scale, hi * scale), method="bvls", tol=1e-14,
                         lsmr_tol=None, max_iter=None)
        theta = res.x / scale
        masses = theta[:3]
    return theta


def params_from_theta(theta: np.ndarray, name: str, vehicle: dict[str, float] = VEHICLE):
    """The :class:`bench.plants.remus.RemusParams` of ``theta`` (``X_udot = m - m11`` etc.)."""
    from bench.plants.remus import RemusParams

    m, I_z = vehicle["m"], vehicle["I_z"]
    m11, m22, m33, X_u, Y_v, N_r = (float(x) for x in theta)
    return RemusParams(m=m, I_z=I_z, X_u=X_u, Y_v=Y_v, N_r=N_r, X_udot=min(m - m11, 0.0),
                       Y_vdot=min(m - m22, 0.0), N_rdot=min(I_z - m33, 0.0), name=name)


def theta_of(p) -> np.ndarray:
    return np.array([p.m - p.X_udot, p.m - p.Y_vdot, p.I_z - p.N_rdot, p.X_u, p.Y_v, p.N_r])


def residuals(theta: np.ndarray, samples: dict[str, np.ndarray]) -> dict[str, dict[str, float]]:
    """Per equation: ``rms`` of the residual in acceleration units (the force residual over ``m_ii``:
    m/s^2, m/s^2, rad/s^2), ``signal`` the RMS of the measured acceleration, ``fraction`` their ratio."""
    A, b = _rows(samples)
    acc = [samples["du"], samples["dv"], samples["dr"]]
    out = {}
    for i, eq in enumerate(EQUATIONS):
        e = (A[i] @ theta - b[i]) / theta[i]
        rms, sig = float(np.sqrt(np.mean(e ** 2))), float(np.sqrt(np.mean(acc[i] ** 2)))
        out[eq] = {"rms": rms, "signal": sig, "fraction": rms / sig if sig > 0 else math.inf}
    return out


def simulation_error(params, trace: dict[str, np.ndarray], window: float = WINDOW) -> dict[str, float]:
    """The model ``params`` (remus-3dof) driven by the logged commands from the logged state over
    ``window`` s windows (back to back): RMS and max of the speed error (m/s) and yaw-rate error (rad/s)
    over every logged row of every window, and the heading error at the windows' ends (rad)."""
    from bench.plants.remus import REMUS_3DOF

    t = trace["t"]
    n_w = int((t[-1] + 1e-9) // window)
    if n_w < 1:
        return {}
    rows_w = int(round(window / t[1]))
    starts = np.arange(n_w) * rows_w
    x = np.array([trace[k][starts] for k in ("x", "y", "psi", "u", "v", "r")])
    P = np.repeat(np.asarray(params.coefficients(), float)[:, None], n_w, axis=1)
    D = np.zeros((16, n_w))
    h = t[1]  # the log step: the commands are constant over it (held over the law's 0.05 s)
    eu, er = [], []
    for j in range(rows_w):
        tau = np.array([trace["tau_u_cmd"][starts + j], trace["tau_r_cmd"][starts + j]])
        x = rk4_step(x, 0.0, h, tau, P, D, REMUS_3DOF.kernel, None, REMUS_3DOF.still_water)
        eu.append(x[3] - trace["u"][starts + j + 1])
        er.append(x[5] - trace["r"][starts + j + 1])
    eu, er = np.array(eu), np.array(er)
    epsi = np.angle(np.exp(1j * (x[2] - trace["psi"][starts + rows_w])))
    return {"u_rms": float(np.sqrt(np.mean(eu ** 2))), "u_max": float(np.max(np.abs(eu))),
            "r_rms": float(np.sqrt(np.mean(er ** 2))), "r_max": float(np.max(np.abs(er))),
            "psi_end_rms": float(np.sqrt(np.mean(epsi ** 2))), "windows": float(n_w)}


# ---------------------------------------------------------------------------
# the study
# ---------------------------------------------------------------------------
COEFF_UNITS = {"m": "kg", "I_z": "kg m^2", "X_u": "kg/s", "Y_v": "kg/s", "N_r": "kg m^2/s", "X_udot": "kg",
               "Y_vdot": "kg", "N_rdot": "kg m^2"}
SIM_UNITS = {"u_rms": "m/s", "u_max": "m/s", "r_rms": "rad/s", "r_max": "rad/s", "psi_end_rms": "rad",
             "windows": ""}


@dataclass
class Identified:
    """The result of :func:`identify`: the parameter set, its residuals and diagnostics (SI units)."""

    plant: str
    params: str
    actuators: str
    name: str
    model: Any  #: the identified :class:`bench.plants.remus.RemusParams`
    theta: np.ndarray  #: (m11, m22, m33, X_u, Y_v, N_r) as fitted
    fit_residuals: dict[str, dict[str, float]]
    held_out_residuals: dict[str, dict[str, float]]
    simulation: dict[str, dict[str, float]]  #: held-out manoeuvre -> :func:`simulation_error`
    baseline: dict[str, Any]  #: the same figures for remus-3dof:paper on the held-out data
    diagnostics: dict[str, float]
    at_bound: list[str] = field(default_factory=list)
    quick: bool = False
    command: str = ""
    #: manoeuvre -> its 200 Hz trace (SI units, :func:`fly`)
    traces: dict[str, dict[str, np.ndarray]] = field(default_factory=dict, repr=False)

    def lines(self) -> list[str]:
        p = self.model
        out = [f"identify {self.plant} ({self.params}), actuators {self.actuators}: remus-3dof set '{self.name}'"
               f"{' (quick)' if self.quick else ''}",
               "  fit:      " + ", ".join(m.name for m in MANOEUVRES if m.role == "fit"),
               "  held out: " + ", ".join(m.name for m in MANOEUVRES if m.role != "fit"),
               "  coefficients (m, I_z known; the rest fitted):"]
        for k, unit in COEFF_UNITS.items():
            note = "  (at its bound: the structure's sign)" if k in self.at_bound else ""
            out.append(f"    {k:<7} {getattr(p, k):12.5g} {unit}{note}")
        out.append(f"    m11 = {self.theta[0]:.5g} kg, m22 = {self.theta[1]:.5g} kg, m33 = {self.theta[2]:.5g} kg m^2")
        out.append("  residuals, RMS (fraction of the measured acceleration's RMS):")
        out.append(f"    {'':<10}" + "".join(f"{eq + ' (' + ACCEL_UNITS[eq] + ')':>26}" for eq in EQUATIONS))
        for label, res in (("fit", self.fit_residuals), ("held out", self.held_out_residuals),
                           ("paper, h-o", self.baseline["residuals"])):
            out.append(f"    {label:<10}" + "".join(f"{res[eq]['rms']:>16.4g} ({res[eq]['fraction']:5.2f})"
                                                    for eq in EQUATIONS))
        out.append(f"  simulation error on the held-out manoeuvres ({WINDOW:g} s windows from the logged state, "
                   "logged commands):")
        for label, sims in (("", self.simulation), ("paper: ", self.baseline["simulation"])):
            for man, s in sims.items():
                out.append(f"    {label}{man:<18} speed RMS {s['u_rms']:.3g} m/s (max {s['u_max']:.3g}), yaw rate "
                           f"RMS {s['r_rms']:.3g} rad/s (max {s['r_max']:.3g}), heading at 10 s RMS "
                           f"{math.degrees(s['psi_end_rms']):.3g} deg")
        d = self.diagnostics
        out.append("  diagnostics (the structure holds no input gain, no side force):")
        if "rudder_moment_per_command" in d:
            out.append(f"    rudder moment per N m of command at cruise (1.4-1.6 m/s), the command held 1 s or more: "
                       f"{d['rudder_moment_per_command']:.4f} N m/(N m)")
        if "rudder_moment_per_command_all" in d:
            out.append(f"    the same over every cruise sample (servo lag and rate limit in it): "
                       f"{d['rudder_moment_per_command_all']:.4f} N m/(N m)")
        if "side_force_per_moment" in d:
            out.append(f"    fin side force per N m of moment: {d['side_force_per_moment']:.3f} N/(N m)")
        out.append(f"    sway-yaw eigenvalues of the model at 1.5 m/s: {d['eig_1']:.3f}, {d['eig_2']:.3f} 1/s"
                   f" ({'stable' if max(d['eig_1'], d['eig_2']) < 0 else 'unstable'})")
        return out


def _diagnostics(theta: np.ndarray, fit_s: dict[str, np.ndarray], direct: bool) -> dict[str, float]:
    m11, m22, m33, _, Y_v, N_r = theta
    U = 1.5
    A = np.array([[Y_v / m22, -m11 * U / m22], [(m11 - m22) * U / m33, N_r / m33]])
    ev = np.sort(np.linalg.eigvals(A).real)
    d = {"eig_1": float(ev[0]), "eig_2": float(ev[1])}
    if not direct:
        cruise = (np.abs(fit_s["u"] - U) < 0.1) & (np.abs(fit_s["tau_r"]) > 0.1)
        for key, sel in (("rudder_moment_per_command", cruise & fit_s["settled"]),
                         ("rudder_moment_per_command_all", cruise)):
            if np.any(sel):
                c, a = fit_s["tau_r"][sel], fit_s["tau_r_applied"][sel]
                d[key] = float(c @ a / (c @ c))
        a, v = fit_s["tau_r_applied"][cruise], fit_s["tau_v"][cruise]
        if np.any(cruise):
            d["side_force_per_moment"] = float(a @ v / (a @ a))
    return d


def identify(plant: str, params: str | None = None, actuators: str | None = None, name: str | None = None,
             quick: bool = False, command: str = "") -> Identified:
    """Fly :data:`MANOEUVRES` on ``plant`` (its set ``params``), fit, validate (module docstring).

    ``actuators``: a preset of ``datasets/actuators/`` or ``"none"`` (default:
    the plant's own preset when there is one, else ideal). ``quick``: every
    manoeuvre at a fifth of its length (for tests). ``name``: the set's name
    (default ``<plant without 'remus-'>-identified``).
    """
    from bench.plants.remus import PAPER

    plant_obj, _, act_name = _plant_and_actuators(plant, actuators)
    p_obj = plant_obj.params(params)
    name = name or f"{plant.removeprefix('remus-')}-identified"
    scale = 0.2 if quick else 1.0
    traces = {m.name: fly(plant, params, m, actuators, scale) for m in MANOEUVRES}
    samples = {k: interval_samples(v) for k, v in traces.items()}
    fit_s = _concat([samples[m.name] for m in MANOEUVRES if m.role == "fit"])
    ho_s = _concat([samples[m.name] for m in MANOEUVRES if m.role != "fit"])
    vehicle = {"m": float(getattr(p_obj, "m", VEHICLE["m"])),
               "I_z": float(getattr(p_obj, "I_z", getattr(p_obj, "I_zz", VEHICLE["I_z"])))}
    theta = fit(fit_s, vehicle=vehicle)
    lo = [vehicle["m"], vehicle["m"], vehicle["I_z"]]
    at_bound = [k for k, v, b in zip(("X_udot", "Y_vdot", "N_rdot"), theta[:3], lo) if v <= b * (1 + 1e-9)]
    at_bound += [k for k, v in zip(("X_u", "Y_v", "N_r"), theta[3:]) if v >= -1e-8]
    model = params_from_theta(theta, name, vehicle)
    held = [m.name for m in MANOEUVRES if m.role != "fit"]
    base = theta_of(PAPER)
    return Identified(
        plant=plant, params=p_obj.name, actuators=act_name, name=name, model=model, theta=theta,
        fit_residuals=residuals(theta, fit_s), held_out_residuals=residuals(theta, ho_s),
        simulation={k: simulation_error(model, traces[k]) for k in held},
        baseline={"residuals": residuals(base, ho_s), "simulation": {k: simulation_error(PAPER, traces[k])
                                                                      for k in held}},
        diagnostics=_diagnostics(theta, fit_s, plant_obj.direct), at_bound=at_bound, quick=quick,
        command=command or shlex.join(["bench", "identify", "--plant", plant]
                                      + (["--params", params] if params else [])), traces=traces)


# ---------------------------------------------------------------------------
# the parameter-set file
# ---------------------------------------------------------------------------
def _f(x: float) -> str:
    s = repr(float(x))
    return s if ("." in s or "e" in s or "n" in s) else s + ".0"


def _q(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def to_toml(result: Identified) -> str:
    """The set as a ``plants/remus-3dof.toml`` file (read by :func:`bench.plants.remus.load_parameter_sets`)."""
    p, n = result.model, result.name
    fitted = "fitted by bench identify: joint weighted linear least squares of eq (2) (bench/studies/identify.py)"
    known = f"the vehicle's, known: the value of {result.plant} ({result.params}), not fitted"
    src = {"m": known, "I_z": known, "X_u": fitted, "Y_v": fitted, "N_r": fitted,
           "X_udot": "m - m11, m11 " + fitted.removeprefix("fitted "), "Y_vdot": "m - m22, m22 "
           + fitted.removeprefix("fitted "), "N_rdot": "I_z - m33, m33 " + fitted.removeprefix("fitted ")}
    for k in result.at_bound:
        src[k] += "; at its bound (the structure's sign)"
    description = (f"the paper structure identified on {result.plant} ({result.params}) through its allocation "
                   f"and actuators ({result.actuators})")
    method = ("joint weighted linear least squares (scipy lsq_linear, bounds of the structure) of eq (2) on the "
              "law commands; interval-averaged equations over each 0.05 s command sample (exact differences, "
              "Simpson means of a 200 Hz log of the true state); fit: "
              + ", ".join(m.name for m in MANOEUVRES if m.role == "fit") + "; held out: "
              + ", ".join(m.name for m in MANOEUVRES if m.role != "fit")
              + ("; quick (a fifth of each manoeuvre)" if result.quick else ""))
    L = ["# Identified parameter sets of the plant remus-3dof: the paper's 3-DOF structure, eq (2)",
         "# (plants/remus.py), fitted to manoeuvres of another plant by `bench identify`",
         "# (bench/studies/identify.py: method, manoeuvres, residuals). Read strictly by",
         "# plants.remus.load_parameter_sets into plants.remus.PARAMETER_SETS. Written by the command",
         "# below: do not edit by hand, re-run it.",
         'id = "remus-3dof"', "", f"[sets.{n}]",
         f"description = {_q(description)}",
         f"command = {_q(result.command)}", f"plant = {_q(result.plant)}", f"params = {_q(result.params)}",
         f"actuators = {_q(result.actuators)}", f"method = {_q(method)}",
         "", f"[sets.{n}.coefficients]"]
    for k, unit in COEFF_UNITS.items():
        L.append(f"{k} = {{ value = {_f(getattr(p, k))}, unit = {_q(unit)}, source = {_q(src[k])} }}")
    for label, res in (("fit", result.fit_residuals), ("held-out", result.held_out_residuals)):
        L += ["", f"[sets.{n}.residuals.{label}]  # RMS of the equation's residual / m_ii; fraction of the "
                  "RMS of the measured acceleration"]
        for eq in EQUATIONS:
            r = res[eq]
            L.append(f"{eq} = {{ rms = {_f(r['rms'])}, signal = {_f(r['signal'])}, fraction = "
                     f"{_f(r['fraction'])}, unit = {_q(ACCEL_UNITS[eq])} }}")
    for man, s in result.simulation.items():
        L += ["", f"[sets.{n}.residuals.simulation.{man}]  # the model from the logged state, logged commands, "
                  f"{WINDOW:g} s windows"]
        for k, v in s.items():
            L.append(f"{k} = {{ value = {_f(v)}, unit = {_q(SIM_UNITS[k])} }}")
    if result.diagnostics:
        L += ["", f"[sets.{n}.residuals.diagnostics]  # not in the structure (no input gain, no side force)"]
        units = {"rudder_moment_per_command": "N m/(N m)", "rudder_moment_per_command_all": "N m/(N m)",
                 "side_force_per_moment": "N/(N m)", "eig_1": "1/s",
                 "eig_2": "1/s"}
        for k, v in result.diagnostics.items():
            L.append(f"{k} = {{ value = {_f(v)}, unit = {_q(units[k])} }}")
    return "\n".join(L) + "\n"


def _check_out(out: Path) -> None:
    parent = out.parent if str(out.parent) else Path(".")
    if out.is_dir():
        raise InputError(f"option '--out': found {str(out)!r}, a folder; expected a file path")
    if not parent.is_dir() or not os.access(parent, os.W_OK) or (out.exists() and not os.access(out, os.W_OK)):
        raise InputError(f"option '--out': found {str(out)!r}, expected a file in an existing writable folder")


def identify_command(plant: str, params: str | None = None, out: Path | None = None, name: str | None = None,
                     actuators: str | None = None, quick: bool = False, argv: list[str] | None = None) -> int:
    """``bench identify``: check the input, identify, print, write ``out`` atomically (nothing on bad input)."""
    import re

    from bench.logs.atomic import atomic_write_text
    from bench.plants.remus import PAPER, PRESTERO2001

    plant_obj = registry.plants.get(plant)  # an unknown plant: bad input
    plant_obj.params(params)  # an unknown set: bad input
    _plant_and_actuators(plant, actuators)
    if name is not None and (not re.fullmatch(r"[A-Za-z0-9_-]+", name) or name in (PAPER.name, PRESTERO2001.name)):
        raise InputError(f"option '--name': found {name!r}, expected a name of letters, digits, '-' and '_' that "
                         "is not a set defined in plants/remus.py (paper, prestero2001)")
    if out is not None:
        _check_out(Path(out))
    command = shlex.join(argv) if argv else ""
    result = identify(plant, params, actuators, name, quick, command)
    print("\n".join(result.lines()))
    if out is not None:
        atomic_write_text(out, to_toml(result))
        print(f"written: {out}")
    return 0
