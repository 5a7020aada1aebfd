"""Interval estimates for campaign figures: Wilson score intervals, median and p95.

A completion rate k/n from n Bernoulli trials carries the 95 % Wilson score
interval (E. B. Wilson, JASA 22 (1927) 209; R. G. Newcombe, Stat. Med. 17
(1998) 857, method 3): with p = k/n and z = Phi^-1(0.975) = 1.96,

    centre    = (p + z^2 / 2n) / (1 + z^2 / n)
    half-width = z / (1 + z^2 / n) * sqrt(p (1 - p) / n + z^2 / 4n^2)

It stays inside [0, 1] and is not degenerate at k = 0 or k = n (where it is
[0, z^2 / (n + z^2)] and [n / (n + z^2), 1]), unlike the normal approximation.
"""

from __future__ import annotations

import math
from statistics import NormalDist

import numpy as np


def wilson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float] | None:
    """The Wilson score interval (lo, hi) of a proportion k/n (fractions in [0, 1]); None if n = 0."""
    if n <= 0:
        return None
    if not 0 <= k <= n:
        raise ValueError(f"successes must be in [0, {n}], got {k}")
    z = NormalDist().inv_cdf(0.5 + confidence / 2)
    p, z2 = k / n, z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z / (1 + z2 / n) * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    # clamp only the rounding at the ends (at k = 0 the lower end is 0 analytically)
    return max(0.0, centre - half), min(1.0, centre + half)


def rate(k: int, n: int) -> dict:
    """{"k", "n", "pct", "ci95_pct": [lo, hi]} in percent, rounded to 0.1 (None when n = 0)."""
    ci = wilson(k, n)
    return {"k": k, "n": n, "pct": round(100.0 * k / n, 1) if n else None,
            "ci95_pct": [round(100.0 * ci[0], 1), round(100.0 * ci[1], 1)] if ci else None}


def median_p95(xs) -> dict:
    """{"median", "p95", "n"} of the finite values of xs (numpy's linear-interpolation quantiles:
    the p-quantile of sorted x_0..x_{n-1} is x at fractional index p (n - 1)); None when empty."""
    a = np.array([float(x) for x in xs if x is not None], float)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return {"median": None, "p95": None, "n": 0}
    return {"median": round(float(np.median(a)), 3), "p95": round(float(np.percentile(a, 95)), 3),
            "n": int(a.size)}
