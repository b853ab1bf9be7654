"""The LQI (integral action on the path-frame position errors) and the LQR's information (issue 17, sections 2-3).

Designs are cached on disk (:func:`bench.control.cache_dir`), so a warm run of this file imports python-control
only where a test builds a system itself.
"""

from __future__ import annotations

import numpy as np
import pytest

from bench import registry
from bench.control import RunContext
from bench.scenarios import SimSettings
from bench.scenarios.gains import load_gains
from bench.scenarios.operation import load_actuators
from bench.scenarios.references import Case, LineReference
from bench.sim.harness import simulate_batch
from bench.controllers.lqi import LQIController, LQIGains, design_lqi, lqi_law
from bench.controllers.lqr import LQRController, LQRPlantController, error_dynamics, error_system, find_trim
from bench.plants.remus import PAPER, PARAMETER_SETS

IDENTIFIED = PARAMETER_SETS["prestero-identified"]
#: REMUS-scale gains: the file the suite remus is to name for lqi.
REMUS_GAINS = LQIGains(**load_gains("datasets/gains/lqi-remus.toml")[1])
#: A straight REMUS leg: north at cruise speed (1.5 m/s), 5 m to starboard of the start (the first leg of the
#: mission transit, which then turns: a line has one design, the mission a schedule).
REMUS_LINE = Case(id="remus-line", duration=80.0, initial_state=(0.0, 0.0, 0.0, 1.5, 0.0, 0.0),
                  reference=LineReference(y0=5.0, vx=1.5))
#: (case, model, gains): the paper's line and circle, a REMUS line on the suite remus's design model.
DESIGNS = [("line", PAPER, LQIGains()), ("circle", PAPER, LQIGains()), ("remus-line", IDENTIFIED, REMUS_GAINS)]


def _reference(case: str) -> np.ndarray:
    return (REMUS_LINE if case == "remus-line" else registry.cases.get(case)).coefficients()[:, None]


def _closed_loop(case, model, gains):
    """The path-frame error system of :func:`bench.controllers.lqr.error_system` (built on :func:`bench.plants.remus.as_iosys`)
    closed by the kernel :func:`bench.controllers.lqi.lqi_law` itself: states ``(e_s, e_n, theta, u, v, r, z_s, z_n)``.

    The reference sample is taken at the origin with its tangent along x (the path frame is then the earth frame):
    ``(x_d, y_d) = 0``, velocity ``(V, 0)``, acceleration ``(0, V omega)``, jerk ``(-V omega^2, 0)``. Returns the
    system, its equilibrium (the trim, ``z = 0``) and the LQI design.
    """
    import control

    ctrl = LQIController(model=model, gains=gains)
    ctrl.design(_reference(case))
    (design,) = ctrl.designs()
    args = ctrl.kernel_args()[:, 0]
    V, w = design.speed, design.turn_rate
    sys_e = error_system(V, w, model)
    ref = (0.0, 0.0, V, 0.0, 0.0, V * w, -V * w * w, 0.0)

    def updfcn(t, X, _u, params):
        e_s, e_n, theta, u, v, r, z_s, z_n = X
        out = lqi_law(e_s, e_n, theta, u, v, r, z_s, z_n, *ref, *args)
        xi_dot = error_dynamics(t, X[:6], (out[0], out[1]), params)
        return np.concatenate([xi_dot, [out[2], out[3]]])

    sys = control.nlsys(updfcn, None, states=8, inputs=0, outputs=0, params=sys_e.params)
    return sys, np.concatenate([design.trim_states, [0.0, 0.0]]), design


@pytest.mark.parametrize("case, model, gains", DESIGNS)
def test_the_augmented_error_system_is_stabilisable(case, model, gains):
    """PBH: ``rank [A_a - lambda I, B_a] = 8`` at every eigenvalue of the augmented system with Re >= 0 (the two
    integrators' zeros among them): the integral of ``(e_s, e_n)`` is reachable through ``(tau_u, tau_r)``."""
    _, _, d = _closed_loop(case, model, gains)
    A_a = np.zeros((8, 8))
    A_a[:6, :6] = d.A
    A_a[6:, :2] = np.eye(2)
    B_a = np.vstack([d.B, np.zeros((2, 2))])
    unstable = [lam for lam in np.linalg.eigvals(A_a) if lam.real >= -1e-9]
    assert len(unstable) >= 2  # at least the two integrators
    for lam in unstable:
        assert np.linalg.matrix_rank(np.hstack([A_a - lam * np.eye(8), B_a]), tol=1e-8) == 8
    assert d.K.shape == (2, 8) and np.all(np.linalg.eigvals(A_a - B_a @ d.K).real < 0)


@pytest.mark.parametrize("case, model, gains", DESIGNS)
def test_the_closed_loop_linearisation_through_the_kernel_is_hurwitz(case, model, gains):
    """control.linearize of the plant's error system closed by lqi_law at the trim: Hurwitz, with the design's poles
    (the anti-windup gate is 1 and flat there, so the kernel is the linear design to first order)."""
    import control

    sys, xeq, d = _closed_loop(case, model, gains)
    assert np.max(np.abs(sys.updfcn(0.0, xeq, np.zeros(0), sys.params))) < 1e-9  # the trim: an equilibrium
    lin = control.linearize(sys, xeq, np.zeros(0))
    poles = np.linalg.eigvals(lin.A)
    assert poles.real.max() < -0.1
    np.testing.assert_allclose(np.sort_complex(poles), np.sort_complex(d.poles), rtol=1e-4, atol=1e-5)


def _paper_run(law, case="line", disturbance="constant"):
    (run,) = simulate_batch(law, [registry.cases.get(case)], [registry.disturbances.get(disturbance)],
                            settings=SimSettings())
    assert run.status == "ok"
    return run


def test_the_integral_removes_the_constant_disturbance_on_the_paper_line():
    """Eq (37) on the paper's line: lqr keeps a steady offset (> 0.1 m), lqi removes it (< 1 cm over the last
    10 s), and at its equilibrium the integral supplies exactly the force and moment that cancel the disturbance:
    ``tau - tau_0 = -(d_1 / M_1, d_2 / M_3)`` (eq (2): ``u' = M_1 (.. + tau_u) + d_1``)."""
    lqi, lqr = _paper_run(LQIController()), _paper_run(LQRController())
    last = lambda run: run.trace["t"] >= run.trace["t"][-1] - 10.0  # noqa: E731
    err = lambda run: np.hypot(run.trace["x"] - run.trace["x_d"], run.trace["y"] - run.trace["y_d"])  # noqa: E731
    assert np.sqrt(np.mean(err(lqr)[last(lqr)] ** 2)) > 0.1
    assert np.sqrt(np.mean(err(lqi)[last(lqi)] ** 2)) < 0.01
    d = registry.disturbances.get("constant").evaluate(30.0)  # (d_1, d_2) = (0.2 m/s^2, 0.15 rad/s^2)
    trim = lqi.config["controller"]["designs"][0]["trim"]
    tau_u, tau_r = lqi.trace["tau_u"][-1], lqi.trace["tau_r"][-1]
    assert tau_u - trim["tau_u0"] == pytest.approx(-d[0] / PAPER.M_1, rel=2e-3)
    assert tau_r - trim["tau_r0"] == pytest.approx(-d[1] / PAPER.M_3, rel=2e-3)


def test_information_lqr_is_nominal_lqr_plant_is_the_plant_and_lqi_is_nominal():
    get = registry.controllers.get
    assert get("lqr") is LQRController and get("lqr-plant") is LQRPlantController and get("lqi") is LQIController
    assert LQRController.information.model == "nominal" and LQRPlantController.information.model == "plant"
    for cls in (LQRController, LQRPlantController, LQIController):
        i = cls.information
        assert (i.velocity, i.current, i.preview) == ("ground", "unknown", 0.0)
    assert LQIController.information.model == "nominal"
    assert LQRPlantController.Gains is LQRController.Gains  # same gains, only the design model differs


def _designed(cls, model, plant_name, params_name, actuators=None, case="remus-line"):
    plant = registry.plants.get(plant_name)
    params = plant.params(params_name)
    ctrl = cls(model=model)
    settings = SimSettings(control_period=0.05, actuators=actuators) if actuators is not None else SimSettings()
    ctrl.prepare(RunContext(plant, (params,), settings, settings.control_period, settings.control_period))
    ctrl.design(_reference(case))
    return ctrl


def test_on_the_suite_remus_lqr_designs_on_the_design_model_and_lqr_plant_on_the_plant():
    act = load_actuators("datasets/actuators/remus-prestero.toml")
    lqr = _designed(LQRController, IDENTIFIED, "remus-prestero", "sea-tuned", act)
    plant = _designed(LQRPlantController, IDENTIFIED, "remus-prestero", "sea-tuned", act)
    assert "designed_on" not in lqr.config() and plant.config()["designed_on"] == {"plant": "remus-prestero",
                                                                                 "params": "sea-tuned"}
    # lqr's trim is the identified model's: X_u u_0 + tau_u0 = 0 (eq (2) on a line), not the plant's quadratic drag
    trim = lqr.designs()[0].trim
    assert trim["tau_u0"] == pytest.approx(-IDENTIFIED.X_u * 1.5, rel=1e-9)
    assert not np.allclose(lqr.kernel_args(), plant.kernel_args())


def test_on_the_paper_suite_lqr_and_lqr_plant_design_alike():
    """The paper's model is its plant: the two variants' designs are equal, bit for bit."""
    for case in ("line", "circle"):
        a = _designed(LQRController, PAPER, "remus-3dof", "paper", case=case)
        b = _designed(LQRPlantController, PAPER, "remus-3dof", "paper", case=case)
        np.testing.assert_array_equal(a.kernel_args(), b.kernel_args())
        assert b.config()["designed_on"] == {"plant": "remus-3dof", "params": "paper"}


def test_lqr_plant_on_a_mismatched_3dof_plant_designs_on_the_true_coefficients():
    """The suite realistic (plant prestero2001, model paper): lqr designs on the paper's Table 1, lqr-plant on the
    run's true set, exactly as lqr would on that model."""
    true = PARAMETER_SETS["prestero2001"]
    plant = _designed(LQRPlantController, PAPER, "remus-3dof", "prestero2001", case="circle")
    nominal = _designed(LQRController, PAPER, "remus-3dof", "prestero2001", case="circle")
    on_true = _designed(LQRController, true, "remus-3dof", "prestero2001", case="circle")
    np.testing.assert_array_equal(plant.kernel_args(), on_true.kernel_args())
    assert not np.array_equal(plant.kernel_args(), nominal.kernel_args())


def test_lqi_gains_map_back_from_the_logged_diagonals():
    """The logged Q_diag has 8 entries (the integrals' last); gains_from_table maps them back to the maxima."""
    g = LQIGains(z_s_max=4.0, e_n_max=0.25)
    q = np.diag(g.Q).tolist()
    assert len(q) == 8 and q[-2] == pytest.approx(1 / 16) and q[1] == pytest.approx(16.0)
    back = LQIController.gains_from_table({"Q_diag": q})
    assert back["z_s_max"] == pytest.approx(4.0) and back["e_n_max"] == pytest.approx(0.25)
    with pytest.raises(ValueError, match="Q_diag"):
        LQIController.gains_from_table({"Q_diag": q[:6]})
    with pytest.raises(ValueError, match="z_lim"):
        LQIGains(z_lim=-1.0)


def test_design_lqi_contains_the_lqr_error_system():
    """The augmented design linearises the same error system as lqr (same A, B, trim) and only adds K_z."""
    from bench.controllers.lqr import design_lqr

    a, b = design_lqr(1.0, 0.0), design_lqi(1.0, 0.0)
    np.testing.assert_array_equal(a.A, b.A)
    np.testing.assert_array_equal(a.B, b.B)
    np.testing.assert_array_equal(a.trim_states, b.trim_states)
    assert b.K_z.shape == (2, 2) and np.all(np.abs(np.diag(b.K_z)) > 0)


def test_the_scheduled_kernel_interpolates_the_integral_gains_too():
    """A batch that mixes a line with a figure eight gives the line as a schedule of equal points: lqi_law's
    interpolated K_z (and lqr_law's trim and K_x) return the fixed design's law to rounding, with z != 0."""
    line = _reference("line")
    fixed = LQIController()
    fixed.design(line)
    mixed = LQIController()
    mixed.design(np.concatenate([line, _reference("figure-eight")], axis=1))
    assert fixed.kernel_args().shape[0] == 30 + 18 and mixed.kernel_args().shape[0] == 30 + 1 + 19 * 7
    rng = np.random.default_rng(1)
    state = (0.3, -0.2, 0.9, 1.2, 0.1, -0.05)  # x, y, psi, u, v, r near the line's start
    ref = (0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0)  # the line's sample at t = 0
    for z in rng.normal(0.0, 0.5, (5, 2)):
        a = lqi_law(*state, *z, *ref, *fixed.kernel_args()[:, 0])
        b = lqi_law(*state, *z, *ref, *mixed.kernel_args()[:, 0])
        np.testing.assert_allclose(np.array(b[:12], dtype=float), np.array(a[:12], dtype=float), rtol=1e-9,
                                   atol=1e-9)
    k_z = fixed.designs()[0].K_z
    z = np.array([0.4, -0.3])
    t0 = lqi_law(*state, 0.0, 0.0, *ref, *fixed.kernel_args()[:, 0])
    t1 = lqi_law(*state, *z, *ref, *fixed.kernel_args()[:, 0])
    np.testing.assert_allclose([t1[0] - t0[0], t1[1] - t0[1]], -k_z @ z, rtol=1e-12)  # (LQI 1)


def test_the_anti_windup_throttles_far_from_the_path_and_clamps():
    """(LQI 2): rate e / (1 + |e|^2 / e_int^2) per axis; no outward integration beyond z_lim."""
    c = LQIController(gains=LQIGains(e_int=0.5, z_lim=1.0))
    c.design(_reference("line"))
    args = c.kernel_args()[:, 0]
    ref = (0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0)  # the line at 45 deg: e_s = (x + y) / sqrt 2
    out = lqi_law(0.3, 0.1, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, *ref, *args)
    e_s, e_n = out[8], out[9]
    w = 1.0 / (1.0 + (e_s**2 + e_n**2) / 0.25)
    assert (out[2], out[3]) == pytest.approx((w * e_s, w * e_n), rel=1e-12)
    out = lqi_law(0.3, 0.1, 0.0, 1.0, 0.0, 0.0, 1.0 * np.sign(e_s), -1.0 * np.sign(e_n), *ref, *args)
    assert out[2] == 0.0 and out[3] == pytest.approx(w * e_n, rel=1e-12)  # z_s at the clamp: held; z_n: back
