"""A trained policy as a law: ``policy`` runs a policy file in the harness like any other law.

The policy maps the *observation* (:func:`observe`, what the law sees at a
sample; the same function :mod:`bench.gym` gives an agent) to an *action*
``a`` in ``[-1, 1]^2``, the command normalised to the action scale ``s``
stored in the file: ``tau_u = a_u s_u`` (N), ``tau_r = a_r s_r`` (N m).

Observation at a sample ``t`` (one row per batch element, SI units), in the
path frame of the reference at ``t``, ``gamma_p = atan2(y_d', x_d')``:

====  ==================  =======  ============================================================
 i    name                unit     definition
====  ==================  =======  ============================================================
 0    ``e_s``             m        along-track error, ``cos g (x - x_d) + sin g (y - y_d)``
 1    ``e_n``             m        cross-track error, ``-sin g (x - x_d) + cos g (y - y_d)``
 2    ``sin_e_psi``       1        ``sin(psi - gamma_p)``
 3    ``cos_e_psi``       1        ``cos(psi - gamma_p)``
 4-6  ``u, v, r``         m/s,     the measured velocities (over ground, the law's information
                          rad/s    contract: ``velocity = "ground"``)
 7    ``U_d``             m/s      the reference speed ``|(x_d', y_d')|``
 8    ``gamma_p_dot``     rad/s    the reference's turn rate ``(x_d' y_d'' - y_d' x_d'') / U_d^2``
 9+   ``p_j_s, p_j_n``    m        preview: the reference at ``t + h_j`` minus the measured
                                   position, in the path frame at ``t`` (one pair per horizon
                                   ``h_j`` of the file, s; the law declares ``preview = max h_j``)
====  ==================  =======  ============================================================

(the path-frame errors are the benchmark's ``ct``/``at`` errors, :mod:`bench.sim.engine`;
``sin/cos`` of the heading error avoid its wrap at +-pi.)

Policy files
------------
* ``.npz`` (no dependency): a multilayer perceptron ``y_0 = (o - obs_mean) / obs_scale``,
  ``y_{l+1} = act(W_l y_l + b_l)`` (``act`` = ``activation``, ``tanh`` or ``relu``, on the
  hidden layers), ``a = tanh(W_L y_L + b_L)``; arrays ``W0, b0, ..., obs_mean, obs_scale,
  action_scale`` (2,), ``horizons`` (k,) s, ``sample_period`` (s, NaN: the control period),
  ``activation``. :func:`save_npz` writes one; :func:`mlp_to_onnx` exports it to ONNX.
* ``.onnx`` (onnxruntime): a graph from ``obs`` (B, n_obs) float32 to (B, 2) in
  ``[-1, 1]`` (clipped), with the metadata property ``auv_bench`` holding JSON
  ``{"action_scale": [s_u, s_r], "horizons": [...], "sample_period": s or null}``.

The law: no model (``information.model = "none"``), no integrator states; batched
evaluation (one matrix product, or one onnxruntime call, per sample for the whole batch),
run by the harness's hybrid loop (the plant compiled, the policy in Python). Without a
``file`` it is the zero policy (commands 0: what an untrained policy does).
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from bench.control import Controller, ControlOutput, Information
from bench.registry import controllers
from bench.scenarios.references import reference_kernel

__all__ = ["BASE_OBSERVATION", "MLPPolicy", "OnnxPolicy", "PolicyController", "PolicyGains", "ZeroPolicy",
           "file_sha256", "load_policy", "mlp_to_onnx", "observation_names", "observation_units", "observe",
           "save_npz"]

#: The observation's first columns (the preview's pairs follow), and their units.
BASE_OBSERVATION = ("e_s", "e_n", "sin_e_psi", "cos_e_psi", "u", "v", "r", "U_d", "gamma_p_dot")
_UNITS = ("m", "m", "1", "1", "m/s", "m/s", "rad/s", "m/s", "rad/s")
#: The policy's information contract (``preview`` set per file from its horizons).
POLICY_INFORMATION = Information(model="none", velocity="ground", current="unknown", preview=0.0)


def observation_names(horizons=()) -> tuple[str, ...]:
    return BASE_OBSERVATION + tuple(f"p{j}_{c}" for j in range(len(horizons)) for c in ("s", "n"))


def observation_units(horizons=()) -> tuple[str, ...]:
    return _UNITS + ("m",) * (2 * len(horizons))


def observe(t: float, x: np.ndarray, ref: np.ndarray, R: np.ndarray | None = None, horizons=()) -> np.ndarray:
    """The observation (B, 9 + 2 k) at ``t`` from the measured state ``x`` (6, B) and the reference sample
    ``ref`` (8, B); ``R`` the reference coefficients (n_ref, B), needed for a preview (``horizons``, s)."""
    x = np.asarray(x, dtype=float)
    ref = np.asarray(ref, dtype=float)
    B = x.shape[1]
    ref = np.broadcast_to(ref.reshape(8, -1), (8, B))
    g = np.arctan2(ref[3], ref[2])
    cg, sg = np.cos(g), np.sin(g)
    dx, dy = x[0] - ref[0], x[1] - ref[1]
    U2 = ref[2] ** 2 + ref[3] ** 2
    with np.errstate(invalid="ignore", divide="ignore"):
        gdot = np.where(U2 > 1e-12, (ref[2] * ref[5] - ref[3] * ref[4]) / np.where(U2 > 1e-12, U2, 1.0), 0.0)
    cols = [cg * dx + sg * dy, -sg * dx + cg * dy, np.sin(x[2] - g), np.cos(x[2] - g), x[3], x[4], x[5],
            np.sqrt(U2), gdot]
    for h in horizons:
        if R is None:
            raise ValueError("observe: a preview needs the reference coefficients R")
        p = np.broadcast_to(np.asarray(reference_kernel(t + float(h), *np.asarray(R, dtype=float)),
                                       dtype=float)[:2].reshape(2, -1), (2, B))
        px, py = p[0] - x[0], p[1] - x[1]
        cols += [cg * px + sg * py, -sg * px + cg * py]
    return np.ascontiguousarray(np.stack([np.broadcast_to(c, (B,)) for c in cols], axis=1))


def file_sha256(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


class ZeroPolicy:
    """Commands zero (the law without a file)."""

    horizons: tuple[float, ...] = ()
    sample_period: float | None = None
    action_scale = np.array([1.0, 1.0])
    kind = "zero"

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return np.zeros((obs.shape[0], 2))


@dataclass
class MLPPolicy:
    """The ``.npz`` policy (module docstring): weights ``W`` (out, in), biases ``b``, per layer."""

    W: list[np.ndarray]
    b: list[np.ndarray]
    obs_mean: np.ndarray
    obs_scale: np.ndarray
    action_scale: np.ndarray  #: (2,) N, N m
    horizons: tuple[float, ...] = ()
    sample_period: float | None = None
    activation: str = "tanh"
    kind: ClassVar[str] = "npz"

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        y = (np.asarray(obs, dtype=float) - self.obs_mean) / self.obs_scale
        act = np.tanh if self.activation == "tanh" else (lambda v: np.maximum(v, 0.0))
        for j, (W, b) in enumerate(zip(self.W, self.b)):
            y = y @ W.T + b
            y = np.tanh(y) if j == len(self.W) - 1 else act(y)
        return y


class OnnxPolicy:
    """An ONNX policy through onnxruntime (module docstring)."""

    kind = "onnx"

    def __init__(self, path: Path):
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = opts.inter_op_num_threads = 1
        self.session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        self.input = self.session.get_inputs()[0].name
        meta = self.session.get_modelmeta().custom_metadata_map.get("auv_bench")
        if meta is None:
            raise ValueError(f"policy file {path}: metadata 'auv_bench' missing, expected JSON with action_scale, "
                             "horizons, sample_period")
        spec = json.loads(meta)
        self.action_scale = np.asarray(spec["action_scale"], dtype=float)
        self.horizons = tuple(float(h) for h in spec.get("horizons", ()))
        sp = spec.get("sample_period")
        self.sample_period = None if sp is None else float(sp)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        out = self.session.run(None, {self.input: np.asarray(obs, dtype=np.float32)})[0]
        return np.clip(np.asarray(out, dtype=float).reshape(len(obs), 2), -1.0, 1.0)


def save_npz(path: str | Path, W, b, action_scale, obs_mean=None, obs_scale=None, horizons=(),
              sample_period: float | None = None, activation: str = "tanh") -> Path:
    """Write an ``.npz`` policy atomically (the arrays of the module docstring); returns the path."""
    import io
    import os

    path = Path(path)
    n_in = np.asarray(W[0]).shape[1]
    arrays: dict[str, Any] = {f"W{j}": np.asarray(w, dtype=float) for j, w in enumerate(W)}
    arrays |= {f"b{j}": np.asarray(v, dtype=float) for j, v in enumerate(b)}
    arrays["obs_mean"] = np.zeros(n_in) if obs_mean is None else np.asarray(obs_mean, dtype=float)
    arrays["obs_scale"] = np.ones(n_in) if obs_scale is None else np.asarray(obs_scale, dtype=float)
    arrays["action_scale"] = np.asarray(action_scale, dtype=float)
    arrays["horizons"] = np.asarray(horizons, dtype=float)
    arrays["sample_period"] = np.array(np.nan if sample_period is None else float(sample_period))
    arrays["activation"] = np.array(activation)
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_bytes(buf.getvalue())
    os.replace(tmp, path)
    return path


def _load_npz(path: Path) -> MLPPolicy:
    with np.load(path, allow_pickle=False) as f:
        n = sum(1 for k in f.files if k.startswith("W"))
        if n == 0:
            raise ValueError(f"policy file {path}: no layer W0, expected arrays W0, b0, ... (bench.controllers.policy)")
        W = [np.asarray(f[f"W{j}"], dtype=float) for j in range(n)]
        b = [np.asarray(f[f"b{j}"], dtype=float) for j in range(n)]
        sp = float(f["sample_period"]) if "sample_period" in f.files else math.nan
        pol = MLPPolicy(W, b, np.asarray(f["obs_mean"], float) if "obs_mean" in f.files else np.zeros(W[0].shape[1]),
                        np.asarray(f["obs_scale"], float) if "obs_scale" in f.files else np.ones(W[0].shape[1]),
                        np.asarray(f["action_scale"], float),
                        tuple(float(h) for h in f["horizons"]) if "horizons" in f.files else (),
                        None if math.isnan(sp) else sp,
                        str(f["activation"]) if "activation" in f.files else "tanh")
    if W[-1].shape[0] != 2:
        raise ValueError(f"policy file {path}: last layer has {W[-1].shape[0]} outputs, expected 2 (a_u, a_r)")
    return pol


def load_policy(path: str | Path):
    """The policy in ``path`` (``.npz`` or ``.onnx``); ``ValueError`` (one line) on a bad file."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"gain 'file': found '{path}', expected an existing .npz or .onnx policy file")
    if path.suffix == ".npz":
        pol = _load_npz(path)
    elif path.suffix == ".onnx":
        pol = OnnxPolicy(path)
    else:
        raise ValueError(f"gain 'file': found '{path}' (suffix '{path.suffix}'), expected a .npz or .onnx file")
    n_obs = len(observation_names(pol.horizons))
    if isinstance(pol, MLPPolicy) and pol.W[0].shape[1] != n_obs:
        raise ValueError(f"policy file {path}: first layer takes {pol.W[0].shape[1]} inputs, expected {n_obs} "
                         f"(the observation with {len(pol.horizons)} preview horizons)")
    s = np.asarray(pol.action_scale, dtype=float)
    if s.shape != (2,) or not np.all(np.isfinite(s)) or np.any(s <= 0):
        raise ValueError(f"policy file {path}: action_scale {s.tolist()}, expected two finite positive numbers "
                         "(N, N m)")
    return pol


def mlp_to_onnx(policy: MLPPolicy, path: str | Path) -> Path:
    """Export an :class:`MLPPolicy` to ONNX (the same function, in float32; needs the ``onnx`` package)."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    n_in = policy.W[0].shape[1]
    inits = [numpy_helper.from_array(np.asarray(policy.obs_mean, np.float32), "mean"),
             numpy_helper.from_array(np.asarray(1.0 / policy.obs_scale, np.float32), "inv_scale")]
    nodes = [helper.make_node("Sub", ["obs", "mean"], ["c"]), helper.make_node("Mul", ["c", "inv_scale"], ["y0"])]
    hidden = "Tanh" if policy.activation == "tanh" else "Relu"
    for j, (W, b) in enumerate(zip(policy.W, policy.b)):
        inits += [numpy_helper.from_array(np.asarray(W, np.float32), f"W{j}"),
                  numpy_helper.from_array(np.asarray(b, np.float32), f"b{j}")]
        nodes.append(helper.make_node("Gemm", [f"y{j}", f"W{j}", f"b{j}"], [f"g{j}"], transB=1))
        last = j == len(policy.W) - 1
        nodes.append(helper.make_node("Tanh" if last else hidden, [f"g{j}"], ["action" if last else f"y{j + 1}"]))
    graph = helper.make_graph(nodes, "auv_bench_policy",
                              [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["B", n_in])],
                              [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["B", 2])], inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    helper.set_model_props(model, {"auv_bench": json.dumps({
        "action_scale": [float(v) for v in policy.action_scale], "horizons": list(policy.horizons),
        "sample_period": policy.sample_period})})
    onnx.checker.check_model(model)
    path = Path(path)
    path.write_bytes(model.SerializeToString())
    return path


@dataclass(frozen=True)
class PolicyGains:
    """The policy's only "gain": its file (a gains file's ``file = "..."``, relative to the gains file)."""

    file: str = ""  #: path of a .npz or .onnx policy; "" the zero policy

    def __post_init__(self) -> None:
        if not isinstance(self.file, str):
            raise ValueError(f"gain 'file': found {self.file!r}, expected a path to a .npz or .onnx policy file")


@controllers.register("policy")
class PolicyController(Controller):
    """A trained policy from a file (``.npz`` MLP or ``.onnx``), on the observation of :func:`observe`."""

    description = "a trained policy from a file (.npz MLP or ONNX) on path-frame errors and measured velocities"
    equations = "controllers/policy.py: a = pi(o), tau = a * action_scale (docs/gym.md)"
    Gains = PolicyGains
    tunable: ClassVar[dict] = {}  # a file, not a number: nothing for `bench tune` to search
    every_suite: ClassVar[bool] = False  # a suite of "every registered law" runs it only when named (its file)
    information = POLICY_INFORMATION

    def __init__(self, model: Any = None, gains: Any = None, **overrides: Any):
        if model is None:
            super().__init__(gains=gains, **overrides)
        else:
            super().__init__(model, gains, **overrides)
        self.policy = load_policy(self.gains.file) if self.gains.file else ZeroPolicy()
        self.sample_period = self.policy.sample_period
        self.horizons = tuple(self.policy.horizons)
        if self.horizons:
            self.information = Information(model="none", velocity="ground", current="unknown",
                                           preview=max(self.horizons))
        self.scale = np.asarray(self.policy.action_scale, dtype=float)
        self.R: np.ndarray | None = None

    def design(self, references: np.ndarray) -> None:
        self.R = np.asarray(references, dtype=float)

    def compute(self, t: float, x: np.ndarray, ref: np.ndarray, z: np.ndarray) -> ControlOutput:
        obs = observe(t, x, ref, self.R, self.horizons)
        a = np.clip(np.asarray(self.policy(obs), dtype=float).reshape(obs.shape[0], 2), -1.0, 1.0)
        return ControlOutput(tau=np.ascontiguousarray(a.T * self.scale[:, None]), z_dot=np.zeros((0, x.shape[1])))

    def config(self) -> dict[str, Any]:
        out = super().config()
        out["policy"] = {"kind": self.policy.kind, "file": self.gains.file,
                         "sha256": file_sha256(self.gains.file) if self.gains.file else "",
                         "action_scale": self.scale.tolist(), "horizons": list(self.horizons),
                         "sample_period": self.sample_period}
        return out
