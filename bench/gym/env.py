"""``auv_bench/Track-v0``: a Gymnasium env on the benchmark's engine (docs/gym.md).

An episode is one run of a suite's cell (case x disturbance) as ``bench run``
makes it: :func:`bench.studies.matrix.plan_runs` resolves the suite, case,
disturbance and options (plant, parameters, actuators, noise, duration, dt,
control period), and :class:`bench.gym.session.EpisodeBatch` runs the harness
with the env's action as the law. A step is one sample of the law (its sample
period, default the control period).

* observation: :func:`bench.controllers.policy.observe` (path-frame errors, measured
  velocities, reference speed and turn rate, the preview at ``horizons``), SI units;
* action: ``a`` in ``[-1, 1]^2``, the command normalised to the action scale
  (:func:`default_action_scale`): ``tau_u = a_u s_u`` (N), ``tau_r = a_r s_r`` (N m);
* reward, after the action of sample ``k``, on the true state at the next sample:
  ``-(T_s / T) (min(e, e_cap)^2 / 1 m^2 + w |a|^2)`` (``e`` the position error, m;
  ``T_s`` the sample period, ``T`` the duration): an episode's return is minus the
  mean squared (capped) position error, the benchmark's ``rms_error`` squared, less
  the effort term; a run that ends early (diverged, singular, error) adds
  ``-((T - t_stop) / T) e_cap^2``, the cap over the time it did not run. Shaping
  only: the leaderboard ranks the engine's metrics, never this reward;
* ``terminated``: the run ended early (its status is not ``ok``); ``truncated``:
  it reached its duration; ``info``: ``t`` (s), ``status``, and at the end
  ``metrics`` (the run's metric columns) and ``result`` (its RunResult).
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from bench.control import Controller, ControlOutput
from bench.errors import InputError
from bench.gym.session import EpisodeBatch, Setup, with_seed
from bench.controllers.policy import POLICY_INFORMATION, observation_names

__all__ = ["IDEAL_SCALE", "TrackEnv", "default_action_scale", "make_setup"]

#: Action scale (N, N m) where the actuators have no limit (the paper's ideal suite): about the paper
#: SMC's command on its offset line (peaks 190 N, 137 N m at the start; typically a few N and N m).
IDEAL_SCALE = (50.0, 50.0)
#: Options that go to the planner (``bench run``'s, in the API's spelling).
PLAN_OPTIONS = ("plant", "params", "actuators", "noise", "duration", "dt", "control_period", "log_rate", "scenario")


class _Placeholder(Controller):
    """Stands for the env's law while the planner validates the options (never run)."""

    name = "gym"
    information = POLICY_INFORMATION

    def compute(self, t, x, ref, z):
        return ControlOutput(tau=np.zeros((2, x.shape[1])), z_dot=np.zeros((0, x.shape[1])))


def default_action_scale(settings, plant, params, case) -> np.ndarray:
    """The command (N, N m) that ``a = 1`` means: the actuator limits of ``settings`` (on a plant with an
    allocation, the force and moment its input limits exert at the case's initial reference speed), else
    :data:`IDEAL_SCALE`."""
    act = settings.actuators
    if not (math.isfinite(act.tau_u_max) and math.isfinite(act.tau_r_max)):
        return np.array(IDEAL_SCALE)
    if plant.forces is None:
        return np.array([act.tau_u_max, act.tau_r_max])
    from bench.scenarios.references import reference_kernel

    ref = reference_kernel(0.0, *case.coefficients())
    U = float(np.hypot(ref[2], ref[3])) or 1.0
    P = params.coefficients()
    fu = abs(float(plant.forces(U, 0.0, 0.0, act.tau_u_max, 0.0, *P)[0]))
    fr = abs(float(plant.forces(U, 0.0, 0.0, 0.0, act.tau_r_max, *P)[1]))
    return np.array([fu, fr])


def _list(value, field: str) -> list:
    items = [value] if isinstance(value, str) or not isinstance(value, Sequence) else list(value)
    if not items:
        raise InputError(f"env keyword '{field}': found an empty list, expected a name or a list of names")
    return items


def make_setup(suite: str | None = "remus", case: Any = "transit", disturbance: Any = "none", seed: int | None = None,
               horizons: Sequence[float] = (), sample_period: float | None = None, action_scale=None,
               error_cap: float = 10.0, effort_weight: float = 0.01, engine: str = "auto", **options: Any):
    """Resolve the env's keywords: ``(Setup, cases, disturbances)``; bad input is a one-line InputError."""
    from bench.studies.matrix import plan_runs

    for name in options:
        if name not in PLAN_OPTIONS:
            raise InputError(f"env keyword {name!r}: unknown, expected one of: suite, case, disturbance, seed, "
                             "horizons, sample_period, action_scale, error_cap, effort_weight, engine, "
                             + ", ".join(PLAN_OPTIONS))
    plan = plan_runs(controllers=_Placeholder, cases=_list(case, "case"),
                     disturbances=_list(disturbance, "disturbance"), suite=suite, recordings=False, **options)
    durations = set(plan.durations().values())
    if len(durations) > 1:
        raise InputError(f"env keyword 'case': found cases of durations {sorted(durations)} s, expected one duration "
                         "(give duration=...)")
    for h in horizons:
        if isinstance(h, bool) or not isinstance(h, (int, float)) or not math.isfinite(h) or h < 0:
            raise InputError(f"env keyword 'horizons': found {h!r}, expected finite non-negative seconds")
    scale = default_action_scale(plan.settings, plan.plant, plan.params, plan.cases[0]) if action_scale is None \
        else np.asarray(action_scale, dtype=float)
    if scale.shape != (2,) or not np.all(np.isfinite(scale)) or np.any(scale <= 0):
        raise InputError(f"env keyword 'action_scale': found {action_scale!r}, expected two positive numbers (N, N m)")
    for label, v in (("error_cap", error_cap), ("effort_weight", effort_weight)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise InputError(f"env keyword '{label}': found {v!r}, expected a finite non-negative number")
    settings = with_seed(plan.settings, seed)
    setup = Setup(settings, plan.params, plan.plant, scale, tuple(float(h) for h in horizons), sample_period,
                  engine, float(error_cap), float(effort_weight))
    from bench.sim.harness import sample_hold

    probe = _Placeholder()
    probe.sample_period = sample_period
    sample_hold(probe, settings.control_period)  # a bad sample period is bad input here, not in the worker
    return setup, plan.cases, plan.disturbances


def observation_space(horizons) -> spaces.Box:
    n = len(observation_names(horizons))
    return spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float64)


ACTION_SPACE = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float64)


class Rewarder:
    """The reward of the module docstring for a batch of ``B`` episodes."""

    def __init__(self, batch: EpisodeBatch):
        s = batch.setup
        hold = round((s.sample_period or s.settings.control_period) / s.settings.control_period)
        self.hold, self.Tc = hold, s.settings.control_period
        self.Ts, self.T = hold * self.Tc, batch.duration
        self.cap, self.w, self.bound = s.error_cap, s.effort_weight, s.settings.error_bound
        self.batch = batch

    def step(self, k: int, x, ref, actions) -> tuple[np.ndarray, np.ndarray]:
        """Reward (B,) for the step into sample ``k`` and whether each element's run stops at ``k``."""
        e = self.batch.true_position_error(k, x, ref)
        stop = ~np.all(np.isfinite(x), axis=0) | ~(e <= self.bound)
        a2 = np.sum(np.clip(actions, -1, 1) ** 2, axis=1)
        r = -(self.Ts / self.T) * (np.minimum(np.nan_to_num(e, nan=self.cap), self.cap) ** 2 + self.w * a2)
        return r, stop

    def penalty(self, t_stop: float) -> float:
        return -max(0.0, self.T - t_stop) / self.T * self.cap ** 2


class TrackEnv(gym.Env):
    """One run of a suite's cell per episode (module docstring); keywords of :func:`make_setup`."""

    metadata = {"render_modes": []}

    def __init__(self, suite: str | None = "remus", case: Any = "transit", disturbance: Any = "none",
                 seed: int | None = None, **kwargs: Any):
        self.setup, self.cases, self.disturbances = make_setup(suite, case, disturbance, seed, **kwargs)
        self.observation_space = observation_space(self.setup.horizons)
        self.action_space = ACTION_SPACE
        self.observation_names = observation_names(self.setup.horizons)
        self._base_seed = self.setup.settings.seed
        self._episode = 0
        self.batch: EpisodeBatch | None = None
        self.result = None  #: the last finished episode's RunResult

    def _pick(self):
        i = int(self.np_random.integers(len(self.cases))) if len(self.cases) > 1 else 0
        j = int(self.np_random.integers(len(self.disturbances))) if len(self.disturbances) > 1 else 0
        return self.cases[i], self.disturbances[j]

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:  # a new seed: the noise and current draws of bench run at that seed, episode 0
            self.setup.settings = with_seed(self.setup.settings, seed)
            self._episode = 0
        self.close()
        case, dist = self._pick()
        rep = None if self._episode == 0 else self._episode
        self._episode += 1
        self.batch = EpisodeBatch(self.setup, [case], [dist], None if rep is None else [rep])
        self.rewarder = Rewarder(self.batch)
        t, obs, x, ref = self.batch.start()
        self._k, self._t, self._obs = 0, t, obs[0]
        self._stopped = False
        return self._obs.copy(), {"t": t, "case": case.id, "disturbance": dist.id}

    def step(self, action):
        if self.batch is None:
            raise RuntimeError("step() before reset()")
        a = np.asarray(action, dtype=float).reshape(1, 2)
        msg = self.batch.advance(a)
        if msg[0] == "done":
            res = self.batch.results[0]
            self.result, self.batch = res, None
            ok = res.status == "ok"
            reward = 0.0 if ok else self.rewarder.penalty(res.t_end)
            info = {"t": res.t_end, "status": res.status, "metrics": res.metrics, "result": res}
            return self._obs.copy(), float(reward), not ok, ok, info
        _, t, obs, x, ref = msg
        self._k += self.rewarder.hold
        r, _ = self.rewarder.step(self._k, x, ref, a)
        self._t, self._obs = t, obs[0]
        return self._obs.copy(), float(r[0]), False, False, {"t": t, "status": "running"}

    def close(self):
        if self.batch is not None:
            self.batch.close()
            self.batch = None
