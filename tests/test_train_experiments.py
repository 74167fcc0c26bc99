"""`pentabot experiments`: sections run on the real bench, are kept, and are assembled into one report."""

from __future__ import annotations

import pytest

from pentabot.errors import UsageError
from pentabot.model.scenario import load_scenario
from pentabot.training.experiments import SECTIONS, perturbations, run_experiments


def test_every_robustness_setting_is_a_valid_changed_rig():
    nominal = load_scenario("2d")
    seen = set()
    for label, over in perturbations(nominal):
        plant = nominal.with_overrides(**over) if over else nominal
        key = (
            plant.k,
            plant.coil_r_ohm,
            plant.coil_l_h,
            plant.fluid.viscosity_pa_s,
            plant.camera.noise_m,
            plant.camera.latency_frames,
        )
        assert key not in seen, label  # each setting changes the rig
        seen.add(key)
    assert nominal.with_overrides(**dict(perturbations(nominal))["k -20%"]).k == pytest.approx(0.8 * nominal.k)


def test_sections_are_kept_and_assembled(tmp_path):
    out = tmp_path / "exp"
    report = run_experiments(None, None, [], out, switches=1, sections=("compare-2d",))
    text = report.read_text()
    assert "| PID |" in text and "| model-based |" in text
    assert (out / "2d_PID.png").is_file()
    # A later call with another section keeps the first one in the report.
    text = run_experiments(None, None, [], out, sections=("training",)).read_text()
    assert "| PID |" in text and "No run folders were given" in text
    assert "compare-3d" in text.split("## Not run", 1)[1]


def test_bad_input_is_refused(tmp_path):
    with pytest.raises(UsageError, match="unknown section"):
        run_experiments(None, None, [], tmp_path, sections=("compare-4d",))
    with pytest.raises(UsageError, match="policy file not found"):
        run_experiments(tmp_path / "none.onnx", None, [], tmp_path, sections=SECTIONS[:1])
    with pytest.raises(UsageError, match="not a run folder"):
        run_experiments(None, None, [tmp_path], tmp_path, sections=("training",))
