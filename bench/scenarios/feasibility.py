"""Reference feasibility: is a reference something this vehicle can follow?

Checked before a run, against documented limits (:class:`VehicleLimits`) and
the zero dynamics of eq (32). An infeasible reference is not refused: it gets
warnings, printed by ``bench run`` and stored with the run (trace metadata and
the ``warnings`` column of the metrics table), so a failure is never silent.

Checks, on the reference sampled at 100 Hz over the run (at most
:data:`MAX_SAMPLES` samples: a run longer than 1,000 s is sampled more
coarsely, so the check's memory is bounded, about 20 arrays of 0.8 MB,
whatever the duration):

* speed ``|p_d'|`` (m/s) <= ``max_speed``;
* acceleration ``|p_d''|`` (m/s^2) <= ``max_acceleration``;
* curvature ``kappa = |x_d' y_d'' - y_d' x_d''| / |p_d'|^3`` (1/m): the turning
  radius ``1/kappa`` >= ``min_turn_radius``;
* zero dynamics (eq 32): on the sliding surfaces the yaw rate is set by
  ``(1 + M_2 a_13) u_d r = -p' sin psi + q' cos psi - M_2 Y_v v_d``, which needs
  forward motion ``u_d > 0`` (the paper's assumption after eq 32); a reference
  whose speed falls below ``min_speed`` leaves ``r`` unbounded there;
* actuation (:func:`check_actuation`, when the run has actuator limits): the
  quasi-steady trim of eq (2) along the reference, on the plant the run uses:
  speed ``U = |p_d'|``, yaw rate ``r = kappa_s U`` (``kappa_s`` the signed
  curvature), sway from ``v_dot = 0``: ``v = -a_13 u r / Y_v``, ``u = U /
  sqrt(1 + (a_13 r / Y_v)^2)``, then ``tau_u = -X_u u - a_23 v r`` and ``tau_r =
  -N_r r - a_12 u v`` (``u_dot = r_dot = 0``). A trim beyond ``tau_u_max`` or
  ``tau_r_max`` cannot be held by any law. On the paper's circle (1 m, 1 rad/s) it
  needs about 36 N and 6.7 N m, against the ``remus-limits`` 22 N and 3.62 N m.
  On any other plant (``plant=``, e.g. ``remus-prestero``) the trim is solved
  numerically from the plant's own kernel (:func:`plant_trim`): at each
  sample (2 Hz) the steady motion ``u' = v' = r' = 0`` with ``r = kappa_s U``
  and speed over ground ``U``, unknowns ``(u, v)`` on ``u^2 + v^2 = U^2`` and
  the plant's inputs ``(a_1, a_2)`` (thrust and rudder angle on
  ``remus-prestero``), compared with the actuator limits in the plant's input
  units. Without a current; a current changes the trim, which the check does
  not model.

Limits per plant (:func:`limits_for`): :data:`REMUS_LIMITS` for the paper's
plant; :data:`PRESTERO_LIMITS` for ``remus-prestero``, whose minimum turn
radius is measured by ``bench manoeuvre turning-circle --plant
remus-prestero --rudder 15`` (5.84 m at full rudder and 3.86 N), times 1.25 for
the rudder a law needs to correct (7.3 m), and whose acceleration is bounded by
its 10 N thrust, ``10 / (m - X_udot)`` = 0.32 m/s^2 along the path, plus the
turns' centripetal part: 0.5 m/s^2 in all.

:func:`reference_warnings` runs every check that applies to a run; ``bench run``
prints its warnings and stores them with each run (``config["warnings"]``, and
the ``warnings`` column of the metrics table).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from bench.scenarios.operation import Actuators
from bench.scenarios.references import Case
from bench.plants.remus import PAPER, RemusParams

__all__ = ["MAX_SAMPLES", "PRESTERO_LIMITS", "REMUS_LIMITS", "VehicleLimits", "check_actuation", "check_reference",
           "limits_for", "plant_trim", "reference_warnings", "trim_controls"]


@dataclass(frozen=True)
class VehicleLimits:
    """Operating limits of the vehicle a reference is checked against."""

    max_speed: float = 2.5  #: m/s: REMUS 100 top speed (Hydroid data; Fossen's remus100 model, 1525 rpm)
    min_speed: float = 0.05  #: m/s: below this u_d ~ 0 and eq (32) leaves r unbounded
    max_acceleration: float = 1.0  #: m/s^2: assumed, ~ the surge thrust of a 30 kg vehicle (no published figure)
    min_turn_radius: float = 2.0  #: m: assumed, ~ one body length (1.6 m) plus margin for fin-steered turns


REMUS_LIMITS = VehicleLimits()
#: ``remus-prestero``: the turning radius measured with ``bench manoeuvre`` (module docstring).
PRESTERO_LIMITS = VehicleLimits(max_acceleration=0.5, min_turn_radius=7.3)
_LIMITS = {"remus-prestero": PRESTERO_LIMITS}


def limits_for(plant: Any = None) -> VehicleLimits:
    """The operating limits of a plant (a :class:`bench.plants.base.Plant` or its name); the paper's by default."""
    name = plant if isinstance(plant, str) or plant is None else getattr(plant, "name", None)
    return _LIMITS.get(name, REMUS_LIMITS)

#: The most samples a feasibility check takes of a reference (100 Hz over 1,000 s).
MAX_SAMPLES = 100_001


def sample_times(duration: float, rate: float = 100.0) -> np.ndarray:
    """``[0, duration]`` at ``rate`` Hz, or at the rate that gives :data:`MAX_SAMPLES` samples if that is fewer."""
    n = int(min(round(duration * rate), MAX_SAMPLES - 1)) + 1
    return np.linspace(0.0, duration, n)


def check_reference(case: Case, duration: float | None = None, limits: VehicleLimits = REMUS_LIMITS,
                    rate: float = 100.0) -> list[str]:
    """Warnings (empty if feasible) for ``case`` over ``[0, duration]``."""
    T = case.duration if duration is None else duration
    t = sample_times(T, rate)
    ref = case.evaluate(t)  # (4, 2, n)
    vel, acc = ref[1], ref[2]
    speed = np.hypot(vel[0], vel[1])
    accel = np.hypot(acc[0], acc[1])
    cross = np.abs(vel[0] * acc[1] - vel[1] * acc[0])
    with np.errstate(divide="ignore", invalid="ignore"):
        kappa = np.where(speed > 0, cross / speed**3, 0.0)
    out = []
    if speed.max() > limits.max_speed:
        out.append(f"case '{case.id}': speed {speed.max():.3g} m/s > max_speed {limits.max_speed:g} m/s")
    if speed.min() < limits.min_speed:
        k = int(np.argmin(speed))
        out.append(f"case '{case.id}': speed {speed[k]:.3g} m/s at t = {t[k]:.2f} s < min_speed "
                   f"{limits.min_speed:g} m/s (eq 32 needs u_d > 0)")
    if accel.max() > limits.max_acceleration * (1 + 1e-9):
        out.append(f"case '{case.id}': acceleration {accel.max():.3g} m/s^2 > max_acceleration "
                   f"{limits.max_acceleration:g} m/s^2")
    if kappa.max() > 1.0 / limits.min_turn_radius:
        out.append(f"case '{case.id}': turning radius {1.0 / kappa.max():.3g} m < min_turn_radius "
                   f"{limits.min_turn_radius:g} m")
    return out


def limits_dict(limits: VehicleLimits = REMUS_LIMITS) -> dict[str, float]:
    return asdict(limits)


def trim_controls(case: Case, params: RemusParams = PAPER, duration: float | None = None,
                  rate: float = 100.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Quasi-steady trim controls along the reference: ``(t, tau_u, tau_r)`` (s, N, N m).

    See the module docstring (actuation); the reference is sampled at ``rate`` Hz.
    """
    T = case.duration if duration is None else duration
    t = sample_times(T, rate)
    ref = case.evaluate(t)
    vel, acc = ref[1], ref[2]
    U = np.hypot(vel[0], vel[1])
    cross = vel[0] * acc[1] - vel[1] * acc[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(U > 0, cross / U**2, 0.0)  # kappa_s U = cross / U^3 * U
    p = params
    c = -p.a_13 * r / p.Y_v  # v = c u from v_dot = 0
    u = U / np.sqrt(1.0 + c * c)
    v = c * u
    tau_u = -p.X_u * u - p.a_23 * v * r
    tau_r = -p.N_r * r - p.a_12 * u * v
    return t, tau_u, tau_r


def plant_trim(case: Case, plant: Any, params: Any, duration: float | None = None,
               rate: float = 2.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The steady inputs along the reference on any plant: ``(t, a_1, a_2)`` in the plant's input units.

    See the module docstring; solved with :func:`scipy.optimize.fsolve` at
    ``rate`` Hz, each sample from the previous solution. A sample without a
    solution is NaN (reported as such by :func:`check_actuation`).
    """
    from scipy.optimize import fsolve

    T = case.duration if duration is None else duration
    t = np.linspace(0.0, T, int(round(T * rate)) + 1)
    ref = case.evaluate(t)
    vel, acc = ref[1], ref[2]
    U = np.hypot(vel[0], vel[1])
    cross = vel[0] * acc[1] - vel[1] * acc[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(U > 0, cross / U**2, 0.0)
    P = tuple(params.coefficients())
    kern = plant.still_water
    if kern is None:
        def kern(psi, u, v, rr, a1, a2, d1, d2, *p):
            return plant.kernel(psi, u, v, rr, a1, a2, d1, d2, 0.0, 0.0, 0.0, 0.0, *p)
    a1 = np.full(len(t), np.nan)
    a2 = np.full(len(t), np.nan)
    guess = np.array([0.0, 0.0, 0.0])  # (crab angle beta, a_1, a_2); u = U cos beta, v = U sin beta
    for k in range(len(t)):
        def f(z, Uk=U[k], rk=r[k]):
            u, v = Uk * math.cos(z[0]), Uk * math.sin(z[0])
            return np.array(kern(0.0, u, v, rk, z[1], z[2], 0.0, 0.0, *P)[3:])
        z, _, ok, _ = fsolve(f, guess, full_output=True, xtol=1e-12)
        if ok == 1 and np.max(np.abs(f(z))) < 1e-8:
            a1[k], a2[k] = z[1], z[2]
            guess = z
    return t, a1, a2


def check_actuation(case: Case, actuators: Actuators, params: Any = PAPER, duration: float | None = None,
                    rate: float = 100.0, plant: Any = None) -> list[str]:
    """Warnings when the reference's quasi-steady trim exceeds the actuators' magnitude limits.

    ``plant``: the run's plant (default the paper's, whose trim is analytic,
    :func:`trim_controls`); on another plant the trim is :func:`plant_trim`, in
    its input units and names.
    """
    if math.isinf(actuators.tau_u_max) and math.isinf(actuators.tau_r_max):
        return []
    if plant is None or isinstance(params, RemusParams):
        t, tau_u, tau_r = trim_controls(case, params, duration, rate)
        names, units, label = ("tau_u", "tau_r"), ("N", "N m"), "trim of eq 2"
    else:
        t, tau_u, tau_r = plant_trim(case, plant, params, duration)
        names, units, label = tuple(plant.input_names), tuple(plant.input_units), f"steady trim of {plant.name}"
    out = []
    if np.any(np.isnan(tau_u)):
        k = int(np.flatnonzero(np.isnan(tau_u))[0])
        out.append(f"case '{case.id}': no steady trim at t = {t[k]:.2f} s ({label}, plant '{params.name}')")
    for name, trim, limit, unit, field_name in ((names[0], tau_u, actuators.tau_u_max, units[0], "tau_u_max"),
                                                (names[1], tau_r, actuators.tau_r_max, units[1], "tau_r_max")):
        over = np.flatnonzero(np.abs(trim) > limit)
        if len(over):
            out.append(f"case '{case.id}': steady {name} up to {np.nanmax(np.abs(trim)):.3g} {unit} (from t = "
                       f"{t[over[0]]:.2f} s) > {field_name} {limit:g} {unit} ({label}, plant '{params.name}')")
    return out


def reference_warnings(case: Case, duration: float | None = None, params: Any = PAPER,
                       actuators: Actuators | None = None, limits: VehicleLimits | None = None,
                       plant: Any = None) -> list[str]:
    """Every feasibility warning for a run of ``case`` on ``plant`` (default the paper's):
    :func:`check_reference` against :func:`limits_for` the plant (or ``limits``), then :func:`check_actuation`."""
    out = check_reference(case, duration, limits if limits is not None else limits_for(plant))
    if actuators is not None:
        out += check_actuation(case, actuators, params, duration, plant=plant)
    return out
