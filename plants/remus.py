"""REMUS AUV in the horizontal plane: eqs (1), (2) and (36) of the paper.

References
----------
Paper: "Trajectory Tracking Sliding Mode Control of Underactuated AUVs",
section 2 (model), Table 1 (parameters), section 6 eq (36) (disturbances).
T. Prestero, "Verification of a six-degree of freedom simulation model for the
REMUS autonomous underwater vehicle", MSc thesis, MIT/WHOI, 2001.

States ``x = (x, y, psi, u, v, r)``: position (m, earth frame), heading (rad),
surge and sway velocity (m/s, body frame), yaw rate (rad/s).
Inputs ``u = (tau_u, tau_r)``: surge force (N), yaw moment (N m).
Disturbances ``d = (d_1, d_2)``: added to the surge acceleration (m/s^2) and to
the yaw acceleration (rad/s^2), eq (36).

The paper writes ``M_6``, ``a_26`` and ``a_16`` in eq (36); they are ``M_3``,
``a_23`` and ``a_13`` (``docs/equations.md`` section 1).

Parameter sets: ``paper`` and ``prestero2001`` are defined here; identified
sets are data, ``plants/remus-3dof.toml`` (package data), written by ``bench
identify --out`` (:mod:`bench.studies.identify`) and read by
:func:`load_parameter_sets`: ``prestero-identified``, this structure fitted to
manoeuvres of ``remus-prestero``, the design model of the suite ``remus``.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from bench.plants.base import STATE_NAMES, Plant, batched_rhs, current_in_body

__all__ = [
    "PAPER",
    "PARAMETER_SETS",
    "PRESTERO2001",
    "REMUS_3DOF",
    "RemusParams",
    "STATE_NAMES",
    "INPUT_NAMES",
    "SET_INFO",
    "TOML_PATH",
    "load_parameter_sets",
    "remus_kernel",
    "remus_rhs",
    "rhs",
]

INPUT_NAMES = ("tau_u", "tau_r")
INPUT_UNITS = ("N", "N m")


def _p(unit: str, source: str, sign: str = "any") -> Any:
    return field(metadata={"unit": unit, "source": source, "sign": sign})


@dataclass(frozen=True)
class RemusParams:
    """Rigid-body and hydrodynamic coefficients of the 3-DOF model, eq (2).

    Derived quantities (``M_1``, ``a_12`` ...) are properties, never fields.
    """

    m: float = _p("kg", "paper Table 1", "positive")
    I_z: float = _p("kg m^2", "paper Table 1", "positive")
    X_u: float = _p("kg/s", "paper Table 1 (linear surge damping)", "negative")
    Y_v: float = _p("kg/s", "paper Table 1 (linear sway damping)", "negative")
    N_r: float = _p("kg m^2/s", "paper Table 1 (linear yaw damping)", "negative")
    X_udot: float = _p("kg", "paper Table 1 (surge added mass)", "nonpositive")
    Y_vdot: float = _p("kg", "paper Table 1 (sway added mass)", "nonpositive")
    N_rdot: float = _p("kg m^2", "paper Table 1 (yaw added inertia)", "nonpositive")
    name: str = field(default="custom", metadata={"unit": "", "source": "label"})
    #: The hydrodynamic coefficients (damping and added mass of each degree of freedom): what a sweep's plant
    #: dispersion spreads by default (:mod:`bench.studies.sweep`); m and I_z are the vehicle's, known.
    HYDRODYNAMIC: ClassVar[tuple[str, ...]] = ("X_u", "Y_v", "N_r", "X_udot", "Y_vdot", "N_rdot")

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name == "name":
                continue
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"plant parameter '{f.name}': found {value!r}, expected a number")
            if not math.isfinite(value):
                raise ValueError(f"plant parameter '{f.name}': found {value!r}, expected a finite number")
            sign = f.metadata["sign"]
            bad = (
                (sign == "positive" and value <= 0)
                or (sign == "negative" and value >= 0)
                or (sign == "nonpositive" and value > 0)
            )
            if bad:
                raise ValueError(f"plant parameter '{f.name}': found {value!r}, expected a {sign} number")
        if self.m - self.X_udot <= 0 or self.m - self.Y_vdot <= 0 or self.I_z - self.N_rdot <= 0:
            raise ValueError("plant parameters: the mass and inertia including added mass must be positive")

    # Derived quantities of eq (2).
    @property
    def M_1(self) -> float:
        """``1/(m - X_udot)`` (1/kg)."""
        return 1.0 / (self.m - self.X_udot)

    @property
    def M_2(self) -> float:
        """``1/(m - Y_vdot)`` (1/kg)."""
        return 1.0 / (self.m - self.Y_vdot)

    @property
    def M_3(self) -> float:
        """``1/(I_z - N_rdot)`` (1/(kg m^2)); the paper's ``M_6``."""
        return 1.0 / (self.I_z - self.N_rdot)

    @property
    def a_12(self) -> float:
        """``Y_vdot - X_udot`` (kg)."""
        return self.Y_vdot - self.X_udot

    @property
    def a_13(self) -> float:
        """``X_udot - m`` (kg); the paper's ``a_16``."""
        return self.X_udot - self.m

    @property
    def a_23(self) -> float:
        """``m - Y_vdot`` (kg); the paper's ``a_26``."""
        return self.m - self.Y_vdot

    def coefficients(self) -> tuple[float, ...]:
        """``(M_1, M_2, M_3, X_u, Y_v, N_r, a_12, a_13, a_23)``, the arguments of :func:`remus_rhs`."""
        return (self.M_1, self.M_2, self.M_3, self.X_u, self.Y_v, self.N_r, self.a_12, self.a_13, self.a_23)

    def as_dict(self) -> dict[str, float | str]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def scaled(self, **factors: float) -> "RemusParams":
        """A copy with the named coefficients multiplied by the given factors."""
        return replace(self, name=f"{self.name}*", **{k: getattr(self, k) * v for k, v in factors.items()})

    @staticmethod
    def units() -> dict[str, str]:
        return {f.name: f.metadata["unit"] for f in fields(RemusParams) if f.name != "name"}


#: The paper's Table 1 (REMUS). ``N_rdot = -35.5`` is the paper's value (equal to
#: ``Y_vdot``); Prestero (2001) gives -4.88 kg m^2 (see docs/equations.md).
PAPER = RemusParams(
    m=30.48,
    I_z=3.45,
    X_u=-8.8065,
    Y_v=-65.5457,
    N_r=-6.7352,
    X_udot=-0.93,
    Y_vdot=-35.5,
    N_rdot=-35.5,
    name="paper",
)

#: REMUS 100 as published by Prestero (2001), where a coefficient exists in this
#: model's form. ``m``, ``I_z``, ``X_udot``, ``Y_vdot`` and ``N_rdot`` are Prestero's
#: (thesis, Tables 4.1-4.5; also in Sgarioto's 2006 coefficient file used by Hall and
#: Anstee): of these only ``N_rdot`` differs from the paper (-4.88 against -35.5 kg m^2).
#: ``X_u``, ``Y_v``, ``N_r`` have no counterpart: Prestero's damping is quadratic
#: (``X_u|u|``, ``Y_v|v|``, ``N_r|r|``) or speed dependent (``Y_uv``,
#: ``N_ur``), and the cross terms ``Y_r``, ``N_v``, ``Y_ur``, ``N_uv`` have no place in
#: eq (2). The paper's linear values are kept for those, so the set isolates the
#: added-inertia mismatch the paper's Table 1 carries.
PRESTERO2001 = replace(PAPER, N_rdot=-4.88, name="prestero2001")

PARAMETER_SETS: dict[str, RemusParams] = {"paper": PAPER, "prestero2001": PRESTERO2001}

# ---------------------------------------------------------------------------
# identified parameter sets (data: plants/remus-3dof.toml, written by `bench identify --out`)
# ---------------------------------------------------------------------------
#: The identified sets' file (package data beside this module): ``prestero-identified``, the design model of
#: the suite ``remus`` (:mod:`bench.studies.identify`).
TOML_PATH = Path(__file__).with_name("remus-3dof.toml")
#: Keys of one ``[sets.<name>]`` table of that file.
SET_KEYS = ("actuators", "coefficients", "command", "description", "method", "params", "plant", "residuals")


def _check_residuals(value: Any, where: str) -> None:
    """The ``residuals`` of a set: nested tables whose leaves are finite numbers or strings (reported, not used)."""
    if isinstance(value, dict):
        for k, v in value.items():
            _check_residuals(v, f"{where}.{k}")
    elif isinstance(value, bool) or not (isinstance(value, str) or (isinstance(value, (int, float))
                                                                    and math.isfinite(value))):
        raise ValueError(f"field '{where}': found {value!r}, expected a finite number or a string")


def load_parameter_sets(path: str | Path = TOML_PATH) -> tuple[dict[str, RemusParams], dict[str, dict[str, Any]]]:
    """``({name: params}, {name: info})`` from an identified-set file (``plants/remus-3dof.toml``).

    Each ``[sets.<name>]`` holds ``coefficients`` (every field of
    :class:`RemusParams` as ``{value, unit, source}``, read strictly by the
    helper of :func:`bench.plants.prestero.load_parameter_sets`: an unknown or
    missing coefficient, a wrong unit, a non-finite value is a one-line
    ``ValueError`` naming the file and the field), and strings ``description``,
    ``command`` (what made it), ``plant``, ``params``, ``actuators``,
    ``method``, and the table ``residuals``: ``info`` is everything but the
    coefficients.
    """
    from bench.plants.prestero import _entry  # the house's strict coefficient reader (one copy of it)

    path = Path(path)
    where = str(path)
    with open(path, "rb") as fh:
        table = tomllib.load(fh)
    for key in table:
        if key not in ("id", "sets"):
            raise ValueError(f"{where}: unknown key '{key}', expected one of: id, sets")
    if table.get("id", "remus-3dof") != "remus-3dof":
        raise ValueError(f"{where}: field 'id': found {table['id']!r}, expected 'remus-3dof'")
    sets_table = table.get("sets")
    if not isinstance(sets_table, dict) or not sets_table:
        raise ValueError(f"{where}: field 'sets': found {sets_table!r}, expected a table of parameter sets")
    units = RemusParams.units()
    sets: dict[str, RemusParams] = {}
    info: dict[str, dict[str, Any]] = {}
    for name, body in sets_table.items():
        here = f"{where} [sets.{name}]"
        if not isinstance(body, dict):
            raise ValueError(f"{here}: found {body!r}, expected a table")
        for key in body:
            if key not in SET_KEYS:
                raise ValueError(f"{here}: unknown key '{key}', expected one of: {', '.join(SET_KEYS)}")
        for key in SET_KEYS:
            if key not in ("coefficients", "residuals") and not (isinstance(body.get(key), str) and body[key]):
                raise ValueError(f"{here}: field '{key}': found {body.get(key)!r}, expected a non-empty string")
        coeffs = body.get("coefficients")
        if not isinstance(coeffs, dict):
            raise ValueError(f"{here}: field 'coefficients': found {coeffs!r}, expected a table")
        values = {k: _entry(v, here, k, units)[0] for k, v in coeffs.items()}
        missing = [n for n in units if n not in values]
        if missing:
            raise ValueError(f"{here}: missing coefficients: {', '.join(missing)}")
        residuals = body.get("residuals", {})
        if not isinstance(residuals, dict):
            raise ValueError(f"{here}: field 'residuals': found {residuals!r}, expected a table")
        _check_residuals(residuals, "residuals")
        try:
            sets[name] = RemusParams(**values, name=name)
        except ValueError as exc:
            raise ValueError(f"{here}: {exc}") from None
        info[name] = {k: v for k, v in body.items() if k != "coefficients"}
    return sets, info


_IDENTIFIED, SET_INFO = load_parameter_sets()
for _name in _IDENTIFIED:
    if _name in PARAMETER_SETS:
        raise ValueError(f"{TOML_PATH}: parameter set '{_name}' is defined in plants/remus.py")
PARAMETER_SETS.update(_IDENTIFIED)


def remus_rhs(psi, u, v, r, tau_u, tau_r, d_1, d_2, M_1, M_2, M_3, X_u, Y_v, N_r, a_12, a_13, a_23):
    """Elementwise right-hand side of eqs (1), (2), (36).

    Every argument is a float or an array of one shape (broadcasting); the
    function is pure and works unchanged under ``numba.njit`` on floats.
    Returns ``(x_dot, y_dot, psi_dot, u_dot, v_dot, r_dot)``.
    """
    c = np.cos(psi)
    s = np.sin(psi)
    x_dot = u * c - v * s  # eq (1)
    y_dot = u * s + v * c  # eq (1)
    psi_dot = r  # eq (1)
    u_dot = M_1 * (X_u * u + a_23 * v * r + tau_u) + d_1  # eq (2), (36)
    v_dot = M_2 * (Y_v * v + a_13 * u * r)  # eq (2): sway unactuated
    r_dot = M_3 * (N_r * r + a_12 * u * v + tau_r) + d_2  # eq (2), (36)
    return x_dot, y_dot, psi_dot, u_dot, v_dot, r_dot


def rhs(t, x, u, params: RemusParams = PAPER, d=None) -> np.ndarray:
    """State derivative ``f(t, x, u, params, d)`` of eqs (1), (2), (36).

    Parameters
    ----------
    t : float
        Time (s); the model is time invariant, ``t`` is accepted for the
        python-control ``updfcn`` signature.
    x : array_like, shape (6,) or (6, B)
        ``(x, y, psi, u, v, r)`` in (m, m, rad, m/s, m/s, rad/s).
    u : array_like, shape (2,) or (2, B)
        ``(tau_u, tau_r)`` in (N, N m).
    params : RemusParams or array_like of shape (9,) or (9, B)
        A parameter set, or its :meth:`RemusParams.coefficients` (one column
        per batch element, for batches of perturbed plants).
    d : array_like, shape (2,) or (2, B), optional
        ``(d_1, d_2)`` in (m/s^2, rad/s^2); zero when omitted.

    Returns
    -------
    ndarray, the shape of ``x`` (a new array; ``x`` is never modified).
    """
    return batched_rhs(remus_rhs, RemusParams, x, u, params, d)


def remus_kernel(psi, u, v, r, tau_u, tau_r, d_1, d_2, c_x, c_y, cd_x, cd_y,
                 M_1, M_2, M_3, X_u, Y_v, N_r, a_12, a_13, a_23):
    """The plant's kernel (:mod:`bench.plants.base`): eqs (1), (2), (36) in a current.

    ``(u, v)`` is the velocity over ground. In a current of earth-frame
    velocity ``(c_x, c_y)`` (m/s) the dynamics of eq (2) act on the velocity
    relative to the water, ``u_r = u - u_c``, ``v_r = v - v_c`` with ``(u_c,
    v_c) = R(psi)^T (c_x, c_y)``, and the kinematics of eq (1) on the velocity
    over ground (Fossen 2021, section 10.3: for an irrotational current the
    equations of motion hold in ``nu_r`` when the rigid-body Coriolis matrix is
    written independent of the linear velocity, as eq (2)'s is). Then
    ``u_dot = u_r_dot + u_c_dot`` with ``u_c_dot = r v_c + (R^T cd)_x`` and
    ``v_dot = v_r_dot - r u_c + (R^T cd)_y`` (``cd``: the current's
    earth-frame acceleration, m/s^2). Without a current (all four zero) this is
    :func:`remus_rhs` to the last bit.
    """
    c = np.cos(psi)
    s = np.sin(psi)
    u_c, v_c, ud_c, vd_c = current_in_body(c, s, r, c_x, c_y, cd_x, cd_y)
    _, _, _, ur_dot, vr_dot, r_dot = remus_rhs(psi, u - u_c, v - v_c, r, tau_u, tau_r, d_1, d_2,
                                               M_1, M_2, M_3, X_u, Y_v, N_r, a_12, a_13, a_23)
    return u * c - v * s, u * s + v * c, r, ur_dot + ud_c, vr_dot + vd_c, r_dot  # eq (1) over ground


REMUS_3DOF = Plant(
    name="remus-3dof",
    description="REMUS AUV, 3-DOF horizontal plane, eqs (1), (2), (36); Table 1 parameters ('paper')",
    rhs=rhs,
    kernel=remus_kernel,
    still_water=remus_rhs,
    parameter_sets=PARAMETER_SETS,
    default_params="paper",
)


# ---------------------------------------------------------------------------
# the plant as a python-control system (added last: the definitions above are the plant)
# ---------------------------------------------------------------------------
#: Inputs of :func:`as_iosys`: the controls, then the disturbances of eq (36).
IOSYS_INPUT_NAMES = ("tau_u", "tau_r", "d_1", "d_2")
IOSYS_INPUT_UNITS = ("N", "N m", "m/s^2", "rad/s^2")
#: The numeric fields of :class:`RemusParams`, the keys of the python-control ``params`` dict.
IOSYS_PARAM_NAMES = tuple(f.name for f in fields(RemusParams) if f.name != "name")


def iosys_updfcn(t, x, u, params: dict[str, float]) -> np.ndarray:
    """The ``updfcn(t, x, u, params)`` of :func:`as_iosys`: :func:`rhs` with the disturbances as inputs.

    Parameters
    ----------
    t : float
        Time (s); the model is time invariant.
    x : array_like, shape (6,)
        ``(x, y, psi, u, v, r)`` in (m, m, rad, m/s, m/s, rad/s).
    u : array_like, shape (4,)
        ``(tau_u, tau_r, d_1, d_2)`` in (N, N m, m/s^2, rad/s^2), eq (36).
    params : dict
        The numeric fields of :class:`RemusParams` by name (kg, kg m^2, kg/s,
        kg m^2/s); other keys are ignored, so a system built on this one may
        keep its own parameters in the same dict.

    Returns
    -------
    ndarray, shape (6,): ``(x_dot, y_dot, psi_dot, u_dot, v_dot, r_dot)``.
    """
    u = np.asarray(u, dtype=float)
    if u.shape[0] != 4:
        raise ValueError(f"u: found shape {u.shape}, expected (4,): (tau_u, tau_r, d_1, d_2)")
    model = RemusParams(**{k: params[k] for k in IOSYS_PARAM_NAMES})  # validates the values
    return rhs(t, x, u[:2], model.coefficients(), u[2:])


def as_iosys(params: RemusParams | str = PAPER, name: str | None = None):
    """The plant, eqs (1), (2), (36), as a python-control ``NonlinearIOSystem``.

    Inputs ``tau_u, tau_r, d_1, d_2`` (N, N m, m/s^2, rad/s^2); states and
    outputs ``x, y, psi, u, v, r`` (m, m, rad, m/s, m/s, rad/s): the output is
    the state. The update function is :func:`iosys_updfcn`, i.e. this module's
    :func:`rhs`: there is one plant definition. The system's ``params`` are
    the numeric fields of the parameter set (``m, I_z, X_u, Y_v, N_r, X_udot,
    Y_vdot, N_rdot``), so any of them can be overridden per call
    (``control.linearize(sys, x0, u0, params={"N_rdot": -4.88})``).

    Parameters
    ----------
    params : RemusParams or str, default PAPER
        A parameter set, or the name of one of :data:`PARAMETER_SETS`.
    name : str, optional
        The system's name; default ``"remus-<parameter set name>"``.

    Returns
    -------
    control.NonlinearIOSystem

    Examples
    --------
    >>> import control
    >>> sys = as_iosys()
    >>> x0 = [0, 0, 0, 1.5, 0, 0]                   # surging at 1.5 m/s
    >>> u0 = [-PAPER.X_u * 1.5, 0, 0, 0]            # tau_u balancing the surge damping
    >>> lin = control.linearize(sys, x0, u0)        # StateSpace, A (6, 6), B (6, 4)

    Notes
    -----
    ``import control`` happens here, not when this module is imported
    (python-control takes about a second to import).
    """
    if isinstance(params, str):
        if params not in PARAMETER_SETS:
            raise ValueError(f"as_iosys: parameter set {params!r}: expected one of {sorted(PARAMETER_SETS)}")
        params = PARAMETER_SETS[params]
    if not isinstance(params, RemusParams):
        raise TypeError(f"as_iosys: params: found {type(params).__name__}, expected a RemusParams or a set name")
    import control  # lazy: keeps `import plants` light

    return control.nlsys(
        iosys_updfcn, None,
        inputs=list(IOSYS_INPUT_NAMES), states=list(STATE_NAMES), outputs=list(STATE_NAMES),
        params={k: float(getattr(params, k)) for k in IOSYS_PARAM_NAMES},
        name=name or f"remus-{params.name}",
    )


__all__ += ["IOSYS_INPUT_NAMES", "as_iosys", "iosys_updfcn"]
