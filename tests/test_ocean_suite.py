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


# ---------------------------------------------------------------------------
# the ocean suite on the leaderboard (issue 21, section 5)
# ---------------------------------------------------------------------------
def _ocean_sweep():
    from bench.studies.leaderboard import load_leaderboard

    lb = load_leaderboard("leaderboard", tuned=False)
    assert lb.suites[-1] == "ocean"
    (spec,) = [s for s in lb.sweeps if s.id == "leaderboard-ocean"]
    return spec


def test_the_ocean_suite_is_on_the_leaderboard_under_its_settings_and_the_pages_protocol():
    from bench.studies.leaderboard import load_leaderboard

    spec = _ocean_sweep()
    main = load_leaderboard("leaderboard", tuned=False).sweeps[0]
    assert (spec.seed, spec.replicates) == (main.seed, main.replicates)  # the page's protocol and key
    ocean = resolve_suite("ocean")
    assert spec.plant_id == "remus-prestero-propeller" and spec.params.name == "sea-tuned"
    assert [c.id for c in spec.cases] == list(ocean.cases)
    assert [d.id for d in spec.disturbances] == list(ocean.disturbances)
    assert spec.simulation.noise.navigation == ocean.simulation.noise.navigation  # every law meets the navigation
    assert spec.simulation.actuators == ocean.simulation.actuators and spec.simulation.control_period == 0.05
    # the suite's REMUS-scale gains files fly its laws, as in `bench run --suite ocean`
    files = {v.name: v.gains_file for v in spec.variants}
    assert files["los"].endswith("los-remus.toml") and files["lqi"].endswith("lqi-ocean.toml") and files["lqr"] == ""


def test_the_ocean_dispersion_spreads_the_hull_and_keeps_the_screw():
    """A draw of the ocean sweep scales the hull's hydrodynamic coefficients and keeps the propeller's thrust
    scale: with drag f times Prestero's, the top speed at 1525 rpm solves
    c_T (K_T0 + s J) n^2 = -f X_uu u^2, J = 0.944 u / (n D), a quadratic in u (2.5 m/s at f = 1)."""
    from bench.plants.prestero import PresteroParams, propeller_forces
    from bench.studies.sweep import draw

    spec = _ocean_sweep()
    nominal = spec.params
    assert spec.plant.coefficients == PresteroParams.HYDRODYNAMIC and spec.plant.spread == 0.1
    dr = draw(spec, "transit", "tidal", 0)
    p = nominal.scaled(**dr.plant_factors)
    for name, f in dr.plant_factors.items():
        assert 0.9 <= f <= 1.1 and getattr(p.hull, name) == pytest.approx(f * getattr(nominal.hull, name), rel=1e-12)
    assert p.c_T == nominal.c_T and p.astern == nominal.astern  # the screw is the nominal one
    f = dr.plant_factors["X_uu"]
    n = nominal.n_max
    s = (nominal.KT_max - nominal.KT_0) / nominal.Ja_max
    a, b, c = f * nominal.hull.X_uu, nominal.c_T * s * nominal.va_ratio / nominal.D_prop * n, nominal.c_T * nominal.KT_0 * n * n
    u = (-b - math.sqrt(b * b - 4 * a * c)) / (2 * a)  # the positive root (a < 0 < c)
    for params, speed in ((nominal, 2.5), (p, u)):
        thrust = float(propeller_forces(speed, 0.0, 0.0, n, 0.0, *params.coefficients())[0])
        assert thrust == pytest.approx(-params.hull.X_uu * speed * speed, rel=1e-9)
    assert (u < 2.5) == (f > 1.0) and abs(u - 2.5) > 1e-4


def test_stalled_and_reversed_runs_score_at_the_cap_like_diverged():
    """Oracle: a run that ends anything but ok scores the tube (m), however small its error before the end."""
    import pandas as pd

    from bench.analysis.score import mission_score
    from bench.studies.leaderboard_tables import run_scores

    statuses = ["ok", "stalled", "reversed", "diverged", "singular", "ok"]
    ct = [0.2, 0.05, 0.1, 0.3, 0.01, 2.5]
    runs = pd.DataFrame({"status": statuses, "acquisition_time": [3.0] * 6, "path_ct_rms_error": ct,
                         "ss_rms_error": ct, "ss_max_error": ct})
    tube = 0.75
    expected = [0.2, tube, tube, tube, tube, tube]  # ok and within the tube: its error; otherwise the cap
    assert mission_score(runs, tube).tolist() == pytest.approx(expected)
    assert run_scores(runs, tube).tolist() == pytest.approx(expected)
    # runs written before the whole-mission metrics: the capped steady-state score, the same cap
    assert run_scores(runs.drop(columns=["path_ct_rms_error"]), tube).tolist() == pytest.approx(expected)
