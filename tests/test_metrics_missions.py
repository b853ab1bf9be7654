"""The shipped suites are worth scoring (issue 19, sections 3 and 4): every realistic reference is feasible under
its limits, and every remus mission has a turn inside the whole-mission score's window."""

from __future__ import annotations

import numpy as np
import pytest

from bench import registry
from bench.scenarios.feasibility import reference_warnings
from bench.scenarios.suites import resolve_suite

#: s: a run that acquires the path within this time is scored from here on at the latest
ACQUIRED_BY = 30.0
#: 1/m: a "turn" is curvature above this (a radius under 100 m; the missions' turns are 8.4-15 m)
TURN_CURVATURE = 0.01


def _suite_plant_and_params(suite):
    plant = registry.plants.get(suite.plant)
    return plant, plant.params(suite.params)


@pytest.mark.parametrize("case_id", resolve_suite("realistic").cases)
def test_every_realistic_reference_is_feasible_under_its_limits(case_id):
    suite = resolve_suite("realistic")
    plant, params = _suite_plant_and_params(suite)
    case = registry.cases.get(case_id)
    assert reference_warnings(case, None, params, suite.simulation.actuators, plant=plant) == []


def test_the_papers_circle_is_infeasible_there_and_stays_in_the_paper_suite():
    """The 1 m circle stays the paper's Case III (its suite is ideal); under remus-limits its trim is flagged."""
    suite = resolve_suite("realistic")
    plant, params = _suite_plant_and_params(suite)
    w = reference_warnings(registry.cases.get("circle"), None, params, suite.simulation.actuators, plant=plant)
    assert any("tau_u" in x for x in w) and any("tau_r" in x for x in w)
    assert "circle" in resolve_suite("paper").cases and "circle" not in suite.cases


def _turning_time(case_id: str, start: float) -> float:
    """Seconds of ``[start, T]`` during which the reference's path curvature exceeds :data:`TURN_CURVATURE`."""
    case = registry.cases.get(case_id)
    t = np.arange(start, case.duration + 1e-9, 0.1)
    ref = case.evaluate(t)
    vel, acc = ref[1], ref[2]
    speed = np.hypot(vel[0], vel[1])
    kappa = np.abs(vel[0] * acc[1] - vel[1] * acc[0]) / speed**3
    return float(np.sum(kappa > TURN_CURVATURE) * 0.1)


@pytest.mark.parametrize("case_id", ["figure-eight", "loiter", "survey", "transit"])
def test_every_remus_mission_scores_a_turn_after_acquisition(case_id):
    assert case_id in resolve_suite("remus").cases
    assert _turning_time(case_id, ACQUIRED_BY) >= 10.0  # at least 10 s of turning inside [30 s, T]
