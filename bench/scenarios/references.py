"""Reference cases: a trajectory to track and the state a run starts from.

Read from ``datasets/cases/*.toml`` (or any case file) into a frozen
:class:`Case`. References are evaluated by one pure elementwise kernel,
:func:`reference_kernel`, on a coefficient vector, so a batch of different
cases (of any kinds) is evaluated in one call (and under ``numba``).

Coefficient vector: ``10 + 18 n`` numbers. The first 10 are the *harmonic*
family, per axis (``x`` shown; ``y`` alike)::

    x_d(t) = x0 + vx t + ax cos(wx t + phx)

with its first three derivatives analytic (the paper's cases I-III, section 5:
a line has ``ax = 0``; a circle of radius ``R`` about ``(cx, cy)`` at
``omega`` rad/s has ``x_d = cx + R cos(omega t + phase)``, ``y_d = cy + R
sin(omega t + phase)``; a Lissajous figure has its own frequency per axis).
Then ``n`` polynomial *pieces* of 18 numbers, ``(t0, t1, cx_0 .. cx_7, cy_0 ..
cy_7)``: on ``t0 <= t < t1`` a piece adds ``sum_k cx_k (t - t0)^k`` to
``x_d`` (and the ``cy`` polynomial to ``y_d``), with its derivatives, and
nothing elsewhere (a window, branch-free). A path made of pieces (the
``lawnmower`` survey: straight legs joined by degree-7 Hermite turns that match
position, velocity, acceleration and jerk at both ends) has three continuous
derivatives, so the third derivative (which the SMC laws use) stays continuous
and bounded. With no piece (the paper's cases) the kernel is the harmonic
family alone, operation for operation, so their numbers are those of before
pieces existed, bit for bit. A batch of cases with different numbers of pieces
is padded with empty pieces (``t0 = t1 = 0``: a zero window) by
:func:`reference_columns`.

Kinds (``[reference] kind = ...``): ``line``, ``circle`` (the paper's),
``lissajous`` (the ``figure-eight`` mission), ``lawnmower`` (``survey``); see
their dataclasses for the fields and units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from bench import registry
from bench.errors import FieldProblem, ScenarioError
from bench.registry import provider
from bench.scenarios.tables import build, fail, load_folder, num, read_toml, resolve_item

__all__ = ["PIECE_SIZE", "REFERENCE_COEFFICIENTS", "Case", "CircleReference", "LawnmowerReference", "LineReference",
           "LissajousReference", "builtin_cases", "load_case", "reference_batch", "reference_columns", "reference_kernel",
           "reference_vector", "resolve_case", "septic_hermite"]


# ---------------------------------------------------------------------------
# references: the paper's (section 5, cases I-III) and the missions'
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class LineReference:
    """``x_d = x0 + vx t``, ``y_d = y0 + vy t`` (m, m/s)."""

    kind: str = field(default="line", metadata={"check": "str"})
    x0: float = num("m", 0.0)
    y0: float = num("m", 0.0)
    vx: float = num("m/s", 0.0)
    vy: float = num("m/s", 0.0)

    def coefficients(self) -> np.ndarray:
        return np.array([self.x0, self.vx, 0.0, 0.0, 0.0, self.y0, self.vy, 0.0, 0.0, 0.0])


@dataclass(frozen=True)
class CircleReference:
    """``x_d = cx + R cos(omega t + phase)``, ``y_d = cy + R sin(omega t + phase)``."""

    kind: str = field(default="circle", metadata={"check": "str"})
    cx: float = num("m", 0.0)
    cy: float = num("m", 0.0)
    radius: float = num("m", 1.0, "positive")
    omega: float = num("rad/s", 1.0)
    phase: float = num("rad", 0.0)

    def coefficients(self) -> np.ndarray:
        # sin(a) = cos(a - pi/2)
        R, w, ph = self.radius, self.omega, self.phase
        return np.array([self.cx, 0.0, R, w, ph, self.cy, 0.0, R, w, ph - math.pi / 2])


@dataclass(frozen=True)
class LissajousReference:
    """``x_d = cx + ax sin(wx t + phx)``, ``y_d = cy + ay sin(wy t + phy)`` (m, rad/s, rad).

    ``wy = 2 wx`` with ``ay = ax / 2`` is Gerono's lemniscate, a figure eight
    whose tightest turns (at the ends of its lobes) have radius ``ax``.
    """

    kind: str = field(default="lissajous", metadata={"check": "str"})
    cx: float = num("m", 0.0)
    cy: float = num("m", 0.0)
    ax: float = num("m", 1.0)
    ay: float = num("m", 1.0)
    wx: float = num("rad/s", 1.0)
    wy: float = num("rad/s", 2.0)
    phx: float = num("rad", 0.0)
    phy: float = num("rad", 0.0)

    def coefficients(self) -> np.ndarray:
        h = math.pi / 2  # sin(a) = cos(a - pi/2)
        return np.array([self.cx, 0.0, self.ax, self.wx, self.phx - h, self.cy, 0.0, self.ay, self.wy, self.phy - h])


#: Numbers per polynomial piece of the coefficient vector: ``t0, t1``, 8 for ``x``, 8 for ``y``.
PIECE_SIZE = 18


def septic_hermite(T: float, start, end) -> np.ndarray:
    """Coefficients ``c_0 .. c_7`` of the degree-7 polynomial on ``[0, T]`` with the given value and first
    three derivatives at both ends (``start``, ``end``: ``(p, p', p'', p''')``)."""
    A = np.zeros((8, 8))
    b = np.zeros(8)
    for row0, tau, values in ((0, 0.0, start), (4, float(T), end)):
        for d in range(4):
            for k in range(d, 8):
                A[row0 + d, k] = math.factorial(k) / math.factorial(k - d) * tau ** (k - d)
            b[row0 + d] = values[d]
    return np.linalg.solve(A, b)


@dataclass(frozen=True)
class LawnmowerReference:
    """A survey: ``legs`` straight legs of ``leg_length`` m at ``speed`` m/s, ``spacing`` m apart, joined by
    smooth turns of ``turn_time`` s; the last leg goes on straight.

    The first leg starts at ``(x0, y0)`` along ``heading`` (rad, from the x
    axis towards y); the legs step sideways by ``spacing`` along the normal
    ``side (-sin heading, cos heading)``: with x north and y east, ``side = 1``
    steps to starboard (to the right of the first leg), ``side = -1`` to port. Each turn is, per axis, the degree-7 polynomial
    (:func:`septic_hermite`) that leaves the end of a leg with the leg's
    velocity and zero acceleration and jerk, and arrives at the start of the
    next leg the same way: position and its first three derivatives are
    continuous everywhere. With 60 m legs, 20 m spacing, 1.5 m/s and 30 s turns
    the tightest turn radius is 8.4 m, the speed in the turns 1.33-1.56 m/s,
    the largest jerk 0.04 m/s^3.
    """

    kind: str = field(default="lawnmower", metadata={"check": "str"})
    x0: float = num("m", 0.0)
    y0: float = num("m", 0.0)
    heading: float = num("rad", 0.0)
    leg_length: float = num("m", 60.0, "positive")
    spacing: float = num("m", 20.0, "positive")
    legs: int = field(default=3, metadata={"check": "int", "unit": "", "doc": "number of legs (>= 1)"})
    speed: float = num("m/s", 1.5, "positive")
    turn_time: float = num("s", 30.0, "positive")
    side: float = num("", 1.0, doc="+1: the legs step to starboard of the first leg, -1: to port")

    def __post_init__(self) -> None:
        if self.legs < 1:
            raise FieldProblem("legs", self.legs, "a positive integer")
        if self.side not in (1.0, -1.0):
            raise FieldProblem("side", self.side, "1 or -1")

    def coefficients(self) -> np.ndarray:
        d = np.array([math.cos(self.heading), math.sin(self.heading)])  # along the first leg
        n = self.side * np.array([-d[1], d[0]])  # towards the next leg
        V, L = self.speed, self.leg_length
        t_leg = L / V
        pieces = []
        t = 0.0
        start = np.array([self.x0, self.y0])
        for i in range(self.legs):
            di = d if i % 2 == 0 else -d
            last = i == self.legs - 1
            t_end = math.inf if last else t + t_leg
            pieces.append([t, t_end, start[0], V * di[0], *[0.0] * 6, start[1], V * di[1], *[0.0] * 6])
            if last:
                break
            end = start + L * di
            nxt = end + self.spacing * n
            t += t_leg
            cx = septic_hermite(self.turn_time, (end[0], V * di[0], 0.0, 0.0), (nxt[0], -V * di[0], 0.0, 0.0))
            cy = septic_hermite(self.turn_time, (end[1], V * di[1], 0.0, 0.0), (nxt[1], -V * di[1], 0.0, 0.0))
            pieces.append([t, t + self.turn_time, *cx, *cy])
            t += self.turn_time
            start = nxt
        return np.concatenate([np.zeros(10), np.ravel(pieces)])


_REFERENCE_KINDS = {"line": LineReference, "circle": CircleReference, "lissajous": LissajousReference,
                    "lawnmower": LawnmowerReference}

#: Names of the first 10 numbers of the reference coefficient vector, the harmonic family (module docstring).
REFERENCE_COEFFICIENTS = ("x0", "vx", "ax", "wx", "phx", "y0", "vy", "ay", "wy", "phy")


def reference_kernel(t, *c):
    """``(x_d, y_d, x_d', y_d', x_d'', y_d'', x_d''', y_d''')`` at ``t`` (m, m/s, m/s^2, m/s^3).

    ``c``: the coefficient vector (module docstring), ``10 + 18 n`` floats or
    arrays of one shape (one element per run of a batch).
    """
    return reference_vector(t, c)


def reference_vector(t, c):
    """:func:`reference_kernel` of the coefficient vector ``c`` given as one sequence: a tuple of floats or of
    arrays, or (in the compiled loop, :mod:`bench.sim.loop_template`) one element's column of ``R``, so that the
    loop is compiled once for references of any number of pieces. The same operations in the same order."""
    x0 = c[0]
    vx = c[1]
    ax = c[2]
    wx = c[3]
    phx = c[4]
    y0 = c[5]
    vy = c[6]
    ay = c[7]
    wy = c[8]
    phy = c[9]
    ax_c = ax * np.cos(wx * t + phx)
    ax_s = ax * np.sin(wx * t + phx)
    ay_c = ay * np.cos(wy * t + phy)
    ay_s = ay * np.sin(wy * t + phy)
    xd = x0 + vx * t + ax_c
    yd = y0 + vy * t + ay_c
    xd1 = vx - wx * ax_s
    yd1 = vy - wy * ay_s
    xd2 = -wx * wx * ax_c
    yd2 = -wy * wy * ay_c
    xd3 = wx * wx * wx * ax_s
    yd3 = wy * wy * wy * ay_s
    for j in range((len(c) - 10) // 18):  # the polynomial pieces (none in the harmonic family)
        b = 10 + 18 * j
        w = (t >= c[b]) * (t < c[b + 1]) * 1.0  # the piece's window
        tau = (t - c[b]) * w  # 0 outside the window: the polynomial stays finite there
        px = c[b + 9]
        qy = c[b + 17]
        p1 = 7.0 * px
        q1 = 7.0 * qy
        p2 = 42.0 * px
        q2 = 42.0 * qy
        p3 = 210.0 * px
        q3 = 210.0 * qy
        for k in range(6, -1, -1):  # Horner: the value and three derivatives of sum_k c_k tau^k
            cxk = c[b + 2 + k]
            cyk = c[b + 10 + k]
            px = px * tau + cxk
            qy = qy * tau + cyk
            if k >= 1:
                p1 = p1 * tau + k * cxk
                q1 = q1 * tau + k * cyk
            if k >= 2:
                p2 = p2 * tau + (k * (k - 1)) * cxk
                q2 = q2 * tau + (k * (k - 1)) * cyk
            if k >= 3:
                p3 = p3 * tau + (k * (k - 1) * (k - 2)) * cxk
                q3 = q3 * tau + (k * (k - 1) * (k - 2)) * cyk
        xd = xd + w * px
        yd = yd + w * qy
        xd1 = xd1 + w * p1
        yd1 = yd1 + w * q1
        xd2 = xd2 + w * p2
        yd2 = yd2 + w * q2
        xd3 = xd3 + w * p3
        yd3 = yd3 + w * q3
    return xd, yd, xd1, yd1, xd2, yd2, xd3, yd3


def reference_batch(t, R):
    """The ``(8, B)`` reference of :func:`reference_kernel` at ``t`` for each column of ``R`` (``(n_ref, B)``), one
    element at a time: what the hybrid loop hands its law, compiled (:func:`bench.sim.compiled.jit_function`; in
    numpy, the references of the 8 shipped cases took 16 s of a 24 s profile of a 30 s batch, a law call each 1 ms)."""
    out = np.empty((8, R.shape[1]))
    for i in range(R.shape[1]):
        ref = reference_vector(t, R[:, i])
        for j in range(8):
            out[j, i] = ref[j]
    return out


def reference_columns(vectors) -> np.ndarray:
    """``(n_ref, B)`` from per-case coefficient vectors with possibly different numbers of pieces, the shorter
    padded with empty pieces (zero windows, which add nothing)."""
    vectors = [np.asarray(v, dtype=float) for v in vectors]
    n = max((len(v) for v in vectors), default=10)
    out = np.zeros((n, len(vectors)))
    for i, v in enumerate(vectors):
        out[:len(v), i] = v
    return np.ascontiguousarray(out)


@dataclass(frozen=True)
class Case:
    """A reference case: a trajectory to track from a given initial state."""

    id: str = field(metadata={"check": "str"})
    title: str = field(default="", metadata={"check": "str"})
    description: str = field(default="", metadata={"check": "str"})
    paper: str = field(default="", metadata={"check": "str", "doc": "where the paper defines it"})
    duration: float = num("s", 30.0, "positive")
    initial_state: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    reference: LineReference | CircleReference | LissajousReference | LawnmowerReference = field(
        default_factory=LineReference)
    source: str = ""

    def coefficients(self) -> np.ndarray:
        """Reference coefficient vector, shape ``(10 + 18 n,)`` (module docstring)."""
        return self.reference.coefficients()

    def evaluate(self, t) -> np.ndarray:
        """Position and first three derivatives, shape ``(4, 2) + shape(t)``."""
        out = np.array(np.broadcast_arrays(*reference_kernel(t, *self.coefficients())))
        return out.reshape((4, 2) + np.shape(t))

    def as_dict(self) -> dict[str, Any]:
        ref = {f.name: getattr(self.reference, f.name) for f in fields(self.reference)}
        return {
            "id": self.id,
            "title": self.title,
            "paper": self.paper,
            "duration": self.duration,
            "initial_state": list(self.initial_state),
            "reference": ref,
        }


def _parse_case(table: dict, where: str, default_id: str) -> Case:
    if not isinstance(table, dict):
        raise fail(where, "(table)", table, "a table")
    table = dict(table)
    table.setdefault("id", default_id)
    for key in table:  # an unknown key first, with every key a case file accepts (not only the plain fields)
        if key not in _CASE_KEYS:
            raise ScenarioError(f"{where}: unknown key '{key}', expected one of: {', '.join(_CASE_KEYS)}")
    ref_table = table.pop("reference", None)
    if ref_table is None:
        raise ScenarioError(f"{where}: missing field 'reference'")
    if not isinstance(ref_table, dict):
        raise fail(where, "reference", ref_table, "a table")
    kind = ref_table.get("kind")
    if not isinstance(kind, str) or kind not in _REFERENCE_KINDS:
        raise fail(where, "reference.kind", kind, f"one of: {', '.join(_REFERENCE_KINDS)}")
    reference = build(_REFERENCE_KINDS[kind], ref_table, where, "reference.")
    init = table.pop("initial_state", None)
    state = (0.0,) * 6
    if init is not None:
        ok = isinstance(init, list) and len(init) == 6
        ok = ok and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in init)
        if not ok:
            raise fail(where, "initial_state", init, "a list of 6 finite numbers (m, m, rad, m/s, m/s, rad/s)")
        state = tuple(float(v) for v in init)
    return build(Case, table, where, also=("initial_state", "reference"), reference=reference, initial_state=state,
                 source=where)


#: Every top-level key of a case file.
_CASE_KEYS = tuple(sorted(f.name for f in fields(Case) if f.name != "source"))


def load_case(path: str | Path) -> Case:
    path = Path(path)
    return _parse_case(read_toml(path), str(path), path.stem)



@provider
def builtin_cases() -> dict[str, Case]:
    """Every case of ``datasets/cases/*.toml``: the paper's cases I-III and the missions."""
    return load_folder("cases", load_case)


def resolve_case(name_or_path: str | Case) -> Case:
    """A registered case id, a path to a case TOML file, or a :class:`Case` (:func:`~bench.scenarios.tables.resolve_item`)."""
    return resolve_item("case", name_or_path, Case, load_case, registry.cases)
