"""The engine as an environment: one harness batch run in a worker thread, its law handing each sample to the env.

No second time loop: :func:`bench.sim.harness.simulate_batch` runs the batch
exactly as ``bench run`` does (the same plan: plant, parameters, reference,
disturbance, current, actuators, noise, sample period, engine), with a law,
:class:`Bridge`, whose ``compute()`` (the engine calls it at every sample of
the law, on the measured state) puts the observation on a queue and blocks
until the env hands back the action. The engine runs in a worker thread; the
env's ``step`` resumes it for exactly one sample. A compute-only law runs on
the engine's hybrid loop (the plant compiled, the law in Python), the same
loop ``bench run`` takes for the ``policy`` law, so the traces are equal.

What the engine does not report while a batch runs (which element stopped) the
session derives from the engine's own end-of-run rule on the same inputs: an
element is ``diverged`` at the first sample where its true state is not finite
or its position error exceeds the error bound (the true position: the
measurement less the noise row the harness drew, :func:`bench.sim.noise.draw_noise_batch`,
drawn here with the same key); the batch's results, when it ends, are the
authority (:attr:`EpisodeBatch.results`).
"""

from __future__ import annotations

import queue
import threading
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from bench.control import Controller, ControlOutput
from bench.sim.harness import simulate_batch
from bench.sim.noise import draw_noise_batch
from bench.controllers.policy import POLICY_INFORMATION, observe

__all__ = ["Bridge", "EpisodeBatch", "Setup"]


class _Closed(BaseException):
    """Raised inside the law to end a batch the env abandons (not an ``Exception``: the engine lets it through)."""


@dataclass
class Setup:
    """Everything an episode batch runs on, resolved once by the planner (:mod:`bench.gym.env`)."""

    settings: Any  #: SimSettings (its seed: the noise and current key)
    params: Any  #: the plant's parameter set
    plant: Any  #: plants.base.Plant
    scale: np.ndarray  #: (2,) action scale: N, N m
    horizons: tuple[float, ...]  #: preview horizons (s)
    sample_period: float | None  #: the law's period (s), None: the control period
    engine: str = "auto"
    error_cap: float = 10.0  #: m, the reward's cap on the position error
    effort_weight: float = 0.01  #: weight of |a|^2 in the reward


class Bridge(Controller):
    """The law of an env batch: hands each sample's observation to the env and returns its action."""

    name = "gym"
    description = "the Gymnasium env's action (bench.gym)"
    information = POLICY_INFORMATION

    def __init__(self, batch: "EpisodeBatch"):
        super().__init__()
        self.batch = batch
        self.sample_period = batch.setup.sample_period
        self.R: np.ndarray | None = None

    def design(self, references: np.ndarray) -> None:
        self.R = np.asarray(references, dtype=float)

    def compute(self, t: float, x: np.ndarray, ref: np.ndarray, z: np.ndarray) -> ControlOutput:
        b = self.batch
        obs = observe(t, x, ref, self.R, b.setup.horizons)
        b._to_env.put(("obs", t, obs, np.array(x), np.array(ref)))
        action = b._to_engine.get()
        if action is None:
            raise _Closed()
        a = np.clip(np.asarray(action, dtype=float).reshape(x.shape[1], 2), -1.0, 1.0)
        return ControlOutput(tau=np.ascontiguousarray(a.T * b.setup.scale[:, None]), z_dot=np.zeros((0, x.shape[1])))


class EpisodeBatch:
    """``B`` episodes in one engine batch (the cases, disturbances and noise replicates given per element)."""

    def __init__(self, setup: Setup, cases, disturbances, replicates=None, keep_trace: bool = True):
        self.setup, self.cases, self.disturbances = setup, list(cases), list(disturbances)
        self.B = len(self.cases)
        self.replicates = replicates
        self.keep_trace = keep_trace
        self._to_env: queue.Queue = queue.Queue()
        self._to_engine: queue.Queue = queue.Queue()
        self.results = None
        s = setup.settings
        self.duration = s.duration if s.duration is not None else self.cases[0].duration
        self.n_ctrl = int(round(self.duration / s.control_period))
        self.noise = None
        if np.any(s.noise.stds("ground")):
            self.noise = draw_noise_batch(s.noise, self.n_ctrl + 1, s.seed, [c.id for c in self.cases],
                                          [d.id for d in self.disturbances], replicates, "ground")
        self.running = np.ones(self.B, dtype=bool)  #: elements whose run goes on
        self.t_stop = np.full(self.B, np.nan)
        self.last_obs: np.ndarray | None = None
        self._thread = threading.Thread(target=self._work, name="auv-bench-gym-engine", daemon=True)
        self._error: BaseException | None = None

    # --- the worker ------------------------------------------------------
    def _work(self) -> None:
        try:
            s = self.setup
            self.results = simulate_batch(Bridge(self), self.cases, self.disturbances, s.params, s.settings,
                                          plant=s.plant, engine=s.engine, threads=1, keep_trace=self.keep_trace,
                                          metrics=True, noise_replicates=self.replicates)
            self._to_env.put(("done",))
        except _Closed:
            self._to_env.put(("closed",))
        except BaseException as exc:  # noqa: BLE001  (reported to the env's thread)
            self._error = exc
            self._to_env.put(("failed",))

    def _receive(self):
        msg = self._to_env.get()
        if msg[0] == "failed":
            raise self._error
        return msg

    def true_position_error(self, k: int, x: np.ndarray, ref: np.ndarray) -> np.ndarray:
        """The position error (B,) (m) of the true state at sample ``k``: the measurement less its noise row."""
        px, py = x[0], x[1]
        if self.noise is not None:
            px, py = px - self.noise[:, k, 0], py - self.noise[:, k, 1]
        ref = np.broadcast_to(ref.reshape(8, -1), (8, self.B))
        return np.hypot(px - ref[0], py - ref[1])

    # --- what the env calls ----------------------------------------------
    def start(self):
        """Run the batch up to its first sample: ``(t, obs, x, ref)``."""
        self._thread.start()
        msg = self._receive()
        if msg[0] != "obs":
            raise RuntimeError(f"the engine ended the batch before its first sample ({msg[0]})")
        return msg[1:]

    def advance(self, actions: np.ndarray):
        """Hand ``actions`` (B, 2) to the waiting sample: ``("obs", t, obs, x, ref)`` at the next, or ``("done",)``."""
        self._to_engine.put(np.asarray(actions, dtype=float))
        msg = self._receive()
        if msg[0] == "done":
            self._thread.join()
        return msg

    def close(self) -> None:
        """End a batch still running (its law raises inside the engine; nothing is kept)."""
        if self._thread.is_alive():
            self._to_engine.put(None)
            self._thread.join()


def with_seed(settings, seed: int | None):
    """``settings`` with its noise and current seed replaced (None: kept)."""
    return settings if seed is None else replace(settings, seed=int(seed))
