"""95 % intervals and verdicts for the cross-check's LIGGGHTS / numpy ratios (`pygrind crosscheck`).

Data.  Each run's record is cut into time blocks of about one drum revolution
(:func:`pygrind.refdem.metrics.block_metrics`); a metric is kept per block as a numerator and a
denominator sum, and its value over any set of blocks is sum(num) / sum(den).  The two runs are
independent simulations of the same condition.

Intervals:

* block bootstrap (every row but S): each run's blocks resampled with replacement, independently;
  the percentile interval of the replicates' ratios, expanded for few blocks (tail probability
  alpha/2 -> Phi(-sqrt(n/(n-1)) t_{n-1}(1 - alpha/2)), n the smaller block count; Hesterberg);
* Poisson (count and rate rows): the Clopper-Pearson interval of p = rho e_a / (rho e_a + e_b)
  given N = n_a + n_b, mapped to the rate ratio rho; the wider of this and the bootstrap is
  reported, and the row says which;
* S (:func:`pygrind.breakage.headline.S_dem`): each run's delete-one-block jackknife standard error
  (:func:`pygrind.breakage.headline.jackknife_S`), R exp(+-t_nu sqrt((se_a/S_a)^2 + (se_b/S_b)^2))
  with Welch-Satterthwaite nu.

Verdict (:func:`verdict`).  A row is decided only when its half-width is at most
``max_half_width_rel`` (10 %) of the ratio: it "agrees" if the whole interval lies inside the band
(0.85-1.15), "disagrees" if entirely outside, and is "inconclusive" if it straddles an edge; an
imprecise interval is "inconclusive" wherever it lies.  :func:`record_needed_s` gives the record
that would decide an undecided row (half-widths shrink as 1/sqrt(record)).

Why these intervals (percentile, not BCa; the Poisson assumption; the jackknife for S):
docs/validation.md (cross-check intervals)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.stats import beta, norm
from scipy.stats import t as student_t

from ..breakage.headline import jackknife_interval

LEVEL = 0.95
N_BOOT = 10000
SEED = 20261217
VERDICTS = ("agrees", "disagrees", "inconclusive")


@dataclass(frozen=True)
class Band:
    """The agreement band of a LIGGGHTS / numpy ratio and the precision a decision needs."""
    low: float = 0.85
    high: float = 1.15
    max_half_width_rel: float = 0.10


BAND = Band()


def ratio_of_sums(num, den) -> float:
    """sum(num) / sum(den); NaN when the denominator sums to zero."""
    d = float(np.sum(den))
    return float(np.sum(num)) / d if d != 0 else math.nan


def bootstrap_weights(n_blocks: int, n_boot: int, rng: np.random.Generator) -> np.ndarray:
    """(n_boot, n_blocks) how often each block is drawn in each bootstrap resample of n_blocks."""
    if n_blocks < 2:
        raise ValueError(f"n_blocks = {n_blocks}; allowed: at least 2 blocks")
    return rng.multinomial(n_blocks, np.full(n_blocks, 1.0 / n_blocks), size=n_boot)


def replicates(num, den, weights: np.ndarray) -> np.ndarray:
    """The metric sum(num) / sum(den) of every bootstrap resample (rows of weights)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return (weights @ np.asarray(num, float)) / (weights @ np.asarray(den, float))


def jackknife_se_rel(num, den) -> float:
    """Relative standard error of sum(num) / sum(den) over blocks from its delete-one-block values
    (one run's share of a ratio's uncertainty: the ratio of two like runs has about sqrt(2) times it)."""
    num, den = np.asarray(num, float), np.asarray(den, float)
    n = len(num)
    if n < 2:
        raise ValueError(f"{n} block(s); allowed: at least 2")
    with np.errstate(invalid="ignore", divide="ignore"):
        loo = (num.sum() - num) / (den.sum() - den)
    v = ratio_of_sums(num, den)
    return float(math.sqrt((n - 1) / n * np.sum((loo - loo.mean()) ** 2)) / abs(v)) if v else math.inf


def expanded_tail(n: int, level: float = LEVEL) -> float:
    """Tail probability of the expanded percentile interval for n blocks:
    Phi(-sqrt(n / (n - 1)) t_{n-1}(1/2 + level/2)); (1 - level) / 2 as n grows."""
    if n < 2:
        raise ValueError(f"n = {n}; allowed: at least 2 blocks")
    return float(norm.cdf(-math.sqrt(n / (n - 1)) * student_t.ppf(0.5 + level / 2, n - 1)))


def bootstrap_ratio_interval(rep_a: np.ndarray, rep_b: np.ndarray, n_blocks: int,
                             level: float = LEVEL, expand: bool = True) -> tuple[float, float]:
    """Percentile interval of the ratio rep_a / rep_b of two runs' independent bootstrap replicates,
    expanded for n_blocks (:func:`expanded_tail`) unless expand is False; NaN if more than 1 % of
    the replicates are undefined."""
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.asarray(rep_a, float) / np.asarray(rep_b, float)
    if np.mean(~np.isfinite(r)) > 0.01:
        return math.nan, math.nan
    a = expanded_tail(n_blocks, level) if expand else (1 - level) / 2
    r = r[np.isfinite(r)]
    return float(np.quantile(r, a)), float(np.quantile(r, 1 - a))


def poisson_ratio_interval(n_a: float, exposure_a: float, n_b: float, exposure_b: float,
                           level: float = LEVEL) -> tuple[float, float]:
    """Exact interval of the ratio of two Poisson rates (n_a / exposure_a) / (n_b / exposure_b):
    n_a given n_a + n_b is binomial; its Clopper-Pearson interval mapped to the rate ratio."""
    na, nb = int(round(n_a)), int(round(n_b))
    if na < 0 or nb < 0 or not (exposure_a > 0 and exposure_b > 0):
        raise ValueError(f"counts ({n_a}, {n_b}) and exposures ({exposure_a}, {exposure_b}); allowed: "
                         f"counts >= 0, exposures > 0")
    if na + nb == 0:
        return math.nan, math.nan
    a = (1 - level) / 2
    p_lo = float(beta.ppf(a, na, nb + 1)) if na > 0 else 0.0
    p_hi = float(beta.ppf(1 - a, na + 1, nb)) if nb > 0 else 1.0
    f = exposure_b / exposure_a
    return p_lo / (1 - p_lo) * f, (p_hi / (1 - p_hi) * f if p_hi < 1 else math.inf)


def jackknife_ratio_interval(S_a: float, loo_a, S_b: float, loo_b, level: float = LEVEL
                             ) -> tuple[float, float]:
    """Interval of S_a / S_b from each run's delete-one-block values (module docstring)."""
    if not (S_a > 0 and S_b > 0):
        return math.nan, math.nan
    loo_a, loo_b = np.asarray(loo_a, float), np.asarray(loo_b, float)
    va = (jackknife_interval(S_a, loo_a, level)[2] / S_a) ** 2
    vb = (jackknife_interval(S_b, loo_b, level)[2] / S_b) ** 2
    if va + vb == 0:
        return S_a / S_b, S_a / S_b
    nu = (va + vb) ** 2 / (va ** 2 / (len(loo_a) - 1) + vb ** 2 / (len(loo_b) - 1))
    h = float(student_t.ppf(0.5 + level / 2, nu)) * math.sqrt(va + vb)
    R = S_a / S_b
    return R * math.exp(-h), R * math.exp(h)


def half_width_rel(ratio: float, lo: float, hi: float) -> float:
    """(hi - lo) / 2 / ratio; inf when undefined."""
    if not all(math.isfinite(v) for v in (ratio, lo, hi)) or ratio <= 0:
        return math.inf
    return (hi - lo) / 2 / ratio


def verdict(ratio: float, lo: float, hi: float, band: Band = BAND) -> str:
    """"agrees", "disagrees" or "inconclusive" (module docstring)."""
    if half_width_rel(ratio, lo, hi) > band.max_half_width_rel:
        return "inconclusive"
    if band.low <= lo and hi <= band.high:
        return "agrees"
    if hi < band.low or lo > band.high:
        return "disagrees"
    return "inconclusive"


def n_blocks_for(record_s: float, revolution_s: float | None) -> int:
    """Blocks of a record of record_s (:func:`pygrind.breakage.headline.default_block_s`'s count)."""
    if revolution_s is None or not revolution_s > 0:
        return 4
    return max(4, int(math.floor(record_s / revolution_s + 1e-9)))


def projected_half_width_rel(hw_rel: float, record_s: float, n_blocks: int, new_record_s: float,
                             revolution_s: float | None = None, student: bool = True) -> float:
    """The relative half-width an interval of hw_rel on record_s (n_blocks blocks) would have on
    new_record_s: the standard error shrinks as 1/sqrt(record); with student, the quantile also
    follows the block count, t_{n-1}(0.975) (the expanded bootstrap and the jackknife both use it)."""
    f = math.sqrt(record_s / new_record_s)
    if student:
        n = n_blocks_for(new_record_s, revolution_s)
        f *= float(student_t.ppf(0.975, n - 1) / student_t.ppf(0.975, n_blocks - 1))
    return hw_rel * f


def record_needed_s(record_s: float, ratio: float, lo: float, hi: float, band: Band = BAND,
                    n_blocks: int | None = None, revolution_s: float | None = None, student: bool = False
                    ) -> float:
    """Record length (s) at which the interval, shrinking about the same ratio
    (:func:`projected_half_width_rel`; student needs n_blocks), would be precise enough and clear of
    the nearest band edge; inf if the ratio sits on an edge (within 0.5 %) or the interval is undefined."""
    hw = half_width_rel(ratio, lo, hi)
    if not math.isfinite(hw):
        return math.inf
    margin = min(abs(ratio - band.low), abs(ratio - band.high)) / ratio
    target = min(band.max_half_width_rel, margin)
    if target < 0.005:
        return math.inf
    if hw <= target:
        return record_s
    T_hi = record_s * (hw / target) ** 2            # 1/sqrt(T) alone; the Student factor only shrinks it
    if not student or n_blocks is None:
        return T_hi
    T_lo = record_s
    for _ in range(60):
        T = 0.5 * (T_lo + T_hi)
        if projected_half_width_rel(hw, record_s, n_blocks, T, revolution_s) <= target:
            T_hi = T
        else:
            T_lo = T
    return T_hi
