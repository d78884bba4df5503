"""The tests the paper reports, from scipy.stats: Wilcoxon signed-rank, binomial intervals, McNemar."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy import stats


@dataclass(frozen=True)
class PairedTest:
    test: str
    n: int               # pairs
    nonzero: int         # pairs that differ (Wilcoxon drops ties at zero)
    statistic: float | None
    p: float | None      # None: no pair differs, nothing to test
    mean_difference: float

    def as_dict(self) -> dict:
        return asdict(self)


def wilcoxon_greater(a: np.ndarray, b: np.ndarray) -> PairedTest:
    """One-sided Wilcoxon signed-rank test that ``a`` is greater than ``b`` (paired), as in the paper's
    Table II. Pairs with a NaN on either side are dropped; zero differences are dropped (Wilcoxon's
    own convention)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.shape != b.shape:
        raise ValueError(f"paired samples differ in length: {a.shape} vs {b.shape}")
    keep = np.isfinite(a) & np.isfinite(b)
    d = a[keep] - b[keep]
    nonzero = int(np.count_nonzero(d))
    mean = float(d.mean()) if len(d) else float("nan")
    if nonzero == 0:
        return PairedTest("wilcoxon signed-rank, one-sided (greater)", int(len(d)), 0, None, None, mean)
    # Ties at zero go before the call: scipy then uses the exact null distribution (n <= 50),
    # which it gives up for the normal approximation when it has to drop zeros itself.
    nz = d != 0
    res = stats.wilcoxon(a[keep][nz], b[keep][nz], alternative="greater")
    return PairedTest("wilcoxon signed-rank, one-sided (greater)", int(len(d)), nonzero, float(res.statistic),
                      float(res.pvalue), mean)


@dataclass(frozen=True)
class Proportion:
    successes: int
    trials: int
    rate: float
    ci_low: float
    ci_high: float
    method: str = "wilson, 95 %"

    def as_dict(self) -> dict:
        return asdict(self)


def success_rate(successes: int, trials: int, confidence: float = 0.95) -> Proportion:
    """Success rate with its binomial (Wilson score) confidence interval."""
    if trials == 0:
        return Proportion(0, 0, float("nan"), float("nan"), float("nan"))
    ci = stats.binomtest(successes, trials).proportion_ci(confidence, method="wilson")
    return Proportion(successes, trials, successes / trials, float(ci.low), float(ci.high),
                      f"wilson, {confidence:.0%}")


def mcnemar_exact(a: np.ndarray, b: np.ndarray) -> dict:
    """Exact McNemar test on paired successes (bool arrays): a binomial test on the discordant
    pairs (a won, b lost) vs (b won, a lost), two-sided."""
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    if a.shape != b.shape:
        raise ValueError(f"paired outcomes differ in length: {a.shape} vs {b.shape}")
    a_only, b_only = int((a & ~b).sum()), int((~a & b).sum())
    n = a_only + b_only
    p = float(stats.binomtest(a_only, n, 0.5).pvalue) if n else None
    return {"test": "McNemar exact (binomial on discordant pairs), two-sided", "pairs": int(len(a)),
            "a_only": a_only, "b_only": b_only, "p": p}
