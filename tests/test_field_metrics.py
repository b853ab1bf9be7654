"""The field's metrics (issue 13 section 3) against analytic traces."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench.analysis.metrics import METRIC_UNITS, path_errors, run_metrics


def _trace(t, x, y, psi, x_d, y_d):
    z = np.zeros_like(t)
    return {"t": t, "x": x, "y": y, "psi": psi, "u": z, "v": z, "r": z, "x_d": x_d, "y_d": y_d,
            "tau_u": z, "tau_r": z}


def test_path_frame_errors_on_a_diagonal_line():
    """Reference along 45 deg at sqrt(2) m/s (north-east in NED); the vehicle 0.3 m ahead and 0.2 m to starboard
    (south-east of the path; the left of the path in the paper's mirrored x-y plots), heading off by 0.1 rad."""
    t = np.linspace(0.0, 30.0, 3001)
    g = math.pi / 4
    x_d, y_d = t, t
    x = x_d + 0.3 * math.cos(g) - 0.2 * math.sin(g)
    y = y_d + 0.3 * math.sin(g) + 0.2 * math.cos(g)
    e_s, e_n, gam = path_errors(_trace(t, x, y, t * 0, x_d, y_d))
    np.testing.assert_allclose(e_s, 0.3, atol=1e-12)
    np.testing.assert_allclose(e_n, 0.2, atol=1e-12)
    np.testing.assert_allclose(gam, g, atol=1e-12)
    stats = {"tv_tau_u": 60.0, "tv_tau_r": 15.0, "control_steps": 30000}
    m = run_metrics(_trace(t, x, y, np.full_like(t, g + 0.1), x_d, y_d), stats, "ok", 30.0)
    assert m["ct_rms_error"] == pytest.approx(0.2) and m["ct_max_error"] == pytest.approx(0.2)
    assert m["at_rms_error"] == pytest.approx(0.3) and m["ss_at_max_error"] == pytest.approx(0.3)
    assert m["ss_heading_misalignment"] == pytest.approx(1 - math.cos(0.1))
    assert m["smooth_u"] == pytest.approx(2.0) and m["smooth_r"] == pytest.approx(0.5)  # N/s, N m/s over 30 s
    assert m["success"] == 1.0  # within the 1 m tube
    assert run_metrics(_trace(t, x, y, t * 0, x_d, y_d), stats, "ok", 30.0, tube=0.3)["success"] == 0.0  # e = 0.36 m
    assert run_metrics(_trace(t, x, y, t * 0, x_d, y_d), stats, "singular", 30.0)["success"] == 0.0


def test_path_frame_errors_on_the_circle():
    """On the unit circle a vehicle on a circle of radius 1.1 at the same angle: cross-track -0.1 m, no along-track."""
    t = np.linspace(0.0, 30.0, 3001)
    x_d, y_d = np.cos(t), np.sin(t)
    e_s, e_n, _ = path_errors(_trace(t, 1.1 * x_d, 1.1 * y_d, t, x_d, y_d))
    np.testing.assert_allclose(e_n, -0.1, atol=1e-5)  # outside a turn to starboard (NED): to port of the path
    np.testing.assert_allclose(e_s, 0.0, atol=1e-5)


def test_every_new_metric_has_a_unit():
    for k in ("ct_rms_error", "ss_at_max_error", "ss_heading_misalignment", "smooth_u", "smooth_r", "success",
              "compute_time_median", "compute_time_max"):
        assert METRIC_UNITS[k]
