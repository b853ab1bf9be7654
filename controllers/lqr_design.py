"""The LQR's design: error dynamics, trim, linearisation, Bryson's weights, the gain; its disk cache; schedules.

What :mod:`bench.controllers.lqr` (the law, which re-exports these names) designs with: the
path-frame tracking-error dynamics of the paper's plant (:func:`error_dynamics`,
:func:`error_system`) or of any plant (:func:`plant_error_dynamics`, :func:`plant_error_system`), the
forward trim (:func:`find_trim`), the gains (:class:`LQRGains`: Bryson's maxima), the design
(:class:`LQRDesign`, :func:`design_lqr`, :func:`design_lqr_on_plant`), its cache on disk
(:func:`design_cache_key`, :func:`cache_design`, :func:`cached_design`,
:func:`cached_design_on_plant`), the reference's motion (:func:`reference_motion`) and a
curvature schedule (:func:`reference_schedule`, :class:`ScheduledDesign`). The equations and the
reasons for each weight: the module docstring of :mod:`bench.controllers.lqr`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from bench.scenarios import reference_kernel
from bench.plants.remus import PAPER, RemusParams, as_iosys, iosys_updfcn

if TYPE_CHECKING:
    import control

__all__ = ["ERROR_NAMES", "SCHEDULE_POINTS", "LQRDesign", "LQRGains", "ScheduledDesign", "cache_design",
           "cached_design", "cached_design_on_plant", "design_cache_key", "design_lqr", "design_lqr_on_plant",
           "error_dynamics", "error_system", "find_trim", "plant_error_dynamics", "plant_error_system",
           "reference_motion", "reference_schedule"]

#: The LQR's state, in the order of the columns of K.
ERROR_NAMES = ("e_s", "e_n", "e_psi", "e_u", "e_v", "e_r")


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


def _pieces_horizon(c: np.ndarray) -> float | None:
    """The last finite end of a reference's pieces + 10 s (s), or ``None`` for a reference without pieces."""
    ends = [e for e in (c[10 + 18 * j + 1] for j in range((len(c) - 10) // 18)) if math.isfinite(e)]
    return max(ends) + 10.0 if ends else None


def reference_schedule(coefficients: np.ndarray, rate: float = 2.0) -> tuple[float, np.ndarray]:
    """``(V_bar, kappa grid)`` of a reference whose speed or curvature varies: its mean speed (m/s) and
    :data:`SCHEDULE_POINTS` curvatures (1/m) spanning it, sampled at ``rate`` Hz over its pieces (or 600 s)."""
    c = np.asarray(coefficients, dtype=float)
    horizon = _pieces_horizon(c) or 600.0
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


def reference_motion(coefficients: np.ndarray, horizon: float | None = None) -> tuple[float, float]:
    """``(V, omega)``: speed (m/s) and turn rate (rad/s) of one reference, coefficients shape (10 + 18 n,).

    Sampled on ``[0, horizon]`` s: by default over the whole of a reference
    made of pieces (their last end + 10 s, at 2 Hz: a mission whose first leg
    is straight for 40 s and then turns is not a line) and on ``[0, 20]`` s
    (41 samples) for one without pieces (a line, a circle: constant on any
    window). Raises ``ValueError`` unless both are constant (a line or a
    circle) and ``V > 0`` (a path frame needs a moving reference).
    """
    coefficients = np.asarray(coefficients, dtype=float)
    if horizon is None and (horizon := _pieces_horizon(coefficients)) is not None:
        t = np.linspace(0.0, horizon, int(horizon * 2.0) + 1)
    else:
        t = np.linspace(0.0, 20.0 if horizon is None else horizon, 41)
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
