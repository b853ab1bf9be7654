"""bench.gym: the env steps the harness's engine (one trace with bench.run), its reward, flags, seeding, the
vectorised env, the throughput function and the cross-entropy trainer (docs/gym.md)."""

from __future__ import annotations

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

import bench  # noqa: E402
import bench.gym  # noqa: E402,F401  (registers auv_bench/Track-v0)
from bench.errors import InputError  # noqa: E402
from bench.gym.env import TrackEnv, make_setup  # noqa: E402
from bench.gym.vector import TrackVectorEnv, throughput  # noqa: E402
from bench.scenarios.references import Case, LineReference  # noqa: E402
from bench.controllers.policy import load_policy, save_npz  # noqa: E402


CELL = dict(suite="remus", case="transit", disturbance="current-0.3")
#: A straight line north at cruise speed, 5 m to starboard of the start, 80 s (the transit before it had a turn):
#: going full astern, the vehicle falls 100 m behind it (``diverged``) well before the end.
STRAIGHT = Case(id="straight", duration=80.0, initial_state=(0.0, 0.0, 0.0, 1.5, 0.0, 0.0),
                reference=LineReference(y0=5.0, vx=1.5))
LINE_CELL = dict(CELL, case=STRAIGHT)
SCALE_OBS = np.array([5, 5, 1, 1, 1.5, 0.5, 0.2, 1.5, 0.1])


def _policy(tmp_path, scale, seed=0, name="p.npz"):
    rng = np.random.default_rng(seed)
    return save_npz(tmp_path / name, [rng.normal(0, 0.3, (2, 9))], [np.array([0.3, 0.0])], scale,
                    obs_scale=SCALE_OBS)


def _episode(env, act, seed=None):
    obs, _ = env.reset(seed=seed)
    observations, rewards = [obs], []
    while True:
        obs, r, term, trunc, info = env.step(act(obs))
        observations.append(obs)
        rewards.append(r)
        if term or trunc:
            return np.array(observations), np.array(rewards), term, trunc, info


@pytest.mark.filterwarnings("ignore:.*infinity")  # the observation is unbounded by design (errors in m)
def test_registered_and_checked_by_gymnasium():
    from gymnasium.utils.env_checker import check_env

    env = gym.make("auv_bench/Track-v0", duration=1.0, **CELL)
    assert isinstance(env.unwrapped, TrackEnv)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_env_and_bench_run_give_one_trace(tmp_path):
    # the policy law through bench.run and the same policy acting through the env: the same engine, one trace
    env = TrackEnv(duration=5.0, **CELL)
    path = _policy(tmp_path, env.setup.scale)
    pol = load_policy(path)
    _, _, term, trunc, info = _episode(env, lambda o: pol(o[None])[0])
    run = bench.run("policy", CELL["case"], CELL["disturbance"], suite="remus", duration=5.0,
                    gains={"policy": {"file": str(path)}})
    a, b = info["result"].trace, run.result.trace
    assert (term, trunc, run.status) == (False, True, "ok")
    assert set(a) == set(b) and len(a["t"]) == len(b["t"]) == 101
    for k in a:
        np.testing.assert_allclose(a[k], b[k], rtol=1e-12, atol=1e-12, err_msg=k)
    assert np.ptp(a["tau_r_cmd"]) > 0  # the policy did act


def test_episode_length_reward_and_truncation():
    # reward oracle: with no effort weight the return is -(T_s/T) sum_k min(e_k, cap)^2 over the samples after
    # the first, e_k read from the engine's own trace (the true state; log rate = the sample rate)
    env = TrackEnv(duration=4.0, effort_weight=0.0, error_cap=3.0, sample_period=0.1, **CELL)
    obs, rewards, term, trunc, info = _episode(env, lambda o: np.array([0.2, -0.1]))
    tr = info["result"].trace
    assert len(rewards) == round(4.0 / 0.1) + 1 and trunc and not term  # one step per sample, the last included
    on = np.isclose(np.mod(tr["t"] + 1e-9, 0.1), 0.0, atol=1e-6)
    e = np.hypot(tr["x"] - tr["x_d"], tr["y"] - tr["y_d"])[on]
    expected = -(0.1 / 4.0) * np.minimum(e[1:], 3.0) ** 2
    np.testing.assert_allclose(rewards[:-1], expected, rtol=1e-9, atol=1e-12)
    assert rewards[-1] == 0.0
    assert np.all(np.diff(tr["tau_u_cmd"][on]) == 0)  # held over the law's period
    assert obs.shape[1] == len(env.observation_names) == 9


def test_a_run_that_diverges_terminates_with_the_penalty():
    env = TrackEnv(error_cap=10.0, **LINE_CELL)  # full astern: the line runs away at 1.5 m/s
    _, rewards, term, trunc, info = _episode(env, lambda o: np.array([-1.0, 0.0]))
    res = info["result"]
    assert term and not trunc and res.status == "diverged" and info["status"] == "diverged"
    assert res.t_end < 80.0
    assert rewards[-1] == pytest.approx(-(80.0 - res.t_end) / 80.0 * 100.0)
    assert len(rewards) == round(res.t_end / 0.05) + 1


def test_seeding_is_reproducible():
    env = TrackEnv(duration=1.0, **CELL)  # the remus suite measures with noise: the seed matters
    a = _episode(env, lambda o: np.zeros(2), seed=5)[0]
    b = _episode(env, lambda o: np.zeros(2), seed=5)[0]
    c = _episode(env, lambda o: np.zeros(2), seed=6)[0]
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    d = _episode(env, lambda o: np.zeros(2))[0]  # the next episode, no new seed: the next noise replicate
    assert not np.array_equal(b, d)


def test_vector_env_is_the_scalar_env_in_one_batch(tmp_path):
    venv = TrackVectorEnv(3, keep_trace=True, duration=3.0, **CELL)
    pol = load_policy(_policy(tmp_path, venv.setup.scale))
    obs, _ = venv.reset(seed=0)
    n = 0
    while True:
        obs, r, term, trunc, info = venv.step(pol(obs))
        n += 1
        if "results" in info:
            break
    assert trunc.all() and not term.any() and n == 61
    env = TrackEnv(duration=3.0, **CELL)
    info1 = _episode(env, lambda o: pol(o[None])[0], seed=0)[4]
    one, batch = info1["result"].trace, venv.results[0].trace
    for k in one:
        np.testing.assert_allclose(batch[k], one[k], rtol=1e-12, atol=1e-12, err_msg=k)
    assert not np.array_equal(venv.results[1].trace["x"], batch["x"])  # another noise replicate
    # NEXT_STEP autoreset: the step after the batch's last starts the next batch
    obs2, r2, term2, trunc2, info2 = venv.step(pol(obs))
    assert not (term2.any() or trunc2.any()) and np.all(r2 == 0) and info2["t"] == 0.0
    venv.close()


def test_vector_env_an_element_that_stops_early():
    venv = TrackVectorEnv(2, **LINE_CELL)
    obs, _ = venv.reset(seed=0)
    flags, steps = [], 0
    while True:  # element 0 goes astern (diverges), element 1 holds the line's heading
        act = np.array([[-1.0, 0.0], [0.45, np.clip(-2 * obs[1, 2] - 2 * obs[1, 6] - 0.2 * obs[1, 1], -1, 1)]])
        obs, r, term, trunc, info = venv.step(act)
        steps += 1
        flags.append((term.copy(), trunc.copy(), info["active"].copy()))
        if "results" in info:
            break
    res = venv.results
    t0 = [i for i, f in enumerate(flags) if f[0][0]]
    assert res[0].status == "diverged" and len(t0) == 1  # terminated once
    assert t0[0] == round(res[0].t_end / 0.05) + 1 - 1  # the step after its stopping sample
    assert all(not f[2][0] for f in flags[t0[0] + 1:])  # then inactive
    assert res[1].status == "ok" and flags[-1][1][1] and steps == 1601


def test_bad_keywords_are_one_line_input_errors():
    with pytest.raises(InputError, match="env keyword 'colour'"):
        make_setup(colour=1)
    with pytest.raises(InputError, match="action_scale"):
        make_setup(action_scale=[1.0, -1.0])
    with pytest.raises(InputError, match="sample_period"):
        make_setup(sample_period=0.07)


def test_throughput_function():
    out = throughput(num_envs=4, duration=1.0)
    assert out["vector_steps"] == 4 * out["scalar_steps"] == 4 * 21
    assert out["scalar_steps_per_s"] > 0 and out["vector_steps_per_s"] > 0


def test_cross_entropy_search_improves_on_its_start():
    from bench.gym.cem import train_cem

    res = train_cem(generations=4, population=12, elite=3, seed=1, duration=10.0, **CELL)
    assert len(res.history) == 4
    assert res.history[-1] > res.history[0]
    assert res.policy.W[0].shape == (2, 9)


def test_vector_env_cells_cycle_and_bad_num_envs():
    venv = TrackVectorEnv(4, suite="remus", case="transit", disturbance=["none", "current-0.3"], cells="cycle",
                          duration=0.5)
    venv.reset(seed=0)
    while True:
        _, _, _, _, info = venv.step(np.zeros((4, 2)))
        if "results" in info:
            break
    assert [r.disturbance for r in venv.results] == ["none", "current-0.3", "none", "current-0.3"]
    with pytest.raises(InputError, match="num_envs"):
        TrackVectorEnv(0)
    with pytest.raises(InputError, match="cells"):
        TrackVectorEnv(2, cells="all")
