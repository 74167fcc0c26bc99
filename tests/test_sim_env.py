"""Gymnasium envs and the batched SB3 VecEnv: both env checkers, registration, bad actions,
termination/truncation, seeding, auto-reset, curriculum and remap switches."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

import pentabot.sim  # noqa: F401  (registers the ids)
from pentabot.errors import PentabotError
from pentabot.sim.batch import InvalidActionError
from pentabot.sim.envs import PentabotEnv
from pentabot.model.scenario import load_scenario
from pentabot.sim.vec_env import PentabotVecEnv

IDS = ["Pentabot2D-v0", "Pentabot3D-v0", "PentabotTransport-v0"]


@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_and_sb3_env_checkers_pass(env_id):
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any checker warning fails the test
        gym_check(gym.make(env_id, render_mode="rgb_array").unwrapped)
        sb3_check(gym.make(env_id).unwrapped, warn=True)


def test_spaces_and_render():
    env = gym.make("Pentabot3D-v0", render_mode="rgb_array")
    assert env.action_space.shape == (5,) and env.action_space.dtype == np.float32
    assert env.observation_space.shape == (39,)
    env.reset(seed=0)
    img = np.asarray(env.render())
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3 and img.std() > 0


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action_is_refused_and_state_unchanged(bad):
    env = PentabotEnv("2d")
    env.reset(seed=3)
    before = (env.sim.physics.pos_m.copy(), env.sim.physics.current_a.copy(), env.sim.physics.t_s.copy())
    with pytest.raises(InvalidActionError, match="finite") as err:
        env.step(np.array([0.1, bad], dtype=np.float32))
    assert isinstance(err.value, PentabotError) and isinstance(err.value, ValueError)
    np.testing.assert_array_equal(env.sim.physics.pos_m, before[0])
    np.testing.assert_array_equal(env.sim.physics.current_a, before[1])
    np.testing.assert_array_equal(env.sim.physics.t_s, before[2])
    with pytest.raises(InvalidActionError, match="shape"):
        env.step(np.zeros(3, dtype=np.float32))


def test_same_seed_same_trajectory_and_other_seed_differs():
    def run(seed):
        env = PentabotEnv("2d")
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(0)
        out = [obs]
        for _ in range(30):
            obs, *_ = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
            out.append(obs)
        return np.array(out)

    np.testing.assert_array_equal(run(7), run(7))
    assert not np.allclose(run(7), run(8))


def test_coils_off_terminates_on_wall_contact():
    env = PentabotEnv("2d")
    env.reset(seed=0)
    term, trunc, info = False, False, {}
    for _ in range(200):
        _, _, term, trunc, info = env.step(np.zeros(2, dtype=np.float32))
        if term:
            break
    assert term and not trunc and info["contact"]
    assert info["pos_m"][1] == pytest.approx(env.scenario.workspace_lo_m[1])


def test_truncation_on_time():
    env = PentabotEnv(load_scenario("2d").with_overrides(episode__max_time_s=0.03))
    env.reset(seed=0)
    flags = [env.step(env.sim.prev_action[0].copy())[3] for _ in range(3)]
    assert flags == [False, False, True]


def test_start_is_near_equilibrium_so_holding_the_start_action_lingers():
    # Reset puts the hold current in the coils and the matching action in prev_action:
    # repeating it keeps the ball near its start for a while (it is unstable, so not forever).
    env = PentabotEnv("2d")
    env.reset(seed=5)
    start = env.sim.physics.pos_m[0].copy()
    for _ in range(10):
        env.step(env.sim.prev_action[0].copy())
    assert np.linalg.norm(env.sim.physics.pos_m[0] - start) < 0.002


def test_random_targets_switch_within_an_episode():
    env = PentabotEnv(load_scenario("2d").with_overrides(walls=False, episode__terminate_on_contact=False,
                                                         episode__target_dwell_s=(0.1, 0.2)))
    env.reset(seed=1)
    targets = {tuple(np.round(env.step(np.zeros(2, np.float32))[4]["target_m"], 6)) for _ in range(60)}
    assert len(targets) >= 3


def test_vec_env_matches_single_env_with_same_seed():
    single = PentabotEnv("2d")
    obs_single, _ = single.reset(seed=11)
    venv = PentabotVecEnv("2d", 1, dtype=np.float64)
    venv.seed(11)
    obs_vec = venv.reset()
    np.testing.assert_array_equal(obs_vec[0], obs_single)
    rng = np.random.default_rng(2)
    done = np.zeros(1, dtype=bool)
    for _ in range(200):
        a = rng.uniform(-1, 1, 2).astype(np.float32)
        o1, r1, term, trunc, _ = single.step(a)
        o2, r2, done, infos = venv.step(a[None])
        assert isinstance(o2, np.ndarray)  # a Box observation space: one array, not a dict
        assert r2[0] == pytest.approx(r1)
        assert bool(done[0]) == (term or trunc)
        if done[0]:  # the VecEnv has auto-reset: the episode's last observation is in infos
            np.testing.assert_array_equal(infos[0]["terminal_observation"], o1)
            break
        np.testing.assert_array_equal(o2[0], o1)
    assert done[0]


def test_vec_env_auto_resets_with_terminal_observation():
    venv = PentabotVecEnv("2d", 8, seed=0)
    obs = venv.reset()
    assert obs.shape == (8, 23) and obs.dtype == np.float32
    saw_done = False
    for _ in range(100):
        obs, rew, done, infos = venv.step(np.zeros((8, 2), np.float32))
        assert isinstance(obs, np.ndarray)
        if done.any():
            i = int(np.flatnonzero(done)[0])
            term_obs = infos[i]["terminal_observation"]
            assert term_obs.shape == (23,) and not np.array_equal(term_obs, obs[i])
            assert infos[i]["TimeLimit.truncated"] is False
            assert np.all(np.abs(venv.sim.physics.vel_m_s[i]) == 0.0)  # fresh start at rest
            saw_done = True
            break
    assert saw_done


def test_vec_env_reward_sigmas_and_remap_switch():
    venv = PentabotVecEnv("2d", 16, seed=0)
    venv.reset()
    a = np.zeros((16, 2), np.float32)
    venv.set_reward_sigmas(0.15, 50.0)
    wide = venv.step(a)[1]
    venv.seed(0)
    venv.reset()
    venv.env_method("set_reward_sigmas", 0.05, 10.0)
    narrow = venv.step(a)[1]
    assert (narrow <= wide + 1e-7).all() and (narrow < wide).any()
    assert venv.get_attr("remap") == [True] * 16
    venv.set_attr("remap", False)
    assert venv.sim.remap is False
    with pytest.raises(PentabotError):
        venv.set_reward_sigmas(0.0, 10.0)


def test_vec_env_trains_with_sb3_ppo_briefly():
    from stable_baselines3 import PPO

    venv = PentabotVecEnv("2d", 16, seed=0)
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=512)
    action, _ = model.predict(venv.reset(), deterministic=True)
    assert action.shape == (16, 2)


def test_3d_resets_cover_the_benchs_minimum_power_hold_and_the_smooth_branch():
    # The bench starts 3D runs at the minimum-power hold (central coil alone at the centre); the
    # interpolated table is the outer-coil branch. Resets mix both, each an equilibrium at its start.
    from pentabot.model.field import hold_current_table, hold_currents, min_power_start_pool

    scn = load_scenario("3d")
    pool = min_power_start_pool(scn)
    assert len(pool.pos_m) > 300 and np.any(np.all(np.isclose(pool.pos_m, scn.workspace_center_m), axis=1))
    sim = PentabotVecEnv(scn, 400, seed=5).sim
    sim.reset()
    pos, cur = sim.physics.pos_m.astype(float), sim.physics.current_a.astype(float)
    want, _ = hold_currents(pos, scn)
    from_pool = np.asarray(np.all(np.abs(cur - want) < 1e-3, axis=1), bool)
    table = hold_current_table(scn).lookup(pos)
    from_table = np.asarray(np.all(np.abs(cur - table) < 1e-3, axis=1), bool)
    assert 0.4 < from_pool.mean() < 0.6 and bool(np.all(np.logical_or(from_pool, from_table)))
    # the pooled starts are the low-power ones the bench uses: far less coil power than the branch
    assert np.median(np.sum(cur[from_pool] ** 2, 1)) < 0.5 * np.median(np.sum(table[from_pool] ** 2, 1))
    none = PentabotVecEnv(scn.with_overrides(episode__min_power_start_frac=0.0), 50, seed=5).sim
    none.reset()
    np.testing.assert_allclose(none.physics.current_a, hold_current_table(none.scenario).lookup(none.physics.pos_m),
                               atol=1e-5)
