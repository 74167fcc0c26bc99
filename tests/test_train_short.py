"""A few-thousand-step PPO 2D and SAC 3D run through `pentabot train`, resumed, exported and loaded as a controller."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from pentabot.cli import main
from pentabot.training.hyperparams import HYPERPARAMS_DIR

pytestmark = pytest.mark.slow

SMALL = {
    # Sizes that keep each run to seconds; the rest of each shipped file is used as is.
    "ppo": {"n_envs": 8, "ppo": {"n_steps": 64, "batch_size": 256, "n_epochs": 2}},
    "sac": {"n_envs": 4, "sac": {"learning_starts": 200, "batch_size": 64, "gradient_steps": 1, "buffer_size": 5000}},
}


def _small_config(tmp_path: Path, algo: str, scenario: str) -> Path:
    data = yaml.safe_load((HYPERPARAMS_DIR / f"{algo}_{scenario}.yaml").read_text())
    for key, value in SMALL[algo].items():
        if isinstance(value, dict):
            data[key].update(value)
        else:
            data[key] = value
    data["eval"].update({"every_steps": 1000, "n_targets": 2, "dwell_s": 0.5})
    data["checkpoint_every_steps"] = 1000
    p = tmp_path / f"{algo}_{scenario}.yaml"
    p.write_text(yaml.safe_dump(data), encoding="utf-8")
    return p


def _train(tmp_path: Path, scenario: str, algo: str, steps_per_phase: int) -> Path:
    cfg = _small_config(tmp_path, algo, scenario)
    code = main(
        [
            "train",
            "--scenario",
            scenario,
            "--algo",
            algo,
            "--config",
            str(cfg),
            "--steps-per-phase",
            str(steps_per_phase),
            "--seed",
            "3",
            "--runs-dir",
            str(tmp_path / "runs"),
            "--name",
            "t",
            "--no-progress",
        ]
    )
    assert code == 0
    return tmp_path / "runs" / f"{scenario}-{algo}-t"


def _rows(path: Path) -> list[dict[str, str]]:
    import csv

    with open(path, encoding="utf-8") as f:
        return list(csv.DictReader(f))


def test_ppo_2d_run_folder_resume_and_export(tmp_path, capsys):
    run = _train(tmp_path, "2d", "ppo", 1000)
    meta = json.loads((run / "meta.json").read_text())
    assert meta["algo"] == "ppo" and meta["scenario"] == "2d" and meta["seed"] == 3 and meta["remap"] is True
    assert meta["git_rev"] and meta["pentabot_version"]
    assert yaml.safe_load((run / "config.yaml").read_text())["n_envs"] == 8
    assert "--steps-per-phase 1000" in (run / "command.txt").read_text()
    assert any((run / "tb").rglob("events.out.tfevents.*"))
    for kind in ("best", "final", "latest"):
        assert (run / kind / "model.zip").is_file(), kind
    assert (run / "best" / "best.json").is_file()
    evals = _rows(run / "evals.csv")
    assert len(evals) >= 3 and all(np.isfinite(float(r["rel_error_x"])) for r in evals)
    summary = json.loads((run / "summary.json").read_text())
    assert summary["total_steps"] >= 3000 and summary["env_steps_per_s"] > 0
    # The curriculum reached its last phase: the env's reward widths were narrowed to (0.05, 10).
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(next((run / "tb").iterdir())))
    acc.Reload()
    sigma_p = [e.value for e in acc.Scalars("curriculum/sigma_p")]
    assert sigma_p[0] == pytest.approx(0.15) and sigma_p[-1] == pytest.approx(0.05)

    # Resume from an earlier checkpoint as after a crash: training continues to the planned total.
    first = sorted((run / "checkpoints").iterdir(), key=lambda p: int(p.name.split("_")[1]))[0]
    shutil.rmtree(run / "latest")
    shutil.copytree(first, run / "latest")
    (run / "latest" / "state.json").write_text(
        json.dumps({"num_timesteps": int(first.name.split("_")[1]), "train_wall_s": 1.0})
    )
    n_evals = len(evals)
    assert main(["train", "--resume", str(run), "--no-progress"]) == 0
    assert json.loads((run / "summary.json").read_text())["total_steps"] >= 3000
    assert len(_rows(run / "evals.csv")) > n_evals
    assert len((run / "command.txt").read_text().splitlines()) == 2

    # Export through the CLI, then run it behind the project's ONNX controller.
    out = tmp_path / "p2d.onnx"
    capsys.readouterr()
    assert main(["export", str(run), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "max abs diff" in printed
    from pentabot.model.controllers.onnx_policy import OnnxPolicy
    from pentabot.model.scenario import load_scenario
    from pentabot.training.export import read_metadata

    meta = read_metadata(out)
    assert meta["pentabot.scenario"] == "2d" and meta["pentabot.remap"] == "1" and meta["pentabot.n_coils"] == "2"
    OnnxPolicy(out, load_scenario("2d"))


def test_sac_3d_short_run(tmp_path):
    run = _train(tmp_path, "3d", "sac", 400)
    summary = json.loads((run / "summary.json").read_text())
    assert summary["total_steps"] >= 1200
    assert (run / "latest" / "replay_buffer.pkl").is_file()
    assert (run / "best" / "model.zip").is_file()
    from pentabot.training.export import export_run, read_metadata

    out, meta = export_run(run, tmp_path / "p3d.onnx")
    assert meta["pentabot.algo"] == "sac" and meta["pentabot.n_coils"] == "5"
    assert read_metadata(out)["pentabot.scenario"] == "3d"


def test_no_remap_is_recorded_and_exported(tmp_path):
    cfg = _small_config(tmp_path, "ppo", "2d")
    code = main(["train", "--scenario", "2d", "--algo", "ppo", "--config", str(cfg), "--steps-per-phase", "200",
                 "--no-remap", "--runs-dir", str(tmp_path / "runs"), "--name", "nr", "--no-progress"])
    assert code == 0
    run = tmp_path / "runs" / "2d-ppo-nr"
    assert json.loads((run / "meta.json").read_text())["remap"] is False
    from pentabot.training.export import export_run

    _, meta = export_run(run, tmp_path / "nr.onnx")
    assert meta["pentabot.remap"] == "0"
    # the envs observed through the scenario's tracker: the run and the policy file say so
    assert json.loads((run / "meta.json").read_text())["estimator"] == "tracker"
    assert meta["pentabot.estimator"] == "tracker"


def test_curriculum_sets_the_env_reward_widths_per_phase():
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor

    from pentabot.sim.vec_env import PentabotVecEnv
    from pentabot.training.curriculum import CurriculumCallback

    env = PentabotVecEnv("2d", 4, seed=0, sigma_p=1.0, sigma_v=1.0)
    model = PPO("MlpPolicy", VecMonitor(env), n_steps=16, batch_size=64, n_epochs=1, seed=0, device="cpu")
    seen = []

    class Spy(CurriculumCallback):
        def _on_rollout_start(self) -> None:
            super()._on_rollout_start()
            seen.append((self.num_timesteps, env.sim.sigma_p, env.sim.sigma_v_mm_s))

    model.learn(64 * 3, callback=Spy(steps_per_phase=64))
    by_phase = {step // 64: (sp, sv) for step, sp, sv in seen}
    assert by_phase[0] == (0.15, 50.0) and by_phase[1] == (0.10, 30.0) and by_phase[2] == (0.05, 10.0)


def test_same_seed_same_policy(tmp_path):
    import torch
    from stable_baselines3 import PPO

    params = []
    for name in ("a", "b"):
        cfg = _small_config(tmp_path, "ppo", "2d")
        assert main(["train", "--scenario", "2d", "--algo", "ppo", "--config", str(cfg), "--steps-per-phase", "300",
                     "--seed", "5", "--runs-dir", str(tmp_path / "runs"), "--name", name, "--no-progress"]) == 0
        model = PPO.load(str(tmp_path / "runs" / f"2d-ppo-{name}" / "final" / "model.zip"), device="cpu")
        params.append(torch.nn.utils.parameters_to_vector(model.policy.parameters()).detach())
    assert torch.equal(params[0], params[1])


def test_fine_tune_from_a_shipped_style_archive_on_an_identified_rig(tmp_path, capsys):
    # A tiny robust (domain-randomized, version-2 observation) run, packed as the shipped run
    # checkpoints are, then continued with --from on a rig scenario whose k is 10 % low.
    import torch
    from stable_baselines3 import PPO

    from pentabot.model.scenario import load_scenario
    from pentabot.training.export import read_metadata
    from pentabot.training.run_archive import pack_run

    data = yaml.safe_load((HYPERPARAMS_DIR / "ppo_2d_robust.yaml").read_text())
    data.update(n_envs=8, checkpoint_every_steps=1000, net_arch=[16, 16], init_policy="", actor_warmup_steps=0)
    data["ppo"].update(n_steps=64, batch_size=256, n_epochs=2)
    data["eval"].update(every_steps=100_000, n_targets=2, dwell_s=0.5, extra_scenarios=[])
    cfg = tmp_path / "robust.yaml"
    cfg.write_text(yaml.safe_dump(data), encoding="utf-8")
    runs = tmp_path / "runs"
    assert main(["train", "--scenario", "2d", "--algo", "ppo", "--config", str(cfg), "--steps-per-phase", "512",
                 "--runs-dir", str(runs), "--name", "src", "--no-progress"]) == 0
    # the source runs with an adaptive load gain (set at its export): the fine-tune's export keeps it
    src_meta = runs / "2d-ppo-src" / "meta.json"
    adapt = "rate 50 vel 0 clip 0.005 min 0.5 max 3"
    src_meta.write_text(json.dumps({**json.loads(src_meta.read_text()), "load_adapt": adapt}))
    archive = pack_run(runs / "2d-ppo-src", tmp_path / "shipped" / "pentabot2d_tiny.zip")
    rig = tmp_path / "rig.toml"
    nominal = Path(load_scenario("2d").source).read_text()
    rig_text = nominal.replace('name = "2d"', 'name = "rig"').replace("k = 1.3e-7", "k = 1.17e-7")
    rig.write_text(rig_text, encoding="utf-8")
    assert load_scenario(str(rig)).k == pytest.approx(1.17e-7)

    capsys.readouterr()
    assert main(["train", "--scenario", str(rig), "--from", str(archive), "--steps", "512", "--runs-dir", str(runs),
                 "--name", "tuned", "--no-progress"]) == 0
    run = runs / "rig-ppo-tuned"
    meta = json.loads((run / "meta.json").read_text())
    assert meta["scenario"] == "rig" and meta["phases"] == [[0.05, 10.0]] and str(archive) in meta["finetuned_from"]
    assert meta["obs_layout_version"] == 2 and meta["obs_dim"] == 27
    assert yaml.safe_load((run / "config.yaml").read_text())["domain"] == yaml.safe_load(
        (runs / "2d-ppo-src" / "config.yaml").read_text())["domain"]
    assert json.loads((run / "summary.json").read_text())["total_steps"] == 512
    # It continued the source's weights (one small update away), not a fresh network.
    src = PPO.load(str(runs / "2d-ppo-src" / "best" / "model.zip"), device="cpu").policy.state_dict()
    tuned = PPO.load(str(run / "final" / "model.zip"), device="cpu").policy.state_dict()
    fresh = PPO("MlpPolicy", "Pendulum-v1", policy_kwargs={"net_arch": [16, 16]}, device="cpu").policy.state_dict()
    key = "mlp_extractor.policy_net.0.weight"
    moved = torch.max(torch.abs(tuned[key] - src[key]))
    assert moved < 0.05 < torch.max(torch.abs(fresh[key][:, :3] - src[key][:, :3]))
    out = tmp_path / "rig.onnx"
    assert main(["export", str(run), "--out", str(out)]) == 0
    assert read_metadata(out)["pentabot.scenario"] == "rig" and read_metadata(out)["pentabot.obs_layout_version"] == "2"
    assert read_metadata(out)["pentabot.load_adapt"] == adapt and "from the run" in capsys.readouterr().out
    assert main(["export", str(run), "--out", str(out), "--load-adapt", "off"]) == 0
    assert "pentabot.load_adapt" not in read_metadata(out)

    # --config gives the fine-tune other hyperparameters (a smaller step size) on the source's networks ...
    slow = tmp_path / "slow.yaml"
    slow.write_text(yaml.safe_dump({**data, "ppo": {**data["ppo"], "learning_rate": 1e-5}}), encoding="utf-8")
    assert main(["train", "--scenario", str(rig), "--from", str(archive), "--config", str(slow), "--steps", "256",
                 "--runs-dir", str(runs), "--name", "slow", "--no-progress"]) == 0
    assert yaml.safe_load((runs / "rig-ppo-slow" / "config.yaml").read_text())["ppo"]["learning_rate"] == 1e-5
    assert f"--config {slow}" in (runs / "rig-ppo-slow" / "command.txt").read_text()  # what reproduces it
    # ... and is refused, with one line, where its networks would not hold the source's weights.
    wide = tmp_path / "wide.yaml"
    wide.write_text(yaml.safe_dump({**data, "net_arch": [32, 32]}), encoding="utf-8")
    capsys.readouterr()
    code = main(["train", "--scenario", str(rig), "--from", str(archive), "--config", str(wide), "--runs-dir",
                 str(runs)])
    assert code == 2 and "'net_arch' is [32, 32] but --from" in capsys.readouterr().err
    # Flags that would contradict the source's settings are refused with one line.
    argv = ["train", "--scenario", str(rig), "--from", str(archive), "--no-remap", "--runs-dir", str(runs)]
    code = main(argv)
    assert code == 2 and "--from keeps the source run's" in capsys.readouterr().err
    code = main(["train", "--scenario", "3d", "--from", str(archive), "--runs-dir", str(runs)])
    assert code == 2 and "fine-tune a run of the same rig" in capsys.readouterr().err


def test_a_shipped_source_s_load_gain_comes_from_its_policy_file():
    """A shipped run archive does not hold the load gain (it is set at export): `--from
    pentabot2d_robust` reads it from pentabot2d_robust.onnx, which pentabot2d_1ms lost that way."""
    from types import SimpleNamespace

    from pentabot.model.controllers.onnx_policy import LOAD_ADAPT_KEY
    from pentabot.policies import find_shipped, policy_metadata
    from pentabot.training.train import source_load_adapt

    robust = find_shipped("pentabot2d_robust.onnx")
    assert robust is not None
    want = policy_metadata(robust)[LOAD_ADAPT_KEY]
    bare: Any = SimpleNamespace(meta={})
    assert source_load_adapt("pentabot2d_robust", bare) == want
    assert source_load_adapt("pentabot/policies/runs/pentabot2d_robust.zip", bare) == want
    assert source_load_adapt("pentabot2d_ppo", bare) is None              # no load gain
    sourced: Any = SimpleNamespace(meta={"load_adapt": "x"})
    assert source_load_adapt("/tmp/some_run", sourced) == "x"


def test_a_load_gain_in_the_training_loop_is_recorded_and_exported(tmp_path, monkeypatch):
    from pentabot.sim import vec_env
    from pentabot.training import evaluate
    from pentabot.training.export import read_metadata

    adapt = "rate 50 vel 0 clip 0.005 min 0.5 max 3"
    cfg = _small_config(tmp_path, "ppo", "2d")
    data = yaml.safe_load(cfg.read_text())
    data["load_adapt"] = adapt
    cfg.write_text(yaml.safe_dump(data), encoding="utf-8")
    made = []
    orig = vec_env.PentabotVecEnv.__init__

    def spy(self, *a, **k):
        orig(self, *a, **k)
        made.append(self.sim.load_adapt)

    monkeypatch.setattr(vec_env.PentabotVecEnv, "__init__", spy)
    scored = []
    orig_ctrl = evaluate.PolicyGraphController.__init__

    def spy_ctrl(self, *a, **k):
        orig_ctrl(self, *a, **k)
        scored.append(self.adapter.settings.to_text() if self.adapter.settings.enabled else None)

    monkeypatch.setattr(evaluate.PolicyGraphController, "__init__", spy_ctrl)
    assert main(["train", "--scenario", "2d", "--config", str(cfg), "--steps-per-phase", "600", "--runs-dir",
                 str(tmp_path / "runs"), "--name", "la", "--no-progress"]) == 0
    assert made and made[0] is not None and made[0].settings.to_text() == adapt   # the envs run the gain
    assert scored and set(scored) == {adapt}   # and the training-time evaluation scores the policy with it
    run = tmp_path / "runs" / "2d-ppo-la"
    assert json.loads((run / "meta.json").read_text())["load_adapt"] == adapt
    out = tmp_path / "p.onnx"
    assert main(["export", str(run), "--out", str(out), "--no-check"]) == 0
    assert read_metadata(out)["pentabot.load_adapt"] == adapt   # and the policy runs with it
    kind = read_metadata(out)["pentabot.run"].rsplit("/", 1)[-1]   # the model the export took
    _evaluated_as_shipped(run / kind / "model.zip", out, adapt)


def _evaluated_as_shipped(model_zip: Path, policy: Path, adapt: str) -> None:
    """The training-time evaluation's controller acts as the exported file does on the host,
    load gain and bumpless handover included (on the transport rig, where the gain starts near 2)."""
    from stable_baselines3 import PPO

    from pentabot.model.controller import ControlInput
    from pentabot.model.controllers.onnx_policy import OnnxPolicy
    from pentabot.model.field import hold_currents
    from pentabot.model.observation import ObservationBuilder
    from pentabot.model.scenario import load_scenario
    from pentabot.training.evaluate import PolicyGraphController
    from pentabot.training.export import read_metadata
    from pentabot.training.policy_graph import build_policy_graph

    s = load_scenario("transport")
    graph = build_policy_graph(PPO.load(str(model_zip), device="cpu"))
    version = int(read_metadata(policy)["pentabot.obs_layout_version"])
    ours = PolicyGraphController(graph, s, remap=True, obs_version=version, load_adapt=adapt)
    host = OnnxPolicy(policy, s)
    pos = np.asarray(s.workspace_center_m, float)
    held, _ = hold_currents(pos[None, :], s)
    for c in (ours, host):
        c.reset()
        c.handover(pos, held[0])
    assert ours.adapter.scale == pytest.approx(host.adapter.scale) and ours.adapter.scale > 1.5
    rng = np.random.default_rng(2)
    obs_dim = ObservationBuilder(s).obs_dim
    for k in range(30):
        inp = ControlInput(pos + rng.normal(0, 0.002, 2), rng.normal(0, 0.02, 2), pos, 0.01 * k,
                           rng.normal(0, 0.3, obs_dim).astype(np.float32))
        np.testing.assert_allclose(ours.act(inp), host.act(inp), atol=2e-5)
    assert ours.adapter.scale == pytest.approx(host.adapter.scale, rel=1e-9)
