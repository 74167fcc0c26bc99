"""Training callbacks for bookkeeping.

A tqdm progress bar with env steps/s, and checkpoints that make a run resumable.
"""

from __future__ import annotations

import json
import time
from typing import Any
from collections.abc import Callable

from stable_baselines3.common.callbacks import BaseCallback

from pentabot.training.curriculum import phase_at

PROGRESS_ROW_EVERY_S = 30.0


class ProgressCallback(BaseCallback):
    """A tqdm bar over the whole run (all phases), TensorBoard `time/env_steps_per_s`, and progress.csv rows.

    `train_wall_s()` is the run's training wall time so far, resumes included; `train_cpu_s()` the
    CPU time of the training processes (user + system, all threads), resumes included.
    """

    def __init__(
        self,
        run: Any,
        total_steps: int,
        steps_per_phase: int,
        prior_wall_s: float = 0.0,
        enabled: bool = True,
        n_phases: int = 3,
        prior_cpu_s: float = 0.0,
    ) -> None:
        super().__init__(0)
        self.n_phases = int(n_phases)
        self.prior_cpu_s = float(prior_cpu_s)
        self.cpu_start: float | None = None
        self.run = run
        self.total = int(total_steps)
        self.steps_per_phase = int(steps_per_phase)
        self.prior_wall_s = float(prior_wall_s)
        self.enabled = enabled
        self.bar: Any = None
        self.t_start: float | None = None
        self.last_row_t = 0.0
        self.last_row_steps = 0
        self.start_steps = 0
        self.shown = 0

    def train_wall_s(self) -> float:
        if self.t_start is None:
            return self.prior_wall_s
        return self.prior_wall_s + time.perf_counter() - self.t_start

    def train_cpu_s(self) -> float:
        if self.cpu_start is None:
            return self.prior_cpu_s
        return self.prior_cpu_s + time.process_time() - self.cpu_start

    def _on_training_start(self) -> None:
        from tqdm import tqdm

        self.t_start = time.perf_counter()
        self.cpu_start = time.process_time()
        self.last_row_t = self.t_start
        self.start_steps = self.last_row_steps = self.shown = int(self.num_timesteps)
        if self.enabled:
            self.bar = tqdm(
                total=self.total, initial=self.shown, unit="step", unit_scale=True, dynamic_ncols=True, smoothing=0.05
            )

    def _on_step(self) -> bool:
        now = time.perf_counter()
        steps = int(self.num_timesteps)
        if self.bar is not None and steps - self.shown >= 1000:
            self.bar.update(steps - self.shown)
            self.shown = steps
            phase = phase_at(steps, self.steps_per_phase, self.n_phases) + 1
            rate = (steps - self.start_steps) / max(now - (self.t_start or now), 1e-9)
            self.bar.set_postfix_str(f"phase {phase}/{self.n_phases}, {rate:,.0f} env steps/s", refresh=False)
        if now - self.last_row_t >= PROGRESS_ROW_EVERY_S:
            self._row(now, steps)
        return True

    def _row(self, now: float, steps: int) -> None:
        rate = (steps - self.last_row_steps) / max(now - self.last_row_t, 1e-9)
        self.logger.record("time/env_steps_per_s", rate)
        self.run.append_csv(
            "progress.csv",
            {
                "step": steps,
                "train_wall_s": self.train_wall_s(),
                "env_steps_per_s": rate,
                "phase": phase_at(steps, self.steps_per_phase, self.n_phases) + 1,
            },
        )
        self.last_row_t, self.last_row_steps = now, steps

    def _on_training_end(self) -> None:
        if self.t_start is not None:
            self._row(time.perf_counter(), int(self.num_timesteps))

    def close(self) -> None:
        if self.bar is not None:
            self.bar.update(max(int(self.num_timesteps) - self.shown, 0))
            self.bar.close()
            self.bar = None


class CheckpointCallback(BaseCallback):
    """Every `every_steps` env steps: a snapshot in checkpoints/ and the resumable state in latest/."""

    def __init__(self, run: Any, save: Callable[..., None], every_steps: int, progress: ProgressCallback) -> None:
        super().__init__(0)
        self.run = run
        self.save = save
        self.every = int(every_steps)
        self.progress = progress
        self.next_save: int | None = None

    def _on_training_start(self) -> None:
        self.next_save = (self.num_timesteps // self.every + 1) * self.every

    def _on_step(self) -> bool:
        if self.next_save is not None and self.num_timesteps >= self.next_save:
            steps = int(self.num_timesteps)
            snap = self.run.checkpoints_dir / f"step_{steps}"
            self.save(snap)
            self.save_latest(steps)
            self.next_save = (steps // self.every + 1) * self.every
        return True

    def save_latest(self, steps: int) -> None:
        """Write latest/ (model, statistics, replay buffer for off-policy) and its state.json.

        Written into latest.partial/ and renamed over latest/: a process killed while saving (kill -9, a sweep
        stopped) leaves the previous latest/ whole, so `--resume` never meets a cut-off model.zip."""
        import shutil

        folder = self.run.model_dir("latest")
        partial = folder.with_name("latest.partial")
        if partial.exists():
            shutil.rmtree(partial)
        self.save(partial, replay=True)
        state = {
            "num_timesteps": int(steps),
            "train_wall_s": self.progress.train_wall_s(),
            "train_cpu_s": self.progress.train_cpu_s(),
            "saved": time.strftime("%Y-%m-%dT%H:%M:%S"),
        }
        (partial / "state.json").write_text(json.dumps(state, indent=2) + "\n", encoding="utf-8")
        old = folder.with_name("latest.old")
        if old.exists():
            shutil.rmtree(old)
        if folder.exists():
            folder.rename(old)
        partial.rename(folder)
        shutil.rmtree(old, ignore_errors=True)


class WallBudgetCallback(BaseCallback):
    """Ends `learn()` once this session of training has run `max_wall_s` of wall-clock time, or used
    `max_cpu_s` of this process's CPU time (all its threads; None: no such limit), so a run on a
    budget still gets its final evaluation, final model and summary. The CPU budget is the one a
    loaded machine does not shrink: trials that share the cores with other work still get the same
    computation (their wall time grows instead)."""

    def __init__(self, max_wall_s: float | None, train_wall_s: Callable[[], float], prior_wall_s: float = 0.0,
                 max_cpu_s: float | None = None, train_cpu_s: Callable[[], float] | None = None,
                 prior_cpu_s: float = 0.0) -> None:
        super().__init__(0)
        self.max_wall_s = max_wall_s
        self.max_cpu_s = max_cpu_s
        self.train_wall_s = train_wall_s
        self.prior_wall_s = float(prior_wall_s)
        self.train_cpu_s = train_cpu_s or time.process_time
        self.prior_cpu_s = float(prior_cpu_s) if train_cpu_s else time.process_time()
        self.stopped_at: int | None = None

    def _on_step(self) -> bool:
        wall_over = self.max_wall_s is not None and self.train_wall_s() - self.prior_wall_s >= self.max_wall_s
        cpu_over = self.max_cpu_s is not None and self.train_cpu_s() - self.prior_cpu_s >= self.max_cpu_s
        if not (wall_over or cpu_over):
            return True
        self.stopped_at = int(self.num_timesteps)
        return False
