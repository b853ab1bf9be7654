"""Reference feasibility: is a reference something this vehicle can follow?

Checked before a run, against documented limits (:class:`VehicleLimits`) and
the zero dynamics of eq (32). An infeasible reference is not refused: it gets
warnings, printed by ``bench run`` and stored with the run (trace metadata and
the ``warnings`` column of the metrics table), so a failure is never silent.

Checks, on the reference sampled at 100 Hz over the run:

* speed ``|p_d'|`` (m/s) <= ``max_speed``;
* acceleration ``|p_d''|`` (m/s^2) <= ``max_acceleration``;
* curvature ``kappa = |x_d' y_d'' - y_d' x_d''| / |p_d'|^3`` (1/m): the turning
  radius ``1/kappa`` >= ``min_turn_radius``;
* zero dynamics (eq 32): on the sliding surfaces the yaw rate is set by
  ``(1 + M_2 a_13) u_d r = -p' sin psi + q' cos psi - M_2 Y_v v_d``, which needs
  forward motion ``u_d > 0`` (the paper's assumption after eq 32); a reference
  whose speed falls below ``min_speed`` leaves ``r`` unbounded there.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from bench.scenarios import Case

__all__ = ["REMUS_LIMITS", "VehicleLimits", "check_reference"]


@dataclass(frozen=True)
class VehicleLimits:
    """Operating limits of the vehicle a reference is checked against."""

    max_speed: float = 2.5  #: m/s: REMUS 100 top speed (Hydroid data; Fossen's remus100 model, 1525 rpm)
    min_speed: float = 0.05  #: m/s: below this u_d ~ 0 and eq (32) leaves r unbounded
    max_acceleration: float = 1.0  #: m/s^2: assumed, ~ the surge thrust of a 30 kg vehicle (no published figure)
    min_turn_radius: float = 2.0  #: m: assumed, ~ one body length (1.6 m) plus margin for fin-steered turns


REMUS_LIMITS = VehicleLimits()


def check_reference(case: Case, duration: float | None = None, limits: VehicleLimits = REMUS_LIMITS,
                    rate: float = 100.0) -> list[str]:
    """Warnings (empty if feasible) for ``case`` over ``[0, duration]``."""
    T = case.duration if duration is None else duration
    t = np.linspace(0.0, T, int(round(T * rate)) + 1)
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
