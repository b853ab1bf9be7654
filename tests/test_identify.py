"""`bench identify` and the committed design model `remus-3dof:prestero-identified` (issue 17, section 2).

Oracles: on the plant `remus-3dof` itself (whose structure is the fitted one) the fit recovers the set it
flew, to rounding, whichever set that is; the committed set is what the command produces now; its held-out
residuals stay under the bounds stated here; bad input is a one-line error with nothing written.
"""

from __future__ import annotations

import math
import os
import tomllib
from pathlib import Path

import numpy as np
import pytest

from bench.cli import main
from bench.scenarios.suites import resolve_suite
from bench.studies import identify as ident
from bench.plants.remus import PAPER, PARAMETER_SETS, PRESTERO2001, SET_INFO, TOML_PATH, RemusParams, load_parameter_sets

ROOT = Path(__file__).resolve().parents[1]
COEFFS = ("m", "I_z", "X_u", "Y_v", "N_r", "X_udot", "Y_vdot", "N_rdot")


@pytest.mark.parametrize("true", [PAPER, PRESTERO2001], ids=lambda p: p.name)
def test_identify_on_the_paper_plant_recovers_the_set_it_flew(true):
    """The structure is exact there: the interval-averaged equations (exact differences, Simpson means of a
    200 Hz log) leave only the quadrature's error, so every coefficient comes back to ~1e-10."""
    res = ident.identify("remus-3dof", true.name, quick=True)
    for k in COEFFS:
        assert getattr(res.model, k) == pytest.approx(getattr(true, k), rel=1e-8, abs=1e-9), k
    for table in (res.fit_residuals, res.held_out_residuals):
        assert all(table[eq]["fraction"] < 1e-8 for eq in ident.EQUATIONS), table
    for sim in res.simulation.values():
        assert sim["u_rms"] < 1e-8 and sim["r_rms"] < 1e-8
    assert res.actuators == "none" and res.at_bound == []


def test_the_fit_is_linear_least_squares_of_the_structure():
    """On synthetic samples of the structure with a known theta the fit returns that theta (the rows are the
    three equations of eq (2)); the bounds keep the structure's signs when the data ask for a wrong one."""
    rng = np.random.default_rng(0)
    n = 400
    s = {k: rng.standard_normal(n) for k in ("du", "dv", "dr", "u", "v", "r", "vr", "ur", "uv")}
    theta = np.array([40.0, 70.0, 9.0, -3.0, -120.0, -15.0])
    m11, m22, m33, X_u, Y_v, N_r = theta
    s["tau_u"] = m11 * s["du"] - m22 * s["vr"] - X_u * s["u"]
    s["dv"] = (-m11 * s["ur"] + Y_v * s["v"]) / m22  # the sway equation has no input
    s["tau_r"] = m33 * s["dr"] - N_r * s["r"] - (m11 - m22) * s["uv"]
    np.testing.assert_allclose(ident.fit(s), theta, rtol=1e-9)
    s["tau_u"] = s["tau_u"] + 2.0 * X_u * s["u"]  # data of a surge "damping" +3 kg/s
    got = ident.fit(s)
    assert got[3] < 0 and got[0] >= ident.VEHICLE["m"]


COMMAND = "bench identify --plant remus-prestero --out plants/remus-3dof.toml"


@pytest.fixture(scope="module")
def rerun():
    """The committed set's command (:data:`COMMAND`), re-run now (its file written to a string)."""
    return ident.identify("remus-prestero", command=COMMAND)


def test_the_committed_set_is_what_the_command_produces_now(rerun, tmp_path):
    out = tmp_path / "remus-3dof.toml"
    out.write_text(ident.to_toml(rerun))
    sets, info = load_parameter_sets(out)
    new, old = sets["prestero-identified"], PARAMETER_SETS["prestero-identified"]
    for k in COEFFS:  # the manoeuvres and the fit are deterministic: only rounding may differ
        assert getattr(new, k) == pytest.approx(getattr(old, k), rel=1e-7, abs=1e-9), k
    committed = SET_INFO["prestero-identified"]
    assert committed["command"] == COMMAND and info["prestero-identified"]["command"] == COMMAND
    assert committed["plant"] == "remus-prestero" and committed["params"] == "sea-tuned"
    assert committed["actuators"] == "remus-prestero"  # the suite remus's actuators
    for label in ("fit", "held-out"):
        for eq in ident.EQUATIONS:
            assert committed["residuals"][label][eq]["rms"] == pytest.approx(
                info["prestero-identified"]["residuals"][label][eq]["rms"], rel=1e-6)
    assert committed["residuals"]["held-out"]["yaw"]["unit"] == "rad/s^2"


def test_the_committed_set_meets_its_held_out_bounds(rerun):
    """Bounds stated for the committed set on the held-out manoeuvres (never fitted):
    equation residuals under 0.03 m/s^2 (surge, sway) and 0.1 rad/s^2 (yaw); over 10 s windows a speed error
    under 0.1 m/s RMS and a yaw-rate error under 0.1 rad/s RMS; and the paper's Table 1, the design model it
    replaces, several times worse on speed and worse on yaw rate overall."""
    model = PARAMETER_SETS["prestero-identified"]
    held = {m.name: rerun.traces[m.name] for m in ident.MANOEUVRES if m.role == "held-out"}
    assert held and not set(held) & {m.name for m in ident.MANOEUVRES if m.role == "fit"}
    samples = ident._concat([ident.interval_samples(t) for t in held.values()])
    res = ident.residuals(ident.theta_of(model), samples)
    assert res["surge"]["rms"] < 0.03 and res["sway"]["rms"] < 0.03 and res["yaw"]["rms"] < 0.1, res
    sims = {k: ident.simulation_error(model, t) for k, t in held.items()}
    paper = {k: ident.simulation_error(PAPER, t) for k, t in held.items()}
    assert all(s["u_rms"] < 0.1 and s["r_rms"] < 0.1 for s in sims.values()), sims
    assert all(paper[k]["u_rms"] > 5 * sims[k]["u_rms"] for k in sims)
    assert sum(s["r_rms"] for s in sims.values()) < sum(s["r_rms"] for s in paper.values())


def test_the_rudder_diagnostic_is_the_allocation_s_inverse_once_settled(rerun):
    """At cruise with the command held (the servo settled) the fin makes the commanded moment to ~1 %; the
    side force that comes with it is Y_uudr / N_uudr = 9.64 / -6.15 N per N m (Prestero's fin constants)."""
    d = rerun.diagnostics
    assert d["rudder_moment_per_command"] == pytest.approx(1.0, abs=0.02)
    assert d["side_force_per_moment"] == pytest.approx(9.64 / -6.15, rel=1e-3)
    assert d["rudder_moment_per_command_all"] < d["rudder_moment_per_command"]  # the lag and the rate limit


def test_the_suite_remus_designs_on_the_identified_set_and_the_paper_suite_does_not():
    assert resolve_suite("remus").model == "remus-3dof:prestero-identified"
    assert resolve_suite("paper").model == "paper"
    p = PARAMETER_SETS["prestero-identified"]
    assert isinstance(p, RemusParams) and p.name == "prestero-identified"
    assert (p.m, p.I_z) == (30.48, 3.45)  # the vehicle's, known, not fitted


def test_the_set_file_is_package_data():
    with open(ROOT / "pyproject.toml", "rb") as fh:
        data = tomllib.load(fh)["tool"]["setuptools"]["package-data"]["bench.plants"]
    assert any(TOML_PATH.match(glob) for glob in data) and TOML_PATH.parent.name == "plants"


# ---------------------------------------------------------------------------
# strict reading of the set file
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("edit, message", [
    (lambda s: s.replace('X_u = { value', 'X_uu = { value', 1), "unknown coefficient 'X_uu'"),
    (lambda s: "\n".join(line for line in s.splitlines() if not line.startswith("N_r = ")),
     "missing coefficients: N_r"),
    (lambda s: s.replace('unit = "kg/s"', 'unit = "kg/m"', 1), "coefficient 'X_u.unit': found 'kg/m'"),
    (lambda s: _set_value(s, "Y_v", "nan"), "coefficient 'Y_v.value': found nan"),
    (lambda s: _set_value(s, "N_r", "0.5"), "plant parameter 'N_r': found 0.5, expected a negative number"),
    (lambda s: s.replace('plant = "remus-prestero"', 'plant = 3'), "field 'plant': found 3"),
    (lambda s: s.replace('[sets.prestero-identified]', '[sets.prestero-identified]\ncolour = "red"'),
     "unknown key 'colour'"),
])
def test_a_bad_set_file_is_a_one_line_error(tmp_path, edit, message):
    bad = tmp_path / "remus-3dof.toml"
    bad.write_text(edit(TOML_PATH.read_text()))
    with pytest.raises(ValueError) as exc:
        load_parameter_sets(bad)
    assert message in str(exc.value) and "\n" not in str(exc.value) and str(bad) in str(exc.value)


def _set_value(text: str, name: str, value: str) -> str:
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if line.startswith(f"{name} = {{ value = "):
            rest = line.split(",", 1)[1]
            lines[i] = f"{name} = {{ value = {value},{rest}"
    return "\n".join(lines)


# ---------------------------------------------------------------------------
# the command line's bad input
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("argv, message", [
    (["--plant", "nope"], "unknown plant 'nope'"),
    (["--plant", "remus-prestero", "--params", "nope"], "nope"),
    (["--plant", "remus-3dof", "--actuators", "nope"], "option '--actuators': found 'nope'"),
    (["--plant", "remus-3dof", "--name", "paper"], "option '--name': found 'paper'"),
    (["--plant", "remus-3dof", "--out", "{tmp}/no/such/folder/x.toml"], "option '--out'"),
    (["--plant", "remus-3dof", "--out", "{tmp}"], "option '--out'"),
    (["--plant", "remus-3dof", "--out", "{tmp}/a-file/x.toml"], "option '--out'"),
])
def test_bad_input_is_a_one_line_error_and_nothing_is_written(tmp_path, capsys, argv, message):
    (tmp_path / "a-file").write_text("")
    before = sorted(tmp_path.rglob("*"))
    code = main(["identify", *[a.replace("{tmp}", str(tmp_path)) for a in argv]])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("bench: error:") and err.count("\n") == 1 and message in err, err
    assert sorted(tmp_path.rglob("*")) == before


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_an_unwritable_out_folder_is_bad_input(tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        assert main(["identify", "--plant", "remus-3dof", "--quick", "--out", str(ro / "x.toml")]) == 2
        assert "option '--out'" in capsys.readouterr().err and not any(ro.iterdir())
    finally:
        ro.chmod(0o700)


def test_quick_identification_writes_a_file_the_plant_module_reads(tmp_path, capsys):
    out = tmp_path / "ident.toml"
    assert main(["identify", "--plant", "remus-3dof", "--quick", "--name", "oracle", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "held out" in printed and f"written: {out}" in printed
    sets, info = load_parameter_sets(out)
    assert sets["oracle"].N_rdot == pytest.approx(PAPER.N_rdot, rel=1e-8)
    assert info["oracle"]["command"] == f"bench identify --plant remus-3dof --quick --name oracle --out {out}"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary file left
    assert math.isfinite(info["oracle"]["residuals"]["fit"]["yaw"]["rms"])
