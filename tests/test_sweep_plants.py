"""Sweeps on any plant (``bench sweep --plant``, the leaderboard's suite ``remus``): the plant dispersion spreads
*that* plant's coefficients, a current's strength is dispersed and each replicate meets its own varying
current, the laws keep the nominal model the sweep names, and missions of different lengths share a sweep."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bench.errors import ScenarioError
from bench.studies import sweep as sw

SWEEP = """
id = "plants"
controllers = ["smc"]
cases = ["transit"]
disturbances = ["current-varying"]
params = "sea-tuned"
replicates = 3
seed = 11
chunk_size = 3

[simulation]
duration = 1.0
control_period = 0.05
log_rate = 20.0

[plant]
spread = 0.2

[disturbance]
amplitude_spread = 0.3

[metrics]
ss_window = 0.5
"""


def _spec(tmp_path: Path, text: str = SWEEP, plant: str | None = "remus-prestero") -> sw.SweepSpec:
    path = tmp_path / "plants.toml"
    path.write_text(text)
    return sw.load_sweep(path, plant=plant)


def _captured(monkeypatch, spec):
    """Run the spec's one chunk with the harness replaced by a recorder of what it was given."""
    import bench.sim.harness as harness

    seen = {}
    real = harness.simulate_batch

    def record(ctrl, cases, disturbances, params, settings, x0=None, **kw):
        seen.update(ctrl=ctrl, disturbances=disturbances, params=params, replicates=kw.get("noise_replicates"))
        return real(ctrl, cases, disturbances, params, settings, x0, **kw)

    monkeypatch.setattr(harness, "simulate_batch", record)
    (job,) = sw.plan_jobs(spec)
    return sw.run_chunk(job), seen


def test_the_plant_dispersion_spreads_the_chosen_plants_own_coefficients(tmp_path, monkeypatch):
    spec = _spec(tmp_path)
    assert spec.plant_id == "remus-prestero"
    assert spec.plant.coefficients == type(spec.params).HYDRODYNAMIC  # Prestero's, not the paper's X_u ...
    result, seen = _captured(monkeypatch, spec)
    nominal = spec.params
    for params, row in zip(seen["params"], result.rows):
        factors = {c: row[f"factor_{c}"] for c in spec.plant.coefficients}
        assert all(0.8 <= f <= 1.2 for f in factors.values()) and len(set(factors.values())) > 1
        for c, f in factors.items():  # each dispersed coefficient of the plant the run flew is scaled by its draw
            assert getattr(params, c) == pytest.approx(getattr(nominal, c) * f, rel=1e-12)
        assert params.m == nominal.m and params.N_uudr == nominal.N_uudr  # the rest is the nominal plant's
    # the laws keep their nominal model (the paper's Table 1 by default), never the drawn plant
    assert seen["ctrl"].model.name == "paper"


def test_paper_coefficient_names_on_prestero_are_one_line(tmp_path):
    text = SWEEP.replace("[plant]\n", '[plant]\ncoefficients = ["X_u", "Y_v"]\n')
    with pytest.raises(ScenarioError) as info:
        _spec(tmp_path, text)
    msg = str(info.value)
    assert len(msg.splitlines()) == 1
    assert "field 'plant.coefficients': found ['X_u', 'Y_v'], expected names among the coefficients of plant " \
           "'remus-prestero'" in msg and "X_uu" in msg
    assert _spec(tmp_path, text.replace('params = "sea-tuned"', 'params = "paper"'), plant=None).plant.coefficients \
        == ("X_u", "Y_v")  # the same names on the paper's plant are its coefficients


def test_a_currents_strength_is_dispersed_and_each_replicate_meets_its_own_current(tmp_path, monkeypatch):
    spec = _spec(tmp_path)
    assert spec.simulation.noise.is_zero  # without measurement noise too
    result, seen = _captured(monkeypatch, spec)
    assert seen["replicates"] == [0, 1, 2]
    base = spec.disturbances[0].current
    for d, row in zip(seen["disturbances"], result.rows):
        a = row["d1_amplitude_factor"]
        assert d.current.speed == pytest.approx(base.speed * a) and d.current.gm_std == pytest.approx(base.gm_std * a)
        assert d.current.direction == base.direction
    from bench.sim.currents import current_batch

    C = current_batch(seen["disturbances"], ["transit"] * 3, 20, 0.05, spec.simulation.seed, seen["replicates"])
    fluct = [C[i, :, 1] / (seen["disturbances"][i].current.speed or 1.0) for i in range(3)]
    assert not np.allclose(fluct[0], fluct[1]) and not np.allclose(fluct[1], fluct[2])  # three realisations


def test_the_sweeps_model_is_the_laws_nominal_model(tmp_path, monkeypatch):
    text = SWEEP.replace('params = "sea-tuned"', 'params = "sea-tuned"\nmodel = "remus-3dof:prestero2001"')
    spec = _spec(tmp_path, text)
    assert spec.model.name == "prestero2001"
    _, seen = _captured(monkeypatch, spec)
    assert seen["ctrl"].model.name == "prestero2001"
    assert spec.fingerprint("smc") != _spec(tmp_path).fingerprint("smc")  # another model: other chunks
    with pytest.raises(ScenarioError, match=r"field 'model': found 'nope', expected a parameter set of "
                                            r"'remus-prestero'"):
        _spec(tmp_path, text.replace("remus-3dof:prestero2001", "nope"))


def test_cases_of_different_lengths_share_a_sweep_each_run_its_own_length(tmp_path):
    for name, T in (("short", 1.0), ("long", 1.5)):
        (tmp_path / f"{name}.toml").write_text(
            f'id = "{name}"\nduration = {T}\ninitial_state = [0.0, 0.5, 0.0, 1.0, 0.0, 0.0]\n'
            '[reference]\nkind = "line"\nvx = 1.0\n')
    text = (SWEEP.replace('cases = ["transit"]', f'cases = ["{(tmp_path / "short.toml").as_posix()}", '
                                                 f'"{(tmp_path / "long.toml").as_posix()}"]')
            .replace("duration = 1.0\n", "").replace("chunk_size = 3", "chunk_size = 2")
            .replace('disturbances = ["current-varying"]', 'disturbances = ["none"]'))
    spec = _spec(tmp_path, text)
    jobs = sw.plan_jobs(spec)
    assert [[spec.cases[c].id for c, _, _ in j.cells] for j in jobs] == [["short", "short"], ["short"],
                                                                        ["long", "long"], ["long"]]
    assert spec.duration == 1.5
    rows = [row for j in jobs for row in sw.run_chunk(j).rows]
    assert {(r["case"], r["t_end"]) for r in rows} == {("short", 1.0), ("long", 1.5)}
    with pytest.raises(ScenarioError, match=r"field 'metrics.ss_window': found 1.2, expected at most the duration "
                                            r"\(1.0 s\)"):
        _spec(tmp_path, text.replace("ss_window = 0.5", "ss_window = 1.2"))
