"""Standard manoeuvres on any registered plant: turning circle, 10/10 zig-zag, pull-out.

The manoeuvring tests naval architects use (ITTC Recommended Procedures
7.5-04-02-01, "Full scale manoeuvring trials"; T. I. Fossen, *Handbook of
Marine Craft Hydrodynamics and Motion Control*, 2021, section 15.1),
run through the harness (:func:`bench.sim.harness.simulate`) like every other
run of the benchmark, by a "law" that sets the plant's inputs open loop
(:class:`ManoeuvreLaw`):

* the propeller holds a constant thrust ``T`` (N, ``--thrust``; default
  Prestero's 3.86 N); the vehicle starts at the straight-flight speed ``U_0``
  that thrust gives (found from the plant's kernel, ``u' = 0`` with ``v = r =
  0`` and no rudder), on the x axis, heading 0 (north), and the rudder is
  executed at ``t = 0``;
* on a plant with an allocation (``remus-prestero``) the law commands the
  physical inputs ``(thrust, delta_r)`` directly (the allocation is bypassed:
  ``dataclasses.replace(plant, allocate=None)``); on a plant that takes a force
  and moment (``remus-3dof``) the rudder is turned into a yaw moment with
  Prestero's fin constant, ``tau_r = N_uudr u|u| delta_r`` (N_uudr = -6.15
  kg/rad), so the same rudder means the same fin on both;
* the actuators are the plant's preset ``datasets/actuators/<plant>.toml``
  when there is one (rudder limit, rate and servo lag), with the propeller's
  lag removed (the thrust is held constant through a manoeuvre), else ideal;
* the law needs the time for the pull-out: its reference is the clock,
  ``x_d = t`` (m = s), never tracked.

Figures (:class:`ManoeuvreResult.figures`):

turning-circle (rudder ``delta``, 240 s)
    steady turning radius ``R = U / |r|`` (m) at the end, where the motion is
    steady; steady speed ``U`` (m/s, over ground) and speed loss ``1 - U /
    U_0`` (%); drift angle ``beta = atan2(v, u)`` (deg); advance (m, along the
    initial heading when the heading has changed by 90 deg) and transfer (m,
    across it), tactical diameter (m, across the initial heading when it has
    changed by 180 deg); steady turn rate (deg/s).
zigzag (10/10 by default: ``delta`` = 10 deg, switching heading 10 deg)
    the rudder is put over to ``+delta``; each time the heading has turned
    ``switch`` deg from the initial one in the direction the rudder turns it,
    the rudder is reversed. First and second overshoot angles (deg): how far
    the heading goes past ``+-switch`` after the first and second reversal;
    the times of the first reversals (s).
pull-out (``delta`` for 60 s, then 0 for 90 s)
    turn rate before release (deg/s, its magnitude, as the turning circle's)
    and the residual turn rate at the end (deg/s, positive in the direction
    of the initial turn): a directionally stable vehicle returns to a straight course
    (residual ~0), an unstable one keeps turning (Prestero's REMUS: about
    6 deg/s either way, the Munk moment's instability).

:func:`min_turn_radius` is the radius of the steady turn at the rudder limit
(15 deg on ``remus-prestero``), the floor for the missions' turns.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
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
from bench.sim.harness import RunResult, simulate

__all__ = ["KINDS", "ManoeuvreLaw", "ManoeuvreResult", "PRESTERO_FIN", "check_limits", "figure", "manoeuvre_command",
           "manoeuvre_law", "min_turn_radius", "pull_out", "run_manoeuvre", "save_figure", "straight_speed",
           "turning_circle", "zigzag"]

KINDS = ("turning-circle", "zigzag", "pull-out")
#: Prestero's fin moment coefficient N_uudr (kg/rad): the rudder of a plant that takes a yaw moment.
PRESTERO_FIN = -6.15
MODE_FIXED, MODE_ZIGZAG, MODE_PULLOUT = 0.0, 1.0, 2.0


def manoeuvre_law(x, y, psi, u, v, r, side,
                  x_d, y_d, x_d1, y_d1, x_d2, y_d2, x_d3, y_d3,
                  thrust, rudder, mode, release, psi_0, switch, turn_sign, fin, Ts):
    """Open-loop inputs of a manoeuvre (module docstring), elementwise.

    ``side`` (integrator state, +-1): the side the rudder is on in a zig-zag.
    ``x_d`` is the clock (s). ``fin`` = 0: the command is ``(thrust,
    delta_r)`` itself (allocation bypassed); else ``tau_r = fin u|u|
    delta_r``. ``turn_sign``: the sign of the yaw rate a positive rudder gives.
    Returns ``(a_1, a_2, side_dot, delta_r, singular)``.
    """
    e = psi - psi_0
    flip = (mode == MODE_ZIGZAG) * (turn_sign * side * e >= switch)
    side_new = side - 2.0 * side * flip
    on = 1.0 - (mode == MODE_PULLOUT) * (x_d >= release)
    delta = rudder * np.where(mode == MODE_ZIGZAG, side_new, on)
    a_2 = np.where(fin == 0.0, delta, fin * u * np.abs(u) * delta)
    zero = 0.0 * x
    return thrust + zero, a_2, (side_new - side) / Ts, delta + zero, zero > 1.0


class ManoeuvreLaw(Controller):
    """Open-loop propeller and rudder of a standard manoeuvre (not a tracking law; never registered)."""

    name = "manoeuvre"
    description = "open-loop thrust and rudder: turning circle, zig-zag, pull-out"
    equations = "ITTC 7.5-04-02-01 manoeuvres"
    state_names = ("side",)
    signal_names = ("delta_cmd",)
    signal_units = {"delta_cmd": "rad"}
    kernel = staticmethod(manoeuvre_law)

    def __init__(self, thrust: float, rudder: float, mode: float, release: float = math.inf, switch: float = 0.0,
                 turn_sign: float = 1.0, fin: float = 0.0, sample_period: float = 0.05):
        super().__init__()
        self.args = np.array([thrust, rudder, mode, release, 0.0, switch, turn_sign, fin, sample_period])

    def reset(self, batch: int) -> np.ndarray:
        return np.ones((1, batch))

    def kernel_args(self) -> np.ndarray:
        return self.args

    def config(self) -> dict[str, Any]:
        return {"name": self.name, "class": f"{type(self).__module__}.ManoeuvreLaw", "equations": self.equations,
                "gains": {}, "model": {}, "args": self.args.tolist()}


@dataclass
class ManoeuvreResult:
    """One manoeuvre: its figures (name -> value, units in the name's entry of :attr:`units`) and its run."""

    kind: str
    plant: str
    params: str
    rudder_deg: float
    thrust: float
    figures: dict[str, float]
    units: dict[str, str]
    run: RunResult
    notes: list[str] = field(default_factory=list)

    def lines(self) -> list[str]:
        head = (f"{self.kind} on {self.plant} ({self.params}): rudder {self.rudder_deg:g} deg, thrust "
                f"{self.thrust:g} N")
        out = [head]
        for k, v in self.figures.items():
            out.append(f"  {k:<28} {v:10.3f} {self.units.get(k, '')}")
        out.extend(f"  note: {n}" for n in self.notes)
        return out


def _plant_and_actuators(plant_name: str):
    plant = registry.plants.get(plant_name)
    presets = actuator_presets()
    act = load_actuators(data_dir() / "actuators" / f"{plant_name}.toml") if plant_name in presets else Actuators()
    act = replace(act, lag_u=0.0, tau_u_rate_max=math.inf)  # the propeller holds its thrust
    if plant.allocate is not None:
        return replace(plant, allocate=None), act, 0.0
    return plant, act, PRESTERO_FIN


def straight_speed(plant, params, thrust: float) -> float:
    """The steady straight-flight speed ``U_0`` (m/s) at ``thrust`` (N): ``u' = 0`` with ``v = r = 0``, no rudder."""
    from scipy.optimize import brentq

    P = params.coefficients()
    kern = plant.still_water or (lambda *a: plant.kernel(*a[:8], 0.0, 0.0, 0.0, 0.0, *a[8:]))

    def u_dot(u):
        return float(kern(0.0, u, 0.0, 0.0, thrust, 0.0, 0.0, 0.0, *P)[3])

    if thrust <= 0 or not u_dot(0.0) > 0:
        raise InputError(f"option '--thrust': found {thrust!r} N, expected a positive thrust that moves the vehicle")
    hi = 1.0
    while u_dot(hi) > 0:
        hi *= 2.0
        if hi > 1e3:
            raise InputError(f"option '--thrust': {thrust!r} N gives no finite straight-flight speed")
    return brentq(u_dot, 0.0, hi, xtol=1e-14)


def _run(plant_name: str, params_name: str | None, thrust: float, rudder_deg: float, mode: float, duration: float,
         release: float = math.inf, switch_deg: float = 0.0, turn_sign: float = 1.0, dt: float = 0.005):
    plant, act, fin = _plant_and_actuators(plant_name)
    params = plant.params(params_name)
    U0 = straight_speed(plant, params, thrust)
    Tc = 0.05
    settings = SimSettings(dt=dt, control_period=Tc, log_rate=20.0, duration=duration, error_bound=1e9,
                           actuators=act)
    law = ManoeuvreLaw(thrust, math.radians(rudder_deg), mode, release, math.radians(switch_deg), turn_sign, fin, Tc)
    case = Case(id="manoeuvre", title="manoeuvre clock", duration=duration,
                initial_state=(0.0, 0.0, 0.0, U0, 0.0, 0.0), reference=LineReference(vx=1.0))
    run = simulate(law, case, Disturbance(id="none"), params, settings, plant=plant)
    if run.status != "ok":
        raise RuntimeError(f"manoeuvre on {plant_name}: run {run.status}: {run.message}")
    return run, U0, params


def _turn_sign(plant_name: str, params_name: str | None, thrust: float, rudder_deg: float) -> float:
    run, _, _ = _run(plant_name, params_name, thrust, abs(rudder_deg) or 1.0, MODE_FIXED, 5.0)
    return 1.0 if run.trace["psi"][-1] > 0 else -1.0


def _crossing(t: np.ndarray, h: np.ndarray, level: float) -> float | None:
    """Linear interpolation of the first index where the increasing ``h`` reaches ``level``."""
    idx = np.flatnonzero(h >= level)
    if not len(idx) or idx[0] == 0:
        return None
    k = idx[0]
    return float(k - 1 + (level - h[k - 1]) / (h[k] - h[k - 1]))


def _at(values: np.ndarray, pos: float) -> float:
    k = int(math.floor(pos))
    f = pos - k
    return float(values[k] * (1 - f) + values[min(k + 1, len(values) - 1)] * f)


def turning_circle(plant: str, rudder_deg: float = 15.0, thrust: float = 3.86, params: str | None = None,
                   duration: float = 240.0) -> ManoeuvreResult:
    """The turning circle at ``rudder_deg`` (module docstring)."""
    run, U0, p = _run(plant, params, thrust, rudder_deg, MODE_FIXED, duration)
    tr = run.trace
    t, x, y, psi, u, v, r = (tr[k] for k in ("t", "x", "y", "psi", "u", "v", "r"))
    turn = np.sign(r[-1]) or 1.0
    h = turn * psi  # heading change in the direction of the turn (rad)
    U = math.hypot(u[-1], v[-1])
    figs = {"approach_speed": U0, "steady_speed": U, "speed_loss": 100.0 * (1.0 - U / U0),
            "steady_turn_rate": math.degrees(abs(r[-1])), "steady_radius": U / abs(r[-1]),
            "drift_angle": math.degrees(math.atan2(v[-1], u[-1]))}
    units = {"approach_speed": "m/s", "steady_speed": "m/s", "speed_loss": "%", "steady_turn_rate": "deg/s",
             "steady_radius": "m", "drift_angle": "deg", "advance": "m", "transfer": "m", "tactical_diameter": "m"}
    notes = []
    k90, k180 = _crossing(t, h, math.pi / 2), _crossing(t, h, math.pi)
    if k90 is not None:
        figs["advance"] = _at(x, k90)
        figs["transfer"] = abs(_at(y, k90))
    if k180 is not None:
        figs["tactical_diameter"] = abs(_at(y, k180))
    else:
        notes.append("the heading did not change by 180 deg: no tactical diameter")
    steady = np.abs(r[-200:] - r[-1]).max() if len(r) > 200 else math.inf
    if not steady < 1e-3 * max(abs(r[-1]), 1e-3):
        notes.append(f"not steady at the end: turn rate varied by {math.degrees(steady):.3g} deg/s over the last 10 s")
    return ManoeuvreResult("turning-circle", plant, p.name, rudder_deg, thrust, figs, units, run, notes)


def zigzag(plant: str, rudder_deg: float = 10.0, switch_deg: float | None = None, thrust: float = 3.86,
           params: str | None = None, duration: float = 120.0) -> ManoeuvreResult:
    """The ``rudder/switch`` zig-zag (10/10 by default; module docstring)."""
    switch_deg = abs(rudder_deg) if switch_deg is None else switch_deg
    q = _turn_sign(plant, params, thrust, rudder_deg) * (1.0 if rudder_deg >= 0 else -1.0)
    run, U0, p = _run(plant, params, thrust, abs(rudder_deg), MODE_ZIGZAG, duration, switch_deg=switch_deg,
                      turn_sign=q)
    tr = run.trace
    t, psi, delta = tr["t"], tr["psi"], tr["delta_cmd"]
    e = np.degrees(q * psi)  # heading change in the direction the first rudder turns the vehicle (deg)
    flips = np.flatnonzero(np.diff(np.sign(delta)) != 0) + 1  # the rows where the rudder reverses
    figs: dict[str, float] = {"approach_speed": U0}
    units = {"approach_speed": "m/s", "first_overshoot": "deg", "second_overshoot": "deg",
             "first_reversal_time": "s", "second_reversal_time": "s", "period": "s"}
    notes = []
    if len(flips) >= 2:
        figs["first_reversal_time"] = float(t[flips[0]])
        figs["second_reversal_time"] = float(t[flips[1]])
        figs["first_overshoot"] = float(e[flips[0]:flips[1]].max() - switch_deg)
        end = flips[2] if len(flips) >= 3 else len(e)
        figs["second_overshoot"] = float(-e[flips[1]:end].min() - switch_deg)
        if len(flips) >= 3:
            figs["period"] = float(t[flips[2]] - t[flips[0]])
    else:
        notes.append("fewer than two rudder reversals: the heading never reached the switching angle")
    return ManoeuvreResult("zigzag", plant, p.name, rudder_deg, thrust, figs, units, run, notes)


def pull_out(plant: str, rudder_deg: float = 15.0, thrust: float = 3.86, params: str | None = None,
             release: float = 60.0, duration: float = 150.0) -> ManoeuvreResult:
    """The pull-out: a steady turn at ``rudder_deg``, the rudder returned to 0 at ``release`` s."""
    run, U0, p = _run(plant, params, thrust, rudder_deg, MODE_PULLOUT, duration, release=release)
    tr = run.trace
    t, r = tr["t"], tr["r"]
    k = int(np.searchsorted(t, release)) - 1
    turn = np.sign(r[k]) or 1.0  # the turn rates are magnitudes in the direction of the turn, as the circle's
    figs = {"approach_speed": U0, "turn_rate_before": math.degrees(abs(r[k])),
            "residual_turn_rate": math.degrees(turn * r[-1]),
            "residual_radius": math.hypot(tr["u"][-1], tr["v"][-1]) / max(abs(r[-1]), 1e-12)}
    units = {"approach_speed": "m/s", "turn_rate_before": "deg/s", "residual_turn_rate": "deg/s",
             "residual_radius": "m"}
    notes = []
    if abs(r[-1]) > 0.05 * abs(r[k]):
        notes.append("the turn does not die out: the vehicle is directionally unstable (a residual turn rate)")
    else:
        notes.append("the turn dies out: the vehicle is directionally stable")
    return ManoeuvreResult("pull-out", plant, p.name, rudder_deg, thrust, figs, units, run, notes)


def min_turn_radius(plant: str = "remus-prestero", rudder_deg: float | None = None, thrust: float = 3.86,
                    params: str | None = None) -> float:
    """The steady turning radius (m) at the rudder limit of the plant's preset (15 deg when it has none)."""
    if rudder_deg is None:
        _, act, _ = _plant_and_actuators(plant)
        rudder_deg = math.degrees(act.tau_r_max) if math.isfinite(act.tau_r_max) and act.tau_r_max < 1.0 else 15.0
    return turning_circle(plant, rudder_deg, thrust, params).figures["steady_radius"]


# ---------------------------------------------------------------------------
# figures and the command
# ---------------------------------------------------------------------------
def _wrapped_deg(angle: np.ndarray) -> np.ndarray:
    """``angle`` (rad) in deg, wrapped to [-180, 180), with a gap (NaN) where it wraps, so no line crosses the plot."""
    deg = (np.degrees(angle) + 180.0) % 360.0 - 180.0
    jump = np.flatnonzero(np.abs(np.diff(deg)) > 180.0) + 1
    return np.insert(deg, jump, np.nan), jump


def figure(result: ManoeuvreResult):
    """The manoeuvre as a :class:`matplotlib.figure.Figure` (Agg, no pyplot): the track to scale, the figures
    beside it (never over it), and the heading (wrapped to [-180, 180) deg), turn rate and rudder against time."""
    from matplotlib.figure import Figure

    tr = result.run.trace
    fig = Figure(figsize=(11.5, 4.4))
    a1, a0, a2 = fig.subplots(1, 3, gridspec_kw={"width_ratios": [1, 0.42, 1.4]})
    a1.plot(tr["y"], tr["x"], color="C0")
    a1.plot([0], [0], "k^", label="execute")
    a1.set_aspect("equal", adjustable="datalim")
    a1.set_xlabel("y east (m)")
    a1.set_ylabel("x north (m)")
    a1.set_title(f"{result.kind}: track")
    a1.grid(True, alpha=0.3)
    a1.legend(loc="best", fontsize=8)
    text = "\n".join(f"{k} = {v:.3g} {result.units.get(k, '')}" for k, v in result.figures.items())
    a0.axis("off")
    a0.text(0.0, 0.5, text, transform=a0.transAxes, fontsize=8, va="center", ha="left", family="monospace")
    heading, jump = _wrapped_deg(tr["psi"])
    t = np.insert(np.asarray(tr["t"], dtype=float), jump, np.nan)
    a2.plot(t, heading, color="C0", label="heading psi (deg, wrapped)")
    a2.plot(tr["t"], np.degrees(tr["r"]), color="C2", lw=1.0, label="turn rate r (deg/s)")
    a2.plot(tr["t"], np.degrees(tr["delta_cmd"]), color="C3", ls="--", label="rudder command (deg)")
    if "delta_r" in tr:
        a2.plot(tr["t"], np.degrees(tr["delta_r"]), color="C1", lw=0.8, label="rudder applied (deg)")
    a2.set_xlabel("t (s)")
    a2.set_title(f"{result.plant} ({result.params}), rudder {result.rudder_deg:g} deg, thrust {result.thrust:g} N",
                 fontsize=10)
    a2.grid(True, alpha=0.3)
    a2.legend(loc="best", fontsize=8)
    fig.tight_layout()
    return fig


def save_figure(result: ManoeuvreResult, folder: Path) -> Path:
    """Write :func:`figure` as ``<folder>/<plant>-<kind>.png``, atomically, headless."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from bench.logs.atomic import atomic_path

    fig = figure(result)
    FigureCanvasAgg(fig)
    path = Path(folder) / f"{result.plant}-{result.kind}.png"
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110, metadata={"Software": None})
    return path


def check_limits(plant: str, rudder: float | None, thrust: float) -> None:
    """Refuse a rudder (deg) or thrust (N) beyond the plant's actuator limits (its preset), one line each.

    The harness would clip them silently: the figures would be those of the
    limit under the header of the value asked for. The rudder limit applies
    where the manoeuvre commands the rudder angle itself (a plant with an
    allocation); a value at the limit runs.
    """
    _, act, fin = _plant_and_actuators(plant)
    where = f"the {{}} limit of {plant} (datasets/actuators/{plant}.toml)"
    if thrust > act.tau_u_max * (1.0 + 1e-9):
        raise InputError(f"option '--thrust': found {thrust!r} N, expected at most {act.tau_u_max:g} N, "
                         + where.format("thrust"))
    limit_deg = math.degrees(act.tau_r_max)
    if fin == 0.0 and rudder is not None and abs(rudder) > limit_deg * (1.0 + 1e-9):
        raise InputError(f"option '--rudder': found {rudder!r} deg, expected at most {limit_deg:.4g} deg in "
                         "magnitude, " + where.format("rudder"))


def run_manoeuvre(kind: str, plant: str, rudder: float | None = None, thrust: float = 3.86,
                  params: str | None = None) -> ManoeuvreResult:
    """One manoeuvre by name (:data:`KINDS`); ``rudder`` in deg (default 15, 10 for the zig-zag)."""
    if kind not in KINDS:
        raise InputError(f"manoeuvre: found {kind!r}, expected one of: {', '.join(KINDS)}")
    if rudder is not None and (not math.isfinite(rudder) or rudder == 0 or abs(rudder) >= 90):
        raise InputError(f"option '--rudder': found {rudder!r} deg, expected a non-zero angle in (-90, 90) deg")
    if not math.isfinite(thrust) or thrust <= 0:
        raise InputError(f"option '--thrust': found {thrust!r} N, expected a positive number")
    registry.plants.get(plant)  # an unknown plant is bad input
    check_limits(plant, rudder, thrust)
    if kind == "turning-circle":
        return turning_circle(plant, 15.0 if rudder is None else rudder, thrust, params)
    if kind == "zigzag":
        return zigzag(plant, 10.0 if rudder is None else rudder, None, thrust, params)
    return pull_out(plant, 15.0 if rudder is None else rudder, thrust, params)


def manoeuvre_command(kind: str, plant: str, rudder: float | None, thrust: float, params: str | None,
                      reports_dir: Path, save: bool = True) -> int:
    """``bench manoeuvre``: run, print the figures, save the figure under ``reports_dir``."""
    result = run_manoeuvre(kind, plant, rudder, thrust, params)
    print("\n".join(result.lines()))
    if save:
        print(f"figure: {save_figure(result, reports_dir)}")
    return 0
