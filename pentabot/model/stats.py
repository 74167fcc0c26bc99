"""Means with a 95 % confidence interval over a few runs (seeds): Student's t-interval.

Used where results are reported over seeds (`pentabot sweep`'s table, model cards). With n runs
the interval is mean +- t(0.975, n-1) * s / sqrt(n), s the sample standard deviation: it assumes
the per-seed figures are roughly normal, which is what one can say with 5 seeds; a bootstrap
would need many more runs to be better than that. Non-finite values (a speed of a run that
reached no target) are left out and the count says how many were used.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

# Two-sided 95 % quantiles t(0.975, df) for df = 1..30 (standard tables); above 30 the
# Cornish-Fisher expansion around the normal quantile is within 1e-4 of the exact value.
_T975 = (
    12.7062, 4.3027, 3.1824, 2.7764, 2.5706, 2.4469, 2.3646, 2.3060, 2.2622, 2.2281,
    2.2010, 2.1788, 2.1604, 2.1448, 2.1314, 2.1199, 2.1098, 2.1009, 2.0930, 2.0860,
    2.0796, 2.0739, 2.0687, 2.0639, 2.0595, 2.0555, 2.0518, 2.0484, 2.0452, 2.0423,
)
_Z975 = 1.959963984540054


def t_quantile_975(df: int) -> float:
    """t(0.975, df): the multiplier of the standard error for a two-sided 95 % interval."""
    if df < 1:
        raise ValueError(f"degrees of freedom must be >= 1, got {df}")
    if df <= len(_T975):
        return _T975[df - 1]
    z = _Z975
    g1 = (z**3 + z) / 4.0
    g2 = (5 * z**5 + 16 * z**3 + 3 * z) / 96.0
    g3 = (3 * z**7 + 19 * z**5 + 17 * z**3 - 15 * z) / 384.0
    return z + g1 / df + g2 / df**2 + g3 / df**3


@dataclass(frozen=True)
class Interval:
    """Mean and 95 % t-interval of `n` finite values (lo = hi = nan when n < 2)."""

    mean: float
    lo: float
    hi: float
    n: int

    @property
    def half_width(self) -> float:
        return (self.hi - self.lo) / 2.0

    def format(self, spec: str = ".4f", scale: float = 1.0) -> str:
        """`mean [lo, hi]`, `mean` alone for one value, `n/a` for none."""
        if self.n == 0:
            return "n/a"
        if self.n == 1 or not math.isfinite(self.lo):
            return f"{self.mean * scale:{spec}}"
        return f"{self.mean * scale:{spec}} [{self.lo * scale:{spec}}, {self.hi * scale:{spec}}]"


def t_interval(values: Iterable[float]) -> Interval:
    """The mean and 95 % Student t-interval of the finite `values`."""
    xs = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    n = len(xs)
    if n == 0:
        return Interval(math.nan, math.nan, math.nan, 0)
    mean = sum(xs) / n
    if n == 1:
        return Interval(mean, math.nan, math.nan, 1)
    sd = math.sqrt(sum((x - mean) ** 2 for x in xs) / (n - 1))
    half = t_quantile_975(n - 1) * sd / math.sqrt(n)
    return Interval(mean, mean - half, mean + half, n)


def welch_interval(a: Iterable[float], b: Iterable[float]) -> Interval:
    """The difference of means mean(a) - mean(b) and its 95 % Welch t-interval (unequal variances; the
    Welch-Satterthwaite degrees of freedom rounded down, which widens the interval slightly). A side with one
    value is a fixed reference (a deterministic baseline run): the interval is the other side's t-interval."""
    xa = [float(v) for v in a if v is not None and math.isfinite(float(v))]
    xb = [float(v) for v in b if v is not None and math.isfinite(float(v))]
    if not xa or not xb:
        return Interval(math.nan, math.nan, math.nan, 0)
    ia, ib = t_interval(xa), t_interval(xb)
    diff = ia.mean - ib.mean
    n = min(len(xa), len(xb))
    if len(xa) < 2 and len(xb) < 2:
        return Interval(diff, math.nan, math.nan, n)
    if len(xb) == 1 or len(xa) == 1:  # one side is a single reference value: the other side's t-interval, shifted
        iv, sign = (ia, 1.0) if len(xb) == 1 else (ib, -1.0)
        lo, hi = sorted((sign * (iv.lo - iv.mean) + diff, sign * (iv.hi - iv.mean) + diff))
        return Interval(diff, lo, hi, max(len(xa), len(xb)))
    va = sum((x - ia.mean) ** 2 for x in xa) / (len(xa) - 1) / len(xa)
    vb = sum((x - ib.mean) ** 2 for x in xb) / (len(xb) - 1) / len(xb)
    se = math.sqrt(va + vb)
    if se == 0.0:
        return Interval(diff, diff, diff, n)
    df = (va + vb) ** 2 / (va**2 / (len(xa) - 1) + vb**2 / (len(xb) - 1))
    half = t_quantile_975(max(1, int(math.floor(df)))) * se
    return Interval(diff, diff - half, diff + half, n)
