"""controllers/policy.py: the observation (analytic oracles), the .npz and ONNX formats, the law in the harness."""

from __future__ import annotations

import math

import numpy as np
import pytest

import bench
from bench import registry
from bench.control import RunContext, check_controller
from bench.errors import InputError
from bench.scenarios.references import reference_columns
from bench.controllers.policy import (PolicyController, file_sha256, load_policy, mlp_to_onnx, observation_names,
                                observe, save_npz)


CELL = dict(suite="remus", duration=3.0)


def _mlp(tmp_path, seed=0, hidden=(8, 8), name="m.npz", **kw):
    rng = np.random.default_rng(seed)
    sizes = (9 + 2 * len(kw.get("horizons", ())), *hidden, 2)
    W = [rng.normal(0, 0.5, (sizes[j + 1], sizes[j])) for j in range(len(sizes) - 1)]
    b = [rng.normal(0, 0.1, sizes[j + 1]) for j in range(len(sizes) - 1)]
    return save_npz(tmp_path / name, W, b, [10.0, 3.0], obs_scale=np.full(sizes[0], 3.0), **kw)


def test_registered_as_policy():
    assert registry.controllers.get("policy") is PolicyController


def test_observation_path_frame_errors():
    # reference heading north (gamma_p = 0) and east (pi/2); the vehicle 1 m ahead, 2 m to the left of north
    x = np.array([[11.0, 11.0], [22.0, 22.0], [0.3, 0.3], [1.4, 1.4], [0.1, 0.1], [0.02, 0.02]])
    ref = np.zeros((8, 2))
    ref[0], ref[1] = 10.0, 20.0
    ref[2:4, 0] = (1.5, 0.0)
    ref[2:4, 1] = (0.0, 2.0)
    o = observe(0.0, x, ref)
    np.testing.assert_allclose(o[0, :2], [1.0, 2.0])  # e_s = dx, e_n = dy
    np.testing.assert_allclose(o[1, :2], [2.0, -1.0])  # rotated by -pi/2
    np.testing.assert_allclose(o[:, 2], np.sin([0.3, 0.3 - math.pi / 2]))
    np.testing.assert_allclose(o[:, 7], [1.5, 2.0])
    assert o.shape == (2, len(observation_names()))


def test_observation_turn_rate_and_preview_of_a_circle():
    from bench import registry as r

    case = r.cases.get("circle")
    R = reference_columns([case.coefficients()])
    from bench.scenarios.references import reference_kernel

    t, h = 3.0, 2.0
    ref = np.array(reference_kernel(t, *R)).reshape(8, 1)
    x = np.zeros((6, 1))
    x[0], x[1] = ref[0], ref[1]  # on the reference
    o = observe(t, x, ref, R, horizons=(h,))
    U = math.hypot(ref[2, 0], ref[3, 0])
    omega = (ref[2, 0] * ref[5, 0] - ref[3, 0] * ref[4, 0]) / U ** 2
    assert o[0, 8] == pytest.approx(omega)
    # a circle of radius U/|omega|: the chord to t + h has length 2 (U/|omega|) sin(|omega| h / 2)
    chord = 2 * U / abs(omega) * math.sin(abs(omega) * h / 2)
    assert math.hypot(o[0, 9], o[0, 10]) == pytest.approx(chord, rel=1e-9)
    assert o[0, 9] > 0  # ahead along the track


def test_npz_and_onnx_give_the_same_actions(tmp_path):
    pytest.importorskip("onnxruntime")
    pytest.importorskip("onnx")
    path = _mlp(tmp_path)
    npz = load_policy(path)
    onnx = load_policy(mlp_to_onnx(npz, tmp_path / "m.onnx"))
    obs = np.random.default_rng(1).normal(0, 3, (50, 9))
    a, b = npz(obs), onnx(obs)
    assert np.all(np.abs(a) <= 1) and np.ptp(a) > 0.5
    np.testing.assert_allclose(a, b, atol=1e-5)  # float32
    np.testing.assert_array_equal(onnx.action_scale, npz.action_scale)


def test_the_law_runs_both_formats_in_the_harness(tmp_path):
    pytest.importorskip("onnxruntime")
    path = _mlp(tmp_path)
    onnx_path = mlp_to_onnx(load_policy(path), tmp_path / "m.onnx")
    runs = [bench.run("policy", "transit", "current-0.3", gains={"policy": {"file": str(p)}}, **CELL)
            for p in (path, onnx_path)]
    assert [r.status for r in runs] == ["ok", "ok"]
    np.testing.assert_allclose(runs[0].trace["tau_r_cmd"], runs[1].trace["tau_r_cmd"], atol=1e-3 * 3.0)
    cfg = runs[0].config["controller"]
    assert cfg["policy"]["sha256"] == file_sha256(path) and cfg["policy"]["kind"] == "npz"
    assert runs[1].config["controller"]["policy"]["kind"] == "onnx"
    # the command is the policy's action times the file's scale, at most the scale
    assert np.max(np.abs(runs[0].trace["tau_u_cmd"])) <= 10.0 and np.max(np.abs(runs[0].trace["tau_r_cmd"])) <= 3.0


def test_a_gains_file_names_the_policy_relative_to_itself(tmp_path):
    _mlp(tmp_path, name="p.npz")
    (tmp_path / "p.toml").write_text('controller = "policy"\n[gains]\nfile = "p.npz"\n')
    run = bench.run("policy", "transit", "none", gains=str(tmp_path / "p.toml"), **CELL)
    assert run.status == "ok"
    assert run.config["controller"]["policy"]["file"] == str(tmp_path / "p.npz")


def test_sample_period_and_preview_from_the_file(tmp_path):
    path = _mlp(tmp_path, sample_period=0.1, horizons=(1.0, 2.5))
    law = PolicyController(file=str(path))
    assert law.sample_period == 0.1 and law.information.preview == 2.5 and law.information.model == "none"
    run = bench.run("policy", "transit", "none", gains={"policy": {"file": str(path)}}, **CELL)
    cmd = run.trace["tau_r_cmd"].to_numpy()
    # held over two control periods of 0.05 s, changing at the law's samples
    assert len(cmd) == 61 and np.all(cmd[0:60:2] == cmd[1:60:2]) and np.any(cmd[1:60:2] != cmd[2:61:2])
    assert run.config["sample_period"] == pytest.approx(0.1)


def test_zero_policy_and_check_controller(tmp_path):
    law = PolicyController()
    plant = registry.plants.get("remus-prestero")
    from bench.scenarios.settings import SimSettings

    check_controller(law, context=RunContext(plant, (plant.params(),) * 3, SimSettings(), 0.05, 0.05))
    check_controller(PolicyController(file=str(_mlp(tmp_path))))
    run = bench.run("policy", "transit", "none", **CELL)
    assert np.all(run.trace["tau_u_cmd"] == 0) and np.all(run.trace["tau_r_cmd"] == 0)


@pytest.mark.parametrize("content, match", [
    (None, "expected an existing .npz or .onnx policy file"),
    (b"not a policy", "expected a .npz or .onnx file"),
])
def test_bad_policy_file_is_a_one_line_input_error(tmp_path, content, match):
    path = tmp_path / ("missing.npz" if content is None else "p.txt")
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(InputError, match=match) as err:
        bench.run("policy", "transit", "none", gains={"policy": {"file": str(path)}}, **CELL)
    assert "\n" not in str(err.value) and "file" in str(err.value)


def test_wrong_input_size_is_refused(tmp_path):
    path = save_npz(tmp_path / "w.npz", [np.zeros((2, 5))], [np.zeros(2)], [1.0, 1.0])
    with pytest.raises(ValueError, match="takes 5 inputs, expected 9"):
        load_policy(path)


def test_the_shipped_example_policy(tmp_path):
    # examples/policy: the ONNX file is the .npz policy's function, the gains file names it, it flies transit
    from pathlib import Path

    pytest.importorskip("onnxruntime")
    from bench.scenarios.gains import load_gains

    here = Path(__file__).resolve().parents[1] / "examples" / "policy"
    npz, onnx = load_policy(here / "transit.npz"), load_policy(here / "transit.onnx")
    obs = np.random.default_rng(2).normal(0, 2, (64, 9))
    np.testing.assert_allclose(npz(obs), onnx(obs), atol=1e-5)
    name, gains = load_gains(here / "transit.toml")
    assert name == "policy" and Path(gains["file"]) == here / "transit.npz"
    run = bench.run("policy", "transit", "current-0.3", suite="remus", gains=str(here / "transit.toml"))
    assert run.status == "ok" and run.metrics["ss_ct_rms_error"] < 1.0  # the zero policy loses the line
    # trained on the mission with its U-turn, it holds the path through it (1.6 m measured; 5.7 m for the
    # policy trained on the straight transit before the turn): the whole mission, the turn included
    assert run.metrics["path_ct_max_error"] < 3.0


def test_a_suite_of_every_law_runs_policy_only_where_it_is_named():
    # a policy is nothing without its file: `bench run --all` (the paper suite lists no controllers) leaves it
    # out; named, it runs (bench.control.Controller.every_suite)
    from bench import registry
    from bench.studies.matrix import plan_runs

    if "policy" not in registry.controllers:
        registry.controllers.register("policy", PolicyController)
    every = [c.name for c in plan_runs(all=True).controllers]
    assert "policy" not in every and {"smc", "lqr", "nmpc"} <= set(every)
    assert [c.name for c in plan_runs(all=True, controllers="policy").controllers] == ["policy"]
