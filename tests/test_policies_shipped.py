"""The shipped policies: each has a model card whose bench figures a fresh bench run reproduces."""

from __future__ import annotations

import re

import pytest

from pentabot.sim.closed_loop import run_bench
from pentabot.model.controllers.onnx_policy import OnnxPolicy
from pentabot.model.scenario import load_scenario

from pentabot.policies import shipped_policies

SHIPPED = shipped_policies()


def test_the_required_policies_ship():
    names = {p.name for p in SHIPPED}
    assert {"pentabot2d_ppo.onnx", "pentabot3d_sac.onnx"} <= names
    for p in SHIPPED:
        assert p.with_suffix(".md").is_file(), f"{p.name} has no model card"


def _card_figures(card: str) -> tuple[str, list[float], int]:
    """(scenario, relative mean error per axis, targets reached) from a card's bench block."""
    cmd = re.search(r"\$ pentabot bench control --scenario (\S+) --controller (\S+)", card)
    assert cmd, "the card names the bench command that reproduces it"
    block = card[cmd.end():].split("```")[0]  # the first bench block (a card may show more)
    errors = [float(v) for v in re.findall(r"relative mean error [xyz]\s+([0-9.]+)", block)]
    success = re.search(r"success \(reached and held 0.5 s\)\s+(\d+)/\d+", block)
    assert success, "the card's bench block shows the success count"
    reached = int(success.group(1))
    return cmd.group(1), errors, reached


@pytest.mark.parametrize("policy", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_card_matches_a_fresh_bench_run(policy):
    scenario_name, card_errors, card_reached = _card_figures(policy.with_suffix(".md").read_text())
    scenario = load_scenario(scenario_name)
    res = run_bench(scenario, OnnxPolicy(policy, scenario), seed=0)  # the bench's defaults, as the card
    fresh = res.metrics.rel_error
    assert len(fresh) == len(card_errors)
    for got, want in zip(fresh, card_errors, strict=True):
        assert abs(got - want) <= 0.1 * want + 0.002, (list(fresh), card_errors)
    reached = sum(s.reached for s in res.metrics.switches)
    assert abs(reached - card_reached) <= 1


def test_the_default_controller_is_a_policy_trained_at_the_period_asked():
    from pentabot.sil.demo import default_controller

    assert default_controller("2d").endswith("pentabot2d_smooth.onnx")   # 10 ms, the paper's period
    assert default_controller("2d", 0.001).endswith("pentabot2d_1ms.onnx")
    assert default_controller("3d").endswith("pentabot3d_adaptive.onnx")
    assert default_controller("3d", 0.001) == "model"   # no 3D policy is trained at 1 ms
    assert default_controller("2d", 0.002) == "model"
    # the unseen 1 g payload: the policy with an adaptive load gain (the nominal one drops it)
    assert default_controller("transport").endswith("pentabot2d_smooth.onnx")
