"""Cross-entropy search over a linear policy on the vectorised env: a cheap trainer with no learning stack.

The policy is :class:`bench.controllers.policy.MLPPolicy` with one layer,
``a = tanh(W (o - 0) / OBS_SCALE + b)`` (``W`` 2 x n, ``b`` 2): ``2 (n + 1)``
parameters. Each generation evaluates ``population`` parameter vectors drawn
from a diagonal normal ``N(mean, std^2)`` as the elements of one engine batch
of :class:`bench.gym.vector.TrackVectorEnv` (each candidate on every case x
disturbance given, its return the mean over them; candidate 0 is the mean
itself: its return is the history), keeps the ``elite`` best returns and refits the
normal to them (``std`` floored at ``min_std``). Seeded: the same arguments
give the same policy. Reference: R. Y. Rubinstein, "Optimization of computer
simulation models with rare events", European Journal of Operational
Research 99 (1997); as a policy search, I. Szita and A. Lorincz, "Learning
Tetris using the noisy cross-entropy method", Neural Computation 18 (2006).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bench.controllers.policy import BASE_OBSERVATION, MLPPolicy

__all__ = ["OBS_SCALE", "CEMResult", "linear_policy", "train_cem"]

#: The observation's typical magnitudes (SI units, :data:`bench.controllers.policy.BASE_OBSERVATION` order): the
#: linear policy's input scaling (a preview pair is scaled as the errors).
OBS_SCALE = dict(zip(BASE_OBSERVATION, (5.0, 5.0, 1.0, 1.0, 1.5, 0.5, 0.2, 1.5, 0.1)))


def _scale(n_obs: int) -> np.ndarray:
    base = np.array(list(OBS_SCALE.values()))
    return np.concatenate([base, np.full(n_obs - len(base), 5.0)])


def linear_policy(theta: np.ndarray, n_obs: int, action_scale, horizons=(), sample_period=None) -> MLPPolicy:
    """The one-layer policy of parameters ``theta`` (``W`` row-major, then ``b``)."""
    theta = np.asarray(theta, dtype=float)
    W = theta[: 2 * n_obs].reshape(2, n_obs)
    b = theta[2 * n_obs: 2 * n_obs + 2]
    return MLPPolicy([W], [b], np.zeros(n_obs), _scale(n_obs), np.asarray(action_scale, float), tuple(horizons),
                     sample_period)


@dataclass
class CEMResult:
    policy: MLPPolicy  #: the final mean
    theta: np.ndarray
    history: list[float] = field(default_factory=list)  #: the mean's return, per generation (element 0)
    best: list[float] = field(default_factory=list)  #: the best return, per generation


def train_cem(generations: int = 30, population: int = 32, elite: int = 6, seed: int = 0, init_std: float = 0.5,
              min_std: float = 0.02, theta0: np.ndarray | None = None, progress=None, **env: Any) -> CEMResult:
    """Train a linear policy by cross-entropy search; ``env``: keywords of :class:`bench.gym.vector.TrackVectorEnv`.

    ``progress(generation, mean_return, best_return)`` is called after each generation when given.
    """
    from bench.gym.vector import TrackVectorEnv

    if not 1 <= elite < population:
        raise ValueError(f"elite: found {elite!r}, expected 1 <= elite < population = {population}")
    probe = TrackVectorEnv(1, **env)  # the cells: every candidate flies every case x disturbance
    n_cells = len(probe.cases) * len(probe.disturbances)
    probe.close()
    venv = TrackVectorEnv(population * n_cells, seed=seed, cells="cycle", **env)
    n_obs = venv.single_observation_space.shape[0]
    scale = _scale(n_obs)
    rng = np.random.default_rng(seed)
    dim = 2 * (n_obs + 1)
    mean = np.zeros(dim) if theta0 is None else np.asarray(theta0, dtype=float).copy()
    std = np.full(dim, float(init_std))
    out = CEMResult(None, mean)  # type: ignore[arg-type]
    obs, _ = venv.reset(seed=seed)
    try:
        for g in range(generations):
            thetas = mean + std * rng.standard_normal((population, dim))
            thetas[0] = mean
            each = np.repeat(thetas, n_cells, axis=0)  # element i: candidate i // n_cells
            W = each[:, : 2 * n_obs].reshape(len(each), 2, n_obs)
            b = each[:, 2 * n_obs:]
            returns = np.zeros(len(each))
            if g > 0:
                obs, _ = venv.reset()
            while True:
                a = np.tanh(np.einsum("pij,pj->pi", W, obs / scale) + b)
                obs, r, term, trunc, info = venv.step(a)
                returns += r
                if "results" in info:
                    break
            returns = returns.reshape(population, n_cells).mean(axis=1)  # the mean over the cells
            order = np.argsort(-returns)
            elites = thetas[order[:elite]]
            mean = elites.mean(axis=0)
            std = np.maximum(elites.std(axis=0), min_std)
            out.history.append(float(returns[0]))
            out.best.append(float(returns[order[0]]))
            if progress is not None:
                progress(g, float(returns[0]), float(returns[order[0]]))
    finally:
        venv.close()
    out.theta = mean
    out.policy = linear_policy(mean, n_obs, venv.setup.scale, venv.setup.horizons, venv.setup.sample_period)
    return out
