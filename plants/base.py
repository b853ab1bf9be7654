"""What a plant is to the benchmark: a frozen description around pure elementwise kernels.

A plant (registered in the entry-point group ``auv_bench.plants``) is a
:class:`Plant`: its name, its named parameter sets, and three pure functions
the stepping loops of :mod:`bench.sim.engine` call, elementwise on floats (the
compiled loop) or on arrays of one shape (the numpy loop). Every plant has the
same six states and is driven by the same two commands, so every law runs on
every plant:

* states ``(x, y, psi, u, v, r)``: position (m, earth frame, x north, y east),
  heading (rad), surge and sway velocity over ground (m/s, body frame), yaw
  rate (rad/s);
* the law's command ``(tau_u, tau_r)``: surge force (N) and yaw moment (N m).

``kernel(psi, u, v, r, a_1, a_2, d_1, d_2, c_x, c_y, cd_x, cd_y, *coefficients)``
    The state derivative ``(x_dot, y_dot, psi_dot, u_dot, v_dot, r_dot)``
    (m/s, m/s, rad/s, m/s^2, m/s^2, rad/s^2). ``(a_1, a_2)``: the plant's
    physical inputs as applied (after the actuators): for the paper's plant
    the force and moment themselves, for a finned vehicle e.g. propeller
    thrust (N) and rudder angle (rad). ``d_1`` (m/s^2) and ``d_2`` (rad/s^2):
    the additive disturbances of eq (36) on ``u_dot`` and ``r_dot``.
    ``(c_x, c_y)``: the earth-frame velocity of the water (m/s; zero without a
    current) and ``(cd_x, cd_y)`` its time derivative (m/s^2): the
    hydrodynamic terms use the velocity relative to the water, the kinematics
    the velocity over ground (Fossen 2021, ch. 10). ``coefficients`` is
    ``params.coefficients()`` of one of the plant's parameter sets.
``allocate(tau_u, tau_r, u, *coefficients)``
    The physical inputs ``(a_1, a_2)`` that realise the command at surge speed
    ``u`` (m/s, the measured one the law saw), before actuator limits: the
    allocation layer between every law and a finned vehicle. ``None``: the
    plant takes the force and moment directly (``a = tau``).
``forces(u, v, r, a_1, a_2, *coefficients)``
    What applied inputs ``(a_1, a_2)`` exert on the vehicle at that motion:
    ``(tau_u, tau_r, tau_v)``, surge force (N), yaw moment (N m) and the sway
    force (N) that comes with them (a rudder gives both a moment and a side
    force). Logged as the trace's ``tau_u, tau_r`` (and ``tau_v``). ``None``:
    ``(a_1, a_2, 0)``.

``envelope``
    Optional ``(u_min, t_stall)``: the forward-flight envelope the coefficients hold for; the engine ends a run
    ``reversed`` (surge through the water below zero) or ``stalled`` (below ``u_min`` for more than
    ``t_stall``), beside ``singular`` and ``diverged``.

``still_water(psi, u, v, r, a_1, a_2, d_1, d_2, *coefficients)``
    Optional: ``kernel`` with no current (equal to it with the four current
    arguments zero), which the engine calls for a batch without a current.

Actuator limits, rate limits and lags (:class:`bench.scenarios.operation.Actuators`)
act on ``(a_1, a_2)`` in the plant's input units (``input_units``). The
kernels must be pure, branch-free on arrays and compile under ``numba.njit``
(no Python objects), like every kernel of the engine.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

__all__ = ["STATE_NAMES", "STATE_UNITS", "Plant", "batched_rhs", "current_in_body"]

STATE_NAMES = ("x", "y", "psi", "u", "v", "r")
STATE_UNITS = ("m", "m", "rad", "m/s", "m/s", "rad/s")


def current_in_body(c, s, r, c_x, c_y, cd_x, cd_y):
    """An earth-frame current seen from the body: ``(u_c, v_c, u_c_dot, v_c_dot)``.

    ``(u_c, v_c) = R(psi)^T (c_x, c_y)`` (m/s) and its time derivative ``(r v_c + (R^T cd)_x,
    -r u_c + (R^T cd)_y)`` (m/s^2), with ``c = cos psi``, ``s = sin psi``, ``r`` the yaw rate (rad/s) and
    ``(cd_x, cd_y)`` the current's earth-frame acceleration (m/s^2). Elementwise, arithmetic only: the
    plants' kernels call it (compiled with them by the engine).
    """
    u_c = c * c_x + s * c_y
    v_c = -s * c_x + c * c_y
    return u_c, v_c, r * v_c + (c * cd_x + s * cd_y), -r * u_c + (-s * cd_x + c * cd_y)


def batched_rhs(still_water: Callable[..., Any], params_type: type, x, u, params, d=None):
    """``f(t, x, u, params, d)`` of a plant from its elementwise still-water kernel (the ``Plant.rhs`` of a plant).

    ``x`` (6,) or (6, B), ``u`` (2,) or (2, B) the plant's inputs, ``params`` a
    ``params_type`` or its ``coefficients()`` (one column per batch element),
    ``d`` ``(d_1, d_2)`` or None (zero). Returns a new array of the shape of ``x``.
    """
    import numpy as np

    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    if x.shape[0] != 6:
        raise ValueError(f"x: found shape {x.shape}, expected (6,) or (6, B)")
    if u.shape[0] != 2:
        raise ValueError(f"u: found shape {u.shape}, expected (2,) or (2, B)")
    d1, d2 = (0.0, 0.0) if d is None else np.asarray(d, dtype=float)
    coeffs = params.coefficients() if isinstance(params, params_type) else np.asarray(params, dtype=float)
    out = still_water(x[2], x[3], x[4], x[5], u[0], u[1], d1, d2, *coeffs)
    return np.stack(np.broadcast_arrays(*out))


@dataclass(frozen=True)
class Plant:
    """A registered plant: pure kernels (see the module docstring) and its named parameter sets."""

    name: str
    description: str
    rhs: Callable[..., Any]  #: batched ``f(t, x, u, params, d)`` for users and oracles (python-control's updfcn form)
    kernel: Callable[..., Any]  #: elementwise state derivative, see the module docstring
    parameter_sets: dict[str, Any]  #: name -> parameters (a frozen dataclass with ``coefficients()``, ``as_dict()``)
    input_names: tuple[str, str] = ("tau_u", "tau_r")  #: the physical inputs ``(a_1, a_2)``
    input_units: tuple[str, str] = ("N", "N m")
    allocate: Callable[..., Any] | None = None  #: command -> physical inputs; None: the identity
    forces: Callable[..., Any] | None = None  #: applied inputs -> (tau_u, tau_r, tau_v); None: (a_1, a_2, 0)
    default_params: str = ""  #: the parameter set used when none is named (default: the first)
    #: ``kernel`` without the current's four arguments, for batches with no current (the same numbers as the
    #: kernel with a zero current, with fewer operations); None: the kernel with a zero current
    still_water: Callable[..., Any] | None = None
    state_names: tuple[str, ...] = STATE_NAMES
    state_units: tuple[str, ...] = STATE_UNITS
    #: The flight envelope its coefficients hold for, ``(u_min, t_stall)`` (m/s, s), or None (none checked): a run
    #: whose surge through the water turns negative ends ``reversed``, one whose surge through the water stays
    #: below ``u_min`` at every control sample for more than ``t_stall`` ends ``stalled`` (:mod:`bench.sim.engine`)
    envelope: tuple[float, float] | None = None
    #: ``power(u, v, r, a_1, a_2, *coefficients)``: the propulsion power (W) the applied inputs draw, logged as
    #: the column ``power`` (for the energy metric); None: no such column
    power: Callable[..., Any] | None = None

    def params(self, name: str | None = None):
        """The parameter set ``name`` (default :attr:`default_params`); an unknown one is an ``UnknownNameError``."""
        name = name or self.default_params or next(iter(self.parameter_sets))
        try:
            return self.parameter_sets[name]
        except KeyError:
            from bench.registry import UnknownNameError

            raise UnknownNameError(f"parameter set of plant '{self.name}'", name, list(self.parameter_sets)) from None

    @property
    def direct(self) -> bool:
        """The plant takes the law's force and moment as its inputs (no allocation, no force map)."""
        return self.allocate is None and self.forces is None

    @property
    def extra_columns(self) -> tuple[str, ...]:
        """Trace columns this plant adds after the base ones: none for a direct plant; else the allocated
        inputs ``<a>_cmd``, the applied inputs ``<a>`` and the sway force ``tau_v``."""
        if self.direct:
            return ()
        a1, a2 = self.input_names
        return (f"{a1}_cmd", f"{a2}_cmd", a1, a2, "tau_v") + (("power",) if self.power is not None else ())

    @property
    def extra_units(self) -> dict[str, str]:
        """Units of :attr:`extra_columns`."""
        if self.direct:
            return {}
        (a1, a2), (u1, u2) = self.input_names, self.input_units
        out = {f"{a1}_cmd": u1, f"{a2}_cmd": u2, a1: u1, a2: u2, "tau_v": "N"}
        return out | ({"power": "W"} if self.power is not None else {})

    def describe(self) -> dict[str, Any]:
        """JSON-able: name, inputs, parameter set names (logged with every run)."""
        return {"name": self.name, "inputs": list(self.input_names), "input_units": list(self.input_units),
                "parameter_sets": sorted(self.parameter_sets)}
