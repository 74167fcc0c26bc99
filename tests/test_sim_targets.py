"""Target schedules (random switching, benchmark sequences, the transport path), domain
randomization at reset, and the `pentabot bench env` command."""

from __future__ import annotations

import numpy as np

from pentabot.cli import main
from pentabot.model import field
from pentabot.sim.batch import BatchSim
from pentabot.model.scenario import load_scenario
from pentabot.model.targets import TargetSchedule, path_target_at, sequence_target_at, target_sequence


def test_benchmark_sequence_is_seeded_inside_the_inner_80_percent_and_moves():
    s = load_scenario("2d")
    seq = target_sequence(s, 21, seed=3)
    np.testing.assert_array_equal(seq, target_sequence(s, 21, seed=3))
    assert not np.array_equal(seq, target_sequence(s, 21, seed=4))
    inner = s.workspace_half_m * 0.8
    assert (np.abs(seq - s.workspace_center_m) <= inner + 1e-12).all()
    steps = np.linalg.norm(np.diff(seq, axis=0), axis=1)
    assert steps.min() >= 0.25 * np.linalg.norm(s.workspace_size_m)
    np.testing.assert_array_equal(sequence_target_at(np.array([0.0, 3.1, 1e9]), seq, 3.0), seq[[0, 1, 20]])


def test_transport_path_is_continuous_and_visits_waypoints():
    s = load_scenario("transport")
    w = np.array(s.episode.path_waypoints_m)
    leg = s.episode.path_leg_s
    np.testing.assert_allclose(path_target_at(np.arange(len(w) + 1) * leg, w, leg), np.vstack([w, w[:1]]), atol=1e-12)
    t = np.linspace(0, 2 * len(w) * leg, 4001)
    p = path_target_at(t, w, leg)
    assert np.abs(np.diff(p, axis=0)).max() < 1e-3  # no jumps
    sched = TargetSchedule(s, 2, np.random.default_rng(0))
    sched.reset()
    np.testing.assert_allclose(sched.update(np.array([0.0, leg])), w[:2])


def test_randomized_rigs_start_at_their_own_hold_current():
    s = load_scenario("2d")
    sim = BatchSim(s, 64, seed=0, randomize={"mass": 0.2, "k": 0.1, "coil_r": 0.1})
    sim.reset()
    phys = sim.physics
    assert np.std(phys.inv_mass) > 0 and np.std(phys._kernel.k) > 0
    k_rel = np.asarray(phys._kernel.k) / s.k
    mag = field.magnetic_force(phys.pos_m, phys.current_a, s) * k_rel[:, None]  # force is linear in k
    weight = np.asarray(phys.weight_acc) / np.asarray(phys.inv_mass)
    resid = np.abs(mag[:, 1] - weight) / weight
    assert np.percentile(resid, 90) < 0.01


def test_bench_env_command_prints_a_table(capsys):
    rc = main(["bench", "env", "--scenario", "2d", "--n", "4", "--repeats", "1", "--env-steps", "40"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "PentabotVecEnv" in out and "physics" in out and "env-steps/s" in out


def test_bench_env_bad_option_is_a_clear_error(capsys):
    assert main(["bench", "env", "--n", "0"]) == 2
    assert "--n" in capsys.readouterr().err
