"""Periodic evaluation of a policy during training on the control bench's metric, and keeping the best model.

The policy is scored as it ships: the PolicyGraph (normalization + actor + clipping, the module the
ONNX export traces) plus the scenario's action remapping and the adaptive load gain the export
will give it (`load_adapt`, with OnnxPolicy's bumpless handover), driven by `run_bench` on a short fixed
target sequence. Score (lower is better) = mean over axes of the relative mean error
- success_weight * the fraction of targets reached and held (+ contact_step_cost per control period of wall
contact).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback

from pentabot.training.policy_graph import PolicyGraph, build_policy_graph


class PolicyGraphController:
    """A Controller (pentabot.model.controller) running a PolicyGraph in torch, with remapping if trained with it."""

    def __init__(
        self, graph: PolicyGraph, scenario: Any, remap: bool, name: str = "policy", obs_version: int = 1,
        load_adapt: str | None = None,
    ) -> None:
        from pentabot.model.controllers.load_adapt import LoadAdapter, LoadAdaptSettings
        from pentabot.model.observation import PolicyObservation

        self.graph = graph
        self._observation = PolicyObservation(scenario, obs_version)
        self.scenario = scenario
        self.remap = bool(remap)
        self.name = name
        # The policy's own output before remapping (as OnnxPolicy.last_action): the observation's "previous action".
        self.last_action = np.zeros(int(scenario.n_coils), np.float32)
        # load_adapt: LoadAdaptSettings text, as the run's meta records it; off when None or ''
        self.adapter = LoadAdapter(LoadAdaptSettings.from_text(load_adapt) if load_adapt else LoadAdaptSettings(),
                                   scenario.control_period_s)

    def reset(self) -> None:
        """The observation builder carries the frame history; the last action, the v2 extension and the
        load gain are reset."""
        self.last_action = np.zeros(int(self.scenario.n_coils), np.float32)
        self._observation.reset()
        self.adapter.reset()

    def handover(self, pos_m: np.ndarray, current_a: np.ndarray) -> None:
        """Bumpless take-over, as OnnxPolicy.handover: the load gain starts from the holding currents' force."""
        self.adapter.handover_at(pos_m, current_a, self.scenario)

    def act(self, inp: Any) -> np.ndarray:
        obs = torch.as_tensor(self._observation(inp.obs))
        with torch.no_grad():
            action = self.graph(obs).numpy()[0].astype(np.float64)
        self.last_action = action.astype(np.float32)
        if self.remap:
            from pentabot.model.remap import apply_remap

            action = apply_remap(action[None, :], np.asarray(inp.pos_m, float)[None, :], self.scenario, enabled=True)[0]
        if self.adapter.settings.enabled:
            self.adapter.update(inp.target_m, inp.pos_m, inp.vel_m_s)
            return self.adapter.apply(action)
        return np.clip(action, -1.0, 1.0)


@dataclass
class EvalResult:
    """One bench evaluation: the score and the figures it came from."""

    score: float
    rel_error: list[float]
    success_rate: float
    mean_speed_mm_s: float
    wall_s: float
    contact_steps: int = 0  # control periods with the ball touching a wall or keep-out (the first scenario)

    def as_row(self) -> dict[str, Any]:
        row: dict[str, Any] = {"score": self.score}
        for i, e in enumerate(self.rel_error):
            row[f"rel_error_{'xyz'[i]}"] = e
        row["success_rate"] = self.success_rate
        row["mean_speed_mm_s"] = self.mean_speed_mm_s
        row["eval_wall_s"] = self.wall_s
        row["contact_steps"] = self.contact_steps
        return row


def _metrics_of(result: Any) -> Any:
    """The RunMetrics inside a BenchResult (or the object itself if it is one)."""
    for attr in ("metrics", "run_metrics"):
        if hasattr(result, attr):
            return getattr(result, attr)
    return result


def bench_score(rel_error: np.ndarray, success_rate: float, success_weight: float, contact_steps: int = 0,
                contact_step_cost: float = 0.0) -> float:
    """Lower is better: mean relative error minus a bonus for reached-and-held targets, plus a cost per
    control period of wall contact (a rig's ball that grazes the enclosure)."""
    err = float(np.mean(rel_error))
    if not math.isfinite(err):
        return float("inf")
    succ = 0.0 if not math.isfinite(success_rate) else float(success_rate)
    return err - success_weight * succ + contact_step_cost * int(contact_steps)


def evaluate_on_bench(controller: Any, scenario: Any, eval_cfg: dict[str, Any]) -> EvalResult:
    """Run the control bench once with `controller` on the evaluation's fixed target sequence
    (figures of that run); with eval.extra_scenarios the score is the mean over it and those."""
    from pentabot.model.scenario import load_scenario
    from pentabot.sim.closed_loop import run_bench

    t0 = time.perf_counter()
    scores: list[float] = []
    first = None
    for scn in [scenario, *eval_cfg.get("extra_scenarios", [])]:
        scn = scn if not isinstance(scn, str) else load_scenario(scn)
        result = run_bench(
            scn,
            controller,
            seed=int(eval_cfg["seed"]),
            switches=int(eval_cfg["n_targets"]),
            dwell_s=float(eval_cfg["dwell_s"]),
        )
        m = _metrics_of(result)
        rel = np.asarray(m.rel_error, dtype=float)
        succ = float(m.success_rate) if math.isfinite(float(m.success_rate)) else 0.0
        contacts = int(np.count_nonzero(result.contact)) if hasattr(result, "contact") else 0
        scores.append(bench_score(rel, succ, float(eval_cfg["success_weight"]), contacts,
                                  float(eval_cfg.get("contact_step_cost", 0.0))))
        if first is None:
            first = (rel, float(m.success_rate), float(m.mean_speed_m_s) * 1000.0, contacts)
    wall = time.perf_counter() - t0
    assert first is not None, "evaluation needs at least one seed"
    rel, succ, speed, contacts = first
    return EvalResult(float(np.mean(scores)), [float(x) for x in rel], succ, speed, wall, contacts)


class BenchEvalCallback(BaseCallback):
    """Every `every_steps` env steps: score the current policy on the bench; save it to best/ if it improved.

    Also logs the figures to TensorBoard (tags eval/*) and appends them to the run's evals.csv.
    """

    def __init__(
        self,
        run: Any,
        scenario: Any,
        remap: bool,
        eval_cfg: dict[str, Any],
        save_model: Any,
        wall_clock: Any = None,
        verbose: int = 0,
        obs_version: int = 1,
        on_eval: Any = None,
        load_adapt: str | None = None,
        average: Any = None,
    ) -> None:
        super().__init__(verbose)
        self.average = average  # a PolicyAverage (policy_average.py) scored beside the actor, or None
        self.load_adapt = load_adapt  # the load gain the export gives the policy: evaluated with it
        self.on_eval = on_eval  # callable(step, EvalResult) -> True to stop training (a sweep's early stopping)
        self.stop_requested = False
        self.obs_version = int(obs_version)
        self.wall_clock = wall_clock  # callable -> training wall time so far (s), for evals.csv
        self.run = run
        self.scenario = scenario
        self.remap = remap
        self.eval_cfg = eval_cfg
        self.every = int(eval_cfg["every_steps"])
        self.save_model = save_model  # callable(folder) saving model (+ VecNormalize) there
        best = run.model_dir("best") / "best.json"
        self.best_score = json.loads(best.read_text())["score"] if best.is_file() else float("inf")
        self.next_eval = None  # set at training start from num_timesteps (resume-safe)
        self.last: EvalResult | None = None

    def _on_training_start(self) -> None:
        self.next_eval = (self.num_timesteps // self.every + 1) * self.every

    def _on_step(self) -> bool:
        if self.next_eval is not None and self.num_timesteps >= self.next_eval:
            self.evaluate_now()
            self.next_eval = (self.num_timesteps // self.every + 1) * self.every
        return not self.stop_requested

    def _score_current(self) -> EvalResult:
        from stable_baselines3.common.vec_env import VecNormalize

        vecnorm = self.model.get_vec_normalize_env() if self.model is not None else None
        graph = build_policy_graph(self.model, vecnorm if isinstance(vecnorm, VecNormalize) else None)
        ctrl = PolicyGraphController(graph, self.scenario, self.remap, obs_version=self.obs_version,
                                     load_adapt=self.load_adapt)
        return evaluate_on_bench(ctrl, self.scenario, self.eval_cfg)

    def evaluate_now(self) -> EvalResult:
        """Evaluate the model as it is now (and its weight average, if kept); keep the better of them as
        best/ if its score is the lowest so far. Returns the actor's own result."""
        res = self._score_current()
        self.last = res
        wall = float(self.wall_clock()) if self.wall_clock is not None else float("nan")
        # best_from_steps: a warm start's early evaluations score the copied policy, not what training made
        eligible = self.num_timesteps > int(self.eval_cfg.get("best_from_steps", 0))
        self._record(res, wall, eligible, "actor")
        if self.average is not None:
            with self.average.swapped_in():
                self._record(self._score_current(), wall, eligible, "average")
        # after a stop, the run's closing evaluation is not reported again
        if self.on_eval is not None and not self.stop_requested and self.on_eval(int(self.num_timesteps), res):
            self.stop_requested = True
        return res

    def _record(self, res: EvalResult, wall: float, eligible: bool, weights: str) -> None:
        """Log one evaluation of the actor (evals.csv, eval/*) or of its average (evals_average.csv,
        eval_average/*), and keep the model as it is now as best/ if it improved."""
        improved = eligible and res.score < self.best_score
        if improved:
            self._keep_best(res, wall, weights)
        tag, csv_name = ("eval", "evals.csv") if weights == "actor" else ("eval_average", "evals_average.csv")
        for k, v in res.as_row().items():
            self.logger.record(f"{tag}/{k}", v)
        self.run.append_csv(
            csv_name, {"step": self.num_timesteps, "train_wall_s": wall, **res.as_row(), "best": int(improved)}
        )
        if self.verbose:
            rel = " ".join(f"{e:.4f}" for e in res.rel_error)
            print(
                f"eval @ {self.num_timesteps}{'' if weights == 'actor' else ' (weight average)'}: rel_error {rel} "
                f"success {res.success_rate:.2f} score {res.score:.4f}{' (best)' if improved else ''}"
            )

    def _keep_best(self, res: EvalResult, wall: float, weights: str) -> None:
        """Save the model as it is now (weights: 'actor', or 'average' while swapped in) to best/."""
        self.best_score = res.score
        folder = self.run.model_dir("best")
        self.save_model(folder)
        (folder / "best.json").write_text(
            json.dumps({"step": self.num_timesteps, "train_wall_s": wall, **res.as_row(), "weights": weights},
                       indent=2) + "\n",
            encoding="utf-8",
        )
