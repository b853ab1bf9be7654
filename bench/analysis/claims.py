"""The paper's claims, as data, and how a set of runs is judged against them (``bench check``).

The claims live in one data-like table, :data:`CLAIMS`, each with the
sentence of the paper it checks, the runs it covers, what is measured, the
threshold and why that threshold. A claim covering several runs is judged on
the worst of them (the largest value for ``<=``, the smallest for ``>=``, the
farthest from the interval for ``within``); a covered run that did not finish
(status other than ``ok``) fails the claim, except where the claim is that the
law fails. A claim with a covered run missing from the folder is *not judged*
(:attr:`ClaimResult.missing` names the runs): it neither holds nor fails.

``bench check`` (:mod:`bench.cli.check`) judges a results folder and exits
with status 0 only if every claim holds (1 when one fails, 3 when runs are
missing).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from bench.analysis.metrics import first_time_within, position_error
from bench.errors import ScenarioError

__all__ = ["CLAIMS", "Claim", "ClaimResult", "applicable_claims", "format_claims", "judge_claims", "missing_runs",
           "suite_claim_ids"]

DISTURBANCES = ("none", "constant", "sinusoidal", "pulse")
SS_WINDOW = 10.0  # s: steady state is the last 10 s of a run


def _steady(trace, summary) -> np.ndarray:
    duration = summary["config"]["settings"]["duration"]
    return np.asarray(trace["t"]) >= duration - SS_WINDOW - 1e-9


def ss_max_error(trace, summary) -> float:
    """max position error over the last 10 s (m)."""
    return float(position_error(trace)[_steady(trace, summary)].max())


def ss_min_error(trace, summary) -> float:
    """min position error over the last 10 s (m)."""
    return float(position_error(trace)[_steady(trace, summary)].min())


def ss_heading_error(trace, summary) -> float:
    """max |psi - path angle of the reference| over the last 10 s (rad)."""
    t = np.asarray(trace["t"])
    path = np.arctan2(np.gradient(np.asarray(trace["y_d"]), t), np.gradient(np.asarray(trace["x_d"]), t))
    err = np.angle(np.exp(1j * (np.asarray(trace["psi"]) - path)))
    return float(np.abs(err[_steady(trace, summary)]).max())


def ss_max_abs_r(trace, summary) -> float:
    """max |r| over the last 10 s (rad/s)."""
    return float(np.abs(np.asarray(trace["r"])[_steady(trace, summary)]).max())


def max_abs_r(trace, summary) -> float:
    """max |r| over the whole run (rad/s)."""
    return float(np.abs(np.asarray(trace["r"])).max())


SURFACE_BAND = 0.01  # |S_1| (m/s) and |S_2| (m/s^2) taken as zero below this


def surfaces_reach_time(trace, summary) -> float:
    """time after which |S_1| and |S_2| stay below 0.01 (s)."""
    t = np.asarray(trace["t"])
    return max(first_time_within(t, np.asarray(trace[s]), SURFACE_BAND) for s in ("S_1", "S_2"))


def settling_time_2pct(trace, summary) -> float:
    """time after which the position error stays within 2% of its peak (s)."""
    e = position_error(trace)
    return first_time_within(np.asarray(trace["t"]), e, 0.02 * float(e.max()))


@dataclass(frozen=True)
class Claim:
    id: str
    quote: str  #: the paper's sentence
    controller: str
    cases: tuple[str, ...]
    disturbances: tuple[str, ...]
    measure: Callable[[Mapping[str, np.ndarray], Mapping[str, Any]], float]
    op: str  #: "<=", ">=" or "within"
    threshold: float | tuple[float, float]
    unit: str
    why: str  #: why this threshold
    expect_failure: bool = False  #: the claim is that the law does not track (a non-ok run also counts)


CLAIMS: tuple[Claim, ...] = (
    Claim("line-tracked", "The asymptotic convergence of the vehicle's position tracking errors x_e and y_e to "
          "zero for the three cases is clear as shown in Figures 4, 9 and 14.", "smc", ("line",), ("none",),
          ss_max_error, "<=", 0.01, "m", "1 cm over the last 10 s: converged, with margin for the tanh boundary layer"),
    Claim("line-heading", "It can be shown from the yaw controller in (23) that this condition is met when the "
          "vehicle is required to track a straight line (r -> 0).", "smc", ("line",), ("none",),
          ss_heading_error, "<=", 0.01, "rad", "heading settles on the line's direction, pi/4, within 0.01 rad"),
    Claim("line-yaw-rate", "... it ensures the asymptotic convergence of r to zero in some cases where the "
          "condition in (35) is satisfied ... when the vehicle is required to track a straight line.", "smc",
          ("line",), ("none",), ss_max_abs_r, "<=", 1e-3, "rad/s", "|r| < 1e-3 rad/s over the last 10 s"),
    Claim("offset-line-tracked", "The proposed control scheme solves the trajectory tracking problem for general "
          "cases of reference trajectories (case II, C_1, C_2 != 0), under each disturbance.", "smc",
          ("offset-line",), DISTURBANCES, ss_max_error, "<=", 0.05, "m",
          "5 cm over the last 10 s under every disturbance scenario"),
    Claim("circle-tracked", "The asymptotic convergence of the vehicle's position tracking errors ... for the three "
          "cases (case III, circle).", "smc", ("circle",), ("none",), ss_max_error, "<=", 0.01, "m",
          "1 cm over the last 10 s"),
    Claim("circle-yaw-bounded", "Figures 5, 10 and 15 show that the yaw motion is bounded in each case.", "smc",
          ("circle",), ("none",), max_abs_r, "<=", 5.0, "rad/s",
          "bounded: the reference turns at 1 rad/s; 5 rad/s leaves room for the initial turn-in"),
    Claim("eq7-fails-offset", "The choice of the desired velocities in (7) solve the trajectory tracking problem for "
          "special cases with appropriate values of C_1 and C_2.", "smc-ashrafiuon", ("offset-line",),
          ("none",), ss_min_error, ">=", 1.0, "m", "the offset persists: more than 1 m at every time of the last 10 s",
          expect_failure=True),
    Claim("case1-surfaces-3s", "The applied controllers forced the sliding surfaces S_1 and S_2 to reach zero in "
          "about 3 seconds for case I.", "smc", ("line",), ("none",), surfaces_reach_time, "within", (2.0, 4.0),
          "s", "'about 3 s' read off a figure: 3 +/- 1 s; zero taken as |S| <= 0.01"),
    Claim("case1-settles-12s", "The position tracking errors asymptotically converge to zero with a settling time "
          "of about 12 seconds.", "smc", ("line",), ("none",), settling_time_2pct, "within", (10.0, 14.0), "s",
          "'about 12 s' read off Fig 4: 12 +/- 2 s; settling by the usual 2%-of-peak criterion"),
    Claim("smc-robust", "These figures clearly indicate that the proposed control scheme is robust to bounded "
          "uncertainties.", "smc", ("line", "offset-line", "circle"), DISTURBANCES, ss_max_error, "<=", 0.05, "m",
          "bounded steady-state error: 5 cm over the last 10 s on every case and disturbance"),
)


@dataclass(frozen=True)
class ClaimResult:
    claim: Claim
    runs: list[str]
    value: float
    passed: bool
    note: str = ""
    missing: tuple[str, ...] = ()  #: covered runs the folder lacks: the claim is not judged (neither holds nor fails)

    @property
    def judged(self) -> bool:
        """Every run the claim covers is there (it holds or fails on them)."""
        return not self.missing

    def threshold_text(self) -> str:
        c = self.claim
        if c.op == "within":
            lo, hi = c.threshold  # type: ignore[misc]
            return f"in [{lo:g}, {hi:g}] {c.unit}"
        return f"{c.op} {c.threshold:g} {c.unit}"


def _judge(claim: Claim, values: list[float]) -> tuple[float, bool]:
    if claim.op == "<=":
        v = max(values)
        return v, v <= claim.threshold
    if claim.op == ">=":
        v = min(values)
        return v, v >= claim.threshold
    lo, hi = claim.threshold  # type: ignore[misc]
    v = max(values, key=lambda x: max(lo - x, x - hi))
    return v, lo <= v <= hi


def applicable_claims(summaries, claims: tuple[Claim, ...] = CLAIMS) -> tuple[Claim, ...]:
    """The claims the runs' suite declares (``config.suite.claims``); all of them for runs of no suite."""
    declared = [s["config"]["suite"]["claims"] for s in summaries if "suite" in s.get("config", {})]
    if not declared:
        return claims
    ids = {cid for ids in declared for cid in ids}
    return tuple(c for c in claims if c.id in ids)


def judge_claims(loaded, claims: tuple[Claim, ...] | None = None) -> list[ClaimResult]:
    """Judge ``claims`` (default: those that apply to the runs' suite) on loaded runs, ``[(trace, summary), ...]``."""
    runs = {(s["controller"], s["case"], s["disturbance"]): (tr, s) for tr, s in loaded}
    if claims is None:
        claims = applicable_claims([s for _, s in loaded])
    out = []
    for claim in claims:
        keys = [(claim.controller, c, d) for c in claim.cases for d in claim.disturbances]
        labels = [f"{claim.controller}/{c}/{d}" for _, c, d in keys]
        missing = [lab for k, lab in zip(keys, labels) if k not in runs]
        if missing:
            out.append(ClaimResult(claim, labels, math.nan, False, f"{len(missing)} of {len(labels)} runs missing, "
                                   f"e.g. {missing[0]}", tuple(missing)))
            continue
        values, notes = [], []
        for key, label in zip(keys, labels):
            trace, summary = runs[key]
            if summary["status"] != "ok":
                notes.append(f"{label} ended {summary['status']} at {summary['t_end']:.2f} s")
                values.append(math.inf if claim.expect_failure else math.nan)
                continue
            values.append(claim.measure(trace, summary))
        if any(math.isnan(v) for v in values):
            out.append(ClaimResult(claim, labels, math.nan, False, "; ".join(notes)))
            continue
        value, passed = _judge(claim, values)
        out.append(ClaimResult(claim, labels, value, passed, "; ".join(notes)))
    return out


def missing_runs(results: list[ClaimResult]) -> list[str]:
    """The runs (``controller/case/disturbance``) the claims cover and the folder lacks, each once, in claim order."""
    return list(dict.fromkeys(lab for r in results for lab in r.missing))


def _runs_text(r: ClaimResult) -> str:
    c = r.claim
    return f"{c.controller} x {'/'.join(c.cases)} x {'/'.join(c.disturbances)} ({len(r.runs)})"


def format_claims(results: list[ClaimResult], markdown: bool = False) -> str:
    header = ("claim", "runs", "measured", "threshold", "result")
    rows = [(r.claim.id, _runs_text(r), f"{r.value:.4g} {r.claim.unit}" if r.judged else "-", r.threshold_text(),
             ("pass" if r.passed else "FAIL" if r.judged else "not judged") + (f" ({r.note})" if r.note else ""))
            for r in results]
    if markdown:
        lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        lines += ["| " + " | ".join(row) + " |" for row in rows]
        return "\n".join(lines)
    widths = [max(len(h), *(len(row[i]) for row in rows)) for i, h in enumerate(header)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    lines = [fmt.format(*header), fmt.format(*("-" * w for w in widths))]
    lines += [fmt.format(*row) for row in rows]
    return "\n".join(lines)


def suite_claim_ids(suite) -> tuple[str, ...]:
    """The ids of the claims that apply to a :class:`bench.scenarios.suites.Suite` (its ``claims``).

    ``"all"`` is every claim of :data:`CLAIMS`; a list must name only claims of
    :data:`CLAIMS` (a suite naming an unknown one is bad input: a one-line
    :class:`bench.errors.ScenarioError`).
    """
    known = [c.id for c in CLAIMS]
    if suite.claims == "all":
        return tuple(known)
    for cid in suite.claims:
        if cid not in known:
            raise ScenarioError(f"{suite.source or suite.id}: field 'claims': found {cid!r}, expected a claim id "
                                f"(one of: {', '.join(known)})")
    return tuple(suite.claims)
