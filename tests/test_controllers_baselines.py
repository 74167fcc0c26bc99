"""Both classical baselines levitate the ball and track targets on the (shortened) control bench
in 2D and 3D, with the sensor model's noise and latency; gains files are validated."""

from __future__ import annotations

import numpy as np
import pytest

from pentabot.errors import ConfigError, PentabotError, UsageError
from pentabot.sim.closed_loop import run_bench
from pentabot.model.controller import ControlInput, Controller
from pentabot.model.controllers.factory import make_controller
from pentabot.model.controllers.gains import load_gains
from pentabot.model.controllers.model_based import ModelBasedController
from pentabot.model.controllers.pid import PidController
from pentabot.model.scenario import load_scenario

# The stated accuracy of the baselines on a 4-switch bench (2 s dwell): every axis' relative
# mean error below 0.045 (the paper's RL policy: 0.05 x, 0.0608 y in 2D; the shaped reference,
# reference.py, moves a little slower than a step would, for robustness), every target reached
# and held, the ball never resting on a wall for more than a few steps.
MAX_REL_ERROR = 0.045


@pytest.mark.parametrize("scenario_name", ["2d", "3d"])
@pytest.mark.parametrize("controller", ["pid", "model"])
def test_baseline_holds_and_tracks(scenario_name, controller):
    res = run_bench(scenario_name, controller, seed=0, switches=4, dwell_s=2.0)
    m = res.metrics
    assert np.all(m.rel_error < MAX_REL_ERROR), f"{controller} {scenario_name}: rel. error {m.rel_error}"
    assert m.success_rate == 1.0, f"{controller} {scenario_name}: {[s.reached for s in m.switches]}"
    assert res.contact_steps <= 10
    assert np.all(np.isfinite(res.pos_m))


def test_transport_path_is_tracked_with_the_payload():
    res = run_bench("transport", "model", seed=0, path_laps=0.5)
    assert res.mode == "path" and res.metrics.n_switches == 0
    assert np.all(res.metrics.rel_error < MAX_REL_ERROR), res.metrics.rel_error
    assert res.contact_steps == 0


def test_controllers_implement_the_one_interface():
    for name in ("2d", "3d"):
        s = load_scenario(name)
        for ctl in (PidController(s), ModelBasedController(s)):
            assert isinstance(ctl, Controller)
            ctl.reset()
            inp = ControlInput(s.workspace_center_m.copy(), np.zeros(s.dim), s.workspace_center_m.copy(), 0.0,
                               np.zeros(1, np.float32))
            duty = ctl.act(inp)
            assert duty.shape == (s.n_coils,) and np.all(np.abs(duty) <= 1.0)
            # Holding at the centre needs every used coil on its preferred sign.
            assert np.all(duty * s.polarity >= -1e-12)


def test_factory_builds_by_name_and_refuses_the_rest(tmp_path):
    s = load_scenario("2d")
    assert isinstance(make_controller("pid", s), PidController)
    assert isinstance(make_controller("model", s), ModelBasedController)
    with pytest.raises(UsageError, match="unknown controller 'lqr'"):
        make_controller("lqr", s)
    missing = tmp_path / "nothing.onnx"
    with pytest.raises(PentabotError, match="policy file not found"):
        make_controller(str(missing), s)


def test_gains_file_errors_name_the_key(tmp_path):
    s = load_scenario("2d")
    bad = tmp_path / "gains.toml"
    bad.write_text("[pid.2d]\nkp_1_s2 = [400.0, 400.0]\nki_1_s3 = [1.0, 1.0]\nkd_1_s = [30.0, 30.0]\nkp_typo = 1.0\n")
    with pytest.raises(ConfigError, match="pid.2d.kp_typo"):
        load_gains("pid", s, bad)
    bad.write_text("[pid.2d]\nkp_1_s2 = [400.0]\nki_1_s3 = [1.0, 1.0]\nkd_1_s = [30.0, 30.0]\n")
    with pytest.raises(ConfigError, match="kp_1_s2"):
        load_gains("pid", s, bad)
    bad.write_text("[model.3d]\nkp_1_s2 = [1.0, 1.0, 1.0]\nkd_1_s = [1.0, 1.0, 1.0]\n")
    with pytest.raises(ConfigError, match=r"\[pid.2d\]"):
        load_gains("pid", s, bad)
    # The transport rig (2D) falls back to the 2D tables of the shipped file.
    assert load_gains("model", load_scenario("transport")).table == "model.2d"
