"""The suite ``remus`` and what it relies on: the plant plumbing, the LQR designed on the plant, the
paper suite's fixed lists, the inputs figure, ``bench manoeuvre`` and ``bench list``.

Oracles: the LQR designed on remus-prestero holds the transit in still water (a linear design on the true
plant: its error decays to centimetres), the laws built on the paper's model keep that model; the inputs
figure draws the preset's limits (10 N, 15 deg); the CLI prints the turning circle the steady-turn solver
gives.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench import registry
from bench.analysis.metrics import position_error
from bench.cli import main
from bench.scenarios import SimSettings
from bench.scenarios.operation import parse_actuators
from bench.scenarios.suites import resolve_suite
from bench.sim.harness import simulate_batch
from bench.studies.matrix import plan_runs, resolve_model
from bench.controllers.lqr import LQRPlantController
from bench.plants.prestero import steady_turn
from bench.plants.remus import PARAMETER_SETS


def test_the_remus_suite_plans_the_missions_on_the_plant_with_the_paper_model():
    plan = plan_runs(suite="remus")
    assert plan.plant.name == "remus-prestero" and plan.params.name == "sea-tuned"
    assert plan.model == PARAMETER_SETS["prestero-identified"]  # the identified design model (issue 17)
    assert [c.id for c in plan.cases] == ["figure-eight", "loiter", "survey", "transit"]
    assert [d.id for d in plan.disturbances] == ["current-0.3", "current-varying", "none"]
    assert plan.settings.control_period == 0.05 and plan.settings.actuators.tau_r_max == pytest.approx(
        math.radians(15.0), rel=1e-4)
    assert all(w == [] for w in plan.warnings.values())  # every mission feasible on this plant
    assert resolve_model(None, registry.plants.get("remus-prestero")).name == "sea-tuned"


def test_the_paper_suite_is_still_its_three_cases_and_four_disturbances():
    suite = resolve_suite("paper")
    assert suite.cases == ("circle", "line", "offset-line")
    assert suite.disturbances == ("constant", "none", "pulse", "sinusoidal")
    assert suite.plant == "remus-3dof"
    plan = plan_runs(all=True)
    assert plan.plant.name == "remus-3dof" and len(plan.cases) * len(plan.disturbances) == 12


def test_lqr_designed_on_remus_prestero_holds_the_transit():
    plant = registry.plants.get("remus-prestero")
    act = parse_actuators("remus-prestero", "test")
    settings = SimSettings(dt=0.002, control_period=0.05, log_rate=20.0, actuators=act)
    case = registry.cases.get("transit")
    lqr = LQRPlantController()  # lqr-plant: the LQR designed on the plant (issue 17: lqr designs on the model)
    (run,) = simulate_batch(lqr, [case], [registry.disturbances.get("none")], plant.params(), settings, plant=plant)
    assert run.status == "ok"
    e = position_error(run.trace)
    assert e[0] == pytest.approx(5.0) and e[-1] < 0.1  # from 5 m off the line to centimetres
    assert run.config["controller"]["designed_on"] == {"plant": "remus-prestero", "params": "sea-tuned"}
    # the mission turns: a gain schedule on its curvature (0 on the legs; the U-turn to port, negative, at a
    # radius between the 7.3 m floor of feasible turns and the 10 m of a turn that joins tracks 20 m apart)
    sched = run.config["controller"]["designs"][0]
    assert sched["schedule"] == "curvature" and -1 / 7.3 < min(sched["curvature_grid"]) < -1 / 10.0
    assert abs(sched["curvature_grid"][-1]) < 1e-12  # the straight legs' design is on the grid
    V_bar = sched["speed"]  # the mean speed, 1.5 m/s on the legs, down to 1.33 m/s in the turn
    assert 1.33 < V_bar < 1.5
    trim = sched["designs"][-1]["trim"]
    assert trim["tau_u0"] == pytest.approx(1.62 * V_bar**2, rel=1e-6)  # the thrust that holds V_bar on a line
    assert LQRPlantController.information.model == "plant"
    assert registry.controllers.get("smc").information.model == "nominal"


def test_inputs_figure_draws_the_actuator_limits_and_the_heading(tmp_path):
    from bench.logs.traces import stored_pair
    from bench.report.figures import build_figure, plant_inputs, runs_from_pairs

    plant = registry.plants.get("remus-prestero")
    act = parse_actuators("remus-prestero", "test")
    settings = SimSettings(dt=0.005, control_period=0.05, log_rate=20.0, duration=5.0, actuators=act)
    case = registry.cases.get("loiter")
    results = simulate_batch(registry.controllers.get("smc")(), [case], [registry.disturbances.get("none")],
                             plant.params(), settings, plant=plant)
    runs = runs_from_pairs([stored_pair(r, {}) for r in results])
    assert plant_inputs(runs) == (("thrust", "delta_r"), ("N", "rad"))
    fig = build_figure("inputs", runs)
    heading, thrust, rudder = fig.axes[:3]
    psi = [ln for ln in heading.get_lines() if ln.get_gid() == "smc/psi"][0]
    np.testing.assert_allclose(psi.get_ydata(), np.degrees(results[0].trace["psi"]))
    limits = sorted(ln.get_ydata()[0] for ln in thrust.get_lines() if ln.get_gid() == "limit")
    assert limits == [-10.0, 10.0]
    limits = sorted(ln.get_ydata()[0] for ln in rudder.get_lines() if ln.get_gid() == "limit")
    assert limits == pytest.approx([-15.0, 15.0], rel=1e-4)


def test_bench_manoeuvre_prints_the_turning_circle(capsys, tmp_path):
    assert main(["manoeuvre", "turning-circle", "--plant", "remus-prestero", "--rudder", "15",
                 "--reports-dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    u, v, r = steady_turn(3.86, math.radians(15.0))
    radius = float(next(ln.split()[1] for ln in out.splitlines() if ln.strip().startswith("steady_radius")))
    assert radius == pytest.approx(math.hypot(u, v) / abs(r), abs=0.01)
    assert "drift_angle" in out and "steady_speed" in out and "tactical_diameter" in out
    assert (tmp_path / "remus-prestero-turning-circle.png").stat().st_size > 10_000
    assert main(["manoeuvre", "zigzag", "--plant", "nope"]) == 2
    assert main(["manoeuvre", "pull-out", "--thrust", "-1", "--no-figure"]) == 2
    assert not list(tmp_path.glob("*pull-out*"))


def test_bench_list_shows_the_plant_the_currents_and_the_missions(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for name in ("remus-prestero", "current-0.3", "current-varying", "transit", "loiter", "survey", "figure-eight"):
        assert f"  {name} " in out, name
