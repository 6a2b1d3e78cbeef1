"""Statistics over seeds for the study tables: summaries, intervals, Welch's test, Holm's correction.

Rates are fractions in [0, 1] (one per seed); every function takes plain sequences of floats.

- :func:`summarize`: mean, sample standard deviation, min, max and the 95 % t-interval of the mean
  over seeds (``scipy.stats.t``).
- :func:`bootstrap_rate`: a percentile bootstrap over *starts* of the mean-over-seeds rate (the same
  resampled starts for every seed, ``scipy.stats.bootstrap``), the interval where the test set's
  own sampling error matters.
- :func:`welch`: Welch's unequal-variance t-test (``scipy.stats.ttest_ind``) with its degrees of
  freedom, and the smallest difference the two samples could have detected (two-sided
  ``alpha``, power ``1 - beta``: ``(t_{1-alpha/2} + t_{1-beta}) * se`` at Welch's degrees of freedom).
- :func:`holm`: Holm's step-down adjustment of several p-values (family-wise error).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats as sps

from torchtraj.errors import ConfigError


@dataclass(frozen=True)
class Summary:
    """Mean, sample sd, range and 95 % t-interval of ``n`` values."""

    n: int
    mean: float
    sd: float
    lo: float
    hi: float
    min: float
    max: float

    def fmt(self, scale: float = 100.0, digits: int = 1, bounds: tuple[float, float] | None = None) -> str:
        """``"mean +- sd [lo, hi]"`` in percent by default; ``bounds`` clip the interval (a rate's [0, 1])."""
        f = f"{{:.{digits}f}}"
        sd = "n/a" if math.isnan(self.sd) else f.format(self.sd * scale)
        if math.isnan(self.lo):
            return f"{f.format(self.mean * scale)} +- {sd}"
        lo, hi = (self.lo, self.hi) if bounds is None else (max(self.lo, bounds[0]), min(self.hi, bounds[1]))
        return f"{f.format(self.mean * scale)} +- {sd} [{f.format(lo * scale)}, {f.format(hi * scale)}]"


def _values(values: Sequence[float], name: str = "values") -> np.ndarray:
    arr = np.asarray(list(values), dtype=np.float64)
    if arr.ndim != 1 or arr.size == 0:
        raise ConfigError(f"{name}: expected a non-empty sequence of numbers, got {values!r}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{name}: every value must be finite, got {values!r}")
    return arr


def summarize(values: Sequence[float], confidence: float = 0.95) -> Summary:
    """Mean, sample sd (ddof 1) and the t-interval of the mean; one value gives NaN sd and interval."""
    arr = _values(values)
    n, mean = arr.size, float(arr.mean())
    if n < 2:
        return Summary(n, mean, math.nan, math.nan, math.nan, float(arr.min()), float(arr.max()))
    sd = float(arr.std(ddof=1))
    half = float(sps.t.ppf(0.5 + confidence / 2, n - 1)) * sd / math.sqrt(n)
    return Summary(n, mean, sd, mean - half, mean + half, float(arr.min()), float(arr.max()))


def bootstrap_rate(outcomes: np.ndarray, confidence: float = 0.95, n_resamples: int = 2000,
                   seed: int = 0) -> tuple[float, float]:
    """Percentile interval of the mean-over-seeds rate, resampling starts.

    ``outcomes (n_seeds, n_starts)`` holds 0/1 per seed and start (the same starts in every row).
    """
    arr = np.asarray(outcomes, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] < 2:
        raise ConfigError(f"outcomes: expected (n_seeds, n_starts >= 2), got shape {arr.shape}")
    per_start = arr.mean(0)  # a start's success over seeds: the rate is the mean of these
    res = sps.bootstrap((per_start,), np.mean, confidence_level=confidence, n_resamples=n_resamples,
                        method="percentile", random_state=np.random.default_rng(seed))
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


@dataclass(frozen=True)
class Welch:
    """Welch's test of ``mean(a) - mean(b)``: statistic, degrees of freedom, two-sided p-value and the
    smallest difference detectable at ``alpha`` with power ``power``."""

    difference: float
    t: float
    df: float
    p: float
    detectable: float


def welch(a: Sequence[float], b: Sequence[float], alpha: float = 0.05, power: float = 0.8) -> Welch:
    """Welch's unequal-variance t-test (two-sided) with its degrees of freedom."""
    xa, xb = _values(a, "a"), _values(b, "b")
    if xa.size < 2 or xb.size < 2:
        raise ConfigError(f"welch: need at least 2 values per sample, got {xa.size} and {xb.size}")
    diff = float(xa.mean() - xb.mean())
    va, vb = xa.var(ddof=1) / xa.size, xb.var(ddof=1) / xb.size
    se = math.sqrt(va + vb)
    if se == 0.0:
        return Welch(diff, math.inf if diff else 0.0, math.nan, 0.0 if diff else 1.0, 0.0)
    res = sps.ttest_ind(xa, xb, equal_var=False)
    df = float(res.df)
    detectable = (float(sps.t.ppf(1 - alpha / 2, df)) + float(sps.t.ppf(power, df))) * se
    return Welch(diff, float(res.statistic), df, float(res.pvalue), detectable)


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values, in the input's order (each at most 1, monotone in rank)."""
    p = _values(pvalues, "pvalues")
    if np.any((p < 0) | (p > 1)):
        raise ConfigError(f"pvalues must lie in [0, 1], got {list(pvalues)}")
    m = p.size
    order = np.argsort(p, kind="stable")
    adjusted = np.empty(m)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p[i]))
        adjusted[i] = running
    return adjusted.tolist()
