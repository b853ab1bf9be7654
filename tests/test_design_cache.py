"""Expensive deterministic designs cached on disk (issue 13 section 2): the LQR's trims and gains."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

from bench.controllers.lqr import LQRGains, cached_design, design_cache_key, design_lqr
from bench.plants.remus import PAPER, PRESTERO2001

PROBE = """
import sys, json
import numpy as np
from bench import registry
from bench.controllers.lqr import LQRController
c = LQRController()
c.design(np.stack([registry.cases.get(n).coefficients() for n in ("line", "offset-line", "circle")], axis=1))
print(json.dumps({"control": "control" in sys.modules, "args": c.kernel_args().tolist()}))
"""


def _probe(env_cache) -> dict:
    import os

    env = dict(os.environ, AUV_BENCH_CACHE=str(env_cache))
    out = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, env=env, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_lqr_design_is_read_back_without_python_control(tmp_path):
    """Cold: python-control designs and the files are written; warm: the same gains, and `control` never imported."""
    cold = _probe(tmp_path)
    warm = _probe(tmp_path)
    assert cold["control"] is True and warm["control"] is False
    assert warm["args"] == cold["args"]  # bit for bit: JSON round-trips floats exactly
    assert len(list((tmp_path / "lqr").glob("*.json"))) == 3  # one per distinct (V, omega)


def test_cached_design_equals_the_design(tmp_path, monkeypatch):
    monkeypatch.setenv("AUV_BENCH_CACHE", str(tmp_path))
    fresh = design_lqr(1.0, 1.0)
    first = cached_design(1.0, 1.0)  # miss: designs and stores
    again = cached_design(1.0, 1.0)  # hit
    for a in (first, again):
        for name in ("trim_states", "trim_inputs", "A", "B", "Q", "R", "K", "poles"):
            np.testing.assert_array_equal(getattr(a, name), getattr(fresh, name))


def test_design_key_names_everything_the_design_depends_on(tmp_path, monkeypatch):
    monkeypatch.setenv("AUV_BENCH_CACHE", str(tmp_path))
    base = design_cache_key(1.0, 1.0, PAPER, LQRGains())
    assert base == design_cache_key(1.0, 1.0, PAPER, LQRGains())
    others = {design_cache_key(1.0, 0.0, PAPER, LQRGains()), design_cache_key(2.0, 1.0, PAPER, LQRGains()),
              design_cache_key(1.0, 1.0, PRESTERO2001, LQRGains()),
              design_cache_key(1.0, 1.0, PAPER, LQRGains(e_n_max=0.25))}
    assert base not in others and len(others) == 4


def test_a_damaged_cache_file_is_a_miss(tmp_path, monkeypatch):
    monkeypatch.setenv("AUV_BENCH_CACHE", str(tmp_path))
    path = tmp_path / "lqr" / f"{design_cache_key(1.0, 0.0, PAPER, LQRGains())}.json"
    path.parent.mkdir(parents=True)
    path.write_text("{not json")
    d = cached_design(1.0, 0.0)
    np.testing.assert_array_equal(d.K, design_lqr(1.0, 0.0).K)
    assert json.loads(path.read_text())["K"] == d.K.tolist()


PLANT_PROBE = """
import sys, json
import numpy as np
from bench import registry
from bench.control import RunContext
from bench.scenarios import SimSettings
from bench.scenarios.operation import load_actuators
from bench.controllers.lqr import LQRPlantController
plant = registry.plants.get("remus-prestero")
act = load_actuators("datasets/actuators/remus-prestero.toml")
c = LQRPlantController()
c.prepare(RunContext(plant, (plant.params(),), SimSettings(control_period=0.05, actuators=act), 0.05, 0.05))
from bench.scenarios.references import LineReference
line = LineReference(y0=5.0, vx=1.5)  # a straight line at cruise speed (the transit's first leg) and the loiter circle
c.design(np.stack([line.coefficients(), registry.cases.get("loiter").coefficients()], axis=1))
print(json.dumps({"control": "control" in sys.modules, "args": c.kernel_args().tolist(),
                  "on": c.config()["designed_on"]}))
"""


def test_lqr_design_on_the_plant_is_cached_too(tmp_path):
    """lqr-plant's design on remus-prestero (through its allocation, the actuators' authority) is cached on disk like
    the paper-form designs: warm, the same gains bit for bit and python-control never imported."""
    import os

    env = dict(os.environ, AUV_BENCH_CACHE=str(tmp_path))
    runs = [json.loads(subprocess.run([sys.executable, "-c", PLANT_PROBE], capture_output=True, text=True, env=env,
                                      check=True).stdout.strip().splitlines()[-1]) for _ in range(2)]
    cold, warm = runs
    assert cold["on"] == {"plant": "remus-prestero", "params": "sea-tuned"}
    assert cold["control"] is True and warm["control"] is False
    assert warm["args"] == cold["args"]
    assert len(list((tmp_path / "lqr").glob("*.json"))) == 2  # the line and the loiter: one design each


def test_plant_design_key_names_the_plant_its_parameters_and_the_actuator_limits():
    from dataclasses import replace

    from bench import registry
    from bench.scenarios.operation import load_actuators

    plant = registry.plants.get("remus-prestero")
    act = load_actuators("datasets/actuators/remus-prestero.toml")
    sea, theory = plant.params("sea-tuned"), plant.params("theoretical-drag")
    base = design_cache_key(1.5, 0.0, sea, LQRGains(), plant, act)
    assert base == design_cache_key(1.5, 0.0, sea, LQRGains(), plant, act)
    others = {design_cache_key(1.5, 0.0, theory, LQRGains(), plant, act),
              design_cache_key(1.5, 0.0, sea, LQRGains(), plant, replace(act, tau_r_max=0.1)),
              design_cache_key(1.5, 0.0, sea, LQRGains(), plant, None),
              design_cache_key(1.5, 0.1, sea, LQRGains(), plant, act),
              design_cache_key(1.5, 0.0, sea, LQRGains(tau_u_max=5.0), plant, act)}
    assert base not in others and len(others) == 5
    # the paper-form key is not a plant key: the plant's name and limits are part of the latter
    assert design_cache_key(1.5, 0.0, PAPER, LQRGains()) != design_cache_key(
        1.5, 0.0, PAPER, LQRGains(), registry.plants.get("remus-3dof"), None)
