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


def mcnemar_pairs_needed(discordant: float, difference: float, alpha: float = 0.05, power: float = 0.8) -> float:
    """Paired scenes a two-sided McNemar test needs to detect a success-rate ``difference`` with
    ``power``, when a fraction ``discordant`` of the pairs disagree (Connor's approximation,
    Biometrics 1987: n = (z_a sqrt(psi) + z_b sqrt(psi - d^2))^2 / d^2)."""
    psi, d = float(discordant), abs(float(difference))
    if not 0.0 < d < 1.0 or not d * d < psi <= 1.0:
        raise ValueError(f"need 0 < difference^2 < discordant <= 1, got difference {difference}, "
                         f"discordant {discordant}")
    z_a, z_b = stats.norm.ppf(1.0 - alpha / 2.0), stats.norm.ppf(power)
    return float((z_a * np.sqrt(psi) + z_b * np.sqrt(psi - d * d)) ** 2 / (d * d))


def mcnemar_detectable_difference(pairs: int, discordant: float, alpha: float = 0.05, power: float = 0.8
                                  ) -> float | None:
    """The smallest success-rate difference ``pairs`` paired scenes detect with ``power`` at this
    discordance (the inverse of ``mcnemar_pairs_needed``); None when no difference up to the
    discordance itself can be detected."""
    from scipy.optimize import brentq

    psi = float(discordant)
    if pairs < 1 or not 0.0 < psi <= 1.0:
        return None
    top = np.sqrt(psi) * (1.0 - 1e-9)
    if mcnemar_pairs_needed(psi, top, alpha, power) > pairs:
        return None
    return float(brentq(lambda d: mcnemar_pairs_needed(psi, d, alpha, power) - pairs, 1e-6, top))


def power_analysis(a: np.ndarray, b: np.ndarray, difference: float = 0.10, alpha: float = 0.05,
                   power: float = 0.8) -> dict:
    """From paired outcomes: the observed discordance, the difference these pairs detect with
    ``power``, and the pairs needed to detect ``difference``."""
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    psi = float(np.mean(a != b)) if len(a) else float("nan")
    out = {"pairs": int(len(a)), "discordant_fraction": psi, "alpha": alpha, "power": power,
           "detectable_difference": None, "difference": difference, "pairs_needed_for_difference": None}
    if len(a) and psi > 0:
        out["detectable_difference"] = mcnemar_detectable_difference(len(a), psi, alpha, power)
        if difference * difference < psi:
            out["pairs_needed_for_difference"] = int(np.ceil(mcnemar_pairs_needed(psi, difference, alpha, power)))
    return out


def stratified_test(a: np.ndarray, b: np.ndarray, strata) -> dict:
    """Cochran-Mantel-Haenszel test that two methods' success odds are equal, stratified (by
    object): one 2 x 2 table (method x success) per stratum, statsmodels' ``StratifiedTable``,
    without continuity correction; with the Mantel-Haenszel pooled odds ratio (a over b)."""
    from statsmodels.stats.contingency_tables import StratifiedTable

    a, b, strata = np.asarray(a, bool), np.asarray(b, bool), np.asarray(strata)
    if not a.shape == b.shape == strata.shape:
        raise ValueError(f"outcomes and strata differ in length: {a.shape}, {b.shape}, {strata.shape}")
    tables = []
    for s in dict.fromkeys(strata.tolist()):
        m = strata == s
        t = np.array([[a[m].sum(), (~a[m]).sum()], [b[m].sum(), (~b[m]).sum()]], float)
        if t[:, 0].sum() > 0 and t[:, 1].sum() > 0:   # a stratum all success or all failure says nothing
            tables.append(t)
    out = {"test": "Cochran-Mantel-Haenszel, stratified by object, no continuity correction",
           "strata": int(len(dict.fromkeys(strata.tolist()))), "informative_strata": len(tables),
           "statistic": None, "p": None, "pooled_odds_ratio": None}
    if tables:
        st = StratifiedTable(tables)
        res = st.test_null_odds(correction=False)
        out.update(statistic=float(res.statistic), p=float(res.pvalue), pooled_odds_ratio=float(st.oddsratio_pooled))
    return out
