"""Issue 21, section 5: the suite `ocean` plans what docs/ocean.md says, and the remus suite is untouched.

Checks on the suite (no runs: the cells are run by `bench run --suite ocean`): the plant with the propeller
map and the envelope, 20 Hz control, the navigation layer with the documented figures, the four missions
and the four waters; the remus suite keeps its plant (no envelope, no power column), its noise (no
navigation) and its waters (no issue-21 fields); the new statuses are known to the harness.
"""

from __future__ import annotations

import math

import pytest

from bench.scenarios.suites import resolve_suite
from bench.sim.harness import STATUSES, trace_columns


def _plan(suite_id):
    """The suite's plant, waters and settings through the registry (plan_runs also designs every law: slow)."""
    from bench import registry

    suite = resolve_suite(suite_id)
    return (registry.plants.get(suite.plant), [registry.disturbances.get(d) for d in suite.disturbances],
            suite.simulation, suite)


def test_the_ocean_suite_plans_the_propeller_plant_with_navigation_in_the_new_waters():
    plant, dists, s, suite = _plan("ocean")
    assert plant.name == "remus-prestero-propeller" and plant.envelope == (0.3, 5.0)
    assert list(suite.cases) == ["figure-eight", "loiter", "survey", "transit"]
    assert [d.id for d in dists] == ["tidal", "tidal+waves-1m", "waves-1m", "waves-2m"]
    assert suite.model == "remus-3dof:prestero-identified" and suite.params == "sea-tuned"
    assert s.control_period == 0.05 and s.dt == 0.001
    nav = s.noise.navigation
    assert nav is not None and nav.fix_period == 5.0 and nav.fix_std == 1.5 and nav.initial_std == 2.0
    assert s.noise.std_x == 0.0 and s.noise.std_u == 0.026
    # the shaft-speed limit is 1525 rpm, the propeller's lag Fossen's 1 s
    assert s.actuators.tau_u_max == pytest.approx(1525 / 60) and s.actuators.lag_u == 1.0
    assert s.actuators.tau_r_max == pytest.approx(math.radians(15.0), rel=1e-4)
    both = next(d for d in dists if d.id == "tidal+waves-1m")
    assert both.current is not None and both.waves is not None and both.waves.height == 1.0
    cols = trace_columns(plant, _law(), True)
    for name in ("shaft_speed", "power", "x_nav", "y_nav", "psi_nav", "nav_error"):
        assert name in cols


def _law():
    from bench import registry

    return registry.controllers.get("lqr")()


def test_the_remus_suite_is_unchanged_by_issue_21():
    plant, dists, s, remus = _plan("remus")
    assert remus.plant == "remus-prestero" and s.noise.navigation is None
    assert plant.envelope is None and plant.power is None
    assert "power" not in trace_columns(plant, _law())
    for d in dists:
        assert d.waves is None and (d.current is None or not d.current.smooth)
        assert "waves" not in d.as_dict()


def test_the_envelope_statuses_are_statuses():
    assert {"stalled", "reversed"} <= set(STATUSES)
