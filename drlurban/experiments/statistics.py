"""Intervals for shares of evaluation episodes, and the comparison with a published share.

A share here is the fraction of a run's evaluation episodes that reach a checkpoint; an
algorithm's share is the mean of its seeds' shares. Two sources of chance move it: which
seeds were trained (runs of one algorithm differ), and which episodes each run was scored
on (50 episodes are a sample of the traffic). An interval that pools seeds has to carry both.

`two_level_interval` does: a two-level (hierarchical) bootstrap. Each resample draws the
seeds with replacement, then, within each drawn seed, that seed's episodes with replacement,
and takes the mean of the drawn seeds' shares; the interval is the 2.5th and 97.5th
percentile of the resampled means (percentile bootstrap, 10 000 resamples, seeded). It is the
stratified bootstrap of Agarwal et al. (2021, "Deep Reinforcement Learning at the Edge of the
Statistical Precipice", the rliable library) taken one level down: rliable resamples runs
within each task of a runs x tasks score matrix; here the runs are resampled, and then the
episodes within each run. rliable installs with our pins but resamples one level only, so
this module writes the two levels itself. For 0/1 outcomes, drawing a seed's n episodes with
replacement gives Binomial(n, k/n) successes (k of its n episodes succeeded), so the count
is drawn directly; the distribution is the same as drawing episode by episode
(tests/test_statistics.py enumerates every resample of a small case). A single run keeps its
Wilson score interval (`wilson`).

The two-level interval errs on the wide side when the seeds agree: a drawn seed's observed
share already carries its episodes' chance, and drawing its episodes again adds that chance a
second time. With S seeds of n episodes, seed shares spread with variance s_b^2 and episode
variance p(1-p), the resampled mean has a variance of about
((S-1)/S (s_b^2 + p(1-p)/n) + p(1-p)/n) / S against the mean's (s_b^2 + p(1-p)/n) / S: up to
(2S-1)/S times as large where the seeds' true shares do not differ (5/3 with three seeds,
towards twice with many), and (S-1)/S times, a little narrow, where they differ much. The
power figures (scripts/power.py) count what that costs in seeds.

`seed_level_interval` is the bootstrap of the seeds' shares alone (resample seeds, keep their
shares): with three seeds it is about their min-max range and ignores that each share comes
from 50 episodes. The success table used it until the two-level interval replaced it; it is
kept to show the difference (notebook 09), and with one episode a seed the two coincide.

`rise_interval` is the same two levels for a change along learning curves: how much the runs'
evaluations rose from one window of training to the next (the plan's budgets,
drlurban.experiments.budgets), the runs resampled and then each window's evaluations.

`compare_with_published` says whether our share is above, below, or not distinguishable at
95 % from a share published from a number of trials of one model (the paper's Table I: 50 a
cell). Test: a bootstrap of the difference. Each resample is our two-level resample minus a
resample of the published trials (their successes drawn with replacement: Binomial(trials,
published share) successes), and the verdict is "above" if the 2.5th percentile of the
differences is above 0, "below" if the 97.5th is below 0, "not distinguishable" otherwise
(two-sided, 95 %). Why this test: our side is a mean over few seeds of shares near 0 or 1,
where a normal approximation (a z-test of two proportions) misstates the spread, and a
two-proportion test on pooled episodes would treat our 150 episodes as one run's; the
bootstrap of the difference uses the same two-level model as our interval, so verdict and
interval agree, and the published side carries its own trials' chance. What it cannot carry:
the paper scored one trained model, so the spread between its seeds is unknown and not in
the test; and a published 0 % or 100 % has no spread in its resample (every resample of 0
successes in 50 is 0), so the verdict there rests on our side alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

Z95 = 1.959963984540054
RESAMPLES = 10_000
LEVEL = 0.95


def wilson(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (95 % by default)."""
    if n == 0:
        return (float("nan"), float("nan"))
    p = successes / n
    denominator = 1 + z**2 / n
    centre = (p + z**2 / (2 * n)) / denominator
    half = z * np.sqrt(p * (1 - p) / n + z**2 / (4 * n**2)) / denominator
    # With no success (or no failure) the bound is exactly 0 (or 1); rounding would leave 1e-17.
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == n else min(1.0, centre + half)
    return (low, high)


def _counts(outcomes) -> tuple[np.ndarray, np.ndarray]:
    """(successes, episodes) per seed from a list of 0/1 (or boolean) arrays, one a seed."""
    arrays = [np.asarray(o, dtype=float) for o in outcomes]
    if not arrays or any(a.size == 0 for a in arrays):
        raise ValueError("need at least one seed, each with at least one episode")
    if any(np.any((a != 0) & (a != 1)) for a in arrays):
        raise ValueError("outcomes must be 0/1 (or booleans), one array a seed")
    return np.array([a.sum() for a in arrays]), np.array([a.size for a in arrays])


def two_level_resamples(outcomes, resamples: int = RESAMPLES, seed: int = 0) -> np.ndarray:
    """`resamples` draws of the mean over seeds of their shares, each draw resampling the
    seeds with replacement and then each drawn seed's episodes with replacement.
    `outcomes`: one 0/1 array a seed (1: the episode succeeded)."""
    successes, episodes = _counts(outcomes)
    rng = np.random.default_rng(seed)
    drawn = rng.integers(0, len(episodes), size=(resamples, len(episodes)))  # the seeds of each resample
    n = episodes[drawn]
    counts = rng.binomial(n, successes[drawn] / n)  # n episodes of the seed drawn with replacement
    return (counts / n).mean(axis=1)


def seed_level_resamples(outcomes, resamples: int = RESAMPLES, seed: int = 0) -> np.ndarray:
    """`resamples` draws of the mean over seeds of their shares, resampling the seeds only
    (each drawn seed keeps its observed share)."""
    successes, episodes = _counts(outcomes)
    rng = np.random.default_rng(seed)
    drawn = rng.integers(0, len(episodes), size=(resamples, len(episodes)))
    return (successes / episodes)[drawn].mean(axis=1)


def _percentiles(draws: np.ndarray, level: float = LEVEL) -> tuple[float, float]:
    tail = 100 * (1 - level) / 2
    return float(np.percentile(draws, tail)), float(np.percentile(draws, 100 - tail))


def share(outcomes) -> float:
    """The mean over seeds of each seed's share of successful episodes."""
    successes, episodes = _counts(outcomes)
    return float(np.mean(successes / episodes))


def two_level_interval(outcomes, resamples: int = RESAMPLES, seed: int = 0) -> tuple[float, float, float]:
    """(share, low, high): the mean over seeds of their shares and its 95 % interval, the
    percentile two-level bootstrap for several seeds, the Wilson interval for one.
    `outcomes`: one 0/1 array a seed."""
    successes, episodes = _counts(outcomes)
    if len(episodes) == 1:
        return (share(outcomes), *wilson(int(successes[0]), int(episodes[0])))
    return (share(outcomes), *_percentiles(two_level_resamples(outcomes, resamples, seed)))


def seed_level_interval(outcomes, resamples: int = RESAMPLES, seed: int = 0) -> tuple[float, float, float]:
    """(share, low, high) with the percentile bootstrap over seeds alone (see the module's
    docstring: too narrow for few seeds; kept for comparison)."""
    return (share(outcomes), *_percentiles(seed_level_resamples(outcomes, resamples, seed)))


def rise_interval(before, after, resamples: int = RESAMPLES, seed: int = 0) -> tuple[float, float, float]:
    """(rise, low, high): how much a learning curve rose between two windows of evaluations,
    the mean over runs of (mean of `after` - mean of `before`), with its 95 % interval, a
    two-level percentile bootstrap: the runs drawn with replacement, then within each drawn
    run each window's evaluations with replacement, the two windows apart.
    `before`, `after`: one array a run of its evaluations' values in each window (a share of
    the evaluation's episodes, say). The unit within a run is the evaluation, not the episode:
    a run's evaluations replay the same starts with a policy that changes, so they, not the
    episodes, are the draws that differ."""
    before, after = [np.asarray(b, dtype=float) for b in before], [np.asarray(a, dtype=float) for a in after]
    if not before or len(before) != len(after) or any(x.size == 0 for x in before + after):
        raise ValueError("need the same runs before and after, at least one, each with at least one evaluation "
                         f"in each window (got {len(before)} and {len(after)} runs)")
    rng = np.random.default_rng(seed)
    runs = len(before)
    drawn = rng.integers(0, runs, size=(resamples, runs))
    rises = np.zeros((resamples, runs))  # one per drawn run of each resample, its windows drawn anew
    for run in range(runs):
        slots = drawn == run
        for sign, values in ((1, after[run]), (-1, before[run])):
            picks = rng.integers(0, values.size, size=(int(slots.sum()), values.size))
            rises[slots] += sign * values[picks].mean(axis=1)
    draws = rises.mean(axis=1)
    observed = float(np.mean([a.mean() - b.mean() for a, b in zip(after, before)]))
    return (observed, *_percentiles(draws))


@dataclass(frozen=True)
class Comparison:
    """Ours minus a published share: the observed difference, its 95 % bootstrap interval
    and the verdict ("above", "below", "not distinguishable")."""
    difference: float
    low: float
    high: float

    @property
    def verdict(self) -> str:
        if self.low > 0:
            return "above"
        if self.high < 0:
            return "below"
        return "not distinguishable"


def compare_with_published(outcomes, published: float, trials: int, resamples: int = RESAMPLES,
                           seed: int = 0) -> Comparison:
    """Ours (one 0/1 array a seed) against a share `published` from `trials` trials of one
    model: the bootstrap of the difference (see the module's docstring). With one seed of
    ours, its episodes alone are resampled."""
    if not 0 <= published <= 1 or trials < 1:
        raise ValueError(f"published must be a share in [0, 1] and trials positive, got {published!r}, {trials!r}")
    successes = int(round(published * trials))
    if not np.isclose(successes / trials, published):
        raise ValueError(f"a share of {published!r} is no whole number of {trials} trials")
    ours = two_level_resamples(outcomes, resamples, seed)
    theirs = np.random.default_rng([seed, 1]).binomial(trials, successes / trials, size=resamples) / trials
    return Comparison(share(outcomes) - published, *_percentiles(ours - theirs))


# -- power --------------------------------------------------------------------------------
def variance_components(outcomes) -> tuple[float, float]:
    """(between-seed variance of the true shares, mean within-seed episode variance p(1-p))
    from one 0/1 array a seed, by the method of moments: the variance of the seeds' observed
    shares is the between-seed variance plus p(1-p)/n, and p(1-p)/n is estimated without bias
    by p_hat (1 - p_hat) / (n - 1). The between-seed estimate may come out negative (the seeds
    agree more than their episodes' chance alone would make them); it is returned as it is."""
    successes, episodes = _counts(outcomes)
    if len(episodes) < 2 or np.any(episodes < 2):
        raise ValueError("need at least two seeds of at least two episodes")
    p = successes / episodes
    within_of_mean = p * (1 - p) / (episodes - 1)  # unbiased for p(1-p)/n
    between = float(np.var(p, ddof=1) - np.mean(within_of_mean))
    return between, float(np.mean(p * (1 - p) * episodes / (episodes - 1)))


def seeds_needed(difference: float, share_a: float, share_b: float, between: float, episodes: int,
                 level: float = LEVEL, power: float = 0.8) -> int:
    """Seeds a side to tell `share_a` from `share_b` (`difference` apart) with a two-sided
    test at `level` and the given power, each seed scored on `episodes` episodes, the seeds'
    true shares spread with variance `between`: the normal approximation to the difference of
    two means over seeds, each seed's share having variance between + (p(1-p) - between)/n."""
    from statistics import NormalDist

    z = NormalDist().inv_cdf(1 - (1 - level) / 2) + NormalDist().inv_cdf(power)
    per_seed = sum(between + (p * (1 - p) - between) / episodes for p in (share_a, share_b))
    return int(np.ceil(per_seed * (z / difference) ** 2))


def simulated_power(share_a: float, share_b: float, between: float, seeds: int, episodes: int,
                    experiments: int = 400, resamples: int = 2000, seed: int = 0) -> float:
    """The share of simulated experiments in which the two-level bootstrap of the difference
    (as `compare_with_published`, but with both sides resampled at two levels) excludes 0:
    each experiment draws `seeds` true shares a side from a beta distribution with the side's
    mean and variance `between` (all equal when between is 0), then `episodes` episodes a
    seed."""
    rng = np.random.default_rng(seed)
    found = 0
    for experiment in range(experiments):
        draws = []
        for mean in (share_a, share_b):
            if between > 0:
                concentration = mean * (1 - mean) / between - 1
                if concentration <= 0:
                    raise ValueError(f"a between-seed variance of {between} is too large for a mean of {mean}")
                truths = rng.beta(mean * concentration, (1 - mean) * concentration, size=seeds)
            else:
                truths = np.full(seeds, mean)
            outcomes = [rng.random(episodes) < t for t in truths]
            draws.append(two_level_resamples(outcomes, resamples, seed=int(rng.integers(2**31))))
        low, high = _percentiles(draws[0] - draws[1])
        found += low > 0 or high < 0
    return found / experiments
