"""The statistics of the report: intervals, paired and unpaired tests, Holm.

Arms are compared over shared platforms (the unit of pairing). Definitions
(docs/report.md has them with their rationale):

- t interval: mean +- t_{0.975, n-1} sd / sqrt(n), sd with n - 1.
- Exact two-sided sign-flip p of |sum of the paired differences|: all 2^n
  sign patterns when n <= EXACT_SIGN_FLIP_MAX_N (the observed one included),
  else M random patterns, p = (hits + 1) / (M + 1). Smallest p: 2 / 2^n.
- Wilcoxon signed-rank p (scipy, zeros dropped), shown beside it.
- Unpaired permutation p of the difference of means when two arms share no
  platform (all relabellings when there are at most M, else M random ones).
- Percentile bootstrap CI of the mean difference: B resamples of the
  platforms from numpy.random.default_rng(seed), so that every measure with
  the same n sees the same resamples and the output is deterministic.
- Cohen's d_z (paired: mean / sd of the differences) and d_s (unpaired:
  difference of means / pooled sd).
- Holm's step-down adjustment over a family of tests.
"""
import itertools
import math
import warnings

import numpy as np
from scipy import stats as sps

EXACT_SIGN_FLIP_MAX_N = 20
ALPHA = 0.05


def mean_of(values):
    """Mean; exactly the value when all values are equal (math.fsum otherwise)."""
    x = [float(v) for v in values]
    if not x:
        return math.nan
    if min(x) == max(x):
        return x[0]
    return math.fsum(x) / len(x)


def nanmean(values):
    """mean_of over the values that are not NaN (NaN when none is)."""
    return mean_of([v for v in values if not math.isnan(v)])


def sd_of(values):
    """Sample standard deviation (n - 1); exactly 0 when all values are equal."""
    x = [float(v) for v in values]
    if len(x) < 2:
        return math.nan
    if min(x) == max(x):
        return 0.0
    m = math.fsum(x) / len(x)
    return math.sqrt(math.fsum((v - m) ** 2 for v in x) / (len(x) - 1))


def t_quantile(p, df):
    """Quantile p of Student's t with df degrees of freedom."""
    if not 0.0 < p < 1.0:
        raise ValueError("p must lie in (0, 1)")
    return float(sps.t.ppf(p, df))


def t_interval(values, level=0.95):
    """(mean, half-width of the Student t interval); half-width NaN for n < 2."""
    x = [float(v) for v in values if not math.isnan(float(v))]
    n = len(x)
    if n == 0:
        return math.nan, math.nan
    mean = mean_of(x)
    if n < 2:
        return mean, math.nan
    return mean, t_quantile(0.5 + level / 2.0, n - 1) * sd_of(x) / math.sqrt(n)


def _ties_tolerance(values):
    return 1e-9 * max(1.0, float(np.sum(np.abs(values))))


def sign_flip_p(diffs, permutations=100000, seed=0):
    """Two-sided paired sign-flip p-value of sum(diffs) (i.e. of the mean).

    Returns (p, exact): exact enumeration of all 2^n patterns for
    n <= EXACT_SIGN_FLIP_MAX_N, else Monte Carlo with (hits + 1) / (M + 1).
    """
    d = np.asarray(diffs, dtype=float)
    n = len(d)
    if n == 0:
        return math.nan, True
    observed = abs(float(np.sum(d)))
    tol = _ties_tolerance(d)
    if n <= EXACT_SIGN_FLIP_MAX_N:
        sums = np.zeros(1)
        for v in d:
            sums = np.concatenate((sums + v, sums - v))
        hits = int(np.count_nonzero(np.abs(sums) >= observed - tol))
        return hits / float(len(sums)), True
    rng = np.random.default_rng(seed)
    hits, left = 0, permutations
    while left > 0:
        k = min(left, 10000)
        signs = rng.integers(0, 2, size=(k, n)) * 2 - 1
        hits += int(np.count_nonzero(np.abs(signs @ d) >= observed - tol))
        left -= k
    return (hits + 1) / float(permutations + 1), False


def wilcoxon_p(diffs):
    """Two-sided Wilcoxon signed-rank p (scipy; zeros dropped; exact for small n
    without ties); 1.0 when every difference is 0, NaN without differences."""
    d = np.asarray(diffs, dtype=float)
    if len(d) == 0:
        return math.nan
    if np.all(np.abs(d) <= 1e-12 * max(1.0, float(np.max(np.abs(d))))):
        return 1.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return float(sps.wilcoxon(d).pvalue)


def mann_whitney_p(a, b):
    """Two-sided Mann-Whitney U p (scipy), the unpaired rank test."""
    if len(a) == 0 or len(b) == 0:
        return math.nan
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return float(sps.mannwhitneyu(a, b, alternative="two-sided").pvalue)


def unpaired_permutation_p(a, b, permutations=100000, seed=0):
    """Two-sided permutation p-value of mean(a) - mean(b); (p, exact)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    na, nb = len(a), len(b)
    if na == 0 or nb == 0:
        return math.nan, True
    pooled = np.concatenate((a, b))
    total, n = float(np.sum(pooled)), na + nb
    tol = _ties_tolerance(pooled) / min(na, nb)

    def stat(sa):
        return np.abs(sa / na - (total - sa) / nb)

    observed = float(stat(float(np.sum(a))))
    if math.comb(n, na) <= permutations:
        idx = np.array(list(itertools.combinations(range(n), na)), dtype=np.int64)
        s = stat(pooled[idx].sum(axis=1))
        return int(np.count_nonzero(s >= observed - tol)) / float(len(idx)), True
    rng = np.random.default_rng(seed)
    hits, left = 0, permutations
    while left > 0:
        k = min(left, 10000)
        perm = np.argsort(rng.random((k, n)), axis=1)[:, :na]
        hits += int(np.count_nonzero(stat(pooled[perm].sum(axis=1)) >= observed - tol))
        left -= k
    return (hits + 1) / float(permutations + 1), False


def bootstrap_ci(diffs, b=10000, seed=0, level=0.95):
    """Percentile bootstrap CI of the mean of `diffs` (resampling its entries)."""
    d = np.asarray(diffs, dtype=float)
    if len(d) == 0:
        return math.nan, math.nan
    rng = np.random.default_rng(seed)
    means = d[rng.integers(0, len(d), size=(b, len(d)))].mean(axis=1)
    lo, hi = np.percentile(means, [50.0 * (1 - level), 50.0 * (1 + level)])
    return float(lo), float(hi)


def bootstrap_ci_unpaired(a, b, resamples=10000, seed=0, level=0.95):
    """Percentile bootstrap CI of mean(a) - mean(b), each arm resampled on its own."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if len(a) == 0 or len(b) == 0:
        return math.nan, math.nan
    rng = np.random.default_rng(seed)
    ma = a[rng.integers(0, len(a), size=(resamples, len(a)))].mean(axis=1)
    mb = b[rng.integers(0, len(b), size=(resamples, len(b)))].mean(axis=1)
    lo, hi = np.percentile(ma - mb, [50.0 * (1 - level), 50.0 * (1 + level)])
    return float(lo), float(hi)


def cohen_dz(diffs):
    """(d_z, note): mean / sd of the paired differences."""
    d = np.asarray(diffs, dtype=float)
    if len(d) < 2:
        return math.nan, "n<2"
    mean, sd = mean_of(d), sd_of(d)
    scale = max(1.0, float(np.max(np.abs(d))))
    if sd <= 1e-12 * scale:
        if abs(mean) <= 1e-12 * scale:
            return math.nan, "sd=0, no difference"
        return math.copysign(math.inf, mean), "sd=0"
    return mean / sd, ""


def cohen_ds(a, b):
    """(d_s, note): difference of means / pooled sd."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    na, nb = len(a), len(b)
    if na < 2 or nb < 2:
        return math.nan, "n<2"
    mean = mean_of(a) - mean_of(b)
    pooled = math.sqrt(((na - 1) * sd_of(a) ** 2 + (nb - 1) * sd_of(b) ** 2)
                       / (na + nb - 2))
    if pooled <= 1e-12 * max(1.0, float(np.max(np.abs(np.concatenate((a, b)))))):
        if abs(mean) <= 1e-12:
            return math.nan, "sd=0, no difference"
        return math.copysign(math.inf, mean), "sd=0"
    return mean / pooled, ""


def holm(pvalues):
    """Holm-adjusted p-values, in the input order (NaN entries stay NaN, not counted)."""
    idx = [i for i, p in enumerate(pvalues) if not math.isnan(p)]
    order = sorted(idx, key=lambda i: pvalues[i])  # stable: ties keep input order
    m = len(order)
    out = [math.nan] * len(pvalues)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * pvalues[i]))
        out[i] = running
    return out


def smallest_sign_flip_p(n):
    """The smallest two-sided p of the exact sign-flip test over n pairs: 2 / 2^n."""
    return 2.0 / 2.0 ** n if n > 0 else math.nan


def smallest_unpaired_p(na, nb):
    """The smallest two-sided p of the exact unpaired permutation test."""
    c = math.comb(na + nb, na)
    return (2.0 if na == nb else 1.0) / c


def smallest_reachable_p(shared, na, nb, permutations):
    """The smallest p the report can give for a pair (paired if shared > 0)."""
    if shared:
        exact = smallest_sign_flip_p(shared)
        if shared > EXACT_SIGN_FLIP_MAX_N:
            return max(exact, 1.0 / (permutations + 1))
        return exact
    exact = smallest_unpaired_p(na, nb)
    if math.comb(na + nb, na) > permutations:
        return max(exact, 1.0 / (permutations + 1))
    return exact


def ema(values, s):
    """TensorBoard's smoothing: m_t = s m_{t-1} + (1 - s) x_t, debiased by 1 - s^t.

    NaN values are skipped (the previous smoothed value is repeated)."""
    out, m, t = [], 0.0, 0
    last = math.nan
    for x in values:
        x = float(x)
        if not math.isnan(x):
            t += 1
            m = s * m + (1.0 - s) * x
            last = m / (1.0 - s ** t) if s > 0 else x
        out.append(last)
    return out
