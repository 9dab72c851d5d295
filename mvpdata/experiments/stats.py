"""The statistics a study reports, for its design: rows evaluated on the same episodes (paired),
seeds as the unit that generalises (a new training run is a new seed).

Per row: each seed's success rate, their mean with a t-interval over seeds, and the pooled
Wilson interval over all episodes as a secondary figure (it treats episodes of different seeds
as one sample and so ignores the seed spread, which is why it is not the primary interval).
Per contrast: the difference of the seed means with a paired t-interval (seed s of both rows
shares its demonstration draw and its evaluation episodes), an exact McNemar test on the
same episodes per seed and stratified over seeds (the discordant pairs summed, which is the
Mantel-Haenszel test for matched pairs), and an exact sign-flip permutation test over the
seeds' paired differences; Holm's adjustment across a study's declared contrasts.

Plain functions of numbers: no records, no files.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Sequence

Z95 = 1.959963984540054


def wilson(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion, as fractions (0-1); (nan, nan) for n = 0."""
    if n <= 0:
        return math.nan, math.nan
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def t_interval(values: Sequence[float], level: float = 0.95) -> tuple[float, float, float]:
    """(mean, low, high): Student's t-interval of the mean of `values` (n - 1 degrees of
    freedom); low and high are nan for fewer than two values."""
    from scipy import stats

    n = len(values)
    if n == 0:
        return math.nan, math.nan, math.nan
    mean = sum(values) / n
    if n < 2:
        return mean, math.nan, math.nan
    sd = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1))
    half = float(stats.t.ppf(0.5 + level / 2, n - 1)) * sd / math.sqrt(n)
    return mean, mean - half, mean + half


def mcnemar_exact(gained: int, lost: int) -> float:
    """Two-sided exact McNemar test: the discordant pairs (episodes one row solves and the other
    does not, `gained` one way and `lost` the other) as Binomial(gained + lost, 1/2)."""
    from scipy import stats

    n = gained + lost
    if n == 0:
        return 1.0
    return min(1.0, 2.0 * float(stats.binom.cdf(min(gained, lost), n, 0.5)))


def sign_flip_p(differences: Sequence[float]) -> float:
    """Exact two-sided permutation test of paired differences (one per seed) around 0: the share
    of the 2^n sign assignments whose mean is at least as far from 0 as the observed one. With n
    seeds the smallest possible p is 2 / 2^n (0.5 at two seeds, 0.125 at four)."""
    n = len(differences)
    if n == 0:
        return math.nan
    observed = abs(sum(differences))
    hits = 0
    for signs in itertools.product((1, -1), repeat=n):
        if abs(sum(s * d for s, d in zip(signs, differences))) >= observed - 1e-12:
            hits += 1
    return hits / 2 ** n


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm's step-down adjustment of a family of p-values (nan entries are left out of the family
    and stay nan)."""
    idx = [i for i, p in enumerate(pvalues) if not math.isnan(p)]
    order = sorted(idx, key=lambda i: pvalues[i])
    m = len(order)
    out = [math.nan] * len(pvalues)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * pvalues[i]))
        out[i] = running
    return out


@dataclass
class RowSummary:
    """One row of a study: success rates in percent."""
    seeds: list[int]
    per_seed: list[float]
    mean: float
    low: float   # t-interval over seeds (nan below two seeds)
    high: float
    successes: int
    episodes: int
    wilson_low: float
    wilson_high: float


def summarise(per_seed: dict[int, Sequence[bool]]) -> RowSummary:
    """{seed: that seed's episode outcomes} -> the row's figures, in percent."""
    seeds = sorted(per_seed)
    rates = [100.0 * sum(per_seed[s]) / len(per_seed[s]) for s in seeds]
    mean, lo, hi = t_interval(rates)
    k = sum(sum(per_seed[s]) for s in seeds)
    n = sum(len(per_seed[s]) for s in seeds)
    wl, wh = wilson(k, n)
    return RowSummary(seeds, rates, mean, lo, hi, k, n, 100 * wl, 100 * wh)


@dataclass
class ContrastSummary:
    """Row a against row b over the seeds both have, in percentage points."""
    seeds: list[int]
    differences: list[float]   # a - b per seed
    mean: float
    low: float
    high: float
    permutation_p: float       # sign flips over the seeds
    per_seed: list[tuple[int, int, float]]  # (gained, lost, exact McNemar p) per seed, on the episodes both ran
    gained: int
    lost: int
    mcnemar_p: float           # stratified: the discordant pairs summed over seeds


def contrast(a: dict[int, dict], b: dict[int, dict]) -> ContrastSummary:
    """a, b: {seed: {episode key: success}} of two rows. Seeds both rows have are paired; within a
    seed, the episodes both rows ran (same task, variation and simulator seed) are paired."""
    seeds = sorted(set(a) & set(b))
    diffs, per_seed = [], []
    for s in seeds:
        ra = 100.0 * sum(a[s].values()) / len(a[s])
        rb = 100.0 * sum(b[s].values()) / len(b[s])
        diffs.append(ra - rb)
        common = sorted(set(a[s]) & set(b[s]))
        g = sum(1 for k in common if a[s][k] and not b[s][k])
        ls = sum(1 for k in common if b[s][k] and not a[s][k])
        per_seed.append((g, ls, mcnemar_exact(g, ls)))
    mean, lo, hi = t_interval(diffs)
    gained = sum(g for g, _, _ in per_seed)
    lost = sum(ls for _, ls, _ in per_seed)
    return ContrastSummary(seeds, diffs, mean, lo, hi, sign_flip_p(diffs), per_seed, gained, lost,
                           mcnemar_exact(gained, lost) if seeds else math.nan)
