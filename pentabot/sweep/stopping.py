"""Early stopping of hopeless trials, decided on the training-time evaluation score (lower is better).

Three rules, each off unless the sweep file's [early_stop] table turns it on; a trial stops when
any of them says so, never before `grace_steps`:
- median: its best score so far is worse than the median of the other trials' best scores at
  the same step (the median stopping rule of Google Vizier, as in Ray Tune's MedianStoppingRule),
  once `min_trials` others have reached that step;
- max_score: its best score so far is still above `max_score` (an absolute bar);
- patience: `patience` evaluations in a row brought no improvement of at least `min_delta`
  (a learning rate of 0 or a collapsed policy: the score never moves).
The decision is made in the trial at each evaluation, against the reports of all trials so far
(a Ray actor holds them in a sweep; `Stopper` is the plain object it wraps, so tests need no Ray).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any


@dataclass
class Decision:
    """Whether to stop and why (for the trial's record and the progress output)."""

    stop: bool
    reason: str = ""


@dataclass
class Stopper:
    """The reports of every trial and the rules of the sweep's [early_stop] table."""

    rules: dict[str, Any]
    history: dict[str, list[tuple[int, float]]] = field(default_factory=dict)

    def best_at(self, trial: str, step: int) -> float | None:
        """The trial's best score over its evaluations at or before `step` (None if it has none)."""
        scores = [s for t, s in self.history.get(trial, []) if t <= step]
        return min(scores) if scores else None

    def report(self, trial: str, step: int, score: float) -> Decision:
        """Record one evaluation of `trial`; say whether it should stop now."""
        score = float(score) if math.isfinite(float(score)) else math.inf
        hist = self.history.setdefault(trial, [])
        hist.append((int(step), score))
        if step < int(self.rules.get("grace_steps", 0)):
            return Decision(False)
        best = min(s for _, s in hist)
        max_score = float(self.rules.get("max_score", 0.0))
        if max_score > 0 and best > max_score:
            return Decision(True, f"best score {best:.4f} above max_score {max_score:g} at step {step}")
        patience = int(self.rules.get("patience", 0))
        if patience and len(hist) > patience:
            delta = float(self.rules.get("min_delta", 0.0))
            before = min(s for _, s in hist[:-patience])
            recent = min(s for _, s in hist[-patience:])
            if not recent < before - delta:
                return Decision(True, f"no improvement over {patience} evaluations (best {before:.4f}) at step {step}")
        if self.rules.get("median"):
            others = [b for t in self.history if t != trial if (b := self._best_reached(t, step)) is not None]
            if len(others) >= int(self.rules.get("min_trials", 3)):
                med = _median(others)
                if best > med:
                    return Decision(
                        True, f"best score {best:.4f} worse than the median {med:.4f} of {len(others)} trials"
                        f" at step {step}"
                    )
        return Decision(False)

    def _best_reached(self, trial: str, step: int) -> float | None:
        """Best score at or before `step` of a trial that has been evaluated at `step` or later."""
        hist = self.history.get(trial, [])
        if not hist or max(t for t, _ in hist) < step:
            return None
        return self.best_at(trial, step)

    @property
    def active(self) -> bool:
        """Whether any rule is on (without one the trials need not report)."""
        return bool(self.rules.get("median") or self.rules.get("max_score") or self.rules.get("patience"))


def _median(values: list[float]) -> float:
    xs = sorted(values)
    n = len(xs)
    return xs[n // 2] if n % 2 else 0.5 * (xs[n // 2 - 1] + xs[n // 2])
