"""The vectorised env: ``num_envs`` episodes in one engine batch (docs/gym.md), and its throughput.

:class:`TrackVectorEnv` (``gym.make_vec("auv_bench/Track-v0", num_envs=B,
vectorization_mode="vector_entry_point", ...)``, keywords of
:func:`bench.gym.env.make_setup`) runs ``B`` episodes as one batch of the
harness: the compiled plant advances every element between two samples in one
call, and the policy's actions for the whole batch come in one ``step``.
Element ``e`` (counted over batches since the last seeded reset, ``e = j B + i``)
meets the noise and current draws of replicate ``e`` (replicate None for
``e = 0``: the draws of ``bench run`` and of the scalar env's first episode).
Each element draws its case and disturbance from the lists given (seeded by
``reset(seed=...)``), or, with ``cells="cycle"``, element ``i`` takes cell ``i``
modulo the grid cases x disturbances (cases slowest).

Autoreset, at the batch's granularity: the elements of a batch share its time
grid, so an element whose run stops early reports ``terminated`` once, at the
step after its stopping sample, exactly as the scalar env does; it then waits,
``info["active"][i] = False``, reward 0 and its last observation repeated,
until every element of the batch is done. The step after the batch's last
(``AutoresetMode.NEXT_STEP``) starts the next batch: its first observations,
reward 0, no flag set. ``info["results"]`` carries the batch's RunResults on
its last step.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from bench.gym.env import ACTION_SPACE, Rewarder, make_setup, observation_space
from bench.gym.session import EpisodeBatch, with_seed
from bench.controllers.policy import observation_names

__all__ = ["TrackVectorEnv", "throughput"]


class TrackVectorEnv(VectorEnv):
    """``num_envs`` episodes of :class:`bench.gym.env.TrackEnv` stepped as one engine batch."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 8, suite: str | None = "remus", case: Any = "transit",
                 disturbance: Any = "none", seed: int | None = None, keep_trace: bool = False, cells: str = "random",
                 **kwargs: Any):
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            from bench.errors import InputError

            raise InputError(f"env keyword 'num_envs': found {num_envs!r}, expected a positive whole number")
        if cells not in ("random", "cycle"):
            from bench.errors import InputError

            raise InputError(f"env keyword 'cells': found {cells!r}, expected 'random' or 'cycle'")
        self.num_envs, self.cells = num_envs, cells
        self.setup, self.cases, self.disturbances = make_setup(suite, case, disturbance, seed, **kwargs)
        self.single_observation_space = observation_space(self.setup.horizons)
        self.single_action_space = ACTION_SPACE
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.observation_names = observation_names(self.setup.horizons)
        self.keep_trace = keep_trace
        self._rng = np.random.default_rng()
        self._n_batches = 0
        self.batch: EpisodeBatch | None = None
        self.results = None  #: the last finished batch's RunResults

    def _start(self):
        B = self.num_envs
        pick = lambda items: [items[int(self._rng.integers(len(items)))] if len(items) > 1 else items[0]  # noqa: E731
                              for _ in range(B)]
        if self.cells == "cycle":  # element i: cell i mod (cases x disturbances), cases slowest
            grid = [(c, d) for c in self.cases for d in self.disturbances]
            cases, dists = [grid[i % len(grid)][0] for i in range(B)], [grid[i % len(grid)][1] for i in range(B)]
        else:
            cases, dists = pick(self.cases), pick(self.disturbances)
        e0 = self._n_batches * B
        reps = [None if e0 + i == 0 else e0 + i for i in range(B)]
        self._n_batches += 1
        self.batch = EpisodeBatch(self.setup, cases, dists, reps, keep_trace=self.keep_trace)
        self.rewarder = Rewarder(self.batch)
        t, obs, x, ref = self.batch.start()
        self._k, self._obs = 0, obs.copy()
        self._running = np.ones(B, dtype=bool)
        self._pending = np.zeros(B, dtype=bool)  # stopped at the last sample: report terminated at this step
        self._t_stop = np.full(B, np.nan)
        self._done = False
        return self._obs.copy(), {"t": t, "active": np.ones(B, dtype=bool)}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
            self.setup.settings = with_seed(self.setup.settings, seed)
            self._n_batches = 0
        self.close_batch()
        return self._start()

    def step(self, actions):
        B = self.num_envs
        if self.batch is None and not self._done:
            raise RuntimeError("step() before reset()")
        if self._done:  # NEXT_STEP autoreset of the whole batch
            obs, info = self._start()
            return obs, np.zeros(B), np.zeros(B, dtype=bool), np.zeros(B, dtype=bool), info
        a = np.asarray(actions, dtype=float).reshape(B, 2)
        a = np.where(self._running[:, None], a, 0.0)  # a stopped element's action is never applied
        msg = self.batch.advance(a)
        rewards = np.zeros(B)
        term = np.zeros(B, dtype=bool)
        trunc = np.zeros(B, dtype=bool)
        report = self._pending.copy()
        for i in np.flatnonzero(report):
            rewards[i] = self.rewarder.penalty(self._t_stop[i])
            term[i] = True
        self._pending[:] = False
        if msg[0] == "done":
            self.results = self.batch.results
            self.batch, self._done = None, True
            for i, res in enumerate(self.results):
                if self._running[i]:
                    ok = res.status == "ok"
                    term[i], trunc[i] = not ok, ok
                    rewards[i] = 0.0 if ok else self.rewarder.penalty(res.t_end)
            self._running[:] = False
            return self._obs.copy(), rewards, term, trunc, {"active": np.zeros(B, dtype=bool),
                                                            "results": self.results}
        _, t, obs, x, ref = msg
        self._k += self.rewarder.hold
        r, stop = self.rewarder.step(self._k, x, ref, a)
        live = self._running.copy()
        rewards = np.where(live, r, rewards)
        self._obs = np.where(live[:, None], obs, self._obs)
        newly = live & stop
        self._pending |= newly
        self._t_stop = np.where(newly, t, self._t_stop)
        self._running &= ~stop
        return self._obs.copy(), rewards, term, trunc, {"t": t, "active": live}

    def close_batch(self) -> None:
        if self.batch is not None:
            self.batch.close()
            self.batch = None
        self._done = False

    def close_extras(self, **kwargs: Any) -> None:
        self.close_batch()


def _episode(env, steps_cap: int | None = None) -> int:
    """Run one episode of zero actions (scalar) or one batch (vector); the env steps taken."""
    n = 0
    if isinstance(env, TrackVectorEnv):
        env.reset(seed=0)
        zeros = np.zeros((env.num_envs, 2))
        while True:
            n += int(np.count_nonzero(env._running))  # the elements this step advances
            _, _, term, trunc, info = env.step(zeros)
            if "results" in info:
                return n
    env.reset(seed=0)
    while True:
        _, _, term, trunc, _ = env.step(np.zeros(2))
        n += 1
        if term or trunc:
            return n


def throughput(num_envs: int = 64, suite: str = "remus", case: str = "transit", disturbance: str = "current-0.3",
               duration: float = 20.0) -> dict[str, float]:
    """Env steps per second of the scalar env and of the vectorised one (``num_envs`` per batch), on one cell.

    An env step is one sample of one episode. Each env runs one warm-up episode (compilation, first
    imports), then one timed: wall and process CPU time (the engine's worker thread included). Returns
    ``scalar_steps_per_s``, ``vector_steps_per_s`` (wall), their ``*_cpu`` forms and ``speedup`` (vector
    over scalar, wall); for ``bench perf``.
    """
    from bench.gym.env import TrackEnv

    out: dict[str, float] = {"num_envs": float(num_envs), "duration": float(duration)}
    for label, env in (("scalar", TrackEnv(suite, case, disturbance, duration=duration)),
                       ("vector", TrackVectorEnv(num_envs, suite, case, disturbance, duration=duration))):
        _episode(env)
        w0, c0 = time.perf_counter(), time.process_time()
        n = _episode(env)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        env.close()
        out[f"{label}_steps"] = float(n)
        out[f"{label}_steps_per_s"] = n / wall
        out[f"{label}_steps_per_s_cpu"] = n / cpu if cpu > 0 else float("nan")
    out["speedup"] = out["vector_steps_per_s"] / out["scalar_steps_per_s"]
    return out
