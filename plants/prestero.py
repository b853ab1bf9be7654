"""REMUS 100 as Prestero (2001) modelled it, in the horizontal plane: fins, propeller, quadratic drag.

References
----------
T. Prestero, "Verification of a six-degree of freedom simulation model for the
REMUS autonomous underwater vehicle", MS thesis, MIT/WHOI, 2001 (the model and
its final coefficient tables). ``../shared/docs/REMUS-PRESTERO.md`` (the
horizontal-plane equations below, the coefficients, their disagreements, the
oracles). T. I. Fossen, *Handbook of Marine Craft Hydrodynamics and Motion
Control*, 2nd ed., 2021, section 10.3 (motion relative to a current).

Model (body frame at the centre of buoyancy, ``x_g = 0``; Prestero's sign:
positive rudder turns to port)::

    (m - X_udot) u_r'                  = X_u|u| u_r|u_r| + (X_vr + m) v_r r + X_rr r^2 + T
    (m - Y_vdot) v_r' - Y_rdot r'      = Y_v|v| v_r|v_r| + Y_r|r| r|r| + Y_uv u_r v_r + (Y_ur - m) u_r r
                                         + Y_uudr u_r|u_r| delta_r
    -N_vdot v_r' + (I_zz - N_rdot) r'  = N_v|v| v_r|v_r| + N_r|r| r|r| + N_uv u_r v_r + N_ur u_r r
                                         + N_uudr u_r|u_r| delta_r
    x' = u cos psi - v sin psi,  y' = u sin psi + v cos psi,  psi' = r

The sway-yaw pair is solved with the inverse of its 2x2 mass matrix
(``[[m - Y_vdot, -Y_rdot], [-N_vdot, I_zz - N_rdot]]``). ``T`` (N) is the
propeller thrust, ``delta_r`` (rad) the rudder angle: the plant's physical
inputs ``(a_1, a_2)``. The fin terms are written ``u|u| delta_r`` (Prestero:
``u^2 delta_r``; equal in forward flight; the lift reverses with the flow).
The additive disturbances of the paper's eq (36) act as on the paper's plant:
``d_1`` (m/s^2) on ``u'``, ``d_2`` (rad/s^2) on ``r'``.

Current (:mod:`bench.plants.base`): ``(u, v)`` is the velocity over ground; the
hydrodynamic terms act on the velocity relative to the water ``(u_r, v_r) =
(u, v) - R(psi)^T (c_x, c_y)`` and ``u' = u_r' + d/dt(u_c)`` (Fossen 2021,
section 10.3), exactly as :func:`bench.plants.remus.remus_kernel` does.

Allocation (:func:`prestero_allocate`): the benchmark's laws command a surge
force and a yaw moment ``(tau_u, tau_r)``; the thrust is ``T = tau_u`` and the
rudder ``delta_r = tau_r / (N_uudr u|u|)`` at the measured surge speed ``u``,
in the regularised form ``delta_r = tau_r u|u| / (N_uudr (u^4 + u_alloc^4))``
(equal to the exact inverse to 1 part in ``(u_alloc/u)^4``: 0.07 % at 1.5 m/s
with ``u_alloc`` = 0.25 m/s, half of it at ``u = u_alloc``, zero at rest, where
the rudder has no authority and a command could only saturate it). The rudder
also pushes sideways, ``Y_uudr u|u| delta_r``: the force map
(:func:`prestero_forces`) logs that side force as ``tau_v``; it is the
unmodelled physics every law designed on the paper's model lives with.

Coefficients are data: ``plants/remus-prestero.toml`` (package data beside this
module), each with its unit and source, read by :func:`load_parameter_sets` into
frozen :class:`PresteroParams`. Two sets: ``sea-tuned`` (Prestero's final
table, the default) and ``theoretical-drag`` (his theoretical cross-flow drag).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from bench.plants.base import Plant, batched_rhs, current_in_body

__all__ = ["COEFFICIENT_NAMES", "DEFAULT_SET", "ENVELOPE", "INPUT_NAMES", "INPUT_UNITS", "PARAMETER_SETS", "PRESTERO",
           "PRESTERO_PLANT", "PROPELLER_COEFFICIENT_NAMES", "PROPELLER_PLANT", "PROPELLER_SETS", "PropellerParams",
           "propeller_allocate", "propeller_forces", "propeller_kernel", "propeller_power", "propeller_thrust", "PresteroParams", "TOML_PATH", "with_coefficients", "load_parameter_sets", "prestero_allocate", "prestero_forces", "prestero_hydro", "prestero_kernel",
           "prestero_still_water", "rhs", "steady_turn", "sway_yaw_linearisation"]

INPUT_NAMES = ("thrust", "delta_r")
INPUT_UNITS = ("N", "rad")
#: The coefficient file (package data beside this module).
TOML_PATH = Path(__file__).with_name("remus-prestero.toml")


def _c(unit: str, sign: str = "any") -> Any:
    return field(metadata={"unit": unit, "sign": sign})


@dataclass(frozen=True)
class PresteroParams:
    """Prestero's horizontal-plane coefficients (units in the field metadata; sources in :attr:`sources`).

    Derived quantities (the inverse masses) are properties. Built from
    ``plants/remus-prestero.toml`` by :func:`load_parameter_sets`.
    """

    m: float = _c("kg", "positive")
    I_zz: float = _c("kg m^2", "positive")
    X_uu: float = _c("kg/m", "negative")
    X_udot: float = _c("kg", "nonpositive")
    X_vr: float = _c("kg/rad")
    X_rr: float = _c("kg m/rad")
    Y_vv: float = _c("kg/m", "negative")
    Y_rr: float = _c("kg m/rad^2")
    Y_vdot: float = _c("kg", "nonpositive")
    Y_rdot: float = _c("kg m/rad")
    Y_uv: float = _c("kg/m")
    Y_ur: float = _c("kg/rad")
    Y_uudr: float = _c("kg/(m rad)")
    N_vv: float = _c("kg")
    N_rr: float = _c("kg m^2/rad^2", "negative")
    N_vdot: float = _c("kg m")
    N_rdot: float = _c("kg m^2/rad", "nonpositive")
    N_uv: float = _c("kg")
    N_ur: float = _c("kg m/rad")
    N_uudr: float = _c("kg/rad", "nonzero")
    u_alloc: float = _c("m/s", "positive")  #: speed scale of the regularised rudder allocation
    name: str = field(default="custom", metadata={"unit": "", "sign": "label"})
    #: coefficient -> where its value comes from (not compared, not part of the physics)
    sources: dict[str, str] = field(default_factory=dict, compare=False, repr=False,
                                    metadata={"unit": "", "sign": "label"})
    #: What a sweep's plant dispersion spreads by default (:mod:`bench.studies.sweep`): each degree of
    #: freedom's cross-flow drag and added mass, and the combined Munk / body-lift / fin-lift terms that decide
    #: the turn and the instability. Not the fin constants Y_uudr, N_uudr: the allocation inverts the run's own
    #: N_uudr, so a spread there would change the rudder angle, not the moment; not m, I_zz (the vehicle's,
    #: weighed), the small cross terms, or u_alloc (the allocation's, not the water's).
    HYDRODYNAMIC: ClassVar[tuple[str, ...]] = ("X_uu", "Y_vv", "N_rr", "X_udot", "Y_vdot", "N_rdot",
                                               "Y_uv", "N_uv", "Y_ur", "N_ur")

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.metadata["sign"] == "label":
                continue
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"plant parameter '{f.name}': found {value!r}, expected a finite number "
                                 f"({f.metadata['unit']})")
            sign = f.metadata["sign"]
            bad = ((sign == "positive" and value <= 0) or (sign == "negative" and value >= 0)
                   or (sign == "nonpositive" and value > 0) or (sign == "nonzero" and value == 0))
            if bad:
                raise ValueError(f"plant parameter '{f.name}': found {value!r}, expected a {sign} number "
                                 f"({f.metadata['unit']})")
        if self.m - self.X_udot <= 0 or self._det <= 0 or self.m - self.Y_vdot <= 0:
            raise ValueError("plant parameters: the mass matrix including added mass must be positive definite")

    @property
    def _det(self) -> float:
        return (self.m - self.Y_vdot) * (self.I_zz - self.N_rdot) - self.Y_rdot * self.N_vdot

    @property
    def mass_matrix(self) -> np.ndarray:
        """The sway-yaw mass matrix ``[[m - Y_vdot, -Y_rdot], [-N_vdot, I_zz - N_rdot]]`` (kg, kg m; kg m, kg m^2)."""
        return np.array([[self.m - self.Y_vdot, -self.Y_rdot], [-self.N_vdot, self.I_zz - self.N_rdot]])

    @property
    def inverse_mass(self) -> tuple[float, float, float, float]:
        """``(Mi_vv, Mi_vr, Mi_rv, Mi_rr)``: the inverse of :attr:`mass_matrix`, row by row."""
        det = self._det
        return ((self.I_zz - self.N_rdot) / det, self.Y_rdot / det, self.N_vdot / det, (self.m - self.Y_vdot) / det)

    def coefficients(self) -> tuple[float, ...]:
        """The arguments of the kernels after the state and inputs (order of :data:`COEFFICIENT_NAMES`)."""
        return (1.0 / (self.m - self.X_udot), self.X_uu, self.X_vr + self.m, self.X_rr,
                self.Y_vv, self.Y_rr, self.Y_uv, self.Y_ur - self.m, self.Y_uudr,
                self.N_vv, self.N_rr, self.N_uv, self.N_ur, self.N_uudr, *self.inverse_mass, self.u_alloc)

    def as_dict(self) -> dict[str, float | str]:
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "sources"}

    def scaled(self, **factors: float) -> "PresteroParams":
        """A copy with the named coefficients multiplied by the given factors (as :meth:`bench.plants.remus.RemusParams.scaled`)."""
        return with_coefficients(self, **{k: getattr(self, k) * v for k, v in factors.items()})

    @staticmethod
    def units() -> dict[str, str]:
        return {f.name: f.metadata["unit"] for f in fields(PresteroParams) if f.metadata["sign"] != "label"}


#: Names of :meth:`PresteroParams.coefficients` (the kernels' trailing arguments).
COEFFICIENT_NAMES = ("M_u", "X_uu", "X_vr_m", "X_rr", "Y_vv", "Y_rr", "Y_uv", "Y_ur_m", "Y_uudr",
                     "N_vv", "N_rr", "N_uv", "N_ur", "N_uudr", "Mi_vv", "Mi_vr", "Mi_rv", "Mi_rr", "u_alloc")


# ---------------------------------------------------------------------------
# the coefficient file
# ---------------------------------------------------------------------------
def _entry(value: Any, where: str, name: str, units: dict[str, str]) -> tuple[float, str]:
    if name not in units:
        raise ValueError(f"{where}: unknown coefficient '{name}', expected one of: {', '.join(units)}")
    if not isinstance(value, dict) or set(value) != {"value", "unit", "source"}:
        raise ValueError(f"{where}: coefficient '{name}': found {value!r}, expected a table "
                         "{{ value = <number>, unit = \"...\", source = \"...\" }}")
    v, unit, source = value["value"], value["unit"], value["source"]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"{where}: coefficient '{name}.value': found {v!r}, expected a finite number")
    if unit != units[name]:
        raise ValueError(f"{where}: coefficient '{name}.unit': found {unit!r}, expected {units[name]!r}")
    if not isinstance(source, str) or not source.strip():
        raise ValueError(f"{where}: coefficient '{name}.source': found {source!r}, expected a non-empty string")
    return float(v), source


def load_parameter_sets(path: str | Path = TOML_PATH) -> tuple[dict[str, PresteroParams], str]:
    """``({name: params}, default name)`` from a coefficient file (see ``plants/remus-prestero.toml``).

    ``[coefficients]`` holds every coefficient as ``{value, unit, source}``;
    each ``[sets.<name>]`` overrides some of them (and has a ``description``).
    The base set is named by ``default``. A bad file raises ``ValueError``
    naming the file, the field, the value found and what was expected.
    """
    path = Path(path)
    where = str(path)
    with open(path, "rb") as fh:
        table = tomllib.load(fh)
    for key in table:
        if key not in ("id", "default", "coefficients", "sets"):
            raise ValueError(f"{where}: unknown key '{key}', expected one of: coefficients, default, id, sets")
    units = PresteroParams.units()
    base = table.get("coefficients")
    if not isinstance(base, dict):
        raise ValueError(f"{where}: field 'coefficients': found {base!r}, expected a table")
    values, sources = {}, {}
    for name, entry in base.items():
        values[name], sources[name] = _entry(entry, where, name, units)
    missing = [n for n in units if n not in values]
    if missing:
        raise ValueError(f"{where}: missing coefficients: {', '.join(missing)}")
    default = table.get("default", "base")
    if not isinstance(default, str) or not default:
        raise ValueError(f"{where}: field 'default': found {default!r}, expected a non-empty string")
    sets = {default: PresteroParams(**values, name=default, sources=dict(sources))}
    for set_name, over in (table.get("sets") or {}).items():
        if not isinstance(over, dict):
            raise ValueError(f"{where}: field 'sets.{set_name}': found {over!r}, expected a table")
        v, s = dict(values), dict(sources)
        for name, entry in over.items():
            if name == "description":
                continue
            v[name], s[name] = _entry(entry, f"{where} [sets.{set_name}]", name, units)
        sets[set_name] = PresteroParams(**v, name=set_name, sources=s)
    return sets, default


PARAMETER_SETS, DEFAULT_SET = load_parameter_sets()
#: The default set, Prestero's final ("sea-tuned") table.
PRESTERO = PARAMETER_SETS[DEFAULT_SET]


# ---------------------------------------------------------------------------
# the pure kernels (elementwise, numba-compilable)
# ---------------------------------------------------------------------------
def prestero_hydro(u, v, r, thrust, delta_r, d_1, d_2,
                   M_u, X_uu, X_vr_m, X_rr, Y_vv, Y_rr, Y_uv, Y_ur_m, Y_uudr,
                   N_vv, N_rr, N_uv, N_ur, N_uudr, Mi_vv, Mi_vr, Mi_rv, Mi_rr, u_alloc):
    """``(u', v', r')`` (m/s^2, m/s^2, rad/s^2) of the equations of motion at the velocity ``(u, v)`` through
    the water (module docstring): the surge equation, then the sway-yaw pair through its inverse mass matrix."""
    uu = u * np.abs(u)
    fin = uu * delta_r
    u_dot = M_u * (X_uu * uu + X_vr_m * v * r + X_rr * r * r + thrust) + d_1
    F_v = Y_vv * v * np.abs(v) + Y_rr * r * np.abs(r) + Y_uv * u * v + Y_ur_m * u * r + Y_uudr * fin
    F_r = N_vv * v * np.abs(v) + N_rr * r * np.abs(r) + N_uv * u * v + N_ur * u * r + N_uudr * fin
    v_dot = Mi_vv * F_v + Mi_vr * F_r  # the coupled sway-yaw added mass
    r_dot = Mi_rv * F_v + Mi_rr * F_r + d_2
    return u_dot, v_dot, r_dot


def prestero_still_water(psi, u, v, r, thrust, delta_r, d_1, d_2,
                         M_u, X_uu, X_vr_m, X_rr, Y_vv, Y_rr, Y_uv, Y_ur_m, Y_uudr,
                         N_vv, N_rr, N_uv, N_ur, N_uudr, Mi_vv, Mi_vr, Mi_rv, Mi_rr, u_alloc):
    """The state derivative without a current (module docstring); ``(x', y', psi', u', v', r')``."""
    c = np.cos(psi)
    s = np.sin(psi)
    u_dot, v_dot, r_dot = prestero_hydro(u, v, r, thrust, delta_r, d_1, d_2, M_u, X_uu, X_vr_m, X_rr, Y_vv,
                                         Y_rr, Y_uv, Y_ur_m, Y_uudr, N_vv, N_rr, N_uv, N_ur, N_uudr,
                                         Mi_vv, Mi_vr, Mi_rv, Mi_rr, u_alloc)
    return u * c - v * s, u * s + v * c, r, u_dot, v_dot, r_dot


def prestero_kernel(psi, u, v, r, thrust, delta_r, d_1, d_2, c_x, c_y, cd_x, cd_y,
                    M_u, X_uu, X_vr_m, X_rr, Y_vv, Y_rr, Y_uv, Y_ur_m, Y_uudr,
                    N_vv, N_rr, N_uv, N_ur, N_uudr, Mi_vv, Mi_vr, Mi_rv, Mi_rr, u_alloc):
    """The plant's kernel (:mod:`bench.plants.base`) in a current, as :func:`bench.plants.remus.remus_kernel` forms it.

    Hydrodynamics on the velocity relative to the water, kinematics over
    ground (Fossen 2021, section 10.3); without a current this is
    :func:`prestero_still_water` to the last bit.
    """
    c = np.cos(psi)
    s = np.sin(psi)
    u_c, v_c, ud_c, vd_c = current_in_body(c, s, r, c_x, c_y, cd_x, cd_y)
    ur_dot, vr_dot, r_dot = prestero_hydro(u - u_c, v - v_c, r, thrust, delta_r, d_1, d_2, M_u, X_uu, X_vr_m,
                                           X_rr, Y_vv, Y_rr, Y_uv, Y_ur_m, Y_uudr, N_vv, N_rr, N_uv, N_ur, N_uudr,
                                           Mi_vv, Mi_vr, Mi_rv, Mi_rr, u_alloc)
    return u * c - v * s, u * s + v * c, r, ur_dot + ud_c, vr_dot + vd_c, r_dot


def prestero_allocate(tau_u, tau_r, u, M_u, X_uu, X_vr_m, X_rr, Y_vv, Y_rr, Y_uv, Y_ur_m, Y_uudr,
                      N_vv, N_rr, N_uv, N_ur, N_uudr, Mi_vv, Mi_vr, Mi_rv, Mi_rr, u_alloc):
    """``(thrust, delta_r)`` (N, rad) for the command ``(tau_u, tau_r)`` (N, N m) at surge speed ``u`` (m/s).

    ``thrust = tau_u``; ``delta_r = tau_r u|u| / (N_uudr (u^4 + u_alloc^4))``,
    the regularised inverse of the fin moment ``N_uudr u|u| delta_r`` (module
    docstring): finite everywhere, zero at rest.
    """
    uu = u * np.abs(u)
    u2 = u * u
    ua2 = u_alloc * u_alloc
    return tau_u + 0.0 * u, tau_r * uu / (N_uudr * (u2 * u2 + ua2 * ua2))


def prestero_forces(u, v, r, thrust, delta_r, M_u, X_uu, X_vr_m, X_rr, Y_vv, Y_rr, Y_uv, Y_ur_m, Y_uudr,
                    N_vv, N_rr, N_uv, N_ur, N_uudr, Mi_vv, Mi_vr, Mi_rv, Mi_rr, u_alloc):
    """What the applied ``(thrust, delta_r)`` exert at surge speed ``u``: ``(tau_u, tau_r, tau_v)`` (N, N m, N).

    The fin moment ``N_uudr u|u| delta_r`` and side force ``Y_uudr u|u|
    delta_r`` at the speed over ground (the force map has no current; in a
    current the plant's fins see ``u_r``).
    """
    fin = u * np.abs(u) * delta_r
    return thrust + 0.0 * u, N_uudr * fin, Y_uudr * fin


def rhs(t, x, u, params: PresteroParams = PRESTERO, d=None) -> np.ndarray:
    """State derivative ``f(t, x, u, params, d)`` in still water (python-control's ``updfcn`` form).

    ``x`` (6,) or (6, B): ``(x, y, psi, u, v, r)`` (m, m, rad, m/s, m/s, rad/s);
    ``u`` (2,) or (2, B): ``(thrust, delta_r)`` (N, rad); ``params`` a
    :class:`PresteroParams` or its :meth:`~PresteroParams.coefficients`;
    ``d`` ``(d_1, d_2)`` (m/s^2, rad/s^2), zero when omitted. Returns a new array
    of the shape of ``x``.
    """
    return batched_rhs(prestero_still_water, PresteroParams, x, u, params, d)


# ---------------------------------------------------------------------------
# analysis helpers (oracles, manoeuvres, the feasibility trim)
# ---------------------------------------------------------------------------
def sway_yaw_linearisation(params: PresteroParams = PRESTERO, u0: float = 1.5436) -> np.ndarray:
    """``A`` (1/s) of the sway-yaw dynamics ``(v, r)' = A (v, r)`` linearised about straight flight at ``u0`` (m/s).

    ``A = M^{-1} [[Y_uv u0, (Y_ur - m) u0], [N_uv u0, N_ur u0]]`` (the quadratic
    drag has no linear part at ``v = r = 0``).
    """
    p = params
    return np.linalg.solve(p.mass_matrix, np.array([[p.Y_uv * u0, (p.Y_ur - p.m) * u0], [p.N_uv * u0, p.N_ur * u0]]))


def steady_turn(thrust: float, delta_r: float, params: PresteroParams = PRESTERO,
                guess: tuple[float, float, float] | None = None) -> tuple[float, float, float]:
    """The steady turn ``(u, v, r)`` (m/s, m/s, rad/s) at a constant thrust (N) and rudder angle (rad).

    Solved with :func:`scipy.optimize.fsolve` from the straight-flight speed;
    raises ``RuntimeError`` if the residual is not below 1e-9.
    """
    from scipy.optimize import fsolve

    P = params.coefficients()
    u0 = math.sqrt(max(thrust, 0.0) / -params.X_uu) or 1.0

    def f(s):
        return np.array(prestero_still_water(0.0, s[0], s[1], s[2], thrust, delta_r, 0.0, 0.0, *P)[3:])

    start = guess or (u0, 0.05 * math.copysign(1.0, -delta_r) if delta_r else 0.05,
                      -0.2 * math.copysign(1.0, delta_r) if delta_r else 0.2)
    s, _, ok, msg = fsolve(f, start, full_output=True, xtol=1e-13)
    if ok != 1 or np.max(np.abs(f(s))) > 1e-9:
        raise RuntimeError(f"prestero: no steady turn at thrust {thrust:g} N, rudder {delta_r:g} rad ({msg})")
    return float(s[0]), float(s[1]), float(s[2])


PRESTERO_PLANT = Plant(
    name="remus-prestero",
    description="REMUS 100, Prestero (2001) horizontal plane: quadratic drag, coupled added mass, fin lift; "
                "inputs thrust (N) and rudder (rad)",
    rhs=rhs,
    kernel=prestero_kernel,
    still_water=prestero_still_water,
    parameter_sets=PARAMETER_SETS,
    input_names=INPUT_NAMES,
    input_units=INPUT_UNITS,
    allocate=prestero_allocate,
    forces=prestero_forces,
    default_params=DEFAULT_SET,
)


def with_coefficients(params: PresteroParams, **values: float) -> PresteroParams:
    """A copy of ``params`` with the named coefficients replaced (sources marked ``"override"``)."""
    return replace(params, name=f"{params.name}*", sources={**params.sources, **{k: "override" for k in values}},
                   **values)


# ---------------------------------------------------------------------------
# the propeller map and the flight envelope (issue 21, section 4; docs/ocean.md)
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class PropellerParams:
    """Prestero's hull (:class:`PresteroParams`) driven through a fixed-pitch propeller map.

    The map's shape is Fossen's REMUS 100 propeller (MSS ``remus100.m``: a 3-bladed Wageningen B-series screw,
    D = 0.14 m, K_T linear in the advance ratio between K_T0 at J = 0 and K_Tmax at J_max, advance speed
    0.944 u_r); its scale is *derived* so that it drives Prestero's hull as Fossen's drives his: top speed
    2.5 m/s at 1525 rpm (where Fossen's ``Ja_max`` is defined), i.e. ``c_T K_Tmax n_max^2 = -X_uu 2.5^2``
    (Prestero's drag is about a quarter of Fossen's REMUS: ``scale`` = 0.25 of ``(1 - t) rho D^4``). Torque is
    scaled alike (the open-water efficiency is Fossen's). The astern factor is an ESTIMATE (docs/ocean.md).
    """

    hull: PresteroParams
    D_prop: float = 0.14      #: m, propeller diameter (Fossen, MSS remus100.m)
    rho: float = 1026.0       #: kg/m^3, sea water (Fossen, MSS remus100.m)
    KT_0: float = 0.4566      #: thrust coefficient at J = 0 (Fossen: wageningen(0, 1, 0.718, 3))
    KT_max: float = 0.1798    #: thrust coefficient at J = Ja_max (Fossen: wageningen(0.6632, 1, 0.718, 3))
    KQ_0: float = 0.0700      #: torque coefficient at J = 0 (Fossen)
    KQ_max: float = 0.0312    #: torque coefficient at J = Ja_max (Fossen)
    Ja_max: float = 0.6632    #: advance ratio at which the linear K_T, K_Q reach their ..._max (Fossen)
    va_ratio: float = 0.944   #: advance speed over surge through the water, 1 - w (Fossen, after Allen et al. 2000)
    t_prop: float = 0.1       #: thrust deduction (Fossen)
    astern: float = 0.5       #: astern thrust and torque over ahead at the same |n|: ESTIMATE (docs/ocean.md)
    n_max: float = 1525.0 / 60.0  #: rev/s, the shaft speed of the top speed (Fossen, MSS remus100.m: 1525 rpm)
    top_speed: float = 2.5    #: m/s, REMUS 100 top speed (Fossen, MSS remus100.m; OCEAN.md)
    name: str = ""
    #: N s^2: the thrust scale the screw was sized with; ``None``: derived from this hull (:attr:`c_T`). A
    #: dispersed copy (:meth:`scaled`) keeps its nominal screw: a hull with 10 % more drag is slower, not re-sized.
    c_T_design: float | None = None
    #: What a sweep disperses by default: the hull's (:attr:`PresteroParams.HYDRODYNAMIC`); the map's
    #: coefficients (:data:`MAP_COEFFICIENTS`) only when a sweep names them.
    HYDRODYNAMIC: ClassVar[tuple[str, ...]] = PresteroParams.HYDRODYNAMIC

    @property
    def c_T(self) -> float:
        """Thrust per ``K_T n|n|`` (N s^2): ``-X_uu top_speed^2 / (K_Tmax n_max^2)`` (derived, class docstring)."""
        if self.c_T_design is not None:
            return self.c_T_design
        return -self.hull.X_uu * self.top_speed ** 2 / (self.KT_max * self.n_max ** 2)

    def units(self) -> dict[str, str]:
        """The coefficients a sweep may disperse (name -> unit): the hull's, then the map's."""
        return PresteroParams.units() | {k: "" for k in MAP_COEFFICIENTS}

    def scaled(self, **factors: float) -> "PropellerParams":
        """A copy with the named coefficients (:meth:`units`) times the factors; the screw's scale stays."""
        hull = {k: v for k, v in factors.items() if k not in MAP_COEFFICIENTS}
        own = {k: getattr(self, k) * v for k, v in factors.items() if k in MAP_COEFFICIENTS}
        return replace(self, hull=self.hull.scaled(**hull) if hull else self.hull, c_T_design=self.c_T,
                       name=f"{self.name}*", **own)

    @property
    def scale(self) -> float:
        """``c_T / ((1 - t) rho D^4)``: the map's scale against Fossen's propeller (about 0.25)."""
        return self.c_T / ((1.0 - self.t_prop) * self.rho * self.D_prop ** 4)

    def coefficients(self) -> tuple[float, ...]:
        """The hull's :meth:`PresteroParams.coefficients`, then :data:`PROPELLER_COEFFICIENT_NAMES`."""
        return (*self.hull.coefficients(), self.c_T, self.KT_0, (self.KT_max - self.KT_0) / self.Ja_max,
                self.va_ratio / self.D_prop, self.Ja_max, self.astern, self.scale * self.rho * self.D_prop ** 5,
                self.KQ_0, (self.KQ_max - self.KQ_0) / self.Ja_max)

    def as_dict(self) -> dict[str, Any]:
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "hull"
               and not (f.name == "c_T_design" and self.c_T_design is None)}
        return out | {"hull": self.hull.as_dict()}


#: The propeller map's coefficients a sweep may name in ``[plant] coefficients`` (dimensionless).
MAP_COEFFICIENTS = ("KT_0", "KT_max", "KQ_0", "KQ_max", "astern")


#: Names of the propeller's kernel coefficients after the hull's (:meth:`PropellerParams.coefficients`).
PROPELLER_COEFFICIENT_NAMES = ("c_T", "KT_0", "KT_slope", "va_d", "Ja_max", "astern", "c_Q", "KQ_0", "KQ_slope")


def _advance(n, u_r, va_d, Ja_max):
    """The advance ratio ``J = 0.944 u_r / (n D)`` clipped to ``[0, Ja_max]`` (where the linear map holds)."""
    an = np.abs(n)
    J = va_d * u_r / np.where(an > 0.0, an, 1.0)
    return np.where(J < 0.0, 0.0, np.where(J > Ja_max, Ja_max, J))


def propeller_thrust(n, u_r, c_T, KT_0, KT_slope, va_d, Ja_max, astern, c_Q, KQ_0, KQ_slope):
    """Thrust (N) of shaft speed ``n`` (rev/s) at surge ``u_r`` (m/s) through the water: ``(1 - t) rho D^4 K_T(J)
    n|n|`` ahead, ``astern`` times the bollard value ``(1 - t) rho D^4 K_T0 n|n|`` astern (docs/ocean.md)."""
    KT = KT_0 + KT_slope * _advance(n, u_r, va_d, Ja_max)
    return np.where(n >= 0.0, c_T * KT * n * n, -astern * c_T * KT_0 * n * n)


def propeller_power(n, u_r, c_T, KT_0, KT_slope, va_d, Ja_max, astern, c_Q, KQ_0, KQ_slope):
    """Shaft power (W) ``2 pi n Q``, ``Q = rho D^5 K_Q(J) n|n|`` (ahead; ``astern`` times ``K_Q0`` astern)."""
    KQ = KQ_0 + KQ_slope * _advance(n, u_r, va_d, Ja_max)
    Q = np.where(n >= 0.0, c_Q * KQ * n * n, -astern * c_Q * KQ_0 * n * n)
    return 2.0 * math.pi * n * Q


def propeller_kernel(psi, u, v, r, n, delta_r, d_1, d_2, c_x, c_y, cd_x, cd_y,
                     M_u, X_uu, X_vr_m, X_rr, Y_vv, Y_rr, Y_uv, Y_ur_m, Y_uudr,
                     N_vv, N_rr, N_uv, N_ur, N_uudr, Mi_vv, Mi_vr, Mi_rv, Mi_rr, u_alloc,
                     c_T, KT_0, KT_slope, va_d, Ja_max, astern, c_Q, KQ_0, KQ_slope):
    """:func:`prestero_kernel` with the thrust of the shaft speed ``n`` (rev/s) at the surge through the water."""
    c = np.cos(psi)
    s = np.sin(psi)
    u_c, v_c, ud_c, vd_c = current_in_body(c, s, r, c_x, c_y, cd_x, cd_y)
    thrust = propeller_thrust(n, u - u_c, c_T, KT_0, KT_slope, va_d, Ja_max, astern, c_Q, KQ_0, KQ_slope)
    ur_dot, vr_dot, r_dot = prestero_hydro(u - u_c, v - v_c, r, thrust, delta_r, d_1, d_2, M_u, X_uu, X_vr_m,
                                           X_rr, Y_vv, Y_rr, Y_uv, Y_ur_m, Y_uudr, N_vv, N_rr, N_uv, N_ur, N_uudr,
                                           Mi_vv, Mi_vr, Mi_rv, Mi_rr, u_alloc)
    return u * c - v * s, u * s + v * c, r, ur_dot + ud_c, vr_dot + vd_c, r_dot


def propeller_allocate(tau_u, tau_r, u, M_u, X_uu, X_vr_m, X_rr, Y_vv, Y_rr, Y_uv, Y_ur_m, Y_uudr,
                       N_vv, N_rr, N_uv, N_ur, N_uudr, Mi_vv, Mi_vr, Mi_rv, Mi_rr, u_alloc,
                       c_T, KT_0, KT_slope, va_d, Ja_max, astern, c_Q, KQ_0, KQ_slope):
    """``(n, delta_r)`` (rev/s, rad) for the command ``(tau_u, tau_r)`` at the measured surge ``u``: the exact
    inverse of :func:`propeller_thrust` at ``u_r = u`` (the law's surge: through the water for a "water" law),
    and :func:`prestero_allocate`'s rudder."""
    up = np.where(u > 0.0, u, 0.0)
    tp = np.where(tau_u > 0.0, tau_u, 0.0)
    n_a = np.sqrt(tp / (c_T * (KT_0 + KT_slope * Ja_max)))  # J clipped at Ja_max (slow shaft, fast water)
    b = KT_slope * va_d * up  # K_T(J) n^2 = KT_0 n^2 + b n on the linear part
    n_b = (-b + np.sqrt(b * b + 4.0 * KT_0 * tp / c_T)) / (2.0 * KT_0)
    ahead = np.where(n_a * Ja_max <= va_d * up, n_a, n_b)
    back = -np.sqrt(np.where(tau_u < 0.0, -tau_u, 0.0) / (astern * c_T * KT_0))
    uu = u * np.abs(u)
    u2 = u * u
    ua2 = u_alloc * u_alloc
    return np.where(tau_u >= 0.0, ahead, back), tau_r * uu / (N_uudr * (u2 * u2 + ua2 * ua2))


def propeller_forces(u, v, r, n, delta_r, M_u, X_uu, X_vr_m, X_rr, Y_vv, Y_rr, Y_uv, Y_ur_m, Y_uudr,
                     N_vv, N_rr, N_uv, N_ur, N_uudr, Mi_vv, Mi_vr, Mi_rv, Mi_rr, u_alloc,
                     c_T, KT_0, KT_slope, va_d, Ja_max, astern, c_Q, KQ_0, KQ_slope):
    """``(tau_u, tau_r, tau_v)``: the thrust of ``n`` at the surge over ground (as :func:`prestero_forces`, no
    current) and the fin's moment and side force."""
    fin = u * np.abs(u) * delta_r
    return (propeller_thrust(n, u, c_T, KT_0, KT_slope, va_d, Ja_max, astern, c_Q, KQ_0, KQ_slope),
            N_uudr * fin, Y_uudr * fin)


def propeller_power_map(u, v, r, n, delta_r, M_u, X_uu, X_vr_m, X_rr, Y_vv, Y_rr, Y_uv, Y_ur_m, Y_uudr,
                        N_vv, N_rr, N_uv, N_ur, N_uudr, Mi_vv, Mi_vr, Mi_rv, Mi_rr, u_alloc,
                        c_T, KT_0, KT_slope, va_d, Ja_max, astern, c_Q, KQ_0, KQ_slope):
    """The propulsion power (W) the applied inputs draw (:attr:`bench.plants.base.Plant.power`): :func:`propeller_power`."""
    return propeller_power(n, u, c_T, KT_0, KT_slope, va_d, Ja_max, astern, c_Q, KQ_0, KQ_slope)


def _propeller_rhs(t, x, u, params=None, d=None) -> np.ndarray:
    """``f(t, x, u, params, d)`` in still water; ``u = (n, delta_r)`` (rev/s, rad)."""
    params = PROPELLER_SETS[DEFAULT_SET] if params is None else params
    x = np.asarray(x, dtype=float)
    a = np.asarray(u, dtype=float)
    coeffs = params.coefficients() if isinstance(params, PropellerParams) else np.asarray(params, dtype=float)
    d1, d2 = (0.0, 0.0) if d is None else np.asarray(d, dtype=float)
    return np.stack(np.broadcast_arrays(*propeller_kernel(x[2], x[3], x[4], x[5], a[0], a[1], d1, d2,
                                                          0.0, 0.0, 0.0, 0.0, *coeffs)))


#: The parameter sets of ``remus-prestero-propeller``: each of Prestero's, driven through the same propeller.
PROPELLER_SETS = {name: PropellerParams(hull=p, name=name) for name, p in PARAMETER_SETS.items()}
#: The forward-flight envelope (docs/ocean.md): surge through the water below 0.3 m/s for more than 5 s is
#: ``stalled`` (ESTIMATE: a fifth of the cruise speed, where the fins' authority u^2 has fallen to 4 %),
#: below zero ``reversed`` (Prestero's coefficients are for forward flight).
ENVELOPE = (0.3, 5.0)

PROPELLER_PLANT = Plant(
    name="remus-prestero-propeller",
    description="REMUS 100, Prestero (2001) horizontal plane driven through a propeller map (shaft speed, "
                "advance ratio, weaker astern) inside a forward-flight envelope; inputs n (rev/s), rudder (rad)",
    rhs=_propeller_rhs,
    kernel=propeller_kernel,
    parameter_sets=PROPELLER_SETS,
    input_names=("shaft_speed", "delta_r"),
    input_units=("rev/s", "rad"),
    allocate=propeller_allocate,
    forces=propeller_forces,
    default_params=DEFAULT_SET,
    envelope=ENVELOPE,
    power=propeller_power_map,
)

# Registered here, as the controllers register themselves (the entry point of remus-prestero imports this module).
from bench.registry import plants as _plants  # noqa: E402

_plants.register("remus-prestero-propeller", PROPELLER_PLANT)
