"""The statistics of the papers' tables: rates with intervals and two-sample tests.

* :func:`wilson_interval`: the 95 % score interval of a success rate (Wilson 1927),
  which stays inside [0, 1] and is not degenerate at 0 or n successes.
* :func:`two_proportion_test`: the two-sided pooled z-test of two success rates.
* :func:`welch_test`: Welch's unequal-variance t-test of two means (PaETS sec. 5,
  SMCP app. A.7), with the Student-t tail from the regularised incomplete beta
  function of :mod:`jax.scipy.special`.
* :func:`mean_interval`: the mean of a sample with its Student-t confidence interval
  (PaETS fig. 5's error bars over seeds), the quantile from :func:`student_t_quantile`.

Everything takes and returns plain Python and NumPy values.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

#: The two-sided 95 % quantile of the standard normal.
Z95 = 1.959963984540054


def _check_counts(successes: int, trials: int) -> None:
    if trials < 1 or not 0 <= successes <= trials:
        raise ValueError(
            f"need 0 <= successes <= trials and trials >= 1, got {successes} of {trials}"
        )


def wilson_interval(successes: int, trials: int) -> tuple[float, float]:
    """The 95 % Wilson score interval of a success rate.

    Args:
        successes: k.
        trials: n >= 1.

    Returns:
        ``(low, high)`` in [0, 1].

    Raises:
        ValueError: counts outside ``0 <= k <= n``, ``n >= 1``.
    """
    _check_counts(successes, trials)
    p, n, z2 = successes / trials, trials, Z95**2
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = Z95 * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    # At k = 0 (k = n) the lower (upper) end is exactly 0 (1); rounding may miss it.
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == trials else min(1.0, centre + half)
    return low, high


def two_proportion_test(k1: int, n1: int, k2: int, n2: int) -> float:
    """Two-sided p-value of the pooled z-test of two success rates.

    Args:
        k1: successes of the first sample.
        n1: its trials.
        k2: successes of the second sample.
        n2: its trials.

    Returns:
        The p-value; 1.0 when the pooled rate is 0 or 1 (no variance to test with).
    """
    _check_counts(k1, n1)
    _check_counts(k2, n2)
    pooled = (k1 + k2) / (n1 + n2)
    var = pooled * (1 - pooled) * (1 / n1 + 1 / n2)
    if var <= 0:
        return 1.0
    z = (k1 / n1 - k2 / n2) / math.sqrt(var)
    return math.erfc(abs(z) / math.sqrt(2))


def student_t_sf(t: float, df: float) -> float:
    """``P(T > t)`` of Student's t with ``df`` degrees of freedom (any real ``df > 0``).

    ``P(T > |t|) = I_x(df / 2, 1 / 2) / 2`` with ``x = df / (df + t^2)``, the
    regularised incomplete beta function (float32: about 7 significant digits).
    """
    import jax.numpy as jnp
    from jax.scipy.special import betainc

    if not df > 0:
        raise ValueError(f"degrees of freedom must be > 0, got {df}")
    x = jnp.float32(df / (df + t * t))
    tail = 0.5 * float(betainc(jnp.float32(df / 2), jnp.float32(0.5), x))
    return tail if t >= 0 else 1.0 - tail


def student_t_quantile(prob: float, df: float) -> float:
    """The ``prob`` quantile of Student's t with ``df`` degrees of freedom.

    Solves ``P(T > t) = 1 - prob`` by bisection on :func:`student_t_sf` (its float32
    tail gives about 6 significant digits).

    Args:
        prob: in (0, 1).
        df: degrees of freedom, > 0.

    Returns:
        ``t`` with ``P(T <= t) = prob``.

    Raises:
        ValueError: ``prob`` outside (0, 1) or ``df <= 0``.
    """
    if not 0.0 < prob < 1.0:
        raise ValueError(f"prob must be in (0, 1), got {prob}")
    if not df > 0:
        raise ValueError(f"degrees of freedom must be > 0, got {df}")
    if prob < 0.5:  # the distribution is symmetric
        return -student_t_quantile(1.0 - prob, df)
    tail = 1.0 - prob
    low, high = 0.0, 1.0
    while student_t_sf(high, df) > tail:
        low, high = high, 2.0 * high
        if high > 1e12:
            return math.inf
    for _ in range(60):
        mid = 0.5 * (low + high)
        if student_t_sf(mid, df) > tail:
            low = mid
        else:
            high = mid
        if high - low <= 1e-9 * high:
            break
    return 0.5 * (low + high)


def mean_interval(values: Sequence[float], level: float = 0.95) -> dict[str, float]:
    """The mean of a sample and its two-sided Student-t confidence interval.

    ``mean +- t_{(1 + level) / 2, n - 1} * s / sqrt(n)``, with ``s`` the sample
    standard deviation (``ddof=1``).

    Args:
        values: the sample, e.g. one metric over seeds (finite values).
        level: the confidence level, in (0, 1).

    Returns:
        ``n``, ``mean``, ``std``, ``half_width``, ``low`` and ``high``; with one
        value the interval (and ``std``) is NaN, with no spread it is the mean.

    Raises:
        ValueError: an empty sample or a non-finite value.
    """
    x = np.asarray(values, np.float64)
    if x.ndim != 1 or x.size < 1 or not np.all(np.isfinite(x)):
        raise ValueError(
            f"mean_interval needs at least 1 finite value, got {x.tolist()}"
        )
    mean = float(x.mean())
    if x.size < 2:
        nan = math.nan
        return {"n": 1, "mean": mean, "std": nan, "half_width": nan, "low": nan, "high": nan}
    std = float(x.std(ddof=1))
    half = 0.0
    if std > 0:
        half = student_t_quantile(0.5 + level / 2, x.size - 1) * std / math.sqrt(x.size)
    return {
        "n": int(x.size),
        "mean": mean,
        "std": std,
        "half_width": half,
        "low": mean - half,
        "high": mean + half,
    }


def welch_test(a: Sequence[float], b: Sequence[float]) -> dict[str, float]:
    """Welch's two-sided t-test of ``mean(a) = mean(b)``.

    Args:
        a: the first sample (at least 2 values).
        b: the second sample (at least 2 values).

    Returns:
        ``t``, ``df`` (Welch-Satterthwaite) and ``p_value``; with both variances 0
        the p-value is 1 for equal means and 0 otherwise.

    Raises:
        ValueError: a sample of fewer than 2 values or with a non-finite value.
    """
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    for name, x in (("a", a), ("b", b)):
        if x.ndim != 1 or x.size < 2 or not np.all(np.isfinite(x)):
            raise ValueError(
                f"welch_test needs at least 2 finite values in {name}, got {x.tolist()}"
            )
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    diff = a.mean() - b.mean()
    if va + vb == 0:
        t = math.copysign(math.inf, diff) if diff else 0.0
        return {"t": t, "df": math.nan, "p_value": 0.0 if diff else 1.0}
    t = diff / math.sqrt(va + vb)
    df = (va + vb) ** 2 / (va**2 / (a.size - 1) + vb**2 / (b.size - 1))
    return {"t": float(t), "df": float(df), "p_value": 2.0 * student_t_sf(abs(t), df)}


def welch_p_value(a: Sequence[float], b: Sequence[float] | None) -> float | None:
    """:func:`welch_test`'s p-value, or None where it is not defined.

    None if ``b`` is None (a row without its baseline) or either sample has fewer
    than 2 values (a single trial).
    """
    if b is None or len(a) < 2 or len(b) < 2:
        return None
    return welch_test(a, b)["p_value"]


__all__ = [
    "Z95",
    "mean_interval",
    "student_t_quantile",
    "student_t_sf",
    "two_proportion_test",
    "welch_p_value",
    "welch_test",
    "wilson_interval",
]
