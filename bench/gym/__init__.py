"""A Gymnasium door to the benchmark's engine (docs/gym.md): ``auv_bench/Track-v0`` and its vectorised form.

>>> import gymnasium as gym, bench.gym
>>> env = gym.make("auv_bench/Track-v0", suite="remus", case="transit", disturbance="current-0.3")
>>> venv = gym.make_vec("auv_bench/Track-v0", num_envs=64, vectorization_mode="vector_entry_point")

Importing this package registers the id (:func:`register_envs`); without it,
``gym.make("bench.gym:auv_bench/Track-v0")`` imports it first. The env steps the same engine as ``bench run``
(:mod:`bench.gym.session`); a trained policy runs as the law ``policy``
(:mod:`bench.controllers.policy`).
"""

from __future__ import annotations

__all__ = ["ENV_ID", "register_envs"]

ENV_ID = "auv_bench/Track-v0"


def register_envs() -> None:
    """Register :data:`ENV_ID` with Gymnasium (idempotent)."""
    import gymnasium as gym

    if ENV_ID not in gym.registry:
        gym.register(ENV_ID, entry_point="bench.gym.env:TrackEnv",
                     vector_entry_point="bench.gym.vector:TrackVectorEnv", disable_env_checker=True)


register_envs()
