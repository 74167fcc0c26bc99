"""A fine-tune at another control period keeps the discount's time constants (train.py, --from)."""

from __future__ import annotations

from pathlib import Path

import pytest

from pentabot.training.train import TrainOptions, _apply_discount, _load_model, _make_env, _prepare

SCENARIO_1MS = Path(__file__).resolve().parents[1] / "training" / "scenarios" / "2d_1ms.toml"


def test_a_1_ms_fine_tune_of_a_10_ms_run_looks_as_far_ahead_in_seconds(tmp_path, capsys):
    p = _prepare(TrainOptions(scenario=str(SCENARIO_1MS), from_run="pentabot2d_robust", runs_dir=tmp_path,
                              finetune_steps=1_000_000, n_envs=64))
    ppo = p.cfg["ppo"]
    # 0.99 per 10 ms step and 0.95 for GAE: the same decay per second at 1 ms steps
    assert ppo["gamma"] == pytest.approx(0.99 ** 0.1) and ppo["gae_lambda"] == pytest.approx(0.95 ** 0.1)
    assert p.cfg["actor_warmup_steps"] == 200_000  # a fifth of the fine-tune, the critic relearns its values
    assert p.cfg["eval"]["extra_scenarios"] == []  # the 10 ms transport evaluation is dropped
    out = capsys.readouterr().out
    assert "gamma 0.99 -> 0.998995" in out and "transport dropped" in out
    assert p.source is not None
    model = _load_model(p, p.source[0], _make_env(p), p.source[1], tb_dir=tmp_path / "tb")
    assert model.gamma == pytest.approx(0.99)  # a saved model keeps its own discount ...
    _apply_discount(model, p.cfg, "ppo")
    assert model.gamma == model.rollout_buffer.gamma == pytest.approx(0.99 ** 0.1)  # ... until told
    assert model.gae_lambda == model.rollout_buffer.gae_lambda == pytest.approx(0.95 ** 0.1)


def test_a_fine_tune_at_the_same_period_keeps_its_discount(tmp_path):
    p = _prepare(TrainOptions(scenario="2d", from_run="pentabot2d_robust", runs_dir=tmp_path, finetune_steps=1000))
    assert p.cfg["ppo"]["gamma"] == 0.99 and p.cfg["ppo"]["gae_lambda"] == 0.95 and p.cfg["actor_warmup_steps"] == 0
    assert p.cfg["eval"]["extra_scenarios"] == ["transport"]


def test_a_fine_tune_draws_with_its_own_seed_not_the_source_s(tmp_path):
    """SB3's load reseeds with the seed saved in the model; two fine-tunes of one source with different
    --seed must not draw the same episodes and exploration noise."""
    import torch

    draws = []
    for seed in (5, 6, 5):
        p = _prepare(TrainOptions(scenario="2d", from_run="pentabot2d_robust", runs_dir=tmp_path / str(seed),
                                  finetune_steps=1000, seed=seed, n_envs=64))
        assert p.source is not None
        model = _load_model(p, p.source[0], _make_env(p), p.source[1], tb_dir=tmp_path / "tb")
        assert model.seed == seed
        draws.append((torch.rand(4), model.env.reset()))
    assert not torch.equal(draws[0][0], draws[1][0]) and not (draws[0][1] == draws[1][1]).all()
    assert torch.equal(draws[0][0], draws[2][0]) and (draws[0][1] == draws[2][1]).all()
